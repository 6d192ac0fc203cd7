"""``run_controller``: a trial as a short loop of phases over the arm's step path.

Every phase steps one :class:`palpsim.env.arm.ArmCore` (the same physics step and safety
chain as the Gymnasium core :class:`palpsim.env.core.PalpationCore`) and records into one
:class:`_Recorder`:

- :func:`settle`: the probe rests above the site (``settle_s``);
- :func:`tare`: every F/T sensor is zeroed on its last 20 samples (the Net F/T "bias");
- :func:`approach`: constant speed down until the primary sensor reads ``touch_force``;
  the contact height from the approach samples (:func:`estimate_contact_height`);
- :func:`control`: the controller at its ``rate_hz`` for ``duration_s`` after touch, every
  target through :meth:`ArmCore.target_stop` and every 1 ms step through
  :meth:`ArmCore.move` / :meth:`ArmCore.sensed_stop`;
- :func:`retract`: after a safety stop, back to above the contact point, still recording.

``palpsim.control.base.run_controller`` is this function (the controller interface lives
there; see its module docstring for what a controller sees).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from ..control.base import Controller, RunLog, RunnerConfig, _new_observation, estimate_contact_height, rate_limit
from ..errors import ConfigError, check_range
from ..robots.arm import ArmKinematics
from ..sensors.ft import FTSensor
from ._fused import FusedArm, fused_for
from .arm import ArmCore

__all__ = ["run_controller", "settle", "tare", "approach", "control", "retract"]

_ND, _F64 = np.ndarray, np.dtype(np.float64)


class _Recorder:
    """The run's logs: F/T samples (every physics step), TCP poses and ground truth (per
    :meth:`sense`), controller ticks."""

    def __init__(self, core: ArmCore) -> None:
        self.core = core
        self.ft = {n: {"time": [], "force": [], "torque": []} for n in core.ft}
        self.pose_t, self.pose_tcp, self.pose_sp = [], [], []
        self.gt_t, self.gt_f, self.gt_d = [], [], []
        self.cmd_t, self.cmd_target = [], []
        self.ctrl_state: list[dict[str, float]] = []
        core.on_samples = self._samples

    def _samples(self, samples) -> None:
        for n, smp_list in samples.items():
            lg = self.ft[n]
            for smp in smp_list:
                lg["time"].append(smp.t)
                lg["force"].append(smp.force)
                lg["torque"].append(smp.torque)

    def sense(self) -> tuple[np.ndarray, float]:
        """Record the TCP pose, setpoint and FE ground truth now; (TCP (3,) [m], normal force [N])."""
        core, sim = self.core, self.core.sim
        p = core.tcp()
        t = sim.time
        self.pose_t.append(t)
        self.pose_tcp.append(p)
        self.pose_sp.append(core.setpoint.copy())
        res = sim.phantom.last
        self.gt_t.append(t)
        self.gt_f.append(np.zeros(3) if res is None else res.force_on_probe)
        self.gt_d.append(0.0 if res is None else res.max_indentation)
        return p, core.normal_force()

    def run_log(self, *, contact_z: float, site: np.ndarray, reason: str, t_touch: float, t_end: float,
                max_kin: float) -> RunLog:
        keys = sorted({k for st in self.ctrl_state for k in st})
        controller_arrays = {k: np.array([st.get(k, np.nan) for st in self.ctrl_state], float) for k in keys}
        return RunLog(
            ft={n: {"time": np.array(v["time"]), "force": np.array(v["force"]).reshape(-1, 3),
                    "torque": np.array(v["torque"]).reshape(-1, 3)} for n, v in self.ft.items()},
            poses={"time": np.array(self.pose_t), "tcp": np.array(self.pose_tcp), "setpoint": np.array(self.pose_sp)},
            commands={"time": np.array(self.cmd_t), "target": np.array(self.cmd_target).reshape(-1, 3)},
            controller=controller_arrays,
            ground_truth={"time": np.array(self.gt_t), "force": np.array(self.gt_f), "indentation": np.array(self.gt_d)},
            contact_height=float(contact_z), site_position=site, reason=reason, t_touch=float(t_touch),
            t_end=float(t_end), max_kinematic_indentation=float(max_kin),
        )


# ---------------------------------------------------------------------- phases
def settle(core: ArmCore, seconds: float, sense: Callable[[], object] | None = None) -> None:
    """Hold the setpoint for ``seconds`` [s] (at least one step), sensing after each step."""
    for _ in range(max(1, int(round(seconds / core.dt)))):
        core.advance()
        if sense is not None:
            sense()


def tare(core: ArmCore) -> None:
    """Zero every F/T sensor on its last (up to) 20 raw samples."""
    for s in core.ft.values():
        s.tare(min(20, s.samples_held))


def approach(core: ArmCore, rec: _Recorder) -> tuple[str, float]:
    """Down at ``approach_speed`` (a 20-step speed ramp) until touch; ``(reason, contact
    height [m])``: reason "" at touch (``no_contact`` after ``approach_height`` + 3 mm, or the
    servo's), the contact height from :func:`estimate_contact_height` (NaN without touch)."""
    cfg, dt = core.cfg, core.dt
    z_app, f_app = [], []
    n_app = int(math.ceil((cfg.approach_height + 3e-3) / (cfg.approach_speed * dt)))
    n_acc = 20  # steps of a linear speed ramp: no acceleration spike on the sensor
    for k in range(n_app):
        sp = core.setpoint + np.array([0.0, 0.0, -cfg.approach_speed * dt * min(1.0, (k + 1) / n_acc)])
        ok, why = core.command(sp)
        if not ok:
            return why, math.nan
        core.advance()
        p, fn = rec.sense()
        z_app.append(p[2])
        f_app.append(fn)
        if fn >= cfg.touch_force:
            break
    else:
        return "no_contact", math.nan
    est = estimate_contact_height(np.array(z_app), np.array(f_app))
    return "", (est if est is not None else float(z_app[-1]))


def control(core: ArmCore, rec: _Recorder, controller: Controller, duration_s: float, rng: np.random.Generator,
            force_source: Callable[[float], float | None] | None = None) -> tuple[str, float]:
    """The controller from touch for ``duration_s`` [s]; ``(reason, deepest kinematic
    indentation [m])``. Each 1 ms: sense, :meth:`ArmCore.sensed_stop`, a controller tick when
    due (its target through :meth:`ArmCore.target_stop`), :meth:`ArmCore.move`, a physics step."""
    sim = core.sim
    t_end_ctrl = sim.time + duration_s
    controller.reset(rng)
    fused = fused_for(core, rec)  # the same step in compiled calls (palpsim.env._fused), or None
    try:
        return _control(core, rec, controller, t_end_ctrl, force_source, fused)
    finally:
        if fused is not None:
            fused.sync()  # the state kept in its arrays back to the objects, also after an error


def _control(core: ArmCore, rec: _Recorder, controller: Controller, t_end_ctrl: float,
             force_source: Callable[[float], float | None] | None, fused: FusedArm | None) -> tuple[str, float]:
    sim = core.sim
    target = core.setpoint.copy()
    period = 1.0 / float(controller.rate_hz)
    next_tick = sim.time
    tol = 1e-9
    max_kin = 0.0
    # user code at the ticks (a controller that may read the simulation, a force_source) sees
    # the objects as the Python path leaves them: the fused loop writes them back first
    user_reads = fused is not None and not (getattr(type(controller), "observation_only", False)
                                            and "tick" not in vars(controller) and force_source is None)
    p, fn = rec.sense()
    while True:
        t = sim.time  # one read per step: nothing below changes it until the physics step
        ind = core.indentation(p)
        max_kin = max(max_kin, ind)
        if t >= t_end_ctrl - tol:
            return "duration", max_kin
        reason = core.sensed_stop(fn, ind)
        if reason:
            return reason, max_kin
        if t >= next_tick - tol:
            next_tick += period
            if user_reads:
                fused.sync_objects()  # the controller and force_source may read the simulation
            ft_now = {n: s.latest for n, s in core.ft.items()}
            fn_obs = fn
            if force_source is not None:
                alt = force_source(t)
                if alt is not None:
                    fn_obs = float(alt)
            # = Observation(t, ft_now, p, ...), without the frozen dataclass's per-field setattr
            obs = _new_observation(t, ft_now, p, core.tcp_rotation, core.setpoint.copy(),
                                   core.contact_height, ind, fn_obs)
            cmd = controller.tick(obs)
            if user_reads:
                fused.reload()  # ... or tare a sensor
            pos = cmd.position
            if pos is not None and cmd.delta is not None:
                raise ConfigError("command", cmd, "position or delta, not both")
            if pos is not None:
                # a (3,) float64 array is its own asarray and reshape: the copy alone
                target = pos.copy() if type(pos) is _ND and pos.dtype is _F64 and pos.shape == (3,) \
                    else np.asarray(pos, float).reshape(3).copy()
            elif cmd.delta is not None:
                target = core.setpoint + np.asarray(cmd.delta, float).reshape(3)
            if not math.isfinite(sum(target.tolist())):  # finite, without a numpy reduction
                raise ConfigError("command.position", target, "finite values [m]")
            rec.cmd_t.append(t)
            rec.cmd_target.append(target)  # the runner's own array, never changed in place
            rec.ctrl_state.append({k: float(v) for k, v in cmd.state.items()})
            reason = core.target_stop(target)  # safety, before commanding
            if reason:
                return reason, max_kin
            if controller.done:
                return controller.reason or "controller", max_kin
        if fused is None:
            reason = core.move(target, fn, ind)
            if reason:
                return reason, max_kin
            core.advance()
            p, fn = rec.sense()
        else:
            reason = fused.move(target, fn, ind)
            if reason:
                return reason, max_kin
            p, fn = fused.advance_sense()


def retract(core: ArmCore, rec: _Recorder, seconds: float) -> None:
    """Back off to ``approach_height`` above the contact height for ``seconds`` [s] (rate
    limited; a step the servos refuse keeps the setpoint), recording."""
    cfg = core.cfg
    up = core.setpoint.copy()
    up[2] = core.contact_height + cfg.approach_height
    for _ in range(int(round(seconds / core.dt))):
        core.command(rate_limit(core.setpoint, up, cfg, core.dt))
        core.advance()
        rec.sense()


# ---------------------------------------------------------------------- the runner
def run_controller(
    sim,
    controller: Controller,
    duration_s: float,
    ft_sensors: Mapping[str, FTSensor],
    arm_kin: ArmKinematics,
    *,
    site_xy: tuple[float, float],
    rng: np.random.Generator,
    config: RunnerConfig | None = None,
    primary_sensor: str | None = None,
    rotation: np.ndarray | None = None,
    force_source: Callable[[float], float | None] | None = None,
    on_step: Callable[[object], None] | None = None,
    surface: tuple[np.ndarray, np.ndarray] | None = None,
) -> RunLog:
    """Approach the site, run ``controller`` for ``duration_s`` [s] after touch, return the log.

    Args:
        sim: a :class:`palpsim.sim.Simulation` of the ``robotic_palpation`` scene.
        controller: any :class:`Controller`.
        duration_s: palpation time after touch [s] (seed 001: 55 s).
        ft_sensors: scene sensor name (``sim.scene.ft_sensors``) -> FTSensor model.
        arm_kin: kinematics with the TCP at the indenter centre (``arm_kinematics()``).
        site_xy: palpation site in the phantom frame [m].
        rng: the controller's generator (passed to ``controller.reset``).
        config: runner and safety settings.
        primary_sensor: the sensor whose normal force the safety limits and
            ``Observation.normal_force`` use (default: the first).
        rotation: TCP orientation (default probe pointing down).
        force_source: optional other force sensor for the controller: called at each
            controller tick (after touch) with the simulated time [s]; a float replaces
            ``Observation.normal_force`` [N] for that tick, None keeps the primary F/T
            value. Touch detection, the contact-height fit and every safety limit keep
            using the primary F/T sensor (a real rig keeps its force limit). Default None:
            the runner behaves exactly as without it.
        on_step: optional observer called with ``sim`` after every physics step (logging,
            visualisation); it must not change the simulation.
        surface: ``(point (3,), outward unit normal (3,))`` of the site on a curved phantom
            surface, phantom frame [m] (``SurfacePhantom.site_points / site_normals``). The
            runner then works in the *site frame* (origin at the point, z along the normal,
            :func:`palpsim.tissue.surface_phantom.surface_frame`): the probe approaches and
            indents along the normal, the controller's positions (``Observation``,
            ``Command``) and the log's poses are site-frame coordinates, and ``site_xy`` is
            not used. Default None: the arm base frame, probe pointing down, as before.
    """
    cfg = config or RunnerConfig()
    check_range("duration_s", duration_s, 0.0, 3600.0, lo_inclusive=False, unit="s")
    core = ArmCore(sim, arm_kin, ft_sensors, cfg, primary_sensor=primary_sensor, rotation=rotation, on_step=on_step)
    check_range("controller.rate_hz", float(controller.rate_hz), 0.0, 1.0 / sim.dt, lo_inclusive=False, unit="Hz")
    core.home()
    if surface is None:  # arm base frame
        site = core.rig.site_point(site_xy)
    else:  # site frame on the curved surface (the scene's arm base frame is the world frame)
        from ..tissue.surface_phantom import surface_frame

        o_ph, R_ph = sim.phantom_pose()
        core.set_frame(o_ph + R_ph @ np.asarray(surface[0], float), R_ph @ surface_frame(surface[1]))
        site = np.zeros(3)
    core.place(site + np.array([0.0, 0.0, float(sim.scene.probe.radius) + cfg.approach_height]))
    rec = _Recorder(core)

    # settle above the site, then tare (the Net F/T "bias" before touching)
    settle(core, cfg.settle_s, rec.sense)
    tare(core)
    settle(core, cfg.settle_s, rec.sense)
    reason, core.contact_height = approach(core, rec)
    t_touch = sim.time
    max_kin = 0.0
    if not reason:
        reason, max_kin = control(core, rec, controller, duration_s, rng, force_source)
    t_end = sim.time
    if reason != "duration" and cfg.retract_s > 0 and math.isfinite(core.contact_height):
        retract(core, rec, cfg.retract_s)  # a safety stop: back off, still recording
    return rec.run_log(contact_z=core.contact_height, site=site, reason=reason, t_touch=t_touch, t_end=t_end,
                       max_kin=max_kin)
