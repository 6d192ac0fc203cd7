"""Compiled (numba) damped-least-squares IK of a serial revolute chain: the fast path of
:meth:`palpsim.robots.arm.ArmKinematics.ik`.

The same iteration as the Pinocchio loop in ``arm.py`` (the readable reference, which
also produces every error message): SE(3) log error of the TCP in its own frame, the
Jacobian ``-Jlog6(err^-1) J_tcp``, ``(J J^T + lambda I) s = err``, ``dq = -J^T s``, the step
limited to 0.5 rad per joint, joint-limit clamping. Only the arithmetic moves into one
compiled call (a servo calls IK every 1 ms physics step; the Pinocchio loop spends most of
its ~80 us in Python and binding overhead). A test checks that both give the same joint
angles (to 1e-10 rad) and iteration counts.

Chain description (built once from the Pinocchio model by ``ArmKinematics``):
``place_R (n, 3, 3)``, ``place_p (n, 3)``: each joint's placement in its parent joint's
frame; ``axis (n, 3)``: its unit rotation axis in its own frame; ``tip_R``, ``tip_p``: the
TCP in the last joint's frame (the tool0 frame times the TCP offset).

The SE(3)/SO(3) log and their Jacobians are the standard closed forms (e.g. J.-L. Blanco,
"A tutorial on SE(3) transformation parameterizations and on-manifold optimization",
2010), with second-order series near theta = 0, where a servo's errors live.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["ik_dls"]

_SMALL = 1e-4  # rad: below it the series forms (error < theta^4 / 720 ~ 1e-19)


@njit(cache=True)
def _mat3(A, B, C):
    """C = A @ B for 3 x 3 (explicit: numba's @ on tiny arrays calls BLAS and allocates)."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _fk_jac(place_R, place_p, axis, tip_R, tip_p, q, R, p, J, work):
    """TCP pose (R (3, 3), p (3,)) and its Jacobian J (6, n) in the TCP frame
    (rows: linear; angular), for joint angles q. work: (4, 3, 3) scratch."""
    n = q.shape[0]
    Rc = work[0]
    Rn = work[1]
    Rq = work[2]
    for i in range(3):
        for j in range(3):
            Rc[i, j] = 1.0 if i == j else 0.0
    pc = np.zeros(3)
    wo = np.empty((n, 3))  # world axis of each joint
    oo = np.empty((n, 3))  # world origin of each joint
    for i in range(n):
        # parent * placement
        pp = place_p[i]
        pn0 = pc[0] + Rc[0, 0] * pp[0] + Rc[0, 1] * pp[1] + Rc[0, 2] * pp[2]
        pn1 = pc[1] + Rc[1, 0] * pp[0] + Rc[1, 1] * pp[1] + Rc[1, 2] * pp[2]
        pn2 = pc[2] + Rc[2, 0] * pp[0] + Rc[2, 1] * pp[1] + Rc[2, 2] * pp[2]
        pc[0], pc[1], pc[2] = pn0, pn1, pn2
        _mat3(Rc, place_R[i], Rn)
        # * rotation about the axis (Rodrigues)
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        s = np.sin(q[i])
        c = np.cos(q[i])
        v = 1.0 - c
        Rq[0, 0] = c + a0 * a0 * v
        Rq[0, 1] = a0 * a1 * v - a2 * s
        Rq[0, 2] = a0 * a2 * v + a1 * s
        Rq[1, 0] = a1 * a0 * v + a2 * s
        Rq[1, 1] = c + a1 * a1 * v
        Rq[1, 2] = a1 * a2 * v - a0 * s
        Rq[2, 0] = a2 * a0 * v - a1 * s
        Rq[2, 1] = a2 * a1 * v + a0 * s
        Rq[2, 2] = c + a2 * a2 * v
        _mat3(Rn, Rq, Rc)
        for k in range(3):
            wo[i, k] = Rc[k, 0] * a0 + Rc[k, 1] * a1 + Rc[k, 2] * a2
            oo[i, k] = pc[k]
    for k in range(3):
        p[k] = pc[k] + Rc[k, 0] * tip_p[0] + Rc[k, 1] * tip_p[1] + Rc[k, 2] * tip_p[2]
    _mat3(Rc, tip_R, R)
    for j in range(n):
        w0, w1, w2 = wo[j, 0], wo[j, 1], wo[j, 2]
        r0, r1, r2 = p[0] - oo[j, 0], p[1] - oo[j, 1], p[2] - oo[j, 2]
        l0 = w1 * r2 - w2 * r1
        l1 = w2 * r0 - w0 * r2
        l2 = w0 * r1 - w1 * r0
        for k in range(3):
            J[k, j] = R[0, k] * l0 + R[1, k] * l1 + R[2, k] * l2
            J[3 + k, j] = R[0, k] * w0 + R[1, k] * w1 + R[2, k] * w2


@njit(cache=True)
def _add_half_skew(M, v):
    """M += 0.5 [v]_x (the skew-symmetric cross-product matrix of v, 3 x 3), in place."""
    M[0, 1] -= 0.5 * v[2]
    M[0, 2] += 0.5 * v[1]
    M[1, 0] += 0.5 * v[2]
    M[1, 2] -= 0.5 * v[0]
    M[2, 0] -= 0.5 * v[1]
    M[2, 1] += 0.5 * v[0]


@njit(cache=True)
def _log3(R):
    """(w (3,), theta): the rotation vector of R, theta in [0, pi]."""
    a = np.array([0.5 * (R[2, 1] - R[1, 2]), 0.5 * (R[0, 2] - R[2, 0]), 0.5 * (R[1, 0] - R[0, 1])])
    s = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])  # sin(theta)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    th = np.arctan2(s, c)
    if th < _SMALL:
        k = 1.0 + s * s / 6.0
    else:
        k = th / s
    return a * k, th


