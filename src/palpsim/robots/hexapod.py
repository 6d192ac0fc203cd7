"""PI H-820 hexapod (Stewart platform): geometry, PI pose convention, IK, FK, workspace.

Frames (all right-handed, SI units):
- base frame B: origin at the centre of the base's mounting face, z up (the model root).
- platform frame P: origin at the centre of the platform's top face, axes parallel to B at
  the home pose; at home it sits at ``(0, 0, geometry.home_height)`` in B.

PI pose convention (manual MS207E, status C in docs/hardware.md): a pose is
``X, Y, Z`` (translation of the pivot point, [m]) and ``U, V, W`` (rotations about the
pivot point, [rad]), composed U -> V -> W. The pivot point is fixed in the platform
frame (``geometry.pivot``, platform coordinates at home) and moves with the platform.
Our reading of "U -> V -> W" is rotations about the moving axes, i.e.
``R = Rx(U) @ Ry(V) @ Rz(W)`` (first U about X, then V about the once-rotated Y, then W
about the twice-rotated Z). A point ``a`` of the platform (platform coordinates) is at::

    B_p(a) = p_home + pivot + t + R @ (a - pivot)

Leg i joins base anchor ``b_i`` (cardan joint) to platform anchor ``a_i`` (spherical joint);
its length is ``|B_p(a_i) - b_i|``. Inverse kinematics is that closed form; forward
kinematics inverts it by Newton iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError, check_positive, check_range

__all__ = [
    "AXES",
    "HexapodTravel",
    "HexapodGeometry",
    "HexapodPose",
    "WorkspaceError",
    "rotation_uvw",
    "platform_transform",
    "ik",
    "fk",
    "check_workspace",
    "pose_from_transform",
]

AXES = ("X", "Y", "Z", "U", "V", "W")


class WorkspaceError(ConfigError):
    """A commanded pose is outside the hexapod's travel or needs a leg outside its stroke."""


@dataclass(frozen=True)
class HexapodTravel:
    """Travel range per PI axis (each about the pivot, the other axes at zero).

    Defaults are the H-820 data-sheet travel as recalled in docs/hardware.md,
    status **U** (unconfirmed): X, Y +-50 mm, Z +-25 mm, thetaX, thetaY +-15 deg,
    thetaZ +-30 deg. They are config values; replace them when the data sheet is checked.

    Attributes:
        x_mm, y_mm, z_mm: half ranges of X, Y, Z [mm].
        u_deg, v_deg, w_deg: half ranges of U, V, W [deg].
    """

    x_mm: float = 50.0
    y_mm: float = 50.0
    z_mm: float = 25.0
    u_deg: float = 15.0
    v_deg: float = 15.0
    w_deg: float = 30.0

    def __post_init__(self) -> None:
        for name in ("x_mm", "y_mm", "z_mm", "u_deg", "v_deg", "w_deg"):
            check_positive(f"hexapod.travel.{name}", getattr(self, name))

    def half_ranges(self) -> np.ndarray:
        """(6,) half ranges in SI: [m, m, m, rad, rad, rad]."""
        return np.array(
            [self.x_mm * 1e-3, self.y_mm * 1e-3, self.z_mm * 1e-3,
             math.radians(self.u_deg), math.radians(self.v_deg), math.radians(self.w_deg)]
        )


