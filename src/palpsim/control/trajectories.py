"""Seed 000 instrument trajectories (Otte et al. 2016, Table I) for the hexapod rig.

Paper (Sec. I-A): "The instrument tip was initially placed at a random position on the
sample surface denoted as pose P0. The hexapod was programmed to drive the instrument
deeper into the surface by moving it to 10 subsequent poses Pi with respect to the initial
pose. Thereby the instrument was moved 0.1 mm in robot coordinates ... While downwards
describes a movement along the negative z-axis, forward, left and right are not
completely in x and y direction, but under a certain angle alpha around x-axis and
y-axis." Table I: forward 5 sets at each of 5, 10, 15 deg; left 10; right 10; downwards 10.

Our reading (documented in docs/rigs.md; every choice is a parameter):
- Robot coordinates = hexapod base frame (z up, +y from the hexapod toward the phantom,
  the instrument's horizontal heading). Pose i = P0 translated by ``i * step * d``.
- downwards: d = (0, 0, -1).
- forward at alpha: +y tilted down by alpha about the x axis, d = (0, cos a, -sin a).
- left / right at alpha: -x / +x tilted down by alpha about the y axis,
  d = (-/+cos a, 0, -sin a). The paper gives no angle for left/right: ``lateral_angle_deg``
  (default 10 deg, assumed, the middle forward angle).
- P0: the home pose (tip on the surface at the phantom centre) translated in X, Y so the
  tip touches the surface at a point drawn uniformly in a disc of ``start_radius``
  (default 2 mm, assumed: keeps the tip and the 60 px x 64 um ROI in front of it inside
  the 8.2 mm OCT field). Orientation unchanged; the pivot (trocar) moves with the
  platform, as PI's pivot does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..errors import ConfigError, check_positive, check_range
from ..robots.hexapod import HexapodPose

__all__ = [
    "KINDS",
    "TABLE_I",
    "STEP_M",
    "N_POSES",
    "TrajectorySet",
    "TipRecord",
    "direction",
    "seed000_library",
    "execute_set",
]

KINDS = ("downwards", "forward", "left", "right")
STEP_M = 0.1e-3  # m, spacing of the poses (seed 000: C)
N_POSES = 10  # poses after P0 (seed 000: C)
# (kind, angle_deg, number of sets), seed 000 Table I (C); downwards has no angle.
TABLE_I: tuple[tuple[str, float, int], ...] = (
    ("forward", 5.0, 5), ("forward", 10.0, 5), ("forward", 15.0, 5),
    ("left", math.nan, 10), ("right", math.nan, 10), ("downwards", 0.0, 10),
)


def direction(kind: str, angle_deg: float = 0.0) -> np.ndarray:
    """Unit movement direction (3,) in robot coordinates for a trajectory kind."""
    if kind not in KINDS:
        raise ConfigError("trajectory.kind", kind, f"one of {KINDS}")
    if kind == "downwards":
        return np.array([0.0, 0.0, -1.0])
    a = math.radians(check_range("trajectory.angle_deg", angle_deg, 0.0, 90.0, hi_inclusive=False, unit="deg"))
    if kind == "forward":
        return np.array([0.0, math.cos(a), -math.sin(a)])
    sx = -1.0 if kind == "left" else 1.0
    return np.array([sx * math.cos(a), 0.0, -math.sin(a)])


@dataclass(frozen=True)
class TrajectorySet:
    """One set: P0 then ``N_POSES`` poses ``step`` apart along ``direction``.

    Attributes:
        index: position in the library.
        kind: "downwards" | "forward" | "left" | "right".
        angle_deg: alpha [deg] (0 for downwards).
        start_xy: tip location of P0 in the phantom frame [m].
        direction: unit vector (3,) in robot coordinates.
        poses: (P0, P1, ..., P10) hexapod poses.
    """

    index: int
    kind: str
    angle_deg: float
    start_xy: tuple[float, float]
    direction: np.ndarray
    poses: tuple[HexapodPose, ...]


@dataclass
class TipRecord:
    """What :func:`execute_set` measured at each pose of a set (world frame).

    Attributes:
        commanded: the poses commanded.
        platform: the platform poses measured in the simulation (PI convention).
        tip: (N, 3) true tip positions [m] (the compliant rod: bending included).
        rigid_tip: (N, 3) where a rigid rod's tip would be (the holder's kinematics) [m].
        axis: (N, 3) tip-segment axis unit vectors (tip toward proximal end).
        time: (N,) simulation time at each record [s].
    """

    commanded: list[HexapodPose] = field(default_factory=list)
    platform: list[HexapodPose] = field(default_factory=list)
    tip: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rigid_tip: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    axis: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))


def seed000_library(
    rng: np.random.Generator,
    *,
    step: float = STEP_M,
    n_poses: int = N_POSES,
    start_radius: float = 2e-3,
    lateral_angle_deg: float = 10.0,
    table: tuple[tuple[str, float, int], ...] = TABLE_I,
) -> list[TrajectorySet]:
    """All sets of Table I (45 by default) with seeded random start locations.

    Args:
        rng: explicit numpy Generator (start locations are its only use).
        step: pose spacing [m]; n_poses: poses after P0.
        start_radius: radius of the disc of start locations around the phantom centre [m].
        lateral_angle_deg: alpha for left/right sets [deg] (assumed, see module docstring).
        table: (kind, angle_deg, count) rows; NaN angle = ``lateral_angle_deg``.
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("trajectories.rng", rng, "a numpy.random.Generator")
    check_positive("trajectories.step", step, "m")
    check_range("trajectories.start_radius", start_radius, 0.0, 0.02, unit="m")
    if int(n_poses) != n_poses or n_poses < 1:
        raise ConfigError("trajectories.n_poses", n_poses, "an integer >= 1")
    sets: list[TrajectorySet] = []
    for kind, angle, count in table:
        a = lateral_angle_deg if math.isnan(angle) else angle
        d = direction(kind, a)
        for _ in range(count):
            r = start_radius * math.sqrt(rng.random())
            phi = 2 * math.pi * rng.random()
            x, y = r * math.cos(phi), r * math.sin(phi)
            poses = tuple(
                HexapodPose(x + i * step * d[0], y + i * step * d[1], i * step * d[2])
                for i in range(n_poses + 1)
            )
            sets.append(TrajectorySet(len(sets), kind, float(a if kind != "downwards" else 0.0),
                                      (x, y), d, poses))
    return sets


