"""Data types of the tissue layer: probe shapes, poses and per-step outputs.

Phantom frame (used by every output here): origin at the centre of the undeformed
top surface, z up; the tissue occupies z in [-H, 0] and its base (bonded to a rigid
plate) is the plane z = -H. Indentation depth of a probe = -(lowest probe z).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

import numpy as np

from ..errors import ConfigError, check_positive

__all__ = ["SphereProbe", "CapsuleProbe", "ParaboloidProbe", "ProbeShape", "Pose", "SurfaceState", "ContactResult", "probe_from_config"]


@dataclass(frozen=True)
class SphereProbe:
    """Rigid sphere; the probe frame origin is the sphere centre.

    Attributes:
        radius: sphere radius [m] (seed 001 indenter: 4 mm).
        shaft: optional stem carrying the sphere, as a capsule in the probe frame:
            ``((ax, ay, az), (bx, by, bz), radius)`` [m] (segment end points and radius;
            read from the compiled model's stem geom, e.g. ``probe_sphere8mm``). The
            contact sees the union of sphere and shaft, so tissue wrapping past the
            sphere's equator can press on the stem.
    """

    radius: float
    shaft: tuple | None = None

    def __post_init__(self) -> None:
        check_positive("probe.radius", self.radius, "m")
        if self.shaft is not None:
            try:
                a, b, rs = self.shaft
                a, b, rs = tuple(float(v) for v in a), tuple(float(v) for v in b), float(rs)
                ok = len(a) == 3 and len(b) == 3
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ConfigError("probe.shaft", self.shaft, "((ax, ay, az), (bx, by, bz), radius) in metres")
            check_positive("probe.shaft.radius", rs, "m")
            object.__setattr__(self, "shaft", (a, b, rs))


@dataclass(frozen=True)
class CapsuleProbe:
    """Rigid capsule (rounded rod): segment along the probe frame z axis from
    z = -half_length to z = +half_length, swept by a sphere of ``radius``.

    The distal tip (the point that touches first when pointing down) is at
    z = -half_length - radius in the probe frame.

    Attributes:
        radius: rod radius [m].
        half_length: half length of the axis segment [m].
    """

    radius: float
    half_length: float

    def __post_init__(self) -> None:
        check_positive("probe.radius", self.radius, "m")
        check_positive("probe.half_length", self.half_length, "m")


@dataclass(frozen=True)
class ParaboloidProbe:
    """Rigid paraboloid of revolution z = r^2 / (2 radius) - radius about the probe frame's
    -z axis (vertex at z = -radius, like a sphere of that radius), out to r = radius.

    The indenter Hertz's theory assumes (the sphere's second-order profile): a
    verification shape for ``palpsim bench hertz --indenter paraboloid``, so the FE can be
    compared with Hertz x Dimitriadis for the geometry that solution is exact for. Upright
    only (probe z axis vertical): the contact uses a vertical gap.

    Attributes:
        radius: curvature radius at the vertex [m].
    """

    radius: float

    def __post_init__(self) -> None:
        check_positive("probe.radius", self.radius, "m")


ProbeShape = Union[SphereProbe, CapsuleProbe, ParaboloidProbe]

PROBE_KINDS = ("sphere", "capsule", "paraboloid")


def probe_from_config(cfg: dict) -> ProbeShape:
    """Build a probe from ``{"shape": "sphere"|"capsule"|"paraboloid", "radius_m": .., "half_length_m": ..}``."""
    kind = cfg.get("shape")
    if kind == "sphere":
        return SphereProbe(float(cfg["radius_m"]))
    if kind == "capsule":
        return CapsuleProbe(float(cfg["radius_m"]), float(cfg["half_length_m"]))
    if kind == "paraboloid":
        return ParaboloidProbe(float(cfg["radius_m"]))
    raise ConfigError("probe.shape", kind, f"one of {PROBE_KINDS}")


@dataclass(frozen=True)
class Pose:
    """Rigid pose in the phantom frame: position [m] and rotation matrix (probe -> phantom)."""

    position: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    @staticmethod
    def at(x: float, y: float, z: float) -> "Pose":
        return Pose(np.array([x, y, z], dtype=float))


@dataclass
class SurfaceState:
    """Deformed top surface of the phantom, phantom frame.

    Attributes:
        vertices: (N, 3) current positions [m].
        triangles: (M, 3) vertex indices, counter-clockwise seen from +z.
        normals: (N, 3) outward unit vertex normals [-].
        pressure: (N,) contact pressure [Pa] (nodal force / tributary area).
        reference: (N, 3) undeformed positions [m].
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    pressure: np.ndarray
    reference: np.ndarray


@dataclass
class ContactResult:
    """Outputs of one quasi-static tissue step (phantom frame, SI units).

    Attributes:
        force_on_probe: (3,) force the tissue exerts on the probe [N].
        torque_on_probe: (3,) torque on the probe about the probe frame origin [N m].
        base_force: (3,) force the tissue exerts on its base plate [N] (= -force_on_probe
            at equilibrium: the tissue's own weight is left to MuJoCo).
        base_torque: (3,) torque on the base plate about the phantom frame origin [N m].
        max_indentation: deepest penetration of the probe below the undeformed surface [m].
        n_active: number of surface nodes in contact [-].
        iterations: contact solver iterations this step [-].
        residual: contact solver complementarity residual [m].
    """

    force_on_probe: np.ndarray
    torque_on_probe: np.ndarray
    base_force: np.ndarray
    base_torque: np.ndarray
    max_indentation: float
    n_active: int
    iterations: int = 0
    residual: float = 0.0
