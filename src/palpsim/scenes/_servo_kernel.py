"""Compiled (numba) arithmetic of :class:`palpsim.scenes.arm_rig.ArmServo` per 1 ms step.

The numpy code it replaces (~15 calls on (6,) arrays, about 1 us each) computed, in this
order and with these operations, what these loops compute (bit-identical results,
``tests/test_arm_servo_kernel.py``):

- ``qd = (q - q_prev) / dt``; the step is refused if ``any(|qd| > v_max)``;
- ``qdd = (qd - qd_prev) / dt`` into the joints' entries of the acceleration vector;
- after ``mj_mulM`` (tau = M qdd, Python): ``u = q + (tau[v] + kv qd) / kp`` into ``ctrl``.
"""

from __future__ import annotations

from numba import njit

__all__ = ["rates", "ctrl_feedforward"]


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