@dataclass(frozen=True)
class HexapodGeometry:
    """Joint layout and strut stroke of the Stewart platform.

    PI does not publish the H-820 joint radii or strut stroke (docs/hardware.md: "not found"),
    so every value here is **assumed** (chosen to resemble an H-820-sized hexapod, base
    about 350 mm across) and configurable. The default stroke (0.205 ... 0.325 m) covers
    each axis alone at its travel limit and all eight X/Y/Z translation corners with at
    least 10 mm of margin (needed 0.2176 ... 0.3133 m); combined translation + rotation
    corners may need more and are then refused by :func:`check_workspace` (the real
    H-820's travel ranges are interdependent too). See models/hexapod_h820/README.md.

    Attributes:
        base_radius: radius of the circle of base (cardan) joint centres [m].
        platform_radius: radius of the circle of platform (spherical) joint centres [m].
        base_half_angle_deg: half angular spacing of a base joint pair about 0/120/240 deg [deg].
        platform_half_angle_deg: half spacing of a platform pair about 60/180/300 deg [deg].
        base_joint_height: height of the base joint plane above the base mounting face [m].
        platform_joint_depth: depth of the platform joint plane below the platform top [m].
        home_height: height of the platform top above the base mounting face at home [m].
        stroke_min, stroke_max: allowed leg length (joint centre to joint centre) [m].
        pivot: pivot point in platform coordinates [m] (PI default is the platform origin).
        travel: per-axis travel limits.
    """

    base_radius: float = 0.150
    platform_radius: float = 0.100
    base_half_angle_deg: float = 10.0
    platform_half_angle_deg: float = 10.0
    base_joint_height: float = 0.030
    platform_joint_depth: float = 0.030
    home_height: float = 0.300
    stroke_min: float = 0.205
    stroke_max: float = 0.325
    pivot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    travel: HexapodTravel = field(default_factory=HexapodTravel)

    def __post_init__(self) -> None:
        check_positive("hexapod.base_radius", self.base_radius, "m")
        check_positive("hexapod.platform_radius", self.platform_radius, "m")
        check_range("hexapod.base_half_angle_deg", self.base_half_angle_deg, 0.0, 60.0,
                    lo_inclusive=False, hi_inclusive=False, unit="deg")
        check_range("hexapod.platform_half_angle_deg", self.platform_half_angle_deg, 0.0, 60.0,
                    lo_inclusive=False, hi_inclusive=False, unit="deg")
        check_positive("hexapod.base_joint_height", self.base_joint_height, "m")
        check_positive("hexapod.platform_joint_depth", self.platform_joint_depth, "m")
        check_range("hexapod.home_height", self.home_height,
                    self.base_joint_height + self.platform_joint_depth, None,
                    lo_inclusive=False, unit="m")
        check_positive("hexapod.stroke_min", self.stroke_min, "m")
        check_range("hexapod.stroke_max", self.stroke_max, self.stroke_min, None,
                    lo_inclusive=False, unit="m")
        if len(self.pivot) != 3 or not all(math.isfinite(float(c)) for c in self.pivot):
            raise ConfigError("hexapod.pivot", self.pivot, "three finite coordinates [m]")
        l0 = self.home_leg_length
        if not self.stroke_min <= l0 <= self.stroke_max:
            raise ConfigError("hexapod.home_height", self.home_height,
                              f"a home leg length {l0:.4g} m inside the stroke "
                              f"[{self.stroke_min:g}, {self.stroke_max:g}] m")

    def with_pivot(self, pivot: tuple[float, float, float]) -> "HexapodGeometry":
        """Copy with another pivot point (platform coordinates [m])."""
        return replace(self, pivot=tuple(float(c) for c in pivot))

    @property
    def base_anchors(self) -> np.ndarray:
        """(6, 3) cardan joint centres in the base frame [m]."""
        return _anchors(self.base_radius, self.base_half_angle_deg, 0.0, self.base_joint_height)

    @property
    def platform_anchors(self) -> np.ndarray:
        """(6, 3) spherical joint centres in platform coordinates [m].

        Ordered so that leg i joins base pair k's joint to the neighbouring platform
        pair (the usual crossed 6-6 layout).
        """
        a = _anchors(self.platform_radius, self.platform_half_angle_deg, 60.0, -self.platform_joint_depth)
        # base joint (k, +) pairs with platform pair k (centre 60 + 120k), joint (-);
        # base joint (k, -) pairs with platform pair k-1, joint (+).
        order = [5, 0, 1, 2, 3, 4]
        return a[order]

    @property
    def home_leg_length(self) -> float:
        """Leg length at the home pose [m] (equal for all six legs by symmetry)."""
        return float(np.linalg.norm(self.home_leg_vectors()[0]))

    def home_leg_vectors(self) -> np.ndarray:
        """(6, 3) vectors from base anchor to platform anchor at home [m]."""
        p_home = np.array([0.0, 0.0, self.home_height])
        return p_home + self.platform_anchors - self.base_anchors


