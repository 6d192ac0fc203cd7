"""Compiled (numba) halves of the seed 001 arm's 1 ms step, for the fused control loop.

:func:`palpsim.env.runner.control` steps the arm through Python objects (``ArmCore.move``,
``ArmServo.command``, ``Simulation.step``, ``Phantom.step``, ``ArmRig.sample_ft``,
``FTSensor.sample``, ``_Recorder.sense``), each a thin wrapper of a compiled kernel. In the
default configuration (:class:`palpsim.env._fused.FusedArm` says which) it calls these two
functions instead, around MuJoCo's own ``mj_step`` / ``mj_kinematics`` (called through the
Python bindings, so a MuJoCo fatal error stays a ``mujoco.FatalError``):

- :func:`pre`: the servo (``ik_rates``, ``mj_mulM``, ``ctrl_feedforward``), the probe pose
  (``probe_pose``), the phantom step (``step_reference``) and its wrench on MuJoCo
  (``apply_wrench``);
- :func:`post_check`: the state check (``state_ok``) and the F/T read (``ati_wrench``) with
  the number of samples due; the caller then draws their noise from the sensor's generator,
  where ``FTSensor._emit`` draws it;
- :func:`post_sample`: the samples (the grid of ``FTSensor._sample_checked``, ``emit``) and
  the sense record of ``_Recorder.sense``.

They call the same kernels on the same arrays in the same order as the Python path (and
the noise is drawn at the same point of the step), so results are bit-identical
(``tests/test_fused_loop.py`` compares whole trials). Each
returns how far it got; the caller finishes the step on the Python path from there
(anything not covered: an IK that needs ``ArmKinematics.ik``, a working set to rebuild, a
non-finite wrench, a TCP with a zero coordinate).
"""

from __future__ import annotations

import glob
import os

import llvmlite.binding as _llvm
import mujoco
import numpy as np
from numba import njit, types

from .. import _coupling
from .._coupling import apply_wrench, probe_pose, state_ok
from .._numba_cache import depend_on
from ..robots import _ik_kernel
from ..scenes import _servo_kernel
from ..scenes._servo_kernel import ctrl_feedforward, ik_rates
from ..sensors import _ft_kernel
from ..sensors._ft_kernel import ati_wrench, emit
from ..tissue import _kernel
from ..tissue._kernel import lowest_z, step_reference

# the cache of pre / post holds the machine code of these modules' kernels: recompile on their edits
depend_on(__file__, *(m.__file__ for m in (_coupling, _ik_kernel, _servo_kernel, _ft_kernel, _kernel)))

__all__ = ["pre", "post_check", "post_sample", "LOAD_ERROR", "PRE_NOTHING", "PRE_SERVO", "PRE_DONE", "CHECK_STATE",
           "CHECK_FT", "POST_SENSE", "POST_DONE", "NF", "NI"]



def _load_mujoco() -> str:
    """Make MuJoCo's C library (the file the bindings load, beside the package) resolvable by
    symbol for compiled code; "" when done, else why not (the fused loop then stays off)."""
    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")), key=len)
    if not libs:
        return "no libmujoco.so* beside the mujoco package"
    try:
        _llvm.load_library_permanently(libs[-1])  # the versioned file (the others link to it)
    except RuntimeError as exc:  # pragma: no cover - a broken install
        return f"cannot load {libs[-1]}: {exc}"
    return ""


LOAD_ERROR = _load_mujoco()
"""Why MuJoCo's C entry points cannot be called from compiled code ("" when they can)."""

# mj_mulM (M @ vec, no error path: pure arithmetic on the factored mass matrix) called by
# symbol from the library the bindings load; numba caches the call by name
_mj_mulM = types.ExternalFunction("mj_mulM", types.void(types.voidptr, types.voidptr, types.voidptr, types.voidptr))

# pre's answers: how far it got
PRE_NOTHING = 0  # nothing changed: the servo needs ArmKinematics.ik, or a joint is too fast (Python says which)
PRE_SERVO = 1  # servo commanded (q_out, qd_out, ctrl); the phantom step runs on the Python path
PRE_DONE = 2  # servo, phantom and the wrench on MuJoCo done
# post_check's answers besides the number of samples due (nothing done: the Python path takes over)
CHECK_STATE = -1  # a non-finite MuJoCo state or a warning (Simulation raises)
CHECK_FT = -2  # the F/T read takes the Python path (a non-finite wrench, time going back)
# post_sample's answers
POST_SENSE = 2  # the samples done; the sense record takes the Python path (TCP with a zero or non-finite entry)
POST_DONE = 4

