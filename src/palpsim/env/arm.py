"""The step path of the seed 001 arm: one physics step and one safety chain.

:class:`ArmCore` is what both :func:`palpsim.env.runner.run_controller` (the trial runner:
settle, tare, approach, control, retract) and :class:`palpsim.env.core.PalpationCore` (the
Gymnasium core) step. Per 1 ms physics step it runs, in this order:

1. :meth:`ArmCore.move`: rate-limit the TCP setpoint towards a target
   (:func:`palpsim.control.base.rate_limit`), refuse a step whose predicted force reaches
   the force limit (Hertz local slope ``1.5 f / d`` or the slope seen over the last step,
   whichever is larger), then IK and joint servos (:class:`palpsim.scenes.arm_rig.ArmServo`:
   joint-velocity limits, feedforward);
2. :meth:`ArmCore.advance`: ``Simulation.step`` (FE contact and MuJoCo), the ``on_step``
   observer, then every F/T sensor model sampled on its own grid;
3. :meth:`ArmCore.sensed_stop`: the measured normal force within ``force_guard`` of the
   limit, or the kinematic indentation beyond ``max_indentation``, ends the run.

:meth:`ArmCore.target_stop` is the check a controller's target passes before it is
commanded (deeper than ``max_indentation - tracking_margin``). The limits are those of one
:class:`palpsim.control.base.RunnerConfig`.

Positions are in the core's *frame* (origin [m], rotation frame -> arm base): the arm base
frame by default, the site frame of a curved phantom surface for the mesh phantoms.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from ..control.base import RunnerConfig, normal_force, rate_limit
from ..errors import ConfigError
from ..robots.arm import ArmKinematics
from ..scenes.arm_rig import ArmRig, ArmServo
from ..sensors.ft import FTSample, FTSensor

__all__ = ["ArmCore"]


class ArmCore:
    """The arm of a ``robotic_palpation`` Simulation with its F/T models and safety limits.

    Args:
        sim: a :class:`palpsim.sim.Simulation` of the ``robotic_palpation`` scene.
        kin: kinematics with the TCP at the indenter centre (``arm_kinematics()``).
        ft_sensors: scene sensor name -> :class:`FTSensor` (at least one).
        config: runner and safety settings (limits, speeds, feedforward).
        primary_sensor: the sensor whose normal force the safety chain uses (default: the first).
        rotation: TCP orientation in the core's frame (default: probe pointing down).
        on_step: observer called with ``sim`` after every physics step, before the F/T
            models sample (logging, visualisation); it must not change the simulation.

    Attributes:
        setpoint: (3,) the TCP position commanded now, core frame [m].
        contact_height: TCP z at contact, core frame [m] (NaN until set): the reference of
            :meth:`indentation`.
        on_samples: optional callback with each physics step's new F/T samples
            (sensor name -> list of :class:`FTSample`).
    """

    def __init__(self, sim, kin: ArmKinematics, ft_sensors: Mapping[str, FTSensor],
                 config: RunnerConfig | None = None, *, primary_sensor: str | None = None,
                 rotation: np.ndarray | None = None, on_step: Callable[[object], None] | None = None) -> None:
        from ..scenes.robotic_palpation import PROBE_DOWN

        self.cfg = config or RunnerConfig()
        if not ft_sensors:
            raise ConfigError("ft_sensors", ft_sensors, "at least one sensor")
        self.primary = primary_sensor or next(iter(ft_sensors))
        if self.primary not in ft_sensors:
            raise ConfigError("primary_sensor", self.primary, f"one of {sorted(ft_sensors)}")
        self.sim = sim
        self.ft = dict(ft_sensors)
        self.rig = ArmRig(sim, kin, self.ft, self.cfg.feedforward)  # checks the sensors are the scene's
        self.R = PROBE_DOWN if rotation is None else np.asarray(rotation, float)
        self.dt = sim.dt
        self.on_step = on_step
        self.on_samples: Callable[[dict[str, list[FTSample]]], None] | None = None
        self.origin, self.Rf = np.zeros(3), np.eye(3)
        for a in (self.origin, self.Rf):
            a.setflags(write=False)  # the default frame stays exactly zeros / identity
        self._frame0 = (self.origin, self.Rf)  # the default frame's own arrays (see _identity_frame)
        self.servo: _FramedServo | None = None
        self.setpoint = np.zeros(3)
        self.contact_height = math.nan
        self.tcp_rotation = np.eye(3)
        self._prev_fn, self._prev_ind = 0.0, 0.0

    # ------------------------------------------------------------------ placing the arm
    def home(self) -> None:
        """MjData to the home keyframe, fresh joint servos (the frame is not changed)."""
        self.servo = _FramedServo(self.rig.home(), self.origin, self.Rf, self._identity_frame())

    def set_frame(self, origin: np.ndarray, rotation: np.ndarray) -> None:
        """The core's frame: origin [m] and rotation (frame -> arm base)."""
        self.origin, self.Rf = np.asarray(origin, float), np.asarray(rotation, float)
        if self.servo is not None:
            self.servo = _FramedServo(self.servo.servo, self.origin, self.Rf, self._identity_frame())

    def _identity_frame(self) -> bool:
        """Whether the frame is still the default one (the arm base frame): :attr:`origin` and
        :attr:`Rf` are the zeros and identity this core made (any other frame, even an
        identity one given to :meth:`set_frame`, takes the general path)."""
        return self.origin is self._frame0[0] and self.Rf is self._frame0[1]

    def place(self, setpoint: np.ndarray) -> None:
        """Teleport the arm to ``setpoint`` (core frame [m]), reset the phantom, check the TCP."""
        self.setpoint = np.asarray(setpoint, float)
        self.servo.set_pose(self.setpoint, self.R)
        self.sim.phantom.reset()
        self._prev_fn, self._prev_ind = 0.0, 0.0
        # the TCP pose each step: MuJoCo's own forward kinematics of the probe site (the same
        # MJCF as the Pinocchio model; Simulation.step keeps it current) when it is the TCP,
        # checked here once; else Pinocchio FK of the measured joints
        self.rig.check_tcp()

    # ------------------------------------------------------------------ the step path
    def advance(self) -> None:
        """One physics step: Simulation, observer, F/T models."""
        self.sim.step(1)
        if self.on_step is not None:
            self.on_step(self.sim)
        samples = self.rig.sample_ft()
        if self.on_samples is not None:
            self.on_samples(samples)

    def command(self, setpoint: np.ndarray) -> tuple[bool, str]:
        """IK and servos for ``setpoint`` (core frame [m]); it becomes the setpoint if they
        accept it, else False with the reason (``ik: ...``, ``joint_velocity: ...``)."""
        ok, why = self.servo.command(setpoint, self.R)
        if ok:
            self.setpoint = setpoint
        return ok, why

    def move(self, target: np.ndarray, fn: float, ind: float) -> str:
        """One rate-limited setpoint step towards ``target`` (core frame [m]) with the
        measured normal force ``fn`` [N] and kinematic indentation ``ind`` [m] of now.
        Returns the stop reason ("" if commanded): ``force_limit`` (predicted), or the
        servo's ``ik: ...`` / ``joint_velocity: ...``."""
        new_sp = self.next_setpoint(target, fn, ind)
        if new_sp is None:
            return "force_limit"
        ok, why = self.command(new_sp)
        return "" if ok else why

    def next_setpoint(self, target: np.ndarray, fn: float, ind: float) -> np.ndarray | None:
        """:meth:`move`'s setpoint before the servos: one rate-limited step towards ``target``,
        or None when the force predicted after it reaches the limit (``force_limit``)."""
        cfg = self.cfg
        new_sp = rate_limit(self.setpoint, target, cfg, self.dt)
        # safety, before commanding: force predicted after this step (Hertz local slope
        # 1.5 f / d, or the slope seen over the last step if larger)
        dz = self.setpoint[2] - new_sp[2]
        if dz > 0:
            k_h = 1.5 * fn / max(ind, 1e-4)
            k_s = (fn - self._prev_fn) / (ind - self._prev_ind) if ind - self._prev_ind > 1e-7 else 0.0
            if fn + max(k_h, k_s) * dz >= cfg.force_limit - cfg.force_guard:
                return None
        self._prev_fn, self._prev_ind = fn, ind
        return new_sp

    def sensed_stop(self, fn: float, ind: float) -> str:
        """The limits on what was measured: ``force_limit`` (within ``force_guard`` of the
        limit), ``max_indentation``, or ""."""
        if fn >= self.cfg.force_limit - self.cfg.force_guard:
            return "force_limit"
        if ind > self.cfg.max_indentation:
            return "max_indentation"
        return ""

    def target_stop(self, target: np.ndarray) -> str:
        """``max_indentation`` if ``target`` lies deeper below the contact height than
        ``max_indentation - tracking_margin`` (the servo's overshoot allowed for), else ""."""
        if self.contact_height - target[2] > self.cfg.max_indentation - self.cfg.tracking_margin + 1e-12:
            return "max_indentation"
        return ""

    # ------------------------------------------------------------------ what the rig's computer reads
    def tcp(self) -> np.ndarray:
        """(3,) TCP position in the core frame [m]; its rotation goes to :attr:`tcp_rotation`."""
        rig = self.rig
        if rig.site_is_tcp:  # MuJoCo's probe site, read in place (copied or multiplied below)
            _, p, rot, _ = rig._views()
        else:
            p, rot = rig.tcp()
        if self._identity_frame():
            # I @ x == x bit for bit when no entry of x is zero (each sum has one exact
            # product 1 * x_i and signed zeros); a zero entry's sign could differ: the product
            r = rot.ravel().tolist()
            self.tcp_rotation = rot.copy() if all(r) and math.isfinite(sum(r)) else self.Rf.T @ rot
            a, b, c = p.tolist()
            return p.copy() if a and b and c and math.isfinite(a + b + c) else self.Rf.T @ (p - self.origin)
        RfT = self.Rf.T
        self.tcp_rotation = RfT @ rot
        return RfT @ (p - self.origin)

    def normal_force(self) -> float:
        """Pressing force [N] of the primary sensor's latest sample (:func:`normal_force`)."""
        return normal_force(self.ft[self.primary].latest)

    def indentation(self, tcp: np.ndarray) -> float:
        """Kinematic indentation [m] of the TCP position ``tcp`` below :attr:`contact_height`."""
        return self.contact_height - tcp[2]