def _anchors(radius: float, half_angle_deg: float, offset_deg: float, z: float) -> np.ndarray:
    angles = []
    for k in range(3):
        c = offset_deg + 120.0 * k
        angles += [c - half_angle_deg, c + half_angle_deg]
    th = np.radians(angles)
    return np.column_stack([radius * np.cos(th), radius * np.sin(th), np.full(6, z)])


@dataclass(frozen=True)
class HexapodPose:
    """A PI hexapod pose: X, Y, Z [m] and U, V, W [rad] (see module docstring)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0

    @staticmethod
    def from_array(q: np.ndarray) -> "HexapodPose":
        """From (6,) [m, m, m, rad, rad, rad]."""
        q = np.asarray(q, dtype=float).reshape(6)
        return HexapodPose(*map(float, q))

    @staticmethod
    def from_mm_deg(x_mm: float = 0.0, y_mm: float = 0.0, z_mm: float = 0.0,
                    u_deg: float = 0.0, v_deg: float = 0.0, w_deg: float = 0.0) -> "HexapodPose":
        """From PI controller units (mm, deg)."""
        return HexapodPose(x_mm * 1e-3, y_mm * 1e-3, z_mm * 1e-3,
                           math.radians(u_deg), math.radians(v_deg), math.radians(w_deg))

    def as_array(self) -> np.ndarray:
        """(6,) [m, m, m, rad, rad, rad]."""
        return np.array([self.x, self.y, self.z, self.u, self.v, self.w])

    def shifted(self, dz: float) -> "HexapodPose":
        """The same pose moved ``dz`` [m] along the platform z (up: + in the PI convention)."""
        return HexapodPose(self.x, self.y, self.z + dz, self.u, self.v, self.w)


def rotation_uvw(u: float, v: float, w: float) -> np.ndarray:
    """Rotation matrix of PI angles composed U -> V -> W: ``Rx(u) @ Ry(v) @ Rz(w)`` [rad]."""
    cu, su = math.cos(u), math.sin(u)
    cv, sv = math.cos(v), math.sin(v)
    cw, sw = math.cos(w), math.sin(w)
    rx = np.array([[1, 0, 0], [0, cu, -su], [0, su, cu]])
    ry = np.array([[cv, 0, sv], [0, 1, 0], [-sv, 0, cv]])
    rz = np.array([[cw, -sw, 0], [sw, cw, 0], [0, 0, 1]])
    return rx @ ry @ rz


def platform_transform(pose: HexapodPose, geometry: HexapodGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Platform frame in the base frame: (origin (3,) [m], rotation (3, 3))."""
    r = rotation_uvw(pose.u, pose.v, pose.w)
    c = np.asarray(geometry.pivot, dtype=float)
    p = np.array([0.0, 0.0, geometry.home_height]) + c + np.array([pose.x, pose.y, pose.z]) - r @ c
    return p, r


def pose_from_transform(origin: np.ndarray, rotation: np.ndarray, geometry: HexapodGeometry) -> HexapodPose:
    """Inverse of :func:`platform_transform`: PI pose of a platform frame given in the base
    frame (origin [m], rotation 3x3). Valid for |V| < 90 deg."""
    r = np.asarray(rotation, dtype=float)
    v = math.asin(max(-1.0, min(1.0, r[0, 2])))
    u = math.atan2(-r[1, 2], r[2, 2])
    w = math.atan2(-r[0, 1], r[0, 0])
    c = np.asarray(geometry.pivot, dtype=float)
    t = np.asarray(origin, dtype=float) - np.array([0.0, 0.0, geometry.home_height]) - c + r @ c
    return HexapodPose(float(t[0]), float(t[1]), float(t[2]), u, v, w)


