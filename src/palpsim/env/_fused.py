"""The fused control loop: the arm's 1 ms step in three compiled calls (issue 19).

Per physics step the runner's control phase (:func:`palpsim.env.runner.control`) and the
Gymnasium core (:class:`palpsim.env.core.PalpationCore`) run ``ArmCore.move``,
``ArmCore.advance`` (and the runner ``_Recorder.sense``): about forty small Python calls
around the compiled kernels (servo IK, phantom step, F/T model), ~0.1 ms per step, a third
of a combined d9 trial. :class:`FusedArm` runs the same step as

1. :meth:`ArmCore.next_setpoint` (Python: the rate limit and the force prediction);
2. :func:`palpsim.env._arm_step.pre` (servo, probe pose, phantom step, wrench);
3. ``mujoco.mj_step`` and ``mujoco.mj_kinematics`` (the bindings: a MuJoCo fatal error
   stays a ``mujoco.FatalError``), then the ``on_step`` observer if there is one;
4. :func:`palpsim.env._arm_step.post_check` (state check, the F/T read, the samples due),
   the noise of those samples drawn from the sensor's generator (where ``FTSensor._emit``
   draws it), :func:`palpsim.env._arm_step.post_sample` (the samples, the sense record),

with the same kernels on the same arrays in the same order, so a trial's results are
bit-identical (``tests/test_fused_loop.py``).

The step's results are kept in arrays. :meth:`FusedArm.sync_objects` writes back what user
code could read: the phantom's ``last`` result, time, counters and displacement,
``Simulation.last``, and the F/T model's grid state and raw history. It runs before every
controller tick, ``force_source`` call and ``on_step`` call (user code), and
:meth:`FusedArm.reload` takes the objects' state back afterwards (a tick may tare the
sensor). The recorder's rows are written back by :meth:`FusedArm.sync`, every 4096 steps,
before a step goes back to the Python path and when the phase ends, also on an error.

:func:`why_not_fused` says whether a run can take it: the default configuration (one
tool-side F/T sensor with the standard model, the compiled IK and phantom paths, the arm
base frame) and ``ENABLED`` (``PALPSIM_FUSED_LOOP=0`` turns it off).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from .._coupling import state_ok
from ..control.base import normal_force
from ..errors import ConfigError
from ..sensors.ft import FTSensor, _new_sample
from ..tissue.types import ContactResult
from . import _arm_step as K

__all__ = ["ENABLED", "FusedArm", "fused_for", "why_not_fused"]



def _enabled_from_env() -> bool:
    v = os.environ.get("PALPSIM_FUSED_LOOP", "1").strip()
    if v not in ("0", "1"):
        raise ConfigError("PALPSIM_FUSED_LOOP", v, "0 (the Python step path) or 1 (the fused loop, default)")
    return v == "1"


ENABLED = _enabled_from_env()
"""Whether the runner and the Gymnasium core may take the fused loop (default True; the
environment variable ``PALPSIM_FUSED_LOOP=0`` sets False at import, any value but 0 or 1 is a
ConfigError)."""

_BLOCK = 4096  # steps of recorder rows kept before they are written back
_FT_SAMPLE, _FT_CHECKED, _FT_EMIT = FTSensor.sample, FTSensor._sample_checked, FTSensor._emit


def why_not_fused(core, rec) -> str:
    """Why the run cannot take the fused loop ("" if it can). ``core``: the run's
    :class:`palpsim.env.arm.ArmCore` after its first physics step; ``rec``: the runner's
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
    servo = core.servo.servo
    kin = servo.kin
    if kin.ik_engine != "numba" or core.servo._rotation(core.R).tobytes() != kin._rot_checked:
        return "the IK is not the compiled one, or the orientation is not checked yet"
    if sim._views is None:
        return "the Simulation has not stepped yet"
    return ""


def fused_for(core, rec, block: int = _BLOCK) -> FusedArm | None:
    """A :class:`FusedArm` for the run, or None where :func:`why_not_fused` gives a reason."""
    return None if why_not_fused(core, rec) else FusedArm(core, rec, block)


