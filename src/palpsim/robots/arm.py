"""Fanuc M-6iB arm kinematics with Pinocchio, loaded from the same MJCF MuJoCo uses.

All poses are in the arm base frame (``base_link``: z up, on the mounting face) unless a
scene transform is applied by the caller; positions [m], rotations as 3x3 matrices.

- :class:`ArmKinematics`: FK, frame Jacobian, damped-least-squares IK that reports why it
  failed (out of reach, joint limits, singularity), Cartesian straight-line paths that
  respect joint position and velocity limits.
- :class:`RepeatabilityError`: seeded pose-repeatability model (+-0.08 mm, seed 001).
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv

from ..errors import ConfigError, check_positive

__all__ = [
    "ArmKinematics",
    "IKError",
    "IKResult",
    "CartesianPath",
    "RepeatabilityError",
    "REPEATABILITY_M",
    "default_arm_path",
    "rotation_error",
]

# Fanuc M-6iB pose repeatability +-0.08 mm (seed 001 paper, docs/hardware.md: C).
REPEATABILITY_M = 0.08e-3
_DIAG6 = (np.arange(6), np.arange(6))
IK_POS_TOL = 1e-8  # m; well inside the 10 um requirement
IK_ROT_TOL = 1e-7  # rad; well inside 0.01 deg


def default_arm_path() -> pathlib.Path:
    """models/arm_m6ib/arm_m6ib.xml."""
    from ..assets import model_path

    return model_path("arm_m6ib")


class IKError(ConfigError):
    """An IK target cannot be reached; ``allowed`` says why (reach, limits, singularity)."""


def _det3(r: np.ndarray) -> float:
    """Determinant of a 3 x 3 matrix (np.linalg.det costs ~10 us for one)."""
    return float(r[0, 0] * (r[1, 1] * r[2, 2] - r[1, 2] * r[2, 1])
                 - r[0, 1] * (r[1, 0] * r[2, 2] - r[1, 2] * r[2, 0])
                 + r[0, 2] * (r[1, 0] * r[2, 1] - r[1, 1] * r[2, 0]))


@dataclass(frozen=True)
class IKResult:
    """IK solution: joint angles (6,) [rad], residual position [m] and rotation [rad] errors."""

    q: np.ndarray
    position_error: float
    rotation_error: float
    iterations: int


@dataclass(frozen=True)
class CartesianPath:
    """Joint trajectory sampled at ``dt``: ``times`` (N,) [s], ``q`` (N, 6) [rad],
    ``positions`` (N, 3) TCP positions [m] the IK was solved for."""

    times: np.ndarray
    q: np.ndarray
    positions: np.ndarray


def rotation_error(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle of ``r_a^T r_b`` [rad]."""
    c = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0))) if c < 0.999999 else float(
        np.linalg.norm(pin.log3(r_a.T @ r_b)))


