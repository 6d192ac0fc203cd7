"""The controller interface and the runner that closes the loop through the Simulation.

A controller sees only what the rig's computer would see: the latest samples of the
simulated F/T sensors (ATI convention, tared before touch), the TCP pose from the arm's
forward kinematics of the measured joint angles, the simulated time and an indentation
estimate from kinematics relative to the contact point found at touch. It never sees the
FE phantom. It answers each tick with a :class:`Command` (an absolute TCP target or an
increment). :func:`run_controller` does the rest at 1 kHz:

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError, check_range
from ..robots.arm import ArmKinematics
from ..scenes.arm_rig import ArmRig, ArmServo
from ..sensors.ft import FTSample, FTSensor

__all__ = [
    "Observation",
    "Command",
    "Controller",
    "RunnerConfig",
    "RunLog",
    "run_controller",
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


@runtime_checkable
class Controller(Protocol):
    """The interface every controller implements.

    ``rate_hz`` is how often :meth:`tick` is called (simulated time); ``reset`` gets the
    trial's generator (all of the controller's randomness) and is called once at touch;
    ``done`` / ``reason`` end the trial on the controller's terms.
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

    max_indentation: float = 6.0e-3
    force_limit: float = 10.0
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
    return 0.0 if sample is None else float(-sample.force[2])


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