def _leg_lengths(q: np.ndarray, geometry: HexapodGeometry, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    p, r = platform_transform(HexapodPose.from_array(q), geometry)
    return np.linalg.norm(p + a @ r.T - b, axis=1)


def ik(pose: HexapodPose, geometry: HexapodGeometry, *, check: bool = True) -> np.ndarray:
    """Leg lengths (6,) [m] for ``pose`` (closed form).

    With ``check`` (default) the pose is first passed through :func:`check_workspace`,
    which raises :class:`WorkspaceError` naming the axis or leg that is out of range.
    """
    if check:
        return check_workspace(pose, geometry)
    return _leg_lengths(pose.as_array(), geometry, geometry.base_anchors, geometry.platform_anchors)


def fk(
    lengths: np.ndarray,
    geometry: HexapodGeometry,
    *,
    guess: HexapodPose | None = None,
    tol: float = 1e-13,
    max_iter: int = 50,
) -> HexapodPose:
    """Pose for six leg lengths [m] by Newton iteration from ``guess`` (home by default).

    The Jacobian is taken by central differences (the residual itself is exact, so the
    converged pose is exact to ``tol`` [m] in leg length). Raises ConfigError if the
    lengths are not six finite numbers, and RuntimeError if Newton does not converge
    (lengths that no pose realises, or a singular configuration).
    """
    lengths = np.asarray(lengths, dtype=float)
    if lengths.shape != (6,) or not np.all(np.isfinite(lengths)):
        raise ConfigError("lengths", lengths, "six finite leg lengths [m]")
    b, a = geometry.base_anchors, geometry.platform_anchors
    q = (guess or HexapodPose()).as_array()
    h = 1e-7
    for _ in range(max_iter):
        res = _leg_lengths(q, geometry, b, a) - lengths
        if np.max(np.abs(res)) < tol:
            return HexapodPose.from_array(q)
        jac = np.empty((6, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            jac[:, j] = (_leg_lengths(q + dq, geometry, b, a) - _leg_lengths(q - dq, geometry, b, a)) / (2 * h)
        if np.linalg.cond(jac) > 1e10:
            raise RuntimeError(f"hexapod fk: singular configuration near pose {q}")
        q = q - np.linalg.solve(jac, res)
    raise RuntimeError(f"hexapod fk: no convergence for lengths {lengths} (residual {np.max(np.abs(res)):.3g} m)")


def check_workspace(pose: HexapodPose, geometry: HexapodGeometry) -> np.ndarray:
    """Refuse a pose outside the travel or needing a leg outside its stroke.

    Returns the leg lengths (6,) [m] when the pose is allowed. Raises
    :class:`WorkspaceError` with field ``pose.<AXIS>`` (PI axis name) or
    ``leg[i].length``.
    """
    q = pose.as_array()
    half = geometry.travel.half_ranges()
    for i, axis in enumerate(AXES):
        if not math.isfinite(q[i]) or abs(q[i]) > half[i] * (1 + 1e-12):
            unit = "m" if i < 3 else "rad"
            shown = f"{q[i] * 1e3:.4g} mm" if i < 3 else f"{math.degrees(q[i]):.4g} deg"
            raise WorkspaceError(
                f"pose.{axis}", float(q[i]),
                f"[{-half[i]:.6g}, {half[i]:.6g}] {unit} (H-820 travel; got {shown})",
            )
    lengths = _leg_lengths(q, geometry, geometry.base_anchors, geometry.platform_anchors)
    for i, length in enumerate(lengths):
        if not geometry.stroke_min <= length <= geometry.stroke_max:
            raise WorkspaceError(
                f"leg[{i}].length", float(length),
                f"[{geometry.stroke_min:g}, {geometry.stroke_max:g}] m (strut stroke) for pose {pose}",
            )
    return lengths
