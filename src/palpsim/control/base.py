"""The controller interface, the runner's settings and its log.

A controller sees only what the rig's computer would see: the latest samples of the
simulated F/T sensors (ATI convention, tared before touch), the TCP pose from the arm's
forward kinematics of the measured joint angles, the simulated time and an indentation
estimate from kinematics relative to the contact point found at touch. It never sees the
FE phantom. It answers each tick with a :class:`Command` (an absolute TCP target or an
increment). :func:`run_controller` (:mod:`palpsim.env.runner`, a loop of phases over the
arm's step path :class:`palpsim.env.arm.ArmCore`; importable from here too) does the rest
at 1 kHz:

1. positions the probe above the site, tares the sensors, approaches until touch and
   estimates the contact height (Hertz extrapolation of the approach force, see
   :func:`estimate_contact_height`);
2. steps the Simulation, samples every FTSensor on its own grid, calls the controller at
   its ``rate_hz``;
3. enforces the safety limits *before* commanding (a target beyond ``max_indentation``,
   or a force predicted beyond ``force_limit``, ends the trial; so does a measured force
   within ``force_guard`` of the limit) and then retracts;
4. turns the TCP setpoint into joint targets with :meth:`ArmKinematics.ik`, checks the
   joint velocity limits and adds a servo feedforward (see :class:`RunnerConfig`);
5. records the F/T samples, TCP pose, commands, controller state and, beside them, the
   ground truth (FE contact force and true indentation) into a :class:`RunLog`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import check_range
from ..scenes.arm_rig import ArmServo
from ..sensors.ft import FTSample
from .limits import SEED001_LIMITS

__all__ = [
    "Observation",
    "Command",
    "Controller",
    "RunnerConfig",
    "RunLog",
    "run_controller",  # noqa: F822 (module __getattr__, below)
    "estimate_contact_height",
    "normal_force",
    "STOP_REASONS",
    "ArmServo",
    "rate_limit",
]

STOP_REASONS = ("duration", "max_indentation", "force_limit", "joint_velocity", "ik", "no_contact")
"""Why :func:`run_controller` ended a trial (besides a controller's own ``reason``)."""


@dataclass(frozen=True)
class Observation:
    """What a controller observes at one tick.

    Attributes:
        t: simulated time [s].
        ft: sensor name -> latest :class:`FTSample` (ATI convention, sensing frame, tared
            before touch) or None before the first sample.
        tcp_position: (3,) TCP (indenter centre) position from FK of the measured joint
            angles, arm base frame [m].
        tcp_rotation: (3, 3) TCP orientation (arm base frame).
        setpoint: (3,) the TCP position the runner is commanding now [m].
        contact_height: TCP z at touch from the approach [m].
        indentation: ``contact_height - tcp_position[2]`` [m] (kinematics, not ground truth).
        normal_force: pressing force on the tissue from the primary sensor [N] (>= 0 when
            pressing; see :func:`normal_force`).
    """

    t: float
    ft: Mapping[str, FTSample | None]
    tcp_position: np.ndarray
    tcp_rotation: np.ndarray
    setpoint: np.ndarray
    contact_height: float
    indentation: float
    normal_force: float


@dataclass(frozen=True)
class Command:
    """A controller's answer. Give ``position`` (absolute TCP target, arm base frame [m])
    or ``delta`` (increment added to the current setpoint [m]), or neither (hold).

    ``state`` is recorded under ``controller/<name>`` (floats; NaN allowed).
    """

    position: np.ndarray | None = None
    delta: np.ndarray | None = None
    state: Mapping[str, float] = field(default_factory=dict)


def _new_observation(t, ft, tcp_position, tcp_rotation, setpoint, contact_height, indentation, normal_force,
                     _new=object.__new__, _cls=Observation) -> Observation:
    """``Observation(...)`` with these fields (positional, in order), the same object, without
    the frozen dataclass's eight ``object.__setattr__`` calls (the runner makes one per tick)."""
    o = _new(_cls)
    d = o.__dict__
    d["t"], d["ft"], d["tcp_position"], d["tcp_rotation"] = t, ft, tcp_position, tcp_rotation
    d["setpoint"], d["contact_height"], d["indentation"], d["normal_force"] = setpoint, contact_height, indentation, normal_force
    return o


def _new_command(position, state, _new=object.__new__, _cls=Command) -> Command:
    """``Command(position=position, state=state)``, the same object (``delta`` None), without
    the frozen dataclass's ``object.__setattr__`` calls (a controller answers every tick)."""
    c = _new(_cls)
    d = c.__dict__
    d["position"], d["delta"], d["state"] = position, None, state
    return c


@runtime_checkable
class Controller(Protocol):
    """The interface every controller implements.

    ``rate_hz`` is how often :meth:`tick` is called (simulated time); ``reset`` gets the
    trial's generator (all of the controller's randomness) and is called once at touch;
    ``done`` / ``reason`` end the trial on the controller's terms.

    Optional: a class attribute ``observation_only = True`` declares that :meth:`tick` reads
    nothing but its :class:`Observation` (no simulation, sensor or phantom it closes over).
    The runner's fused loop (``palpsim.env._fused``) then skips writing the simulation's
    state back before each tick; a tick replaced on the instance loses the declaration.
    """

    rate_hz: float

    def reset(self, rng: np.random.Generator) -> None: ...

    def tick(self, obs: Observation) -> Command: ...

    @property
    def done(self) -> bool: ...

    @property
    def reason(self) -> str: ...


@dataclass(frozen=True)
class RunnerConfig:
    """Runner and safety settings (SI).

    Attributes:
        max_indentation: hard limit on the kinematic indentation from the contact point
            [m]; seed 001: "maximum possible indentation depth of the probe is 6 mm".
        force_limit: hard limit on the normal force [N]; assumed 10 N, below the Nano17
            SI-12-0.12 Fz range of 17 N (specs, 2H), and far above the < 2 N of palpation.
        force_guard: the trial stops when the measured force comes within this of the
            limit [N]; assumed 0.2 N: at ``max_normal_speed`` one 1 ms step adds < 0.05 N
            even on an RTV615-backed contact.
        approach_height: indenter bottom above the surface at the start [m] (assumed 1 mm).
        approach_speed: approach speed [m/s] (assumed 2 mm/s: 1 mm in 0.5 s).
        touch_force: normal force that ends the approach [N] (assumed 0.03 N, 6 sigma of
            the Nano17 noise after a 21-sample moving average).
        max_normal_speed: setpoint speed limit along z [m/s] (assumed 25 mm/s: a 0.25 mm
            increment in 10 ms).
        max_lateral_speed: setpoint speed limit in x, y [m/s] (assumed 0.2 m/s, above the
            0.14 m/s peak of a 2 mm, 22.3 Hz sinusoid).
        settle_s: time the probe rests above the site before the sensors are tared, and
            again after the tare so the moving average is full before the approach [s].
        retract_s: time simulated after a safety stop while the probe retracts [s].
        feedforward: add the servo feedforward ``((kv + damping) qd' + M qd'') / kp``
            to the joint targets so the position servos track the setpoint without the
            kv/kp velocity lag (the scene's links are gravity-compensated; the rig's
            R-J3iB has velocity/acceleration feedforward; assumed ideal here).
        tracking_margin: servo tracking error allowed for [m]: a target deeper than
            ``max_indentation - tracking_margin`` ends the trial (assumed 0.05 mm, 5x the
            largest overshoot seen with feedforward).
    """

    max_indentation: float = SEED001_LIMITS.max_indentation_mm * 1e-3  # one source: palpsim.control.limits
    force_limit: float = SEED001_LIMITS.force_limit_N
    force_guard: float = 0.2
    approach_height: float = 1.0e-3
    approach_speed: float = 2.0e-3
    touch_force: float = 0.03
    max_normal_speed: float = 25e-3
    max_lateral_speed: float = 0.2
    settle_s: float = 0.05
    retract_s: float = 0.2
    feedforward: bool = True
    tracking_margin: float = 0.05e-3

    def __post_init__(self) -> None:
        check_range("runner.max_indentation", self.max_indentation, 0.0, 0.03, lo_inclusive=False, unit="m")
        check_range("runner.force_limit", self.force_limit, 0.0, 17.0, lo_inclusive=False, unit="N (Nano17 Fz range 17 N)")
        check_range("runner.force_guard", self.force_guard, 0.0, self.force_limit, hi_inclusive=False, unit="N")
        check_range("runner.approach_height", self.approach_height, 0.0, 0.05, lo_inclusive=False, unit="m")
        check_range("runner.approach_speed", self.approach_speed, 0.0, 0.05, lo_inclusive=False, unit="m/s")
        check_range("runner.touch_force", self.touch_force, 0.005, 1.0, unit="N")
        check_range("runner.max_normal_speed", self.max_normal_speed, 0.0, 0.5, lo_inclusive=False, unit="m/s")
        check_range("runner.max_lateral_speed", self.max_lateral_speed, 0.0, 1.0, lo_inclusive=False, unit="m/s")
        check_range("runner.settle_s", self.settle_s, 0.0, 10.0, unit="s")
        check_range("runner.retract_s", self.retract_s, 0.0, 10.0, unit="s")
        check_range("runner.tracking_margin", self.tracking_margin, 0.0, 0.5 * self.max_indentation, unit="m")


@dataclass
class RunLog:
    """Everything a run recorded (numpy arrays, SI).

    ``ft[name]``: dict of ``time`` (n,), ``force`` (n, 3), ``torque`` (n, 3).
    ``poses``: ``time``, ``tcp`` (n, 3) measured TCP, ``setpoint`` (n, 3) (1 kHz).
    ``commands``: ``time`` (m,), ``target`` (m, 3) at each controller tick.
    ``controller``: name -> (m,) controller state at each tick (NaN where not given).
    ``ground_truth``: ``time``, ``force`` (n, 3) FE force on the probe (phantom frame),
    ``indentation`` (n,) true depth of the indenter's lowest point below the surface.
    """

    ft: dict[str, dict[str, np.ndarray]]
    poses: dict[str, np.ndarray]
    commands: dict[str, np.ndarray]
    controller: dict[str, np.ndarray]
    ground_truth: dict[str, np.ndarray]
    contact_height: float
    site_position: np.ndarray
    reason: str
    t_touch: float
    t_end: float
    max_kinematic_indentation: float


def normal_force(sample: FTSample | None) -> float:
    """Pressing force [N] from a Nano17 sample with the probe pointing down.

    The sensing frame's z runs along tool0's z, i.e. down the probe; the tissue pushes the
    tool side back along -z, which the ATI convention reports as Fz < 0, so the pressing
    force is -Fz.
    """
    return 0.0 if sample is None else -float(sample.force[2])  # = float(-Fz), one numpy scalar fewer


def estimate_contact_height(z: np.ndarray, f: np.ndarray, search: float = 1.5e-3, step: float = 5e-6) -> float | None:
    """Contact height [m] from the approach samples (TCP z [m], normal force [N]).

    Hertz: f = k (z0 - z)^1.5 below the contact height z0, 0 above. For each candidate z0
    on a ``step`` grid from the lowest sample up to ``search`` above it, k is the linear
    least-squares fit; the z0 with the smallest residual wins. Every sample, the
    force-free ones before contact included, constrains z0, which makes the fit robust
    to the sensor noise at the few-mN forces of first contact. None if < 4 samples or the
    best z0 is at the top of the search range (the caller then uses the touch height).
    """
    z = np.asarray(z, float)
    f = np.asarray(f, float)
    if len(z) < 4:
        return None
    cands = np.arange(z.min(), z.min() + search + 0.5 * step, step)
    u = np.clip(cands[:, None] - z[None, :], 0.0, None) ** 1.5
    uu = np.einsum("ij,ij->i", u, u)
    uf = u @ f
    k = np.where(uu > 0, uf / np.where(uu > 0, uu, 1.0), 0.0)
    resid = np.einsum("ij,ij->i", f[None, :] - k[:, None] * u, f[None, :] - k[:, None] * u)
    resid[k <= 0] = np.inf
    if not np.isfinite(resid).any():
        return None
    i = int(np.argmin(resid))
    return None if i == len(cands) - 1 else float(cands[i])  # at the search edge: no fit


def rate_limit(cur: np.ndarray, target: np.ndarray, cfg: RunnerConfig, dt: float) -> np.ndarray:
    """The setpoint one physics step ``dt`` [s] from ``cur`` towards ``target`` (3,) [m],
    limited to ``cfg.max_lateral_speed`` in x, y and ``cfg.max_normal_speed`` along z."""
    # on Python floats: the same float64 operations as on the (3,) arrays, without numpy's per-call cost
    c0, c1, c2 = np.asarray(cur, float).tolist()
    t0, t1, t2 = np.asarray(target, float).tolist()
    s0, s1, s2 = t0 - c0, t1 - c1, t2 - c2
    lat = math.hypot(s0, s1)
    lmax = cfg.max_lateral_speed * dt
    if lat > lmax:
        f = lmax / lat
        s0, s1 = s0 * f, s1 * f
    zmax = cfg.max_normal_speed * dt
    s2 = min(max(s2, -zmax), zmax)
    return np.array([c0 + s0, c1 + s1, c2 + s2])


def __getattr__(name: str):
    # run_controller is a loop of phases over the arm's step path, which lives one layer up
    # (palpsim.env.runner, beside the Gymnasium core that steps the same path). This module
    # keeps the name for its callers, resolved by name at first use (no static import, so
    # the layer contract "control imports no environment" holds; docs/architecture.md).
    if name == "run_controller":
        import importlib

        return importlib.import_module("palpsim.env.runner").run_controller
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
