"""Compiled (numba) pieces of :meth:`palpsim.sim.Simulation.step` around the phantom solve:
the probe pose in the phantom frame, the contact wrench onto ``xfrc_applied``, the finite
state check. The same arithmetic as the numpy expressions they replace (``Simulation``'s
``probe_pose`` and ``_apply`` stay the readable reference; a test compares them). Each
saves ~10 numpy calls on 3-vectors per 1 ms physics step; imported only by a Simulation
with a phantom.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["probe_pose", "apply_wrench", "finite_state", "state_ok"]


@njit(cache=True)
def probe_pose(xmat, xpos, site_xmat, site_xpos, ph, site, p, R):
    """p = Rph^T (ps - pph), R = Rph^T Rs (into p (3,), R (3, 3))."""
    for i in range(3):
        acc = 0.0
        for k in range(3):
            acc += xmat[ph, 3 * k + i] * (site_xpos[site, k] - xpos[ph, k])
        p[i] = acc
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += xmat[ph, 3 * k + i] * site_xmat[site, 3 * k + j]
            R[i, j] = acc


@njit(cache=True)
def _rot(xmat, b, v, out):
    for i in range(3):
        out[i] = xmat[b, 3 * i] * v[0] + xmat[b, 3 * i + 1] * v[1] + xmat[b, 3 * i + 2] * v[2]


@njit(cache=True)
def _wrench_about_com(xfrc, body, F, T, r):
    """xfrc[body] = (F, T + r x F)."""
    xfrc[body, 0] = F[0]
    xfrc[body, 1] = F[1]
    xfrc[body, 2] = F[2]
    xfrc[body, 3] = T[0] + (r[1] * F[2] - r[2] * F[1])
    xfrc[body, 4] = T[1] + (r[2] * F[0] - r[0] * F[2])
    xfrc[body, 5] = T[2] + (r[0] * F[1] - r[1] * F[0])


@njit(cache=True)
def apply_wrench(xmat, xpos, xipos, site_xpos, xfrc, ph, pr, site, f_probe, t_probe, f_base, t_base):
    """The phantom-frame contact wrench, in the world: on the probe body (force at the probe
    site, torque about it, moved to the body COM) and the base reaction on the phantom body
    (about the phantom origin, moved to its COM)."""
    F = np.empty(3)
    T = np.empty(3)
    r = np.empty(3)
    _rot(xmat, ph, f_probe, F)
    _rot(xmat, ph, t_probe, T)
    for i in range(3):
        r[i] = site_xpos[site, i] - xipos[pr, i]
    _wrench_about_com(xfrc, pr, F, T, r)
    _rot(xmat, ph, f_base, F)
    _rot(xmat, ph, t_base, T)
    for i in range(3):
        r[i] = xpos[ph, i] - xipos[ph, i]
    _wrench_about_com(xfrc, ph, F, T, r)


@njit(cache=True)
def finite_state(qpos, qvel):
    """Whether every qpos and qvel entry is finite."""
    s = 0.0
    for v in qpos:
        s += v
    for v in qvel:
        s += v
    return np.isfinite(s)


@njit(cache=True)
def state_ok(qpos, qvel, warning_number):
    """:func:`finite_state` and MuJoCo's warning counters in one call: 0 when every qpos and
    qvel entry is finite and no warning counter is set, 1 for a non-finite state (checked
    first), 2 for a warning (``Simulation._check`` names them)."""
    if not finite_state(qpos, qvel):
        return 1
    for k in warning_number:
        if k != 0:
            return 2
    return 0