# slots of the float state ``sf`` and the int state ``si`` (kept across steps, synced by FusedArm)
F_PH_TIME, F_T_LAST, F_FN, F_RES, F_DEPTH = 0, 1, 2, 3, 4
NF = 5
(I_NEXT_K, I_HAS_HELD, I_RING_N, I_NSAT, I_NFT, I_NPOSE, I_NMISS, I_RIM, I_IT, I_ROUNDS, I_NACT,
 I_NEW) = range(12)
NI = 12


@njit(cache=True)
def pre(place_R, place_p, axis, tip_R, tip_p, lower, upper, rot_cmd, pos, q_prev, qd_prev, pos_tol, rot_tol,
        max_iter, dt, vmax, vadr, q_out, qd_out, acc, ff, m_addr, d_addr, tau, kv, kp, ctrl, act,
        xmat, xpos, xipos, sxmat, sxpos, xfrc, phb, prb, prs, p, R,
        kind, radius, half, parts, Xxy, work_margin, work_mask, widx, Xw, Cw, Czw, Rbw, rim, active, xi, f, touched,
        h, f_el, ge, ggam, e, gam, alpha, memY, memZ, mu, tol, max_pen, max_it, friction_passes, force_tol,
        lz_parts, uw, u0w_out, wr, sf, si):
    """``ArmServo.command`` (the compiled-IK fast path), then ``Simulation.step``'s part before
    ``mj_step``: probe pose, ``Phantom._step_fast``, the wrench on ``xfrc_applied``.

    The servo's new joint targets go to ``q_out``, ``qd_out`` (and ``acc``, ``ctrl``); the
    phantom's scalars to ``sf`` / ``si``, its displacement to ``uw``, ``u0w_out`` and its
    wrench (force, torque on the probe; base force, torque) to ``wr`` (12,): what
    ``Phantom._step_fast`` keeps and returns. ``lz_parts``: the capsule parts
    for the probe's lowest point, or an empty (0, 7) array for a bare sphere (p_z - r).
    Returns :data:`PRE_NOTHING`, :data:`PRE_SERVO` or :data:`PRE_DONE`."""
    bad = ik_rates(place_R, place_p, axis, tip_R, tip_p, lower, upper, rot_cmd, pos, q_prev, qd_prev,
                   pos_tol, rot_tol, max_iter, dt, vmax, vadr, q_out, qd_out, acc)
    if bad != -1:
        return PRE_NOTHING
    if ff:
        _mj_mulM(m_addr, d_addr, tau.ctypes.data, acc.ctypes.data)
        ctrl_feedforward(q_out, tau, vadr, kv, qd_out, kp, ctrl, act)
    else:
        for i in range(act.shape[0]):
            ctrl[act[i]] = q_out[i]
    probe_pose(xmat, xpos, sxmat, sxpos, phb, prs, p, R)
    status, it, res, rounds, rim_hit, n_active, F, T, base, u, u0w, nmiss = step_reference(
        kind, radius, half, parts, p, R, Xxy, work_margin, work_mask, widx, Xw, Cw, Czw, Rbw, rim, active, xi, f,
        touched, h, f_el, ge, ggam, e, gam, alpha, memY, memZ, mu, tol, max_pen, max_it, friction_passes, force_tol)
    if status != 0:
        # 3: the working set must be rebuilt; 1, 2: the Python path raises (the state is as before)
        return PRE_SERVO
    apply_wrench(xmat, xpos, xipos, sxpos, xfrc, phb, prb, prs, F, T, base[:3], base[3:])
    si[I_NMISS] += nmiss
    si[I_RIM] += 1 if rim_hit else 0
    si[I_IT] = it
    si[I_ROUNDS] = rounds
    si[I_NACT] = n_active
    sf[F_PH_TIME] += dt
    sf[F_RES] = res
    lz = p[2] - radius if lz_parts.shape[0] == 0 else lowest_z(lz_parts, p, R)
    sf[F_DEPTH] = max(0.0, -lz)
    for c in range(3):
        wr[c] = F[c]
        wr[3 + c] = T[c]
    for c in range(6):
        wr[6 + c] = base[c]
    for a in range(uw.shape[0]):
        for c in range(3):
            uw[a, c] = u[a, c]
    for r in range(u0w_out.shape[0]):
        u0w_out[r] = u0w[r]
    return PRE_DONE


