"""Step-level environment core: ``reset(seed, options)`` and ``step(command)`` over a
Simulation and the seed 001 arm rig, with separate ``terminated`` / ``truncated`` flags.

This is what a learning agent or a hand-written controller steps at its own rate
(``control_period_s``); under it every physics step (1 ms) runs the arm's step path
:class:`palpsim.env.arm.ArmCore`, the one :func:`palpsim.env.runner.run_controller` steps
in its phases: rate-limited setpoint and predicted-force check -> arm IK and joint servos ->
FE contact and MuJoCo -> F/T sensor model -> measured force and depth limits. What the agent sees is what the rig's
computer sees (the Nano17 after tare, the TCP from the arm's kinematics); the FE ground
truth goes into ``info`` only.

Randomness: ``reset(seed)`` makes one ``numpy.random.Generator`` and spawns one child per
component (F/T noise, start-pose jitter), so adding a component does not change the others'
draws; the same seed gives the same episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..control.base import RunnerConfig
from ..errors import ConfigError, SimulationDiverged, check_range

__all__ = ["PalpationEnvConfig", "PalpationCore", "StepResult", "TERMINATION_REASONS"]

TERMINATION_REASONS = ("force_limit", "max_indentation", "ik", "joint_velocity", "diverged")
"""Why an episode ends early (``terminated``); running out of time is ``truncated``."""


@dataclass(frozen=True)
class PalpationEnvConfig:
    """Settings of the palpation environment (SI; the limits are seed 001's).

    Attributes:
        location: seed 001 site (``none``, ``d3`` ... ``d15``: the nodule under the site).
        duration_s: episode length in simulated time [s]; then ``truncated``.
        control_period_s: time between agent actions [s] (default 20 ms: the AR
            controller's increment-and-check cycle).
        max_increment: largest setpoint change per action and axis [m] (default 0.5 mm
            per 20 ms = 25 mm/s, the runner's normal speed limit).
        workspace_radius: setpoint kept within this lateral distance of the site [m].
        start_height: probe bottom above the undeformed surface at reset [m].
        start_jitter: uniform lateral jitter of the start position, +- [m] (0: none).
        max_indentation: kinematic depth below the surface that ends the episode [m]
            (seed 001: 6 mm).
        force_limit: Nano17 normal force limit [N] (assumed 10 N, as the runner's; below the
            Nano17 Fz range of 17 N): the episode ends when the measured force comes within
            the runner's ``force_guard`` (0.2 N) of it or a step would be predicted to reach it.
        target_force: normal force of the default reward [N] (an example: seed 001's
            palpation works at 0.1-1 N).
        friction: probe-tissue Coulomb coefficient [-].
        mesh_size_mm: FE element size under the site [mm].
        noise_scale: F/T noise in resolution counts (None: the sensor model's default).
        filter_span: F/T moving-average span [samples] (seed 001 human study: 21).
    """

    location: str = "d9"
    duration_s: float = 5.0
    control_period_s: float = 0.02
    max_increment: float = 0.5e-3
    workspace_radius: float = 10e-3
    start_height: float = 1.0e-3
    start_jitter: float = 0.0
    max_indentation: float = RunnerConfig.max_indentation  # the runner's limits: one source
    force_limit: float = RunnerConfig.force_limit
    target_force: float = 0.5
    friction: float = 0.5
    mesh_size_mm: float = 1.5
    noise_scale: float | None = None
    filter_span: int | None = 21

    def __post_init__(self) -> None:
        from ..scenes.robotic_palpation import LOCATIONS

        if self.location not in LOCATIONS:
            raise ConfigError("env.location", self.location, f"one of {sorted(LOCATIONS)}")
        check_range("env.duration_s", self.duration_s, 0.0, 3600.0, lo_inclusive=False, unit="s")
        check_range("env.control_period_s", self.control_period_s, 1e-3, 1.0, unit="s")
        check_range("env.max_increment", self.max_increment, 0.0, 5e-3, lo_inclusive=False, unit="m")
        check_range("env.workspace_radius", self.workspace_radius, 0.0, 20e-3, unit="m")
        check_range("env.start_height", self.start_height, 0.0, 20e-3, lo_inclusive=False, unit="m")
        check_range("env.start_jitter", self.start_jitter, 0.0, self.workspace_radius, unit="m")
        check_range("env.max_indentation", self.max_indentation, 0.0, 10e-3, lo_inclusive=False, unit="m")
        check_range("env.force_limit", self.force_limit, 0.0, 17.0, lo_inclusive=False, unit="N")
        check_range("env.target_force", self.target_force, 0.0, self.force_limit, unit="N")
        check_range("env.friction", self.friction, 0.0, 2.0, unit="(dimensionless)")
        check_range("env.mesh_size_mm", self.mesh_size_mm, 0.3, 5.0, unit="mm")
        if self.filter_span is not None and (not isinstance(self.filter_span, int) or self.filter_span < 1):
            raise ConfigError("env.filter_span", self.filter_span, "None or an integer >= 1 [samples]")

    def with_(self, **kw) -> "PalpationEnvConfig":
        return replace(self, **kw)


@dataclass
class StepResult:
    """One environment step: observation parts (SI) and the two end flags."""

    force: np.ndarray  # (3,) Nano17 force, ATI sensing frame [N] (tared, filtered)
    torque: np.ndarray  # (3,) [N m]
    position: np.ndarray  # (3,) probe bottom relative to the site on the undeformed surface [m]
    terminated: bool
    truncated: bool
    reason: str
    info: dict = field(default_factory=dict)

    @property
    def normal_force(self) -> float:
        """Pressing force [N] (>= 0 when pressing; -Fz of the sensor, probe pointing down)."""
        return float(-self.force[2])

    def observation(self) -> np.ndarray:
        """(9,) float32: force [N], torque [N m], position [m]."""
        return np.concatenate([self.force, self.torque, self.position]).astype(np.float32)


class PalpationCore:
    """The seed 001 arm over a silicone phantom, stepped at ``control_period_s``.

    ``step(delta)`` adds ``delta`` (3,) [m] (clipped to ``max_increment`` per axis and to
    the workspace) to the TCP setpoint and simulates one control period. Below it runs the
    arm's step path :class:`palpsim.env.arm.ArmCore`, the one the trial runner
    (:func:`palpsim.env.runner.run_controller`) steps: per 1 ms the rate-limited setpoint
    with the predicted-force check, IK and servos, the physics step, the F/T model and the
    measured-force / depth limits; a target deeper than ``max_indentation`` less the
    runner's tracking margin ends the episode before it is commanded.
    """

    def __init__(self, config: PalpationEnvConfig | None = None) -> None:
        from ..scenes.arm_rig import ArmRig
        from ..scenes.robotic_palpation import arm_kinematics
        from ..scenes.robotic_palpation import location_simulation

        self.config = c = config or PalpationEnvConfig()
        # the seed 001 trial kind's rig defaults (contact radius 6 mm, viscoelastic)
        self.sim, self.site_xy = location_simulation(c.location, mesh_size_mm=c.mesh_size_mm, friction=c.friction)
        self.kin = arm_kinematics()
        self._runner = RunnerConfig(max_indentation=c.max_indentation, force_limit=c.force_limit)
        self.arm = None  # the ArmCore of the episode (made in reset)
        self.radius = float(self.sim.scene.probe.radius)
        from ..sensors.ft import get_calibration

        self.ft_range = get_calibration("nano17").range  # (6,) full scale [N, N m]
        self.surface_point = ArmRig(self.sim, self.kin).site_point(self.site_xy)
        self.n_sub = max(1, int(round(c.control_period_s / self.sim.dt)))
        self.ft = None
        self._fused = None  # the episode's palpsim.env._fused.FusedArm (None: the Python step path)
        self.t0 = 0.0
        self._done = True

    @property
    def rig(self):
        """The episode's :class:`palpsim.scenes.arm_rig.ArmRig` (None before ``reset``)."""
        return None if self.arm is None else self.arm.rig

    @property
    def setpoint(self) -> np.ndarray:
        """(3,) the TCP setpoint commanded now, arm base frame [m]."""
        return np.zeros(3) if self.arm is None else self.arm.setpoint

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None) -> StepResult:
        """Start an episode: the probe ``start_height`` above the site, sensors tared.

        ``options``: ``{"start_height": m, "site_offset": (dx, dy) m}`` override the start.
        """
        from ..sensors.ft import FTSensor
        from .arm import ArmCore
        from .runner import settle, tare

        c = self.config
        self._fused = None
        options = dict(options or {})
        unknown = set(options) - {"start_height", "site_offset"}
        if unknown:
            raise ConfigError("options", sorted(unknown), "keys start_height, site_offset")
        rng = np.random.default_rng(seed)
        ft_rng, start_rng = rng.spawn(2)
        kw = {} if c.noise_scale is None else {"noise_scale": c.noise_scale}
        self.ft = FTSensor("nano17", 1000.0, rng=ft_rng, filter_span=c.filter_span, **kw)
        self.arm = arm = ArmCore(self.sim, self.kin, {"nano17": self.ft}, self._runner)
        arm.home()
        h = check_range("options.start_height", options.get("start_height", c.start_height), 0.0, 20e-3,
                        lo_inclusive=False, unit="m")
        off = np.asarray(options.get("site_offset", (0.0, 0.0)), float).reshape(2)
        if c.start_jitter > 0:
            off = off + start_rng.uniform(-c.start_jitter, c.start_jitter, 2)
        if math.hypot(*off) > c.workspace_radius:
            raise ConfigError("options.site_offset", tuple(off), f"within workspace_radius = {c.workspace_radius} m")
        arm.place(self.surface_point + np.array([off[0], off[1], self.radius + h]))
        arm.contact_height = float(self.surface_point[2] + self.radius)  # TCP z at the undeformed surface
        try:  # the runner's phases: settle, tare, settle
            settle(arm, self._runner.settle_s)
            tare(arm)
            settle(arm, self._runner.settle_s)
        except SimulationDiverged as exc:
            raise SimulationDiverged(f"palpation env reset: {exc}") from exc
        self.t0 = self.sim.time
        self._done = False
        from ._fused import fused_for

        # one write-back per step(): blocks of one control period (and a step to spare)
        self._fused = fused_for(arm, None, block=self.n_sub + 1)
        return self._result(False, False, "")

    def step(self, delta) -> StepResult:
        """Apply a setpoint increment ``delta`` (3,) [m] and simulate one control period."""
        if self._done:
            raise ConfigError("step", "after the episode ended", "reset() first")
        c, arm = self.config, self.arm
        dlt = np.asarray(delta, float).reshape(3)
        if not np.all(np.isfinite(dlt)):
            raise ConfigError("action", delta, "3 finite values [m]")
        dlt = np.clip(dlt, -c.max_increment, c.max_increment)
        target = arm.setpoint + dlt
        lat = target[:2] - self.surface_point[:2]
        r = math.hypot(*lat)
        if r > c.workspace_radius:
            target[:2] = self.surface_point[:2] + lat * (c.workspace_radius / r)
        reason = arm.target_stop(target)  # safety, before commanding
        fused = self._fused
        if fused is not None:
            fused.reload()  # what the agent may have changed between steps (a tare)
        try:
            try:
                fn, ind = arm.normal_force(), arm.indentation(arm.tcp())
                for _ in range(0 if reason else self.n_sub):
                    if fused is None:
                        reason = arm.move(target, fn, ind)
                        if reason:
                            break
                        arm.advance()
                        fn, ind = arm.normal_force(), arm.indentation(arm.tcp())
                    else:  # the same step in two compiled calls (palpsim.env._fused)
                        reason = fused.move(target, fn, ind)
                        if reason:
                            break
                        p, fn = fused.advance_sense()
                        ind = arm.indentation(p)
                    reason = arm.sensed_stop(fn, ind)
                    if reason:
                        break
            finally:
                if fused is not None:
                    fused.sync()  # the phantom's result, the sensor's state: as the Python path leaves them
        except SimulationDiverged as exc:
            reason = "diverged"
            res = self._result(True, False, reason)
            res.info["diverged"] = str(exc)
            self._done = True
            return res
        reason = reason.split(":", 1)[0]  # the servo's "ik: ..." / "joint_velocity: ..."
        terminated = bool(reason)
        truncated = (not terminated) and self.sim.time - self.t0 >= c.duration_s - 1e-9
        self._done = terminated or truncated
        return self._result(terminated, truncated, reason or ("duration" if truncated else ""))

    # ------------------------------------------------------------------ internals
    def _tcp(self) -> np.ndarray:
        return self.arm.tcp()

    def _indentation(self) -> float:
        """Kinematic depth of the probe bottom below the undeformed surface [m]."""
        return float(self.arm.indentation(self._tcp()))

    def _result(self, terminated: bool, truncated: bool, reason: str) -> StepResult:
        s = self.ft.latest
        f = np.zeros(3) if s is None else np.asarray(s.force, float)
        tq = np.zeros(3) if s is None else np.asarray(s.torque, float)
        pos = self._tcp() - (self.surface_point + np.array([0.0, 0.0, self.radius]))
        last = self.sim.phantom.last
        info = {
            "t": self.sim.time - self.t0,
            "indentation": self._indentation(),
            "setpoint": self.setpoint - (self.surface_point + np.array([0.0, 0.0, self.radius])),
            "true_force": np.zeros(3) if last is None else np.asarray(last.force_on_probe, float).copy(),
            "true_indentation": 0.0 if last is None else float(last.max_indentation),
            "reason": reason,
        }
        return StepResult(f, tq, pos, terminated, truncated, reason, info)

    def close(self) -> None:
        self.sim.close()