class _FramedServo:
    """An :class:`ArmServo` commanded in a frame (origin [m], rotation frame -> arm base):
    the identity frame passes every pose through unchanged."""

    def __init__(self, servo: ArmServo, origin: np.ndarray, rotation: np.ndarray, identity: bool = False) -> None:
        self.servo, self._o, self._R = servo, origin, rotation
        self._identity = identity  # origin zeros, rotation the identity (ArmCore's default frame)
        self._rot_key: bytes | None = None
        self._rot_out: np.ndarray | None = None

    def _position(self, position: np.ndarray) -> np.ndarray:
        if self._identity and type(position) is np.ndarray and position.shape == (3,) \
                and math.isfinite(sum(position.tolist())):
            # zeros + I @ p == p + 0.0 bit for bit for finite p: each nonzero entry is the one
            # exact product 1 * p_i, a zero entry's sum of signed zeros plus +0.0 is +0.0
            return position + 0.0
        return self._o + self._R @ position

    def _rotation(self, rotation: np.ndarray) -> np.ndarray:
        # the runner commands one orientation every step: the product once per (frame, orientation);
        # the default frame's rotation is a read-only identity (ArmCore), so the orientation is the key
        rb = np.asarray(rotation, float).tobytes()
        key = rb if self._identity else self._R.tobytes() + rb
        if key != self._rot_key:
            self._rot_out, self._rot_key = self._R @ rotation, key
        return self._rot_out

    def set_pose(self, position: np.ndarray, rotation: np.ndarray) -> None:
        self.servo.set_pose(self._position(position), self._rotation(rotation))

    def command(self, position: np.ndarray, rotation: np.ndarray) -> tuple[bool, str]:
        return self.servo.command(self._position(position), self._rotation(rotation))
