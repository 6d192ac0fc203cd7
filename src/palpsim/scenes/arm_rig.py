"""The seed 001 arm rig as a typed object: joint servos, TCP, F/T sensors, phantom top.

A ``robotic_palpation`` scene describes its arm in ``Scene.rig``, a
:class:`palpsim.scene.ArmRigSpec` (joints, actuators, home keyframe, TCP in tool0, phantom
top); :class:`ArmRig` reads it once and owns what every arm experiment needs per physics step:

- :class:`ArmServo`: joint targets for the position servos from a TCP setpoint (IK,
  joint-velocity limits, the servo feedforward);
- :meth:`ArmRig.tcp`: the TCP pose (MuJoCo's probe site, checked once against Pinocchio FK;
  Pinocchio FK of the measured joints if they differ);
- :meth:`ArmRig.sample_ft`: every F/T sensor model sampled from MuJoCo's sensordata on its
  own time grid;
- :meth:`ArmRig.home` and :meth:`ArmRig.site_point`: the home keyframe and a site on the
  undeformed phantom surface (world frame).

:func:`palpsim.control.base.run_controller` and the step-level environment
(:mod:`palpsim.env`) both drive the arm through it, so the chain below a controller is
written once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from ..errors import ConfigError
from ..robots.arm import IK_POS_TOL as _IK_POS_TOL
from ..robots.arm import IK_ROT_TOL as _IK_ROT_TOL
from ..robots.arm import ArmKinematics, IKError
from ..sensors.ft import FTSample, FTSensor, mujoco_to_ati, mujoco_to_ati_wrench
from ..sensors._ft_kernel import ati_wrench as _ati_wrench
from . import _servo_kernel as _sk

__all__ = ["ArmServo", "ArmRig"]

_ND, _F64 = np.ndarray, np.dtype(np.float64)
_FT_SAMPLE = FTSensor.sample
# IK iterations per servo command (assumed: warm-started from the last step's q, a converging
# target takes a few; both the fused fast path and the ArmKinematics.ik fallback use it)
_SERVO_IK_ITERS = 50


class ArmServo:
    """Joint targets for the arm's position servos from a TCP setpoint."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, kin: ArmKinematics, joints: Sequence[str],
                 actuators: Sequence[str], feedforward: bool) -> None:
        self.m, self.d, self.kin = model, data, kin
        self.qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints])
        self.vadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in joints])
        self.act = np.array([model.actuator(a).id for a in actuators])
        self.kp = model.actuator_gainprm[self.act, 0].copy()
        self.kv = -model.actuator_biasprm[self.act, 2].copy() + model.dof_damping[self.vadr]
        self.ff = feedforward
        self.dt = float(model.opt.timestep)
        self.q = self.measured()
        self.qd = np.zeros(len(self.qadr))
        self._acc = np.zeros(model.nv)
        self._tau = np.zeros(model.nv)
        self._ctrl = data.ctrl  # a view of MjData's buffer (kept for its lifetime)

    def measured(self) -> np.ndarray:
        return self.d.qpos[self.qadr].copy()

    def set_pose(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Teleport the arm to the pose (before a trial: 'positioned before palpation')."""
        q = self.kin.ik(position, rotation, self.measured()).q
        self.d.qpos[self.qadr] = q
        self.d.qvel[self.vadr] = 0.0
        self.q, self.qd = q, np.zeros_like(q)
        self.d.ctrl[self.act] = q
        mujoco.mj_forward(self.m, self.d)
        self._apply(np.zeros_like(q))

    def command(self, position: np.ndarray, rotation: np.ndarray) -> tuple[bool, str]:
        """IK for the setpoint; False with the reason if it breaks a joint limit."""
        kin = self.kin
        # the per-step fast path: float64 arrays of the right shapes, the compiled IK engine and
        # an orientation ArmKinematics.ik has checked (it caches the last one's bytes): its IK
        # kernel and the rates in one compiled call; anything else (and an IK that does not
        # converge) takes ArmKinematics.ik below, which gives the same q or says why not
        if (kin.ik_engine == "numba" and type(position) is _ND and position.dtype is _F64 and position.shape == (3,)
                and type(rotation) is _ND and rotation.dtype is _F64 and rotation.shape == (3, 3)
                and rotation.tobytes() == kin._rot_checked):
            n = kin._nq
            q, qd = np.empty(n), np.empty(n)
            bad = _sk.ik_rates(*kin._chain, rotation, position, self.q, self.qd, _IK_POS_TOL, _IK_ROT_TOL, _SERVO_IK_ITERS,
                               self.dt, kin.velocity_limit, self.vadr, q, qd, self._acc)
            if bad == -1:
                self.q, self.qd = q, qd
                self._ctrl_out()
                return True, ""
            if bad >= 0:
                return self._too_fast(qd)
        try:
            q = kin.ik(position, rotation, self.q, max_iter=_SERVO_IK_ITERS).q
        except IKError as exc:
            return False, f"ik: {exc}"
        # qd = (q - q_prev) / dt, the velocity limits, qdd = (qd - qd_prev) / dt into the
        # acceleration vector: one compiled call (scenes/_servo_kernel.py)
        qd = np.empty(len(q))
        bad = _sk.rates(q, self.q, self.qd, self.dt, kin.velocity_limit, qd, self._acc, self.vadr)
        if bad >= 0:
            return self._too_fast(qd)
        self.q, self.qd = q, qd
        self._ctrl_out()
        return True, ""

    def _too_fast(self, qd: np.ndarray) -> tuple[bool, str]:
        j = int(np.argmax(np.abs(qd) / self.kin.velocity_limit))
        return False, f"joint_velocity: {self.kin.joint_names[j]} {qd[j]:.3g} rad/s"

    def _apply(self, qdd: np.ndarray) -> None:
        self._acc[self.vadr] = qdd  # the other dofs' entries stay 0
        self._ctrl_out()

    def _ctrl_out(self) -> None:
        """Joint targets from :attr:`q`, :attr:`qd` and the accelerations in ``_acc``."""
        if self.ff:
            mujoco.mj_mulM(self.m, self.d, self._tau, self._acc)
            _sk.ctrl_feedforward(self.q, self._tau, self.vadr, self.kv, self.qd, self.kp, self._ctrl, self.act)
        else:
            self._ctrl[self.act] = self.q


class ArmRig:
    """The arm of a built ``robotic_palpation`` Simulation with its F/T sensor models.

    Args:
        sim: a :class:`palpsim.sim.Simulation` of a scene with an arm rig
            (``robotic_palpation``, ``kidney_palpation``: ``sim.scene.arm_rig``).
        kin: kinematics with the TCP at the indenter centre (``arm_kinematics()``).
        ft_sensors: scene sensor name -> :class:`FTSensor` (may be empty).
        feedforward: the servo feedforward (see :class:`palpsim.control.base.RunnerConfig`).
    """

    def __init__(self, sim, kin: ArmKinematics, ft_sensors: Mapping[str, FTSensor] | None = None,
                 feedforward: bool = True) -> None:
        self.sim, self.kin = sim, kin
        m = sim.model
        self.rig_spec = rig = sim.scene.arm_rig  # ConfigError for a scene without the arm
        self.joints, self.actuators = rig.joints, rig.actuators
        self.home_key = m.key(rig.home_key).id
        self.phantom_top = np.array(rig.phantom_top, float)
        self.feedforward = feedforward
        self.ft = dict(ft_sensors or {})
        mounts = sim.scene.ft_sensors
        for name in self.ft:
            if name not in mounts:
                raise ConfigError("ft_sensors", name, f"a sensor of the scene: {sorted(mounts)}")
        # sensordata slices of each F/T site (a name lookup per step costs more than the read)
        self._ft_adr = {n: (int(m.sensor(mounts[n].force_sensor).adr[0]), int(m.sensor(mounts[n].torque_sensor).adr[0]))
                        for n in self.ft}
        self._site = sim.probe_site_id
        self.servo: ArmServo | None = None
        self.site_is_tcp = False
        self._bound = None  # see _views

    def home(self) -> ArmServo:
        """Reset MjData to the home keyframe and make a fresh servo."""
        m, d = self.sim.model, self.sim.data
        mujoco.mj_resetDataKeyframe(m, d, self.home_key)
        mujoco.mj_forward(m, d)
        self.servo = ArmServo(m, d, self.kin, self.joints, self.actuators, self.feedforward)
        return self.servo

    def check_tcp(self) -> bool:
        """Whether MuJoCo's probe site is the TCP (equals Pinocchio FK of the measured
        joints to 1e-9); :meth:`tcp` reads the site when it is (cheaper than an FK)."""
        d = self.sim.data
        p_fk, r_fk = self.kin.fk(self.servo.measured())
        self.site_is_tcp = bool(np.abs(d.site_xpos[self._site] - p_fk).max() < 1e-9
                                and np.abs(d.site_xmat[self._site].reshape(3, 3) - r_fk).max() < 1e-9)
        return self.site_is_tcp

    def site_point(self, site_xy: tuple[float, float]) -> np.ndarray:
        """(3,) the point of the undeformed phantom surface above ``site_xy`` (phantom frame) [m]."""
        return self.phantom_top + np.array([site_xy[0], site_xy[1], 0.0])

    def _views(self):
        """Views of the MjData rows read each step (MjData keeps its buffers for its lifetime):
        (data, probe site position (3,), its rotation (3, 3), sensordata)."""
        d = self.sim.data
        v = self._bound
        if v is None or v[0] is not d:
            v = self._bound = (d, d.site_xpos[self._site], d.site_xmat[self._site].reshape(3, 3), d.sensordata)
        return v

    def tcp(self) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of the TCP now (arm base frame = world)."""
        if self.site_is_tcp:
            _, xpos, xmat, _ = self._views()
            return xpos.copy(), xmat.copy()
        return self.kin.fk(self.servo.measured())

    def sample_ft(self) -> dict[str, list[FTSample]]:
        """Feed every F/T model the current wrench; the new samples per sensor."""
        d, _, _, sd = self._views()
        t = float(d.time)  # = Simulation.time
        out = {}
        ft_adr = self._ft_adr
        for n, s in self.ft.items():
            fa, ta = ft_adr[n]
            if ta == fa + 3:  # force and torque adjacent: one compiled read, sign and finite check
                w = np.empty(6)
                # a sensor whose class or instance has its own sample() takes that below
                if _ati_wrench(sd, fa, w) and type(s).sample is _FT_SAMPLE and "sample" not in s.__dict__:
                    out[n] = s._sample_checked(t, w)
                    continue
                w = mujoco_to_ati_wrench(sd[fa:fa + 6])  # or the ConfigError of a non-finite wrench
            else:
                F, T = mujoco_to_ati(sd[fa:fa + 3], sd[ta:ta + 3])
                w = np.concatenate([F, T])
            out[n] = s.sample(t, w)
        return out