def execute_set(
    scene,
    data: mujoco.MjData,
    tset: TrajectorySet,
    *,
    move_s: float = 0.05,
    settle_s: float = 0.05,
    approach_s: float = 0.3,
    step: Callable[[], None] | None = None,
) -> TipRecord:
    """Drive the hexapod of an ``oct_indentation`` scene through ``tset`` and record the tip.

    The hexapod ramps to P0 over ``approach_s`` [s], then to each Pi over ``move_s`` [s],
    holding ``settle_s`` [s] before each record; finally it returns to P0.
    ``step`` advances the world one timestep (default ``mj_step``; pass the coupled
    Simulation's step to include the tissue).
    """
    from ..scenes.oct_indentation import HexapodRig

    rig = HexapodRig(scene)
    m = scene.model
    step = step or (lambda: mujoco.mj_step(m, data))
    inst_id = m.body(scene.probe_body).id
    rec = TipRecord()
    tips, rigid, axes, times = [], [], [], []

    def ramp(pose: HexapodPose, duration: float) -> None:
        c0 = data.ctrl[rig.act_ids].copy()
        c1 = rig.ctrl_for(pose)
        n = max(1, int(round(duration / m.opt.timestep)))
        for k in range(1, n + 1):
            data.ctrl[rig.act_ids] = c0 + (c1 - c0) * (k / n)
            step()
        for _ in range(int(round(settle_s / m.opt.timestep))):
            step()

    for i, pose in enumerate(tset.poses):
        ramp(pose, approach_s if i == 0 else move_s)
        rec.commanded.append(pose)
        rec.platform.append(rig.measured_pose(data))
        tips.append(rig.tip_position(data))
        rigid.append(rig.rigid_tip_position(data))
        axes.append(data.xmat[inst_id].reshape(3, 3)[:, 2].copy())
        times.append(float(data.time))
    ramp(tset.poses[0], move_s)
    rec.tip, rec.rigid_tip, rec.axis, rec.time = np.array(tips), np.array(rigid), np.array(axes), np.array(times)
    return rec