class FusedArm:
    """The fused 1 ms step of one run (see the module docstring): :meth:`move` and
    :meth:`advance_sense` in place of ``ArmCore.move``, ``ArmCore.advance`` and
    ``_Recorder.sense``.

    Args:
        core: the run's :class:`palpsim.env.arm.ArmCore` (:func:`why_not_fused` says "").
        rec: the runner's ``_Recorder`` (its logs get the steps' rows), or None (nothing recorded).
        block: steps of recorder rows kept between write-backs [-] (>= 1).
    """

    def __init__(self, core, rec, block: int = _BLOCK) -> None:
        from ..robots.arm import IK_POS_TOL, IK_ROT_TOL
        from ..scenes.arm_rig import _SERVO_IK_ITERS

        self.block = max(1, min(int(block), _BLOCK))
        self.core, self.rec, self.sim = core, rec, core.sim
        self.ph = core.sim.phantom
        (self.name, self.s), = core.ft.items()
        sv = core.servo.servo
        kin = sv.kin
        self._servo = sv
        self._rot_cmd = core.servo._rotation(core.R)
        m, d = self.sim.model, self.sim.data
        self._m, self._d = m, d
        self._chain = kin._chain
        self._ik = (IK_POS_TOL, IK_ROT_TOL, _SERVO_IK_ITERS)
        self._servo_args = (sv.dt, kin.velocity_limit, sv.vadr)
        self._servo_tail = (sv._acc, bool(sv.ff), m._address, d._address, sv._tau, sv.kv, sv.kp, sv._ctrl, sv.act)
        (xmat, xpos, xipos, sxmat, sxpos, xfrc, qpos, qvel, warn, phb, prb, prs, _, _, _) = self.sim._hot
        self._mj = (xmat, xpos, xipos, sxmat, sxpos, xfrc, phb, prb, prs)
        self._check = (qpos, qvel, warn, d.sensordata, core.rig._ft_adr[self.name][0])
        self._site = (sxpos, sxmat, prs)
        s = self.s
        lim, res = s._lim_res
        self._rate_tol = (float(s.rate_hz), float(s.time_tol_s))
        self._ft_consts = (lim, res, s.noise_sigma, s.bias)
        self._lz = self.ph._lowest_z_parts()
        self.sf = np.zeros(K.NF)
        self.si = np.zeros(K.NI, dtype=np.int64)
        self._held, self._w, self._z = np.zeros(6), np.empty(6), np.empty(6)
        self._phantom_args = None  # fetched when the phantom's compiled step is ready
        self._python_step = False  # the step being made takes the Python path from the phantom on
        self._pending = 0  # phantom steps not yet written back to the objects
        self._last = None  # (p, R, uw, u0w, wrench) of the last one
        self._ft_pending = False
        self._raw_synced = 0  # rows of the raw buffer already in the sensor's history
        self._new_rows()
        self.reload()

    # ------------------------------------------------------------------ state in and out
    def reload(self, refetch: bool = False) -> None:
        """Take the objects' state into the arrays: at the start, after user code (a tick
        may tare the sensor) and, with ``refetch``, after a step on the Python path (the
        phantom may have rebuilt its working set)."""
        s, sf, si = self.s, self.sf, self.si
        sf[K.F_PH_TIME] = self.ph.time
        sf[K.F_T_LAST] = s._t_last
        sf[K.F_FN] = normal_force(s.latest)
        si[K.I_NEXT_K] = s._next_k
        si[K.I_HAS_HELD] = s._held is not None
        if s._held is not None:
            self._held[:] = s._held
        si[K.I_RING_N] = s._ring_n
        si[K.I_NSAT] = s.n_saturated
        self._tare = s.tare_offset
        if refetch:
            self._phantom_args = None

    def _new_rows(self) -> None:
        n = self.block
        self._ft_t, self._ft_k = np.empty(n), np.empty(n, dtype=np.int64)
        self._ft_y, self._ft_raw, self._ft_sat = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6), dtype=np.bool_)
        self._pose_t, self._pose_tcp, self._pose_sp = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        self._gt_f, self._gt_d = np.empty((n, 3)), np.empty(n)
        self.si[K.I_NFT] = self.si[K.I_NPOSE] = 0
        self._raw_synced = 0

    def sync_objects(self) -> None:
        """Write the phantom's, the Simulation's and the F/T model's state back, as the
        Python path would have left them (what user code may read)."""
        si, sf = self.si, self.sf
        if self._pending:
            ph = self.ph
            p, R, uw, u0w, wr = self._last
            ph._uw, ph._u0w, ph._widx = uw, u0w, ph._work_idx
            ph._tangential_rounds = int(si[K.I_ROUNDS])
            ph.time = float(sf[K.F_PH_TIME])
            ph._version += self._pending
            ph._pose = (p, R)
            if si[K.I_NMISS]:
                ph.footprint_releases += int(si[K.I_NMISS])
                si[K.I_NMISS] = 0
            if si[K.I_RIM]:
                ph.rim_contact_steps += int(si[K.I_RIM])
                si[K.I_RIM] = 0
            ph.last = self.sim.last = ContactResult(wr[0:3], wr[3:6], wr[6:9], wr[9:12], float(sf[K.F_DEPTH]),
                                                    int(si[K.I_NACT]), int(si[K.I_IT]), float(sf[K.F_RES]))
            self._pending = 0
        if self._ft_pending:
            s = self.s
            nft = int(si[K.I_NFT])
            if nft > self._raw_synced:
                raw = self._ft_raw
                s._raw_hist.extend([raw[r] for r in range(self._raw_synced, nft)])
                self._raw_synced = nft
            s._next_k = int(si[K.I_NEXT_K])
            s._t_last = float(sf[K.F_T_LAST])
            s._held = self._held.copy()
            s._ring_n = int(si[K.I_RING_N])
            s.n_saturated = int(si[K.I_NSAT])
            self._ft_pending = False

    def sync(self) -> None:
        """:meth:`sync_objects`, then the recorder's rows (F/T samples, poses, setpoints,
        ground truth) into its lists."""
        self.sync_objects()
        si, rec = self.si, self.rec
        nft, npose = int(si[K.I_NFT]), int(si[K.I_NPOSE])
        if rec is not None and nft:
            lg = rec.ft[self.name]
            y = self._ft_y
            lg["time"].extend(self._ft_t[:nft].tolist())
            lg["force"].extend([y[r, :3] for r in range(nft)])
            lg["torque"].extend([y[r, 3:] for r in range(nft)])
        if rec is not None and npose:
            t = self._pose_t[:npose].tolist()
            rec.pose_t.extend(t)
            rec.pose_tcp.extend([self._pose_tcp[r] for r in range(npose)])
            rec.pose_sp.extend([self._pose_sp[r] for r in range(npose)])
            rec.gt_t.extend(t)
            rec.gt_f.extend([self._gt_f[r] for r in range(npose)])
            rec.gt_d.extend(self._gt_d[:npose].tolist())
        if nft or npose:
            self._new_rows()  # fresh arrays: the lists hold views of the old ones

    def _fetch_phantom(self) -> None:
        ph = self.ph
        if not ph._fast_ready(self.sim.dt):
            self._phantom_args = None
            return
        args, (kind, radius, half, parts) = ph._fast_args()
        self._phantom_args = (kind, radius, half, parts) + args + (self._lz,)
        self._nw = len(ph._work_idx)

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
        nq, nw = len(sv.q), self._nw
        q, qd, pos = np.empty(nq), np.empty(nq), np.empty(3)
        for i in range(3):
            pos[i] = new_sp[i] + 0.0  # _FramedServo._position in the default frame
        p, R, uw, u0w, wr = np.empty(3), np.empty((3, 3)), np.empty((nw, 3)), np.empty(3 * nw), np.empty(12)
        st = K.pre(*self._chain, self._rot_cmd, pos, sv.q, sv.qd, *self._ik, *self._servo_args, q, qd,
                   *self._servo_tail, *self._mj, p, R, *self._phantom_args, uw, u0w, wr, self.sf, self.si)
        if st == K.PRE_NOTHING:
            return self._python_move(new_sp)
        sv.q, sv.qd = q, qd
        core.setpoint = self._sp = new_sp
        if st == K.PRE_DONE:
            self._pending += 1
            self._last = (p, R, uw, u0w, wr)
            self._python_step = False
        else:
            self._python_step = True
        return ""

    def _python_move(self, new_sp) -> str:
        self.sync()
        ok, why = self.core.command(new_sp)
        self._python_step = True
        return "" if ok else why

    def advance_sense(self) -> tuple[np.ndarray, float]:
        """``ArmCore.advance`` then ``_Recorder.sense``: (TCP (3,) [m], normal force [N])."""
        core = self.core
        if self._python_step:
            self.sync()
            core.advance()
            return self._python_sensed()
        d = self._d
        mujoco.mj_step(self._m, d)
        mujoco.mj_kinematics(self._m, d)
        if core.on_step is not None:
            self.sync_objects()
            core.on_step(self.sim)
            self.reload()
        t = d.time
        si = self.si
        n = K.post_check(*self._check, self._w, t, *self._rate_tol, self.sf, si)
        if n < 0:
            self.sync()
            if n == K.CHECK_STATE:
                self.sim._raise_state(int(state_ok(*self._check[:3])))
            samples = core.rig.sample_ft()  # the Python path: its error, or the samples
            if core.on_samples is not None:
                core.on_samples(samples)
            return self._python_sensed()
        if si[K.I_NFT] + n > self.block or si[K.I_NPOSE] >= self.block:
            self.sync()  # a full block of rows
        s = self.s
        z = self._z if n == 1 else np.empty(6 * n)
        if n:
            s.rng.standard_normal(out=z)  # FTSensor._emit's draws: one per axis and sample, in order
        p, rot = np.empty(3), np.empty((3, 3))
        st = K.post_sample(self._w, t, z, n, *self._rate_tol, *self._ft_consts, self._tare, s._ring, s._ring_sum,
                           s.filter_span or 0, self._held, self._ft_t, self._ft_k, self._ft_y, self._ft_raw,
                           self._ft_sat, *self._site, self._sp, p, rot, self._pose_t, self._pose_tcp, self._pose_sp,
                           self._last[4], self._gt_f, self._gt_d, self.sf, si)
        self._ft_pending = True
        if n:
            r = int(si[K.I_NFT]) - 1
            y = self._ft_y[r]
            s.latest = _new_sample(float(self._ft_t[r]), int(self._ft_k[r]), y[:3], y[3:], self._ft_sat[r])
        if st == K.POST_DONE:
            core.tcp_rotation = rot
            return p, float(self.sf[K.F_FN])
        self.sync()  # POST_SENSE
        return self._python_sensed()

    def _python_sensed(self) -> tuple[np.ndarray, float]:
        """``_Recorder.sense`` (without a recorder: the TCP and the normal force) after a step
        (part) on the Python path, then the objects' new state into the arrays."""
        core = self.core
        out = self.rec.sense() if self.rec is not None else (core.tcp(), core.normal_force())
        self.reload(refetch=True)
        return out