class ArmKinematics:
    """Kinematics of the chain in ``models/arm_m6ib/arm_m6ib.xml`` (or ``path``).

    Args:
        path: MJCF file; Pinocchio builds the model from it and the joint velocity
            limits are read from its ``<custom><numeric name="vmax_<joint>">``.
        tcp_position: tool centre point in the ``tool0`` frame [m] (e.g. probe centre).
        tcp_rotation: TCP orientation in the ``tool0`` frame (3x3, default identity).
    """

    def __init__(
        self,
        path: pathlib.Path | str | None = None,
        tcp_position: np.ndarray | None = None,
        tcp_rotation: np.ndarray | None = None,
    ) -> None:
        self.path = pathlib.Path(path) if path is not None else default_arm_path()
        self.model = pin.buildModelFromMJCF(str(self.path))
        self.data = self.model.createData()
        mj = mujoco.MjModel.from_xml_path(str(self.path))
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        vmax = []
        for name in self.joint_names:
            nid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_NUMERIC, f"vmax_{name}")
            if nid < 0:
                raise ConfigError(f"{self.path.name}:numeric", f"vmax_{name}", "a velocity limit per joint")
            vmax.append(float(mj.numeric_data[mj.numeric_adr[nid]]))
        self.velocity_limit = np.array(vmax)
        self.model.velocityLimit = self.velocity_limit.copy()
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.tool0 = self.model.getFrameId("tool0", pin.FrameType.BODY)
        tcp_p = np.zeros(3) if tcp_position is None else np.asarray(tcp_position, float)
        tcp_r = np.eye(3) if tcp_rotation is None else np.asarray(tcp_rotation, float)
        self.tcp = pin.SE3(tcp_r, tcp_p)
        self._tcp_inv_action = self.tcp.inverse().toActionMatrix()
        self._fk_cache: tuple[bytes, pin.SE3] | None = None  # (q bytes, TCP pose) of ik's last FK
        self._nq = int(self.model.nq)
        self._rot_checked: bytes | None = None  # bytes of the last target rotation that passed ik's det check
        # wrist centre (joint_5 origin) in the tool0 frame: constant, j6 passes through it.
        q0 = pin.neutral(self.model)
        pin.framesForwardKinematics(self.model, self.data, q0)
        o_t0 = self.data.oMf[self.tool0]
        self._wrist_in_tool0 = o_t0.rotation.T @ (self.data.oMi[5].translation - o_t0.translation)
        self._shoulder = self.data.oMi[2].translation.copy()  # joint_2 origin at q1 = 0
        l_upper = np.linalg.norm(self.data.oMi[3].translation - self.data.oMi[2].translation)
        l_fore = np.linalg.norm(self.data.oMi[5].translation - self.data.oMi[3].translation)
        self.reach_max = float(l_upper + l_fore)
        self.reach_min = float(abs(l_upper - l_fore))
        self._chain = self._compiled_chain()
        self._ik_dls = None
        # "numba": the compiled DLS loop (robots/_ik_kernel.py), with this class's Pinocchio
        # loop as the fallback that says why a target fails; "pinocchio": that loop only
        # (the reference the compiled one is tested against)
        self.ik_engine = "numba" if self._chain is not None else "pinocchio"

    def _compiled_chain(self):
        """The chain as arrays for ``_ik_kernel.ik_dls`` (joint placements, axes, TCP in
        the last joint's frame), or None if the model is not a serial chain of revolute
        joints with tool0 on its last joint (then only the Pinocchio loop runs)."""
        m = self.model
        n = m.njoints - 1
        axes = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
        if list(m.parents) != [0] + list(range(n)) or m.frames[self.tool0].parentJoint != n:
            return None
        place_R, place_p, axis = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
        for i in range(1, n + 1):
            j = m.joints[i]
            name = j.shortname()
            if name in axes:
                axis[i - 1] = axes[name]
            elif name == "JointModelRevoluteUnaligned":
                axis[i - 1] = np.asarray(j.extract().axis, float)
            else:
                return None
            place_R[i - 1] = m.jointPlacements[i].rotation
            place_p[i - 1] = m.jointPlacements[i].translation
        tip = m.frames[self.tool0].placement * self.tcp
        return (place_R, place_p, axis, np.ascontiguousarray(tip.rotation), np.ascontiguousarray(tip.translation),
                np.ascontiguousarray(self.lower), np.ascontiguousarray(self.upper))

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    def _oMtcp(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.tool0] * self.tcp

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose for joint angles ``q`` (6,) [rad]: (position (3,) [m], rotation (3, 3))."""
        m = self._oMtcp(q)
        return m.translation.copy(), m.rotation.copy()

    def frame_pose(self, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """Pose of any Pinocchio frame (e.g. "tool0", "link_3") for ``q``."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        fid = self.model.getFrameId(frame, pin.FrameType.BODY)
        if fid >= self.model.nframes:
            fid = self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            raise ConfigError("frame", frame, f"one of {[f.name for f in self.model.frames]}")
        m = self.data.oMf[fid]
        return m.translation.copy(), m.rotation.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """TCP Jacobian (6, 6): rows [v (m/s); omega (rad/s)] in base-aligned axes."""
        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        j_t0 = pin.getFrameJacobian(self.model, self.data, self.tool0, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # shift the linear part from tool0's origin to the TCP: v_tcp = v_t0 + w x r
        r = self.data.oMf[self.tool0].rotation @ self.tcp.translation
        j = j_t0.copy()
        j[:3] -= _skew(r) @ j_t0[3:]
        return j

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """True if every joint is inside its range shrunk by ``margin`` [rad]."""
        q = np.asarray(q, float)
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    def check_reach(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Raise IKError if the wrist centre for this TCP pose is out of the arm's reach."""
        t0 = pin.SE3(np.asarray(rotation, float), np.asarray(position, float)) * self.tcp.inverse()
        w = t0.translation + t0.rotation @ self._wrist_in_tool0
        rho = math.hypot(w[0], w[1])
        r_sh = math.hypot(self._shoulder[0], self._shoulder[1])
        dz = w[2] - self._shoulder[2]
        d_near, d_far = math.hypot(rho - r_sh, dz), math.hypot(rho + r_sh, dz)
        if d_near > self.reach_max or d_far < self.reach_min:
            raise IKError(
                "ik.target.position", _t(position),
                f"a pose whose wrist centre is within {self.reach_min:.4g}..{self.reach_max:.4g} m of the "
                f"shoulder (joint_2); this one needs {d_near:.4g} m: out of reach",
            )

    def ik(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        q0: np.ndarray | None = None,
        *,
        pos_tol: float = IK_POS_TOL,
        rot_tol: float = IK_ROT_TOL,
        max_iter: int = 300,
    ) -> IKResult:
        """Joint angles reaching TCP ``position`` [m] / ``rotation`` from ``q0``.

        Damped least squares on the SE(3) log error with joint-limit clamping. Raises
        :class:`IKError` with the reason: target out of reach, joint limits, or a
        singular configuration (smallest singular value of J < 1e-4).
        """
        position = np.asarray(position, float)
        rotation = np.asarray(rotation, float)
        # finite: the sum of the three as Python floats (one tolist, not a numpy reduction)
        if position.shape != (3,) or rotation.shape != (3, 3) or not math.isfinite(sum(position.tolist())):
            raise ConfigError("ik.target", (position, rotation), "position (3,) [m] and rotation (3, 3)")
        rot_key = rotation.tobytes()
        if rot_key != self._rot_checked:  # a servo commands the same orientation every step: checked once
            if abs(_det3(rotation) - 1.0) > 1e-6:
                raise ConfigError("ik.target.rotation", rotation, "a proper rotation matrix (det = 1)")
            self._rot_checked = rot_key
        # the reach test (a clear "out of reach" message) runs only when the iteration fails:
        # a servo calls this every physics step with reachable targets
        if self.ik_engine == "numba":
            ik_dls = self._ik_dls
            if ik_dls is None:
                from ._ik_kernel import ik_dls  # numba: compiled on first use, then cached on disk

                self._ik_dls = ik_dls
            q0a = pin.neutral(self.model) if q0 is None else np.asarray(q0, float)
            q_out = np.empty(self._nq)  # model.nq is a binding call
            status, it, perr, rerr = ik_dls(*self._chain, np.ascontiguousarray(rotation), np.ascontiguousarray(position),
                                            np.ascontiguousarray(q0a), float(pos_tol), float(rot_tol), int(max_iter), q_out)
            if status == 0:
                return IKResult(q_out, perr, rerr, it)
            # not converged, or a rotation error near pi: the reference loop below, which
            # either converges (near pi) or raises with the reason
        target = pin.SE3(rotation, position)
        # np.minimum(np.maximum()) is np.clip for finite values, at a third of its call cost
        q = pin.neutral(self.model) if q0 is None else np.minimum(np.maximum(np.asarray(q0, float), self.lower), self.upper)
        damp = 1e-6
        clamped = False
        sigma_min = np.inf
        for it in range(max_iter):
            key = q.tobytes()
            hit = self._fk_cache
            if hit is not None and hit[0] == key:
                cur = hit[1]  # a servo's next call starts where the last one converged
            else:
                cur = self._oMtcp(q)
                self._fk_cache = (key, cur)
            err_se3 = cur.actInv(target)
            err = pin.log6(err_se3).vector
            dp = target.translation - cur.translation
            perr = math.sqrt(float(dp @ dp))
            rerr = math.sqrt(float(err[3:] @ err[3:]))
            if perr < pos_tol and rerr < rot_tol:
                return IKResult(q.copy(), perr, rerr, it)
            pin.computeJointJacobians(self.model, self.data, q)
            j_local = pin.getFrameJacobian(self.model, self.data, self.tool0, pin.ReferenceFrame.LOCAL)
            j_tcp = self._tcp_inv_action @ j_local
            j = -pin.Jlog6(err_se3.inverse()) @ j_tcp
            # the singular values are only needed when convergence is slow (near a
            # singularity, where extra damping helps) and for the error message
            if it >= 3:
                sigma_min = float(np.linalg.svd(j, compute_uv=False)[-1])
            lam = damp + (1e-3 if sigma_min < 1e-2 else 0.0)
            a = j @ j.T
            a[_DIAG6] += lam  # the diagonal
            _, _, sol, info = _dgesv(a, err)  # LAPACK directly: np.linalg.solve's checks cost 4x the solve
            if info != 0:
                self.check_reach(position, rotation)
                raise IKError("ik.target", _t(position), f"a non-singular configuration (LAPACK dgesv info {info})")
            dq = -j.T @ sol
            step = min(1.0, 0.5 / max(max(map(abs, dq.tolist())), 1e-12))  # the same max, without numpy's reduction overhead
            q_new = q + step * dq
            q = np.minimum(np.maximum(q_new, self.lower), self.upper)
            clamped = bool((q != q_new).any())
        self.check_reach(position, rotation)
        if clamped:
            names = [n for n, v, lo, hi in zip(self.joint_names, q, self.lower, self.upper)
                     if v <= lo + 1e-9 or v >= hi - 1e-9]
            raise IKError("ik.q", _t(q),
                          f"joint angles inside the limits; the target needs {names} beyond them")
        if sigma_min < 1e-4:
            raise IKError("ik.target", _t(position),
                          f"a non-singular configuration (smallest singular value {sigma_min:.2g})")
        raise IKError("ik.target", _t(position),
                      f"a pose IK converges to within {pos_tol:g} m / {rot_tol:g} rad from q0 "
                      f"(left {perr:.3g} m, {rerr:.3g} rad)")

    def cartesian_path(
        self,
        q_start: np.ndarray,
        target_position: np.ndarray,
        target_rotation: np.ndarray | None = None,
        *,
        speed: float = 0.01,
        dt: float = 0.001,
    ) -> CartesianPath:
        """Straight-line TCP move from ``fk(q_start)`` to the target at ``speed`` [m/s].

        The orientation is interpolated along the geodesic (slerp). Waypoints every
        ``dt`` [s] are solved by IK warm-started from the previous one; if any joint would
        exceed its velocity limit the move is slowed uniformly until none does. Joint
        limits are enforced by the IK (an IKError names the joint). Small increments (the
        palpation controller's 0.25 mm steps) are just short paths.
        """
        check_positive("cartesian_path.speed", speed, "m/s")
        check_positive("cartesian_path.dt", dt, "s")
        q_start = np.asarray(q_start, float)
        if not self.within_limits(q_start):
            raise ConfigError("cartesian_path.q_start", _t(q_start), "joint angles inside the limits")
        p0, r0 = self.fk(q_start)
        p1 = np.asarray(target_position, float)
        r1 = r0 if target_rotation is None else np.asarray(target_rotation, float)
        dist = float(np.linalg.norm(p1 - p0))
        ang = float(np.linalg.norm(pin.log3(r0.T @ r1)))
        # 0.5 rad/s per (m/s) is a conservative angular speed for a short probe move
        duration = max(dist / speed, ang / (50.0 * speed), dt)
        for _ in range(10):
            n = int(math.ceil(duration / dt))
            s = _min_jerk(np.linspace(0.0, 1.0, n + 1))
            w = pin.log3(r0.T @ r1)
            qs = [q_start]
            pts = [p0]
            for si in s[1:]:
                p = p0 + si * (p1 - p0)
                r = r0 @ pin.exp3(si * w)
                qs.append(self.ik(p, r, qs[-1]).q)
                pts.append(p)
            q = np.array(qs)
            vel = np.max(np.abs(np.diff(q, axis=0)), axis=0) / dt
            ratio = float(np.max(vel / self.velocity_limit))
            if ratio <= 1.0:
                return CartesianPath(np.arange(n + 1) * dt, q, np.array(pts))
            duration *= 1.1 * ratio
        raise IKError("cartesian_path", (_t(p0), _t(p1)),
                      "a path within the joint velocity limits (the move passes near a singularity)")


def _min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling 10 s^3 - 15 s^4 + 6 s^5 (zero speed at both ends)."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _t(v: np.ndarray) -> tuple[float, ...]:
    return tuple(round(float(x), 6) for x in np.ravel(v))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


class RepeatabilityError:
    """Seeded pose-repeatability model of the arm.

    Each call to :meth:`sample` returns a TCP position offset [m] drawn uniformly inside a
    ball of radius ``bound`` (default 0.08 mm, the M-6iB's +-0.08 mm repeatability, seed
    001 paper). Assumed model: the data sheet gives only the bound, so the distribution is
    a documented choice (uniform in the ball: mean radius 3/4 of the bound, never beyond).

    Args:
        rng: explicit numpy Generator (the only source of randomness).
        bound: radius of the ball [m].
    """

    def __init__(self, rng: np.random.Generator, bound: float = REPEATABILITY_M) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ConfigError("repeatability.rng", rng, "a numpy.random.Generator")
        self.bound = check_positive("repeatability.bound", bound, "m")
        self.rng = rng

    def sample(self) -> np.ndarray:
        """One offset (3,) [m]."""
        d = self.rng.normal(size=3)
        d /= np.linalg.norm(d)
        return d * self.bound * self.rng.random() ** (1.0 / 3.0)

    def apply(self, position: np.ndarray) -> np.ndarray:
        """``position`` [m] plus one sampled offset."""
        return np.asarray(position, float) + self.sample()
