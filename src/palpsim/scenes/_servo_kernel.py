"""Compiled (numba) arithmetic of :class:`palpsim.scenes.arm_rig.ArmServo` per 1 ms step.

The numpy code it replaces (~15 calls on (6,) arrays, about 1 us each) computed, in this
order and with these operations, what these loops compute (bit-identical results,
``tests/test_arm_servo_kernel.py``):

- ``qd = (q - q_prev) / dt``; the step is refused if ``any(|qd| > v_max)``;
- ``qdd = (qd - qd_prev) / dt`` into the joints' entries of the acceleration vector;
- after ``mj_mulM`` (tau = M qdd, Python): ``u = q + (tau[v] + kv qd) / kp`` into ``ctrl``.

:func:`ik_rates` is the servo's per-step IK (``robots/_ik_kernel.ik_dls``, the call
``ArmKinematics.ik`` makes) and :func:`rates` in one compiled call: the same two kernels
on the same inputs, without ``ArmKinematics.ik``'s Python prelude and ``IKResult``
(``tests/test_arm_servo_kernel.py`` compares it with ``ArmKinematics.ik`` + :func:`rates`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._numba_cache import depend_on
from ..robots import _ik_kernel
from ..robots._ik_kernel import ik_dls

depend_on(__file__, _ik_kernel.__file__)  # ik_rates' cache holds ik_dls: recompile on its edits

__all__ = ["rates", "ctrl_feedforward", "ik_rates", "IK_FALLBACK"]

IK_FALLBACK = -2
""":func:`ik_rates`' answer when the caller must take ``ArmKinematics.ik`` (a non-finite
target, or the compiled IK did not converge: the reference loop says why or converges)."""


@njit(cache=True)
def rates(q, q_prev, qd_prev, dt, vmax, qd, acc, vadr):
    """Joint velocities ``qd`` (out) of the step q_prev -> q in ``dt`` [s]; if none exceeds
    ``vmax`` the accelerations go to ``acc[vadr]`` and the result is -1, else the first
    joint over its limit (``acc`` untouched)."""
    n = q.shape[0]
    bad = -1
    for i in range(n):
        v = (q[i] - q_prev[i]) / dt
        qd[i] = v
        if bad < 0 and abs(v) > vmax[i]:
            bad = i
    if bad >= 0:
        return bad
    for i in range(n):
        acc[vadr[i]] = (qd[i] - qd_prev[i]) / dt
    return -1


@njit(cache=True)
def ctrl_feedforward(q, tau, vadr, kv, qd, kp, ctrl, act):
    """``ctrl[act] = q + (tau[vadr] + kv * qd) / kp`` (position target plus feedforward)."""
    for i in range(q.shape[0]):
        ctrl[act[i]] = q[i] + (tau[vadr[i]] + kv[i] * qd[i]) / kp[i]


@njit(cache=True)
def ik_rates(place_R, place_p, axis, tip_R, tip_p, lower, upper, target_R, target_p, q_prev, qd_prev,
             pos_tol, rot_tol, max_iter, dt, vmax, vadr, q, qd, acc):
    """The IK of ``ArmKinematics.ik`` (compiled engine; chain arrays ``ArmKinematics._chain``)
    from ``q_prev`` to the target into ``q`` (out), then :func:`rates` of the step. Returns
    -1 (accepted: ``qd`` and ``acc[vadr]`` written), the first joint over its velocity
    limit (``qd`` written, ``acc`` untouched), or :data:`IK_FALLBACK` (``acc`` untouched)."""
    s = 0.0
    for v in target_p:
        s += v
    if not np.isfinite(s):  # ArmKinematics.ik raises its ConfigError
        return IK_FALLBACK
    status, it, perr, rerr = ik_dls(place_R, place_p, axis, tip_R, tip_p, lower, upper, target_R, target_p,
                                    q_prev, pos_tol, rot_tol, max_iter, q)
    if status != 0:
        return IK_FALLBACK
    return rates(q, q_prev, qd_prev, dt, vmax, qd, acc, vadr)