@njit(cache=True)
def post_check(qpos, qvel, warn, sd, fa, w, t, rate, time_tol, sf, si):
    """After ``mj_step`` / ``mj_kinematics``: ``Simulation.step``'s state check, then the
    checks of ``ArmRig.sample_ft`` / ``FTSensor._sample_checked`` on the sensor's wrench (into
    ``w``) at time ``t`` [s]. Returns the number of samples due (>= 0; the caller draws their
    noise, 6 per sample, as ``FTSensor._emit`` does at this point of the step), or
    :data:`CHECK_STATE` / :data:`CHECK_FT` (nothing done: the Python path raises or samples)."""
    if state_ok(qpos, qvel, warn) != 0:
        return CHECK_STATE
    if not ati_wrench(sd, fa, w):
        return CHECK_FT
    if not t >= sf[F_T_LAST]:
        return CHECK_FT
    t_hi = t + time_tol
    k0 = si[I_NEXT_K]
    n = 0
    while (k0 + n) / rate <= t_hi:
        n += 1
    return n


@njit(cache=True)
def post_sample(w, t, z, n_new, rate, time_tol, lim, res, sigma, bias, tare, ring, ring_sum, span, held,
                ft_t, ft_k, ft_y, ft_raw, ft_sat, sxpos, sxmat, prs, sp, p_out, rot_out, pose_t, pose_tcp, pose_sp,
                wr, gt_f, gt_d, sf, si):
    """After :func:`post_check`: the ``n_new`` samples due (``FTSensor._sample_checked``,
    noise ``z`` (6 n_new,)) into the ``ft_*`` rows from ``si[I_NFT]`` (the caller made
    room), then ``_Recorder.sense``: the TCP into ``p_out`` / ``rot_out`` and the ``pose_*`` /
    ``gt_*`` rows at ``si[I_NPOSE]`` (ground truth: the wrench ``wr`` of :func:`pre`).
    Returns :data:`POST_DONE`, or :data:`POST_SENSE` (samples done, the sense record takes
    the Python path: a TCP with a zero or non-finite entry)."""
    t_lo = t - time_tol
    k0 = si[I_NEXT_K]
    for j in range(n_new):
        k = k0 + j
        tk = k / rate
        r = si[I_NFT]
        src = w if (tk >= t_lo or si[I_HAS_HELD] == 0) else held
        y = ft_y[r]
        si[I_NSAT] += emit(src, z[6 * j:6 * j + 6], lim, res, sigma, bias, tare, ring, ring_sum, si[I_RING_N], span,
                           ft_raw[r], y, ft_sat[r])
        if span:
            si[I_RING_N] += 1
        ft_t[r] = tk
        ft_k[r] = k
        si[I_NFT] = r + 1
        sf[F_FN] = -y[2]  # normal_force of the latest sample
    si[I_NEXT_K] = k0 + n_new
    si[I_NEW] = n_new
    for c in range(6):
        held[c] = w[c]
    si[I_HAS_HELD] = 1
    sf[F_T_LAST] = t
    # the sense record (ArmCore.tcp's default frame: the probe site as it is)
    a, b, c3 = sxpos[prs, 0], sxpos[prs, 1], sxpos[prs, 2]
    s = 0.0
    nz = True
    for k in range(9):
        v = sxmat[prs, k]
        s += v
        if v == 0.0:
            nz = False
    if not (a != 0.0 and b != 0.0 and c3 != 0.0 and np.isfinite(a + b + c3) and nz and np.isfinite(s)):
        return POST_SENSE
    n = si[I_NPOSE]
    p_out[0], p_out[1], p_out[2] = a, b, c3
    for i in range(3):
        for j in range(3):
            rot_out[i, j] = sxmat[prs, 3 * i + j]
    pose_t[n] = t
    for i in range(3):
        pose_tcp[n, i] = p_out[i]
        pose_sp[n, i] = sp[i]
        gt_f[n, i] = wr[i]
    gt_d[n] = sf[F_DEPTH]
    si[I_NPOSE] = n + 1
    return POST_DONE
