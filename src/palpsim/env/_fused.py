"""The fused control loop: the runner's 1 ms step in two compiled calls (issue 19).

Per controller step :func:`palpsim.env.runner.control` runs ``ArmCore.move``,
``ArmCore.advance`` and ``_Recorder.sense``: about forty small Python calls around the
compiled kernels (servo IK, phantom step, F/T model), ~0.1 ms per step, a third of a
combined d9 trial. :class:`FusedArm` runs the same step as

1. :meth:`ArmCore.next_setpoint` (Python: the rate limit and the force prediction);
2. :func:`palpsim.env._arm_step.pre` (servo, probe pose, phantom step, wrench);
3. ``mujoco.mj_step`` and ``mujoco.mj_kinematics`` (the bindings: a MuJoCo fatal error
   stays a ``mujoco.FatalError``);
4. :func:`palpsim.env._arm_step.post` (state check, F/T sample, sense record),

with the same kernels on the same arrays in the same order, so a trial's results are
bit-identical (``tests/test_fused_loop.py``). What the Python objects would have updated
per step and nobody reads inside the loop (the phantom's ``last`` result, time and
counters, the sensor's grid state and raw history, the recorder's lists) is kept in
arrays and written back by :meth:`FusedArm.sync`: before any step that takes the Python
path, every 4096 steps, and when the loop ends. The sensor's noise is drawn in blocks of
the same stream; :meth:`FusedArm.sync` puts the generator back where the samples taken
leave it (``standard_normal`` draws one number per call, with no cache, so a block of n is
the n single draws).

:func:`fused_for` says whether a run can take it (the default configuration: one
tool-side F/T sensor with the standard model, the compiled IK and phantom paths, the arm
base frame, no ``on_step`` observer or ``force_source``; ``PALPSIM_FUSED_LOOP=0`` or
:data:`ENABLED` = False turns it off) and, if not, why.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from .._coupling import state_ok
from ..control.base import normal_force
from ..sensors.ft import FTSensor, _new_sample
from ..tissue.types import ContactResult
from . import _arm_step as K

__all__ = ["ENABLED", "FusedArm", "fused_for", "why_not_fused"]

ENABLED = os.environ.get("PALPSIM_FUSED_LOOP", "1") != "0"
"""Whether :func:`palpsim.env.runner.control` may take the fused loop (default True; the
environment variable ``PALPSIM_FUSED_LOOP=0`` sets False at import)."""

_BLOCK = 4096  # steps between write-backs (recorder rows, noise draws: 6 per sample)
_NO_DRAWS = np.zeros(0)
_FT_SAMPLE, _FT_CHECKED, _FT_EMIT = FTSensor.sample, FTSensor._sample_checked, FTSensor._emit


def why_not_fused(core, rec, controller_rng, force_source) -> str:
    """Why the run cannot take the fused loop ("" if it can). ``rec``: the runner's
    ``_Recorder``, or None for a caller that records nothing (the Gymnasium core)."""
    if not ENABLED:
        return "disabled (palpsim.env._fused.ENABLED / PALPSIM_FUSED_LOOP=0)"
    if K.LOAD_ERROR:
        return K.LOAD_ERROR
    sim, ph = core.sim, core.sim.phantom
    if ph is None or not getattr(ph, "_fast_path", False):
        return "the phantom has no compiled step (geometry, engine or probe)"
    if ph._lowest_z_parts() is None:
        return "the probe's lowest point is not compiled"
    if core.on_step is not None or force_source is not None:
        return "an on_step observer or a force_source"
    if core.on_samples != (None if rec is None else rec._samples):
        return "an on_samples callback other than the recorder's"
    if not (core._identity_frame() and core.rig.site_is_tcp):
        return "a site frame, or a TCP that is not MuJoCo's probe site"
    if len(core.ft) != 1:
        return "more than one F/T sensor"
    (name, s), = core.ft.items()
    cls = type(s)
    if not (isinstance(s, FTSensor) and cls.sample is _FT_SAMPLE and cls._sample_checked is _FT_CHECKED
            and cls._emit is _FT_EMIT and not {"sample", "_sample_checked", "_emit"} & set(vars(s))):
        return "an F/T model other than FTSensor's"
    fa, ta = core.rig._ft_adr[name]
    if ta != fa + 3 or not s._tool_identity or s._next_k is None:
        return "an F/T sensor in a tool frame, with split sensordata or not yet sampled"
    if s.rng is controller_rng:
        return "the F/T noise and the controller share a generator"
    servo = core.servo.servo
    kin = servo.kin
    if kin.ik_engine != "numba" or core.servo._rotation(core.R).tobytes() != kin._rot_checked:
        return "the IK is not the compiled one, or the orientation is not checked yet"
    if sim._views is None:
        return "the Simulation has not stepped yet"
    return ""


def fused_for(core, rec, controller_rng, force_source, block: int = 4096) -> FusedArm | None:
    """A :class:`FusedArm` for the run, or None where :func:`why_not_fused` gives a reason."""
    return None if why_not_fused(core, rec, controller_rng, force_source) else FusedArm(core, rec, block)


class FusedArm:
    """The fused 1 ms step of one run (see the module docstring); the runner calls
    :meth:`move` and :meth:`advance_sense` in place of ``ArmCore.move``, ``ArmCore.advance``
    and ``_Recorder.sense``, and :meth:`sync` when it leaves the loop.

    Args:
        core: the run's :class:`palpsim.env.arm.ArmCore` (:func:`why_not_fused` says "").
        rec: the runner's ``_Recorder`` (its logs get the steps' rows), or None (nothing recorded).
        block: steps between write-backs [-] (the rows and noise draws kept; >= 1).
    """

    def __init__(self, core, rec, block: int = 4096) -> None:
        self.block = max(1, int(block))
        self.core, self.rec, self.sim = core, rec, core.sim
        self.ph = core.sim.phantom
        (self.name, self.s), = core.ft.items()
        sv = core.servo.servo
        kin = sv.kin
        self._servo = sv
        self._rot_cmd = core.servo._rotation(core.R)
        from ..scenes.arm_rig import _SERVO_IK_ITERS
        from ..robots.arm import IK_POS_TOL, IK_ROT_TOL

        m, d = self.sim.model, self.sim.data
        self._m, self._d = m, d
        self._servo_args = (sv.dt, kin.velocity_limit, sv.vadr)
        self._servo_tail = (sv._acc, bool(sv.ff), m._address, d._address, sv._tau, sv.kv, sv.kp, sv._ctrl, sv.act)
        self._ik = (IK_POS_TOL, IK_ROT_TOL, _SERVO_IK_ITERS)
        self._chain = kin._chain
        (xmat, xpos, xipos, sxmat, sxpos, xfrc, qpos, qvel, warn, phb, prb, prs, _, _, opt) = self.sim._hot
        self._p, self._R = np.empty(3), np.empty((3, 3))
        self._mj = (xmat, xpos, xipos, sxmat, sxpos, xfrc, phb, prb, prs, self._p, self._R)
        self._post_mj = (qpos, qvel, warn, d.sensordata, core.rig._ft_adr[self.name][0])
        self._sxpos, self._sxmat, self._prs = sxpos, sxmat, prs
        self._opt = opt
        s = self.s
        lim, res = s._lim_res
        self._ft_consts = (float(s.rate_hz), float(s.time_tol_s), lim, res, s.noise_sigma, s.bias)
        self._lz = self.ph._lowest_z_parts()
        self.sf = np.zeros(K.NF)
        self.si = np.zeros(K.NI, dtype=np.int64)
        self._held, self._w = np.zeros(6), np.empty(6)
        self._phantom_args = None  # fetched when the phantom's compiled step is ready
        self._python_step = False  # the step being made takes the Python path from the phantom on
        self._load()

    # ------------------------------------------------------------------ state in and out
    def _load(self) -> None:
        """Take the objects' state into the arrays (at the start and after a Python-path step)."""
        s, sf, si = self.s, self.sf, self.si
        sf[K.F_PH_TIME] = self.ph.time
        sf[K.F_T_LAST] = s._t_last
        sf[K.F_FN] = normal_force(s.latest)
        si[:] = 0
        si[K.I_NEXT_K] = s._next_k
        si[K.I_HAS_HELD] = s._held is not None
        if s._held is not None:
            self._held[:] = s._held
        si[K.I_RING_N] = s._ring_n
        si[K.I_NSAT] = s.n_saturated
        self._tare = s.tare_offset
        self._new_buffers()
        self._z_state, self._zbuf = None, _NO_DRAWS  # drawn when a sample needs them (_draw_block)
        self._phantom_args = None

    def _draw_block(self) -> None:
        """The next block of the sensor's noise draws (after :meth:`sync`: none held)."""
        rng = self.s.rng
        self._z_state = rng.bit_generator.state
        self._zbuf = rng.standard_normal(6 * min(self.block, _BLOCK))

    def _new_buffers(self) -> None:
        n = min(self.block, _BLOCK)
        self._ft_t, self._ft_k = np.empty(n), np.empty(n, dtype=np.int64)
        self._ft_y, self._ft_raw, self._ft_sat = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6), dtype=np.bool_)
        self._pose_t, self._pose_tcp, self._pose_sp = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        self._gt_f, self._gt_d = np.empty((n, 3)), np.empty(n)

    def sync(self) -> None:
        """Write the kept state back to the phantom, the Simulation, the F/T sensor and the
        recorder, as the Python path would have left them, and put the noise generator back
        where the samples taken leave it."""
        ph, s, si, sf, rec = self.ph, self.s, self.si, self.sf, self.rec
        steps = int(si[K.I_STEPS])
        if steps:
            ph.footprint_releases += int(si[K.I_NMISS])
            ph.rim_contact_steps += int(si[K.I_RIM])
            ph._uw, ph._u0w, ph._widx = self._uw.copy(), self._u0w.copy(), ph._work_idx
            ph._tangential_rounds = int(si[K.I_ROUNDS])
            ph.time = float(sf[K.F_PH_TIME])
            ph._version += steps
            ph._pose = (self._p.copy(), self._R.copy())
            wr = sf[K.F_WRENCH:K.F_WRENCH + 12].copy()
            ph.last = ContactResult(wr[0:3], wr[3:6], wr[6:9], wr[9:12], float(sf[K.F_DEPTH]), int(si[K.I_NACT]),
                                    int(si[K.I_IT]), float(sf[K.F_RES]))
            self.sim.last = ph.last
        nft, npose = int(si[K.I_NFT]), int(si[K.I_NPOSE])
        if nft:
            s._raw_hist.extend([self._ft_raw[r] for r in range(nft)])
        if nft and rec is not None:
            lg = rec.ft[self.name]
            y = self._ft_y
            lg["time"].extend(self._ft_t[:nft].tolist())
            lg["force"].extend([y[r, :3] for r in range(nft)])
            lg["torque"].extend([y[r, 3:] for r in range(nft)])
        if si[K.I_HAS_HELD]:  # post ran (or the sensor had sampled before): its grid state
            s._next_k = int(si[K.I_NEXT_K])
            s._t_last = float(sf[K.F_T_LAST])
            s._held = self._held.copy()
            s._ring_n = int(si[K.I_RING_N])
            s.n_saturated = int(si[K.I_NSAT])
        if npose and rec is not None:
            t = self._pose_t[:npose].tolist()
            rec.pose_t.extend(t)
            rec.pose_tcp.extend([self._pose_tcp[r] for r in range(npose)])
            rec.pose_sp.extend([self._pose_sp[r] for r in range(npose)])
            rec.gt_t.extend(t)
            rec.gt_f.extend([self._gt_f[r] for r in range(npose)])
            rec.gt_d.extend(self._gt_d[:npose].tolist())
        # the generator as after the draws the samples used (6 per sample) and no more
        if self._z_state is not None:
            used = int(si[K.I_ZPOS])
            s.rng.bit_generator.state = self._z_state
            if used:
                s.rng.standard_normal(used)
        self._load()

    def _fetch_phantom(self) -> None:
        ph = self.ph
        if not ph._fast_ready(self.sim.dt):
            self._phantom_args = None
            return
        args, (kind, radius, half, parts) = ph._fast_args()
        self._phantom_args = (kind, radius, half, parts) + args + (self._lz,)
        nw = len(ph._work_idx)
        self._uw, self._u0w = np.empty((nw, 3)), np.empty(3 * nw)

    # ------------------------------------------------------------------ the step
    def move(self, target: np.ndarray, fn: float, ind: float) -> str:
        """``ArmCore.move``: the stop reason, "" when commanded."""
        core = self.core
        new_sp = core.next_setpoint(target, fn, ind)
        if new_sp is None:
            return "force_limit"
        if self._phantom_args is None:
            self._fetch_phantom()
        if self._phantom_args is None:  # the phantom rebuilds its working set: the Python path
            return self._python_move(new_sp)
        sv = self._servo
        q, qd = np.empty(len(sv.q)), np.empty(len(sv.q))
        pos = np.empty(3)
        for i in range(3):
            pos[i] = new_sp[i] + 0.0  # _FramedServo._position in the default frame
        st = K.pre(*self._chain, self._rot_cmd, pos, sv.q, sv.qd, *self._ik, *self._servo_args, q, qd,
                   *self._servo_tail, *self._mj, *self._phantom_args, self._uw, self._u0w, self.sf, self.si)
        if st == K.PRE_NOTHING:
            return self._python_move(new_sp)
        sv.q, sv.qd = q, qd
        core.setpoint = new_sp
        self._sp = new_sp
        self._python_step = st != K.PRE_DONE
        return ""

    def _python_move(self, new_sp) -> str:
        self.sync()
        ok, why = self.core.command(new_sp)
        self._python_step = True
        return "" if ok else why

    def advance_sense(self) -> tuple[np.ndarray, float]:
        """``ArmCore.advance`` then ``_Recorder.sense``: (TCP (3,) [m], normal force [N])."""
        if self._python_step:
            self.sync()
            self.core.advance()
            return self._python_sensed()
        d = self._d
        mujoco.mj_step(self._m, d)
        mujoco.mj_kinematics(self._m, d)
        p, rot = np.empty(3), np.empty((3, 3))
        while True:
            st = K.post(*self._post_mj, d.time, *self._ft_consts, self._tare, self.s._ring, self.s._ring_sum,
                        self.s.filter_span or 0, self._held, self._w, self._zbuf, self._ft_t, self._ft_k,
                        self._ft_y, self._ft_raw, self._ft_sat, self._sxpos, self._sxmat, self._prs, self._sp, p, rot,
                        self._pose_t, self._pose_tcp, self._pose_sp, self._gt_f, self._gt_d, self.sf, self.si)
            if st != K.POST_ZBUF:
                break
            self.sync()  # a full block (or none drawn yet): write back, draw the next
            self._draw_block()
        core, si = self.core, self.si
        if st == K.POST_DONE or st == K.POST_SENSE:
            if si[K.I_NEW]:
                r = int(si[K.I_NFT]) - 1
                y = self._ft_y[r]
                self.s.latest = _new_sample(float(self._ft_t[r]), int(self._ft_k[r]), y[:3], y[3:], self._ft_sat[r])
            if st == K.POST_DONE:
                core.tcp_rotation = rot
                return p, float(self.sf[K.F_FN])
            self.sync()
            return self._python_sensed()
        self.sync()
        if st == K.POST_STATE:
            self.sim._raise_state(int(state_ok(*self._post_mj[:3])))
        samples = core.rig.sample_ft()  # POST_FT: the Python path (its error, or the sample)
        if core.on_samples is not None:
            core.on_samples(samples)
        return self._python_sensed()

    def _python_sensed(self) -> tuple[np.ndarray, float]:
        """``_Recorder.sense`` (without a recorder: the TCP and the normal force) after a step
        (part) on the Python path, then the objects' new state into the arrays (the phantom
        may have rebuilt its working set)."""
        core = self.core
        out = self.rec.sense() if self.rec is not None else (core.tcp(), core.normal_force())
        self._load()
        return out