@njit(cache=True)
def _jlog3(th, w, A):
    """Jacobian of log3 at the rotation with vector w (angle th), into A (3, 3)."""
    if th < _SMALL:
        alpha = 1.0 / 12.0 + th * th / 720.0
        diag = 0.5 * (2.0 - th * th / 6.0)
    else:
        st = np.sin(th)
        ct = np.cos(th)
        st_1mct = st / (1.0 - ct)
        alpha = 1.0 / (th * th) - st_1mct / (2.0 * th)
        diag = 0.5 * th * st_1mct
    for i in range(3):
        for j in range(3):
            A[i, j] = alpha * w[i] * w[j]
        A[i, i] += diag
    _add_half_skew(A, w)


@njit(cache=True)
def _log6(R, p, out):
    """SE(3) log of (R, p) into out (6,): [linear; angular]; returns theta."""
    w, th = _log3(R)
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if th < _SMALL:
        alpha = 1.0 - t2 / 12.0 - t2 * t2 / 720.0
        beta = 1.0 / 12.0 + t2 / 720.0
    else:
        st = np.sin(th)
        ct = np.cos(th)
        alpha = th * st / (2.0 * (1.0 - ct))
        beta = 1.0 / (th * th) - st / (2.0 * th * (1.0 - ct))
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    cx = np.array([w[1] * p[2] - w[2] * p[1], w[2] * p[0] - w[0] * p[2], w[0] * p[1] - w[1] * p[0]])
    for k in range(3):
        out[k] = alpha * p[k] - 0.5 * cx[k] + beta * wp * w[k]
        out[3 + k] = w[k]
    return th


@njit(cache=True)
def _jlog6(R, p, Jl):
    """Jacobian of log6 at (R, p), into Jl (6, 6)."""
    w, t = _log3(R)
    A = np.empty((3, 3))
    _jlog3(t, w, A)
    if t < _SMALL:
        beta = 1.0 / 12.0 + t * t / 720.0
        bdot = 1.0 / 360.0
    else:
        t2 = t * t
        tinv = 1.0 / t
        t2inv = tinv * tinv
        st = np.sin(t)
        ct = np.cos(t)
        inv_2_2ct = 1.0 / (2.0 * (1.0 - ct))
        beta = t2inv - st * tinv * inv_2_2ct
        bdot = -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv_2_2ct
    t2 = t * t
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    C = np.empty((3, 3))
    for i in range(3):
        v = bdot * wp * w[i] - (t2 * bdot + 2.0 * beta) * p[i]
        for j in range(3):
            C[i, j] = v * w[j] + beta * w[i] * p[j]
        C[i, i] += wp * beta
    _add_half_skew(C, p)
    B = C @ A
    for i in range(6):
        for j in range(6):
            Jl[i, j] = 0.0
    for i in range(3):
        for j in range(3):
            Jl[i, j] = A[i, j]
            Jl[3 + i, 3 + j] = A[i, j]
            Jl[i, 3 + j] = B[i, j]