def _rate_limit(cur: np.ndarray, target: np.ndarray, cfg: RunnerConfig, dt: float) -> np.ndarray:
    step = target - cur
    lat = math.hypot(step[0], step[1])
    lmax = cfg.max_lateral_speed * dt
    if lat > lmax:
        step[:2] *= lmax / lat
    zmax = cfg.max_normal_speed * dt
    step[2] = min(max(float(step[2]), -zmax), zmax)
    return cur + step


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
    from ..scenes.robotic_palpation import PROBE_DOWN

    cfg = config or RunnerConfig()
    check_range("duration_s", duration_s, 0.0, 3600.0, lo_inclusive=False, unit="s")
    if not ft_sensors:
        raise ConfigError("ft_sensors", ft_sensors, "at least one sensor")
    primary = primary_sensor or next(iter(ft_sensors))
    if primary not in ft_sensors:
        raise ConfigError("primary_sensor", primary, f"one of {sorted(ft_sensors)}")
    rig = ArmRig(sim, arm_kin, ft_sensors, cfg.feedforward)  # checks the sensors are the scene's
    rate = float(controller.rate_hz)
    check_range("controller.rate_hz", rate, 0.0, 1.0 / sim.dt, lo_inclusive=False, unit="Hz")
    R = PROBE_DOWN if rotation is None else np.asarray(rotation, float)
    servo = rig.home()
    if surface is None:  # arm base frame
        origin, Rf = np.zeros(3), np.eye(3)
        site = rig.site_point(site_xy)
    else:  # site frame on the curved surface (the scene's arm base frame is the world frame)
        from ..tissue.surface_phantom import surface_frame

        o_ph, R_ph = sim.phantom_pose()
        origin = o_ph + R_ph @ np.asarray(surface[0], float)
        Rf = R_ph @ surface_frame(surface[1])
        site = np.zeros(3)
    r = float(sim.scene.probe.radius)
    setpoint = site + np.array([0.0, 0.0, r + cfg.approach_height])
    servo = _FramedServo(servo, origin, Rf)
    servo.set_pose(setpoint, R)
    sim.phantom.reset()
    dt = sim.dt
    # the TCP pose each step: MuJoCo's own forward kinematics of the probe site (the same
    # MJCF as the Pinocchio model; Simulation.step keeps it current) when it is the TCP,
    # checked here once; else Pinocchio FK of the measured joints
    rig.check_tcp()

    ft_log = {n: {"time": [], "force": [], "torque": []} for n in ft_sensors}
    pose_t, pose_tcp, pose_sp = [], [], []
    gt_t, gt_f, gt_d = [], [], []
    cmd_t, cmd_target = [], []
    ctrl_state: list[dict[str, float]] = []

    tcp_rot = np.eye(3)  # TCP rotation of the last sense() (one pose read per step)

    def sense() -> tuple[np.ndarray, float]:
        nonlocal tcp_rot
        for n, samples in rig.sample_ft().items():
            lg = ft_log[n]
            for smp in samples:
                lg["time"].append(smp.t)
                lg["force"].append(smp.force)
                lg["torque"].append(smp.torque)
        p, rot = rig.tcp()
        p, rot = Rf.T @ (p - origin), Rf.T @ rot
        tcp_rot = rot
        pose_t.append(sim.time)
        pose_tcp.append(p)
        pose_sp.append(setpoint.copy())
        res = sim.phantom.last
        gt_t.append(sim.time)
        gt_f.append(np.zeros(3) if res is None else res.force_on_probe)
        gt_d.append(0.0 if res is None else res.max_indentation)
        return p, normal_force(ft_sensors[primary].latest)

    def step() -> None:
        sim.step(1)
        if on_step is not None:
            on_step(sim)

    # settle above the site, then tare (the Net F/T "bias" before touching)
    for _ in range(max(1, int(round(cfg.settle_s / dt)))):
        step()
        sense()
    for s in ft_sensors.values():
        s.tare(min(20, s.samples_held))
    for _ in range(max(1, int(round(cfg.settle_s / dt)))):
        step()
        sense()
    # approach at constant speed until touch
    z_app, f_app = [], []
    reason = ""
    contact_z = math.nan
    n_app = int(math.ceil((cfg.approach_height + 3e-3) / (cfg.approach_speed * dt)))
    n_acc = 20  # steps of a linear speed ramp: no acceleration spike on the sensor
    for k in range(n_app):
        setpoint = setpoint + np.array([0.0, 0.0, -cfg.approach_speed * dt * min(1.0, (k + 1) / n_acc)])
        ok, why = servo.command(setpoint, R)
        if not ok:
            reason = why
            break
        step()
        p, fn = sense()
        z_app.append(p[2])
        f_app.append(fn)
        if fn >= cfg.touch_force:
            break
    else:
        reason = "no_contact"
    t_touch = sim.time
    if not reason:
        est = estimate_contact_height(np.array(z_app), np.array(f_app))
        contact_z = est if est is not None else float(z_app[-1])
    t_end_ctrl = t_touch + duration_s
    max_kin = 0.0
    if not reason:
        controller.reset(rng)
        target = setpoint.copy()
        period = 1.0 / rate
        next_tick = t_touch
        prev_fn, prev_ind = 0.0, 0.0
        tol = 1e-9
        while True:
            p, fn = sense()
            ind = contact_z - p[2]
            max_kin = max(max_kin, ind)
            if sim.time >= t_end_ctrl - tol:
                reason = "duration"
                break
            if fn >= cfg.force_limit - cfg.force_guard:
                reason = "force_limit"
                break
            if ind > cfg.max_indentation:
                reason = "max_indentation"
                break
            if sim.time >= next_tick - tol:
                next_tick += period
                ft_now = {n: s.latest for n, s in ft_sensors.items()}
                fn_obs = fn
                if force_source is not None:
                    alt = force_source(sim.time)
                    if alt is not None:
                        fn_obs = float(alt)
                obs = Observation(sim.time, ft_now, p, tcp_rot, setpoint.copy(),
                                  contact_z, ind, fn_obs)
                cmd = controller.tick(obs)
                if cmd.position is not None and cmd.delta is not None:
                    raise ConfigError("command", cmd, "position or delta, not both")
                if cmd.position is not None:
                    target = np.asarray(cmd.position, float).reshape(3).copy()
                elif cmd.delta is not None:
                    target = setpoint + np.asarray(cmd.delta, float).reshape(3)
                if not math.isfinite(float(target.sum())):
                    raise ConfigError("command.position", target, "finite values [m]")
                cmd_t.append(sim.time)
                cmd_target.append(target.copy())
                ctrl_state.append({k: float(v) for k, v in cmd.state.items()})
                # safety, before commanding: depth of the target from the contact point
                if contact_z - target[2] > cfg.max_indentation - cfg.tracking_margin + 1e-12:
                    reason = "max_indentation"
                    break
                if controller.done:
                    reason = controller.reason or "controller"
                    break
            new_sp = _rate_limit(setpoint, target, cfg, dt)
            # safety, before commanding: force predicted after this step (Hertz local slope
            # 1.5 f / d, or the slope seen over the last step if larger)
            dz = setpoint[2] - new_sp[2]
            if dz > 0:
                k_h = 1.5 * fn / max(ind, 1e-4)
                k_s = (fn - prev_fn) / (ind - prev_ind) if ind - prev_ind > 1e-7 else 0.0
                if fn + max(k_h, k_s) * dz >= cfg.force_limit - cfg.force_guard:
                    reason = "force_limit"
                    break
            prev_fn, prev_ind = fn, ind
            ok, why = servo.command(new_sp, R)
            if not ok:
                reason = why
                break
            setpoint = new_sp
            step()
    t_end = sim.time
    if reason != "duration" and cfg.retract_s > 0 and math.isfinite(contact_z):
        # a safety stop: back off to above the contact point, still recording
        up = setpoint.copy()
        up[2] = contact_z + cfg.approach_height
        for _ in range(int(round(cfg.retract_s / dt))):
            sp = _rate_limit(setpoint, up, cfg, dt)
            ok, _ = servo.command(sp, R)
            if ok:
                setpoint = sp
            step()
            sense()

    keys = sorted({k for st in ctrl_state for k in st})
    controller_arrays = {k: np.array([st.get(k, np.nan) for st in ctrl_state], float) for k in keys}
    return RunLog(
        ft={n: {"time": np.array(v["time"]), "force": np.array(v["force"]).reshape(-1, 3),
                "torque": np.array(v["torque"]).reshape(-1, 3)} for n, v in ft_log.items()},
        poses={"time": np.array(pose_t), "tcp": np.array(pose_tcp), "setpoint": np.array(pose_sp)},
        commands={"time": np.array(cmd_t), "target": np.array(cmd_target).reshape(-1, 3)},
        controller=controller_arrays,
        ground_truth={"time": np.array(gt_t), "force": np.array(gt_f), "indentation": np.array(gt_d)},
        contact_height=float(contact_z), site_position=site, reason=reason, t_touch=float(t_touch),
        t_end=float(t_end), max_kinematic_indentation=float(max_kin),
    )


class _FramedServo:
    """An :class:`ArmServo` commanded in a frame (origin [m], rotation frame -> arm base):
    the identity frame passes every pose through unchanged."""

    def __init__(self, servo: ArmServo, origin: np.ndarray, rotation: np.ndarray) -> None:
        self._s, self._o, self._R = servo, origin, rotation

    def set_pose(self, position: np.ndarray, rotation: np.ndarray) -> None:
        self._s.set_pose(self._o + self._R @ position, self._R @ rotation)

    def command(self, position: np.ndarray, rotation: np.ndarray) -> tuple[bool, str]:
        return self._s.command(self._o + self._R @ position, self._R @ rotation)


# public name for the step-level environment (palpsim.env), which runs the same chain
rate_limit = _rate_limit