@njit(cache=True)
def ik_dls(place_R, place_p, axis, tip_R, tip_p, lower, upper, target_R, target_p, q0,
           pos_tol, rot_tol, max_iter, q_out):
    """Damped least squares from q0 (clamped to the limits) to the target TCP pose.

    Returns (status, iterations, position error [m], rotation error [rad]); the joint
    angles go to q_out. status 0: converged; 1: not converged in max_iter (the caller
    re-runs the reference loop, which says why); 2: a rotation error near pi (the series
    and the plain log lose accuracy there: the reference loop handles it).
    """
    n = q0.shape[0]
    q = np.minimum(np.maximum(q0.copy(), lower), upper)
    R = np.empty((3, 3))
    p = np.empty(3)
    Jt = np.empty((6, n))
    Jl = np.empty((6, 6))
    j = np.empty((6, n))
    a = np.empty((6, 6))
    L = np.empty((6, 6))
    y = np.empty(6)
    sol = np.empty(6)
    dq = np.empty(n)
    Re = np.empty((3, 3))
    Ri = np.empty((3, 3))
    pe = np.empty(3)
    pi_ = np.empty(3)
    work = np.empty((3, 3, 3))
    err = np.empty(6)
    damp = 1e-6
    sigma_min = np.inf
    perr = 0.0
    rerr = 0.0
    for it in range(max_iter):
        _fk_jac(place_R, place_p, axis, tip_R, tip_p, q, R, p, Jt, work)
        # err_se3 = cur^-1 target: (R^T R_t, R^T (p_t - p))
        for r in range(3):
            for c in range(3):
                Re[r, c] = R[0, r] * target_R[0, c] + R[1, r] * target_R[1, c] + R[2, r] * target_R[2, c]
        d0, d1, d2 = target_p[0] - p[0], target_p[1] - p[1], target_p[2] - p[2]
        for r in range(3):
            pe[r] = R[0, r] * d0 + R[1, r] * d1 + R[2, r] * d2
        th = _log6(Re, pe, err)
        if th > 3.0:
            return 2, it, 0.0, 0.0
        perr = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        rerr = np.sqrt(err[3] * err[3] + err[4] * err[4] + err[5] * err[5])
        if perr < pos_tol and rerr < rot_tol:
            q_out[:] = q
            return 0, it, perr, rerr
        # Jlog6 of err_se3^-1 = (Re^T, -Re^T pe)
        for r in range(3):
            for c in range(3):
                Ri[r, c] = Re[c, r]
            pi_[r] = -(Re[0, r] * pe[0] + Re[1, r] * pe[1] + Re[2, r] * pe[2])
        _jlog6(Ri, pi_, Jl)
        for r in range(6):
            for c in range(n):
                acc = 0.0
                for k in range(6):
                    acc += Jl[r, k] * Jt[k, c]
                j[r, c] = -acc
        if it >= 3:
            sv = np.linalg.svd(j)[1]
            sigma_min = sv[sv.shape[0] - 1]
        lam = damp + (1e-3 if sigma_min < 1e-2 else 0.0)
        for r in range(6):
            for c in range(6):
                acc = 0.0
                for k in range(n):
                    acc += j[r, k] * j[c, k]
                a[r, c] = acc
            a[r, r] += lam
        # (J J^T + lam I) sol = err by Cholesky (symmetric positive definite)
        for r in range(6):
            for c in range(r + 1):
                acc = a[r, c]
                for k in range(c):
                    acc -= L[r, k] * L[c, k]
                if r == c:
                    L[r, r] = np.sqrt(acc)
                else:
                    L[r, c] = acc / L[c, c]
        for r in range(6):
            acc = err[r]
            for k in range(r):
                acc -= L[r, k] * y[k]
            y[r] = acc / L[r, r]
        for r in range(5, -1, -1):
            acc = y[r]
            for k in range(r + 1, 6):
                acc -= L[k, r] * sol[k]
            sol[r] = acc / L[r, r]
        m = 1e-12
        for c in range(n):
            acc = 0.0
            for k in range(6):
                acc += j[k, c] * sol[k]
            dq[c] = -acc
            m = max(m, abs(dq[c]))
        step = min(1.0, 0.5 / m)
        for c in range(n):
            q[c] = min(max(q[c] + step * dq[c], lower[c]), upper[c])
    q_out[:] = q
    return 1, max_iter, perr, rerr
