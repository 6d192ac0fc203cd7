"""Compiled (numba) contact step: the same algorithm as ``Phantom._solve_numpy``.

Kept separate so the numpy implementation stays the readable reference; a test checks
that both give the same forces. See phantom.py for the formulation.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

__all__ = ["contact_step", "contact_step_current", "wrench"]

INF = np.inf

# LAPACK dgesv (LU with partial pivoting, then the solve) through numba's own binding, the
# one its np.linalg.solve calls (scipy.linalg.cython_lapack underneath, so the same
# arithmetic): called on a matrix built in column order, it skips np.linalg.solve's finite
# check and Fortran-order copy (~6 % of the contact step: perf on 600 recorded lateral-only
# steps, session 8). numba.np.linalg._LAPACK is numba's internal binding; where it is
# missing (another numba), np.linalg.solve itself runs (the same values).
try:
    from numba.np.linalg import _LAPACK, ensure_lapack

    ensure_lapack()
    _xgesv = _LAPACK().numba_xgesv(types.float64)
    _xpotrf = _LAPACK().numba_xxpotrf(types.float64)
except Exception:  # pragma: no cover - depends on the numba version
    _xgesv = _xpotrf = None

if _xgesv is not None:

    @njit(cache=True)
    def _solve_cols(MF, r):
        """Solve M x = r in place (r becomes x; MF is overwritten by the LU factors), where MF
        holds M by columns (MF[b, a] = M[a, b]). Non-finite entries give non-finite x (the
        callers' finiteness checks report them); a singular M raises like np.linalg.solve."""
        n = r.shape[0]
        ipiv = np.empty(n, dtype=np.int32)
        info = _xgesv(100, n, 1, MF.ctypes, n, ipiv.ctypes, r.ctypes, n)  # 100: ord("d")
        if info > 0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if info < 0:
            raise ValueError("dgesv: illegal argument")

    @njit(cache=True)
    def _cholesky_lower(S):
        """Cholesky factor of the SPD S in place: S's lower triangle becomes L (S = L L^T), by
        the LAPACK dpotrf call of np.linalg.cholesky (the same numbers) without its copy
        and the zeroing of the upper triangle (the callers read only the lower one)."""
        n = S.shape[0]
        info = _xpotrf(100, 85, n, S.ctypes, n)  # "d", "U": C order is the transpose
        if info > 0:
            raise np.linalg.LinAlgError("Matrix is not positive definite.")
        if info < 0:
            raise ValueError("dpotrf: illegal argument")
        return S

else:  # pragma: no cover

    @njit(cache=True)
    def _solve_cols(MF, r):
        x = np.linalg.solve(MF.T, r)
        r[:] = x

    @njit(cache=True)
    def _cholesky_lower(S):
        return np.linalg.cholesky(S)


@njit(cache=True, inline="always")
def _gap_node(kind, radius, half, p, Rm, X, x, phi, cpz, i):
    """Vertical gap of node i at its reference (x, y); phi = h - z (inf: ray misses).
    kind 0 sphere, 1 capsule, 2 upright paraboloid (h = p_z - R + rho^2 / 2R, rho <= R).
    Whether the ray misses depends on X, p and Rm only (not on x)."""
    if kind == 2:
        rho2 = (X[i, 0] - p[0]) ** 2 + (X[i, 1] - p[1]) ** 2
        if rho2 <= radius * radius:
            hz = p[2] - radius + rho2 / (2.0 * radius)
            phi[i] = hz - x[i, 2]
            cpz[i] = hz
        else:
            phi[i] = INF
            cpz[i] = x[i, 2]
        return
    d0 = Rm[2, 0]
    d1 = Rm[2, 1]
    d2 = Rm[2, 2]
    wz = p[2] - 1.0
    a0 = X[i, 0] - p[0]
    a1 = X[i, 1] - p[1]
    a2 = wz - p[2]
    # probe-frame origin of the upward ray
    o0 = a0 * Rm[0, 0] + a1 * Rm[1, 0] + a2 * Rm[2, 0]
    o1 = a0 * Rm[0, 1] + a1 * Rm[1, 1] + a2 * Rm[2, 1]
    o2 = a0 * Rm[0, 2] + a1 * Rm[1, 2] + a2 * Rm[2, 2]
    tb = INF
    ncap = 2 if kind == 1 else 1
    for c in range(ncap):
        cz = 0.0 if kind == 0 else (-half if c == 0 else half)
        q2 = o2 - cz
        b = o0 * d0 + o1 * d1 + q2 * d2
        cc = o0 * o0 + o1 * o1 + q2 * q2 - radius * radius
        disc = b * b - cc
        if disc >= 0.0:
            t = -b - np.sqrt(disc)
            if t < tb:
                tb = t
    if kind == 1:
        a = d0 * d0 + d1 * d1
        if a > 1e-14:
            b = o0 * d0 + o1 * d1
            cc = o0 * o0 + o1 * o1 - radius * radius
            disc = b * b - a * cc
            if disc >= 0.0:
                t = (-b - np.sqrt(disc)) / a
                zl = o2 + t * d2
                if abs(zl) <= half and t < tb:
                    tb = t
    hz = wz + tb
    phi[i] = hz - x[i, 2]
    cpz[i] = hz if tb < INF else x[i, 2]


@njit(cache=True)
def _gap(kind, radius, half, p, Rm, X, x, phi, cpz):
    """Vertical gap at each node's reference (x, y) (:func:`_gap_node`)."""
    for i in range(X.shape[0]):
        _gap_node(kind, radius, half, p, Rm, X, x, phi, cpz, i)


@njit(cache=True)
def _gap_on(kind, radius, half, p, Rm, X, x, phi, cpz, S, ns):
    """:func:`_gap_node` of the nodes S[:ns] only (the others keep phi, cpz)."""
    for k in range(ns):
        _gap_node(kind, radius, half, p, Rm, X, x, phi, cpz, S[k])


@njit(cache=True)
def _disp(Ce, u0, f, u):
    """u = u0 + Ce f, skipping unloaded nodes (most of the working set); Ce symmetric."""
    n = f.shape[0]
    m = 3 * n
    uf = u.reshape(m)
    for r in range(m):
        uf[r] = u0[r]
    for j in range(n):
        f0 = f[j, 0]
        f1 = f[j, 1]
        f2 = f[j, 2]
        if f0 == 0.0 and f1 == 0.0 and f2 == 0.0:
            continue
        c0 = 3 * j
        # Ce is symmetric (a principal block of the symmetric compliance): read rows
        for r in range(m):
            uf[r] += Ce[c0, r] * f0 + Ce[c0 + 1, r] * f1 + Ce[c0 + 2, r] * f2


@njit(cache=True)
def _disp_z(Cz, u0, f, u):
    """Only the vertical column of :func:`_disp` (all the gap test needs): a third of the work.

    Cz = Ce[:, 2::3] stored contiguous (:func:`z_columns`): row c holds Ce[c, 3i+2] for all
    nodes i, so each loaded node adds three contiguous rows (vectorised). The same products
    in the same order over the loaded nodes as before (Ce[c, 3i+2] read through a stride of
    3), so the values are bit-identical."""
    n = f.shape[0]
    uz = np.empty(n)
    for i in range(n):
        uz[i] = u0[3 * i + 2]
    for j in range(n):
        f0 = f[j, 0]
        f1 = f[j, 1]
        f2 = f[j, 2]
        if f0 == 0.0 and f1 == 0.0 and f2 == 0.0:
            continue
        c0 = 3 * j
        r0 = Cz[c0]
        r1 = Cz[c0 + 1]
        r2 = Cz[c0 + 2]
        for i in range(n):
            uz[i] += r0[i] * f0 + r1[i] * f1 + r2[i] * f2
    for i in range(n):
        u[i, 2] = uz[i]


def z_columns(Ce):
    """The (3n, n) contiguous copy of Ce[:, 2::3] that :func:`_disp_z` reads (one per working set)."""
    return np.ascontiguousarray(Ce[:, 2::3])


@njit(cache=True)
def _lateral(Ce, u0, f, i):
    """(u_x, u_y) of node i for the forces f (Ce symmetric: rows 3i, 3i+1)."""
    n = f.shape[0]
    a = u0[3 * i]
    b = u0[3 * i + 1]
    for j in range(n):
        for k in range(3):
            fk = f[j, k]
            if fk != 0.0:
                a += Ce[3 * i, 3 * j + k] * fk
                b += Ce[3 * i + 1, 3 * j + k] * fk
    return a, b


@njit(cache=True)
def _spd_solve(M, r):
    """Solve M z = r for a symmetric positive definite M (Cholesky; half the cost of LU).

    The stick systems of :func:`_tresca` are principal blocks of the tangential compliance,
    which is SPD (the condensed FE compliance is)."""
    L = np.linalg.cholesky(M)
    m = r.shape[0]
    y = np.empty(m)
    _fwd(L, r, y, 0, m)
    z = np.empty(m)
    _bwd_t(L, y, z, m)
    return z


@njit(cache=True)
def _bwd_t(L, y, z, m):
    """z[:m] = L[:m, :m]^-T y[:m] (L lower triangular), by sweeps over L's contiguous rows:
    a column-wise back substitution would touch one cache line per element."""
    w = y[:m].copy()
    for i in range(m - 1, -1, -1):
        zi = w[i] / L[i, i]
        z[i] = zi
        for k in range(i):
            w[k] -= L[i, k] * zi


@njit(cache=True)
def _fwd(L, r, y, lo, hi):
    """y[lo:hi] = L[lo:hi, lo:hi]^-1 (r[lo:hi] - L[lo:hi, :lo] y[:lo]) (lower triangular)."""
    for i in range(lo, hi):
        acc = r[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]


@njit(cache=True)
def _minus_loads(M, r0, slide, ts, p0, r):
    """r = r0 - M[:, S] ts[S] over the sliding positions S (>= p0, ascending): each row's sum
    in the same order with the same products as a row at a time, four rows at a time."""
    m = slide.shape[0]
    n2 = r0.shape[0]
    S = np.empty(m - p0, dtype=np.int64)
    ns = 0
    for a in range(p0, m):
        if slide[a]:
            S[ns] = 2 * a
            ns += 1
    q = 0
    while q + 4 <= n2:
        a0 = r0[q]
        a1 = r0[q + 1]
        a2 = r0[q + 2]
        a3 = r0[q + 3]
        for k in range(ns):
            c = S[k]
            s0 = ts[c]
            s1 = ts[c + 1]
            a0 -= M[q, c] * s0 + M[q, c + 1] * s1
            a1 -= M[q + 1, c] * s0 + M[q + 1, c + 1] * s1
            a2 -= M[q + 2, c] * s0 + M[q + 2, c + 1] * s1
            a3 -= M[q + 3, c] * s0 + M[q + 3, c + 1] * s1
        r[q] = a0
        r[q + 1] = a1
        r[q + 2] = a2
        r[q + 3] = a3
        q += 4
    for qq in range(q, n2):
        acc = r0[qq]
        for k in range(ns):
            c = S[k]
            acc -= M[qq, c] * ts[c] + M[qq, c + 1] * ts[c + 1]
        r[qq] = acc


@njit(cache=True)
def _tresca_core(M, r0, lim, t):
    """Tresca discs |t_a| <= lim_a (all lim_a > 0) for M t = r0, M (2m, 2m) SPD: stick
    trial, then radial return of the nodes over their disc, re-solving the rest with them as
    loads (the sliding set only grows, so at most m rounds; as ``phantom._tresca_numpy``).

    One Cholesky factor serves every round. The callers order the nodes by how close to
    sliding they came in the previous forces (:func:`_slide_order`), so the nodes that slide
    are mostly at the end; a round whose first sliding node sits at position p reuses the
    factor's leading 2p rows unchanged (a principal leading block's Cholesky factor is the
    leading block of the factor) and factors only the Schur complement of the nodes kept
    after p. The linear systems are those of the refactoring algorithm, so only round-off
    differs. t (m, 2) out; returns the number of rounds (linear solves)."""
    m = lim.shape[0]
    if m == 0:
        return 0
    n2 = 2 * m
    L = _cholesky_lower(M.copy())  # M itself is read below (the rounds' right-hand sides)
    slide = np.zeros(m, dtype=np.bool_)
    ts = np.zeros(n2)  # the sliding nodes' forces (positions in the order)
    r = np.empty(n2)
    y = np.empty(n2)
    z = np.empty(n2)
    solves = 0
    for _ in range(m + 1):
        p0 = m
        for a in range(m):
            if slide[a]:
                p0 = a
                break
        lead = 2 * p0
        # kept positions after the first sliding node
        nT = 0
        for a in range(p0, m):
            if not slide[a]:
                nT += 2
        if lead == 0 and nT == 0:
            break
        # right-hand side of the kept rows: b minus the sliding nodes' loads
        _minus_loads(M, r0, slide, ts, p0, r)
        _fwd(L, r, y, 0, lead)
        T = np.empty(nT, dtype=np.int64)
        k = 0
        for a in range(p0, m):
            if not slide[a]:
                T[k] = 2 * a
                T[k + 1] = 2 * a + 1
                k += 2
        if nT > 0:
            # Schur complement of the kept trailing rows: M_TT - L_T1 L_T1^T (BLAS product)
            LT = np.empty((nT, lead))
            rT = np.empty(nT)
            for pq in range(nT):
                u = T[pq]
                acc = r[u]
                for kk in range(lead):
                    LT[pq, kk] = L[u, kk]
                    acc -= L[u, kk] * y[kk]
                rT[pq] = acc
            S22 = np.empty((nT, nT))
            for pq in range(nT):
                for qq in range(nT):
                    S22[pq, qq] = M[T[pq], T[qq]]
            if lead > 0:
                S22 -= np.dot(LT, LT.T)
            L22 = _cholesky_lower(S22)
            y2 = np.empty(nT)
            for i in range(nT):
                acc = rT[i]
                for kk in range(i):
                    acc -= L22[i, kk] * y2[kk]
                y2[i] = acc / L22[i, i]
            z2 = np.empty(nT)
            _bwd_t(L22, y2, z2, nT)
            for pq in range(nT):
                z[T[pq]] = z2[pq]
                # lead block's right-hand side: y1 - L[T, :lead]^T z2 (rows of L)
                u = T[pq]
                zu = z2[pq]
                for kk in range(lead):
                    y[kk] -= L[u, kk] * zu
        # lead block: L11^T z1 = y1 - L[T, :lead]^T z2
        _bwd_t(L, y, z, lead)
        solves += 1
        over = False
        for a in range(m):
            if slide[a]:
                continue
            i = a
            x0 = z[2 * a]
            x1 = z[2 * a + 1]
            nn = np.sqrt(x0 * x0 + x1 * x1)
            if nn > lim[i] * (1.0 + 1e-9):
                over = True
                slide[a] = True
                x0 *= lim[i] / nn
                x1 *= lim[i] / nn
                ts[2 * a] = x0
                ts[2 * a + 1] = x1
            t[i, 0] = x0
            t[i, 1] = x1
        if not over:
            break
    return solves


@njit(cache=True)
def _slide_order(t, lim, idx):
    """The nodes idx ordered by |t| / lim ascending (t: the previous forces), stable."""
    m = idx.shape[0]
    key = np.empty(m)
    for a in range(m):
        i = idx[a]
        key[a] = np.sqrt(t[i, 0] ** 2 + t[i, 1] ** 2) / lim[i]
        if key[a] == 0.0:
            key[a] = 2.0  # no previous force (newly in contact, at the edge): likely to slide
    return idx[np.argsort(key, kind="mergesort")]


@njit(cache=True)
def _tresca_on(A, s, b, lim, loaded, t):
    """Tresca discs for the loaded nodes of a compliance A whose node i has its two tangential
    rows/columns at s i and s i + 1 (s = 3: the working-set Ce; s = 2: a tangential W): order
    them (:func:`_slide_order`), gather the stick matrix once, solve (:func:`_tresca_core`),
    scatter. b (n, 2), t (n, 2) in (previous forces) / out; unloaded nodes get t = 0."""
    n = lim.shape[0]
    m = 0
    for i in range(n):
        if loaded[i]:
            m += 1
        else:
            t[i, 0] = 0.0
            t[i, 1] = 0.0
    idx = np.empty(m, dtype=np.int64)
    k = 0
    for i in range(n):
        if loaded[i]:
            idx[k] = i
            k += 1
    S = _slide_order(t, lim, idx)
    M = np.empty((2 * m, 2 * m))
    r0 = np.empty(2 * m)
    lo = np.empty(m)
    col = np.empty(m, dtype=np.int64)
    for bb in range(m):
        col[bb] = s * S[bb]
    for a in range(m):
        i = S[a]
        lo[a] = lim[i]
        for c in range(2):
            src = A[s * i + c]
            dst = M[2 * a + c]
            r0[2 * a + c] = b[i, c]
            for bb in range(m):
                q = col[bb]
                dst[2 * bb] = src[q]
                dst[2 * bb + 1] = src[q + 1]
    to = np.empty((m, 2))
    solves = _tresca_core(M, r0, lo, to)
    for a in range(m):
        t[S[a], 0] = to[a, 0]
        t[S[a], 1] = to[a, 1]
    return solves


@njit(cache=True)
def _tresca(Ce, b, lim, t, active):
    """Tangential forces for fixed normal forces (Tresca discs |t_i| <= lim_i).

    Stick trial for every loaded node (exact solve), then radial return: nodes over
    their disc slide with |t| = lim in the trial direction and the rest are re-solved
    with them as loads (:func:`_tresca_core`, one factorisation). The sliding set only
    grows within a call, so it terminates in at most n rounds (usually 1-3). ``t`` on entry
    holds the previous forces (they order the nodes); returns the number of linear solves.
    """
    loaded = np.empty(lim.shape[0], dtype=np.bool_)
    for i in range(lim.shape[0]):
        loaded[i] = active[i] and lim[i] > 0.0
    return _tresca_on(Ce, 3, b, lim, loaded, t)


@njit(cache=True)
def _normal_system(Ce, A, slide, f, tau, mu, cpz, X, u0, MF, rhs):
    """The normal contact system on the active nodes A, by columns: M[a, b] = -C_zz(a, b)
    (plus mu C_zt(a, b) tau_b for a sliding node b), rhs[a] = the gap at zero force minus the
    held tangential forces' displacement (sticking nodes).

    Rows four at a time: each row's sum runs over b in the same order with the same products
    as one row at a time (bit-identical), but four independent sums hide the add latency."""
    na = A.shape[0]
    a = 0
    while a + 4 <= na:
        z0 = 3 * A[a] + 2
        z1 = 3 * A[a + 1] + 2
        z2 = 3 * A[a + 2] + 2
        z3 = 3 * A[a + 3] + 2
        acc0 = cpz[A[a]] - X[A[a], 2] - u0[z0]
        acc1 = cpz[A[a + 1]] - X[A[a + 1], 2] - u0[z1]
        acc2 = cpz[A[a + 2]] - X[A[a + 2], 2] - u0[z2]
        acc3 = cpz[A[a + 3]] - X[A[a + 3], 2] - u0[z3]
        for b in range(na):
            j = A[b]
            c = 3 * j
            if not slide[j]:
                g0 = f[j, 0]
                g1 = f[j, 1]
                acc0 -= Ce[z0, c] * g0 + Ce[z0, c + 1] * g1
                acc1 -= Ce[z1, c] * g0 + Ce[z1, c + 1] * g1
                acc2 -= Ce[z2, c] * g0 + Ce[z2, c + 1] * g1
                acc3 -= Ce[z3, c] * g0 + Ce[z3, c + 1] * g1
                MF[b, a] = -Ce[z0, c + 2]
                MF[b, a + 1] = -Ce[z1, c + 2]
                MF[b, a + 2] = -Ce[z2, c + 2]
                MF[b, a + 3] = -Ce[z3, c + 2]
            else:
                t0 = tau[j, 0]
                t1 = tau[j, 1]
                MF[b, a] = -Ce[z0, c + 2] + mu * (Ce[z0, c] * t0 + Ce[z0, c + 1] * t1)
                MF[b, a + 1] = -Ce[z1, c + 2] + mu * (Ce[z1, c] * t0 + Ce[z1, c + 1] * t1)
                MF[b, a + 2] = -Ce[z2, c + 2] + mu * (Ce[z2, c] * t0 + Ce[z2, c + 1] * t1)
                MF[b, a + 3] = -Ce[z3, c + 2] + mu * (Ce[z3, c] * t0 + Ce[z3, c + 1] * t1)
        rhs[a] = acc0
        rhs[a + 1] = acc1
        rhs[a + 2] = acc2
        rhs[a + 3] = acc3
        a += 4
    for aa in range(a, na):
        i = A[aa]
        zi = 3 * i + 2
        acc = cpz[i] - X[i, 2] - u0[zi]
        # held tangential forces of sticking nodes (all active, non-sliding)
        for b in range(na):
            j = A[b]
            if not slide[j]:
                acc -= Ce[zi, 3 * j] * f[j, 0] + Ce[zi, 3 * j + 1] * f[j, 1]
            val = -Ce[zi, 3 * j + 2]
            if slide[j]:
                val += mu * (Ce[zi, 3 * j] * tau[j, 0] + Ce[zi, 3 * j + 1] * tau[j, 1])
            MF[b, aa] = val
        rhs[aa] = acc


@njit(cache=True)
def _tangential_of_normal(Ce, f, AA, vn):
    """vn[q] += the (x, y) displacement of node AA[q] under the normal forces f[:, 2] of the
    nodes AA (ascending), by rows of the symmetric Ce: each entry's sum over the loaded
    nodes in the same order with the same products as the full-row product it replaced
    (which also filled the rows no one read)."""
    m = AA.shape[0]
    for jj in range(m):
        j = AA[jj]
        fz = f[j, 2]
        if fz != 0.0:
            row = Ce[3 * j + 2]
            for q in range(m):
                c0 = 3 * AA[q]
                vn[q, 0] += row[c0] * fz
                vn[q, 1] += row[c0 + 1] * fz


@njit(cache=True)
def _on_shadow(S, ns, X, u, f, fd, x):
    """After a u_z update: fd = f (the forces u belongs to) and x_z = X_z + u_z on the
    nodes S[:ns] (elsewhere f, so fd, stays 0 and x_z is not read)."""
    for k in range(ns):
        i = S[k]
        fd[i, 0] = f[i, 0]
        fd[i, 1] = f[i, 1]
        fd[i, 2] = f[i, 2]
        x[i, 2] = X[i, 2] + u[i, 2]


@njit(cache=True)
def contact_step(kind, radius, half, p, Rm, X, Ce, Cz, u0, active, xi, f, mu, tol, max_pen,
                 max_it, friction_passes, force_tol):
    """One quasi-static contact solve on the working set (arrays modified in place).

    Returns (status, passes, residual, rounds, u, phi, released): status 0 ok, 1 not
    converged, 2 residual; rounds counts the tangential radial-return solves; released the
    active nodes dropped because their vertical ray no longer meets the probe.
    u (n, 3) displacement, phi (n,) gaps are returned through the trailing outputs.
    """
    n = X.shape[0]
    u = np.zeros((n, 3))
    x = np.empty((n, 3))
    phi = np.empty(n)
    cpz = np.empty(n)
    released = np.zeros(n, dtype=np.bool_)
    slide = np.zeros(n, dtype=np.bool_)
    tau = np.zeros((n, 2))
    fd = np.empty((n, 3))
    for i in range(n):
        if not active[i]:
            f[i, 0] = 0.0
            f[i, 1] = 0.0
            f[i, 2] = 0.0
    _disp_z(Cz, u0, f, u)
    fd[:, :] = f  # the forces the current u belongs to
    for i in range(n):
        x[i, 2] = X[i, 2] + u[i, 2]
    _gap(kind, radius, half, p, Rm, X, x, phi, cpz)
    # an active node whose vertical ray now misses the probe (the probe moved sideways
    # until the node's reference (x, y) left its footprint, e.g. past a sphere's equator
    # at depth > R) can no longer touch it in this model: it is released (counted)
    nmiss = 0
    for i in range(n):
        if active[i] and phi[i] == INF:
            active[i] = False
            f[i, 0] = 0.0
            f[i, 1] = 0.0
            f[i, 2] = 0.0
            nmiss += 1
    if nmiss > 0:
        _disp_z(Cz, u0, f, u)
        fd[:, :] = f
        for i in range(n):
            x[i, 2] = X[i, 2] + u[i, 2]
        _gap(kind, radius, half, p, Rm, X, x, phi, cpz)
    # the nodes whose vertical ray meets the probe (phi < inf: it depends on X, p and Rm
    # only, so it holds for the whole call): the only ones that can be active, so the
    # passes below update phi, x, fd and the flags on them alone (each node's values are
    # computed as before; the others stay inactive with f = 0 and phi = inf)
    S = np.empty(n, dtype=np.int64)
    ns = 0
    for i in range(n):
        if phi[i] != INF:
            S[ns] = i
            ns += 1
    passes = 0
    rounds = 0
    final = False
    final_done = False
    converged = False
    for outer in range(max_it):
        final_done = final
        # sliding nodes (on the cone) and their directions; sticking nodes' t is held
        for k in range(ns):
            i = S[k]
            slide[i] = False
            if mu > 0.0 and active[i]:
                tn = np.sqrt(f[i, 0] ** 2 + f[i, 1] ** 2)
                lim = mu * max(-f[i, 2], 0.0)
                if tn > 0.0 and tn >= lim * (1.0 - 1e-6):
                    slide[i] = True
                    tau[i, 0] = f[i, 0] / tn
                    tau[i, 1] = f[i, 1] / tn
        normal_ok = False
        for _ in range(max_it):
            passes += 1
            for k in range(ns):
                i = S[k]
                thr = -0.5 * max_pen if released[i] else -tol
                if (not active[i]) and phi[i] < thr:
                    active[i] = True
                    slide[i] = False
                    f[i, 0] = 0.0
                    f[i, 1] = 0.0
                    # attachment point on the probe, probe frame: (x, y, h) - p rotated
                    ux, uy = _lateral(Ce, u0, fd, i)
                    c0 = X[i, 0] + ux - p[0]
                    c1 = X[i, 1] + uy - p[1]
                    c2 = cpz[i] - p[2]
                    for k in range(3):
                        xi[i, k] = c0 * Rm[0, k] + c1 * Rm[1, k] + c2 * Rm[2, k]
            na = 0
            for k in range(ns):
                if active[S[k]]:
                    na += 1
            if na == 0:
                for i in range(n):
                    f[i, 0] = 0.0
                    f[i, 1] = 0.0
                    f[i, 2] = 0.0
                normal_ok = True
                break
            A = np.empty(na, dtype=np.int64)
            k = 0
            for kk in range(ns):
                i = S[kk]
                if active[i]:
                    A[k] = i
                    k += 1
            MF = np.empty((na, na))  # the normal system by columns: MF[b, a] = M[a, b]
            rhs = np.empty(na)
            _normal_system(Ce, A, slide, f, tau, mu, cpz, X, u0, MF, rhs)
            _solve_cols(MF, rhs)
            lam = rhs
            for k in range(ns):
                f[S[k], 2] = 0.0
            lmax = 1.0
            for a in range(na):
                lmax = max(lmax, abs(lam[a]))
            for a in range(na):
                i = A[a]
                f[i, 2] = -lam[a]
                if slide[i]:
                    lim = mu * max(lam[a], 0.0)
                    f[i, 0] = lim * tau[i, 0]
                    f[i, 1] = lim * tau[i, 1]
            _disp_z(Cz, u0, f, u)
            _on_shadow(S, ns, X, u, f, fd, x)
            _gap_on(kind, radius, half, p, Rm, X, x, phi, cpz, S, ns)
            any_rel = False
            for a in range(na):
                if lam[a] < -1e-12 * lmax:
                    i = A[a]
                    any_rel = True
                    released[i] = True
                    active[i] = False
                    slide[i] = False
                    f[i, 0] = 0.0
                    f[i, 1] = 0.0
                    f[i, 2] = 0.0
            if any_rel:
                continue
            pend = False
            for k in range(ns):
                i = S[k]
                thr = -0.5 * max_pen if released[i] else -tol
                if (not active[i]) and phi[i] < thr:
                    pend = True
                    break
            if not pend:
                normal_ok = True
                break
        if not normal_ok:
            return 1, passes, 0.0, rounds, u, phi, nmiss
        if mu <= 0.0 or final_done:
            converged = True
            break
        # tangential Coulomb problem with the normal forces held
        lim = np.zeros(n)
        b = np.empty((n, 2))
        t = np.empty((n, 2))
        limmax = 0.0
        # tangential displacement of the normal forces at the active nodes (the only rows
        # the Tresca problem reads), by rows of the symmetric Ce, over the loaded nodes in order
        nact = 0
        for k in range(ns):
            if active[S[k]]:
                nact += 1
        AA = np.empty(nact, dtype=np.int64)
        k = 0
        for kk in range(ns):
            if active[S[kk]]:
                AA[k] = S[kk]
                k += 1
        vn = np.zeros((nact, 2))
        _tangential_of_normal(Ce, f, AA, vn)
        for i in range(n):
            b[i, 0] = 0.0
            b[i, 1] = 0.0
            t[i, 0] = f[i, 0]
            t[i, 1] = f[i, 1]
        for q in range(nact):
            i = AA[q]
            lim[i] = mu * max(-f[i, 2], 0.0)
            limmax = max(limmax, lim[i])
            # stick target minus the normal forces' contribution
            for c in range(2):
                tg = p[c] + Rm[c, 0] * xi[i, 0] + Rm[c, 1] * xi[i, 1] + Rm[c, 2] * xi[i, 2] - X[i, c] - u0[3 * i + c]
                b[i, c] = tg - vn[q, c]
        rounds += _tresca(Ce, b, lim, t, active)
        dz = 0.0
        fmax = 1e-12
        for i in range(n):
            dz = max(dz, abs(t[i, 0] - f[i, 0]), abs(t[i, 1] - f[i, 1]))
            fmax = max(fmax, abs(f[i, 2]))
            f[i, 0] = t[i, 0]
            f[i, 1] = t[i, 1]
        _disp_z(Cz, u0, f, u)
        _on_shadow(S, ns, X, u, f, fd, x)
        _gap_on(kind, radius, half, p, Rm, X, x, phi, cpz, S, ns)
        if dz <= force_tol * fmax or outer + 1 >= friction_passes:
            final = True
    if not converged:
        return 1, passes, 0.0, rounds, u, phi, nmiss
    _disp(Ce, u0, f, u)  # the full field, once (the passes above needed only u_z)
    for i in range(n):
        for c in range(3):
            x[i, c] = X[i, c] + u[i, c]
    res = 0.0
    for k in range(ns):
        i = S[k]
        if active[i]:
            res = max(res, abs(phi[i]))
        elif phi[i] < 0.0:
            res = max(res, -phi[i])
    if mu > 0.0:
        # sliding nodes re-attach where they now are
        for i in range(n):
            if active[i]:
                tn = np.sqrt(f[i, 0] ** 2 + f[i, 1] ** 2)
                if tn >= mu * max(-f[i, 2], 0.0) * (1.0 - 1e-6) and tn > 0.0:
                    c0 = x[i, 0] - p[0]
                    c1 = x[i, 1] - p[1]
                    c2 = cpz[i] - p[2]
                    for k in range(3):
                        xi[i, k] = c0 * Rm[0, k] + c1 * Rm[1, k] + c2 * Rm[2, k]
    status = 2 if res > max_pen else 0
    return status, passes, res, rounds, u, phi, nmiss


@njit(cache=True)
def wrench(X, u, f, p, Rb):
    """Probe force and torque about p of the nodal forces -f at X + u, and the base
    wrench Rb f (Rb: the (6, 3n) base-reaction operator columns of these nodes)."""
    n = X.shape[0]
    F = np.zeros(3)
    T = np.zeros(3)
    for i in range(n):
        f0 = f[i, 0]
        f1 = f[i, 1]
        f2 = f[i, 2]
        if f0 == 0.0 and f1 == 0.0 and f2 == 0.0:
            continue
        r0 = X[i, 0] + u[i, 0] - p[0]
        r1 = X[i, 1] + u[i, 1] - p[1]
        r2 = X[i, 2] + u[i, 2] - p[2]
        F[0] -= f0
        F[1] -= f1
        F[2] -= f2
        T[0] -= r1 * f2 - r2 * f1
        T[1] -= r2 * f0 - r0 * f2
        T[2] -= r0 * f1 - r1 * f0
    base = np.zeros(Rb.shape[0])
    for k in range(Rb.shape[0]):
        acc = 0.0
        for i in range(n):
            acc += Rb[k, 3 * i] * f[i, 0] + Rb[k, 3 * i + 1] * f[i, 1] + Rb[k, 3 * i + 2] * f[i, 2]
        base[k] = acc
    return F, T, base


# ---------------------------------------------------------------------------------------
# Contact in the deformed configuration (geometry="current"): the compiled twin of
# ``Phantom._solve_numpy``. The probe is a union of capsules ``parts`` (k, 7): segment end
# points a, b (probe frame) and radius; kind 2 is the upright paraboloid (vertical gap).


@njit(cache=True)
def _sdist(kind, parts, radius, p, Rm, x, g, nrm, cp):
    """Signed distance g, outward probe normal nrm and closest probe point cp of points x
    (phantom frame), as ``probes.probe_signed_distance``."""
    n = x.shape[0]
    for i in range(n):
        if kind == 2:
            rho2 = (x[i, 0] - p[0]) ** 2 + (x[i, 1] - p[1]) ** 2
            nrm[i, 0] = 0.0
            nrm[i, 1] = 0.0
            nrm[i, 2] = -1.0
            cp[i, 0] = x[i, 0]
            cp[i, 1] = x[i, 1]
            if rho2 <= radius * radius:
                hz = p[2] - radius + rho2 / (2.0 * radius)
                g[i] = hz - x[i, 2]
                cp[i, 2] = hz
            else:
                g[i] = INF
                cp[i, 2] = x[i, 2]
            continue
        d0 = x[i, 0] - p[0]
        d1 = x[i, 1] - p[1]
        d2 = x[i, 2] - p[2]
        q0 = d0 * Rm[0, 0] + d1 * Rm[1, 0] + d2 * Rm[2, 0]
        q1 = d0 * Rm[0, 1] + d1 * Rm[1, 1] + d2 * Rm[2, 1]
        q2 = d0 * Rm[0, 2] + d1 * Rm[1, 2] + d2 * Rm[2, 2]
        best = INF
        n0 = n1 = n2 = 0.0
        c0 = c1 = c2 = 0.0
        for k in range(parts.shape[0]):
            a0, a1, a2 = parts[k, 0], parts[k, 1], parts[k, 2]
            e0, e1, e2 = parts[k, 3] - a0, parts[k, 4] - a1, parts[k, 5] - a2
            r = parts[k, 6]
            L2 = e0 * e0 + e1 * e1 + e2 * e2
            t = 0.0
            if L2 > 0.0:
                t = ((q0 - a0) * e0 + (q1 - a1) * e1 + (q2 - a2) * e2) / L2
                t = min(1.0, max(0.0, t))
            s0, s1, s2 = a0 + t * e0, a1 + t * e1, a2 + t * e2
            w0, w1, w2 = q0 - s0, q1 - s1, q2 - s2
            rho = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            gk = rho - r
            if gk < best:
                best = gk
                inv = 1.0 / max(rho, 1e-300)
                n0, n1, n2 = w0 * inv, w1 * inv, w2 * inv
                c0, c1, c2 = s0 + r * n0, s1 + r * n1, s2 + r * n2
        g[i] = best
        for j in range(3):
            nrm[i, j] = Rm[j, 0] * n0 + Rm[j, 1] * n1 + Rm[j, 2] * n2
            cp[i, j] = p[j] + Rm[j, 0] * c0 + Rm[j, 1] * c1 + Rm[j, 2] * c2


@njit(cache=True)
def _basis(nv, T):
    """Tangent basis (3, 2) of unit normal nv: t1 = n x e_k (k: least aligned axis), t2 = n x t1."""
    k = 0
    if abs(nv[1]) < abs(nv[k]):
        k = 1
    if abs(nv[2]) < abs(nv[k]):
        k = 2
    e = np.zeros(3)
    e[k] = 1.0
    t0 = nv[1] * e[2] - nv[2] * e[1]
    t1 = nv[2] * e[0] - nv[0] * e[2]
    t2 = nv[0] * e[1] - nv[1] * e[0]
    nn = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    T[0, 0], T[1, 0], T[2, 0] = t0 / nn, t1 / nn, t2 / nn
    T[0, 1] = nv[1] * T[2, 0] - nv[2] * T[1, 0]
    T[1, 1] = nv[2] * T[0, 0] - nv[0] * T[2, 0]
    T[2, 1] = nv[0] * T[1, 0] - nv[1] * T[0, 0]


@njit(cache=True)
def _tresca_w(W, b, lim, t):
    """Tresca discs |t_a| <= lim_a for W t = b (W: 2m x 2m SPD): stick trial, radial return
    (:func:`_tresca_on`; as ``phantom._tresca_numpy``). t (m, 2) in (the previous forces,
    which order the nodes) and out; returns the number of solves."""
    m = lim.shape[0]
    b2 = np.empty((m, 2))
    for i in range(m):
        b2[i, 0] = b[2 * i]
        b2[i, 1] = b[2 * i + 1]
    return _tresca_on(W, 2, b2, lim, lim > 0.0, t)


@njit(cache=True)
def _dot3(a, i, b, j):
    return a[i, 0] * b[j, 0] + a[i, 1] * b[j, 1] + a[i, 2] * b[j, 2]


ANDERSON_DEPTH = 2  # residual differences the normal loop's Anderson step keeps (as phantom.py)


@njit(cache=True)
def _anderson(hr, hg, nh, r, go, L, xn):
    """Anderson step (type II, depth <= 2) for the fixed point x = G(x) of the active nodes'
    positions, the arithmetic of ``Phantom._solve_numpy``'s ``anderson``: appends the
    residual r = G(x) - x and go = G(x) (first L entries) to the history hr, hg (3, L) with
    nh entries, restarting it when the residual grew; with m >= 1 differences dR, dG,
    gamma minimises |r - dR gamma| (2 x 2 normal equations; a near-singular pair drops the
    oldest difference) and xn = go - dG gamma. Returns (nh, accelerated)."""
    rr = 0.0
    for q in range(L):
        rr += r[q] * r[q]
    if nh > 0:
        pr = 0.0
        for q in range(L):
            pr += hr[nh - 1, q] * hr[nh - 1, q]
        if rr > pr:
            nh = 0
    if nh == ANDERSON_DEPTH + 1:
        for j in range(nh - 1):
            for q in range(L):
                hr[j, q] = hr[j + 1, q]
                hg[j, q] = hg[j + 1, q]
        nh -= 1
    for q in range(L):
        hr[nh, q] = r[q]
        hg[nh, q] = go[q]
    nh += 1
    if nh == 3:
        h00 = h01 = h11 = b0 = b1 = 0.0
        for q in range(L):
            d0 = hr[1, q] - hr[0, q]
            d1 = hr[2, q] - hr[1, q]
            h00 += d0 * d0
            h01 += d0 * d1
            h11 += d1 * d1
            b0 += d0 * r[q]
            b1 += d1 * r[q]
        det = h00 * h11 - h01 * h01
        if det > 1e-10 * h00 * h11:
            g0 = (h11 * b0 - h01 * b1) / det
            g1 = (h00 * b1 - h01 * b0) / det
            for q in range(L):
                xn[q] = go[q] - g0 * (hg[1, q] - hg[0, q]) - g1 * (hg[2, q] - hg[1, q])
            return nh, True
        for q in range(L):  # nearly collinear differences: keep the newest one
            hr[0, q] = hr[1, q]
            hg[0, q] = hg[1, q]
            hr[1, q] = hr[2, q]
            hg[1, q] = hg[2, q]
        nh = 2
    if nh == 2:
        h00 = b0 = 0.0
        for q in range(L):
            d0 = hr[1, q] - hr[0, q]
            h00 += d0 * d0
            b0 += d0 * r[q]
        if h00 > 0.0:
            g0 = b0 / h00
            for q in range(L):
                xn[q] = go[q] - g0 * (hg[1, q] - hg[0, q])
            return nh, True
        for q in range(L):
            hr[0, q] = hr[1, q]
            hg[0, q] = hg[1, q]
        nh = 1
    return nh, False


@njit(cache=True)
def contact_step_current(kind, parts, radius, p, Rm, X, Ce, u0, active, xi, f, mu, tol, max_pen,
                         max_it, friction_passes, force_tol, normal_tol):
    """One contact solve in the deformed configuration (arrays modified in place); the same
    algorithm as ``Phantom._solve_numpy``. Returns (status, passes, residual, rounds, u, g):
    status 0 ok, 1 the normal problem did not converge, 2 residual above max_pen."""
    n = X.shape[0]
    u = np.zeros((n, 3))
    x = np.empty((n, 3))
    g = np.empty(n)
    nrm = np.empty((n, 3))
    cp = np.empty((n, 3))
    released = np.zeros(n, dtype=np.bool_)
    slide = np.zeros(n, dtype=np.bool_)
    t = np.zeros((n, 3))
    sdir = np.zeros((n, 3))
    neff = np.zeros((n, 3))
    T = np.empty((3, 2))
    xin = np.empty((n, 3))
    hr = np.empty((ANDERSON_DEPTH + 1, 3 * n))
    hg = np.empty((ANDERSON_DEPTH + 1, 3 * n))
    ar = np.empty(3 * n)
    ago = np.empty(3 * n)
    axn = np.empty(3 * n)
    for i in range(n):
        if not active[i]:
            f[i, 0] = 0.0
            f[i, 1] = 0.0
            f[i, 2] = 0.0
    _disp(Ce, u0, f, u)
    for i in range(n):
        for c in range(3):
            x[i, c] = X[i, c] + u[i, c]
    _sdist(kind, parts, radius, p, Rm, x, g, nrm, cp)
    passes = 0
    rounds = 0
    final = False
    final_done = False
    converged = False
    for outer in range(max_it):
        final_done = final
        for i in range(n):
            slide[i] = False
            for c in range(3):
                t[i, c] = 0.0
                sdir[i, c] = 0.0
            if active[i] and mu > 0.0:  # frictionless: no tangential force is held
                lam = _dot3(f, i, nrm, i)
                for c in range(3):
                    t[i, c] = f[i, c] - lam * nrm[i, c]
                tn = np.sqrt(t[i, 0] ** 2 + t[i, 1] ** 2 + t[i, 2] ** 2)
                if mu > 0.0 and tn > 0.0 and tn >= mu * max(lam, 0.0) * (1.0 - 1e-6):
                    slide[i] = True
                    for c in range(3):
                        sdir[i, c] = t[i, c] / tn
        normal_ok = False
        # where this pass's normals / closest points were evaluated, and the Anderson history
        for i in range(n):
            for c in range(3):
                xin[i, c] = x[i, c]
        nh = 0
        for _ in range(max_it):
            passes += 1
            for i in range(n):
                thr = -0.5 * max_pen if released[i] else -tol
                if (not active[i]) and g[i] < thr:
                    nh = 0
                    active[i] = True
                    slide[i] = False
                    for c in range(3):
                        t[i, c] = 0.0
                    c0 = cp[i, 0] - p[0]
                    c1 = cp[i, 1] - p[1]
                    c2 = cp[i, 2] - p[2]
                    for k in range(3):
                        xi[i, k] = c0 * Rm[0, k] + c1 * Rm[1, k] + c2 * Rm[2, k]
            na = 0
            for i in range(n):
                if active[i]:
                    na += 1
            if na == 0:
                for i in range(n):
                    f[i, 0] = 0.0
                    f[i, 1] = 0.0
                    f[i, 2] = 0.0
                normal_ok = True
                break
            A = np.empty(na, dtype=np.int64)
            k = 0
            for i in range(n):
                if active[i]:
                    A[k] = i
                    k += 1
            for a in range(na):
                i = A[a]
                # held forces / slide directions in the current tangent plane
                tp = _dot3(t, i, nrm, i)
                sp = _dot3(sdir, i, nrm, i)
                for c in range(3):
                    t[i, c] -= tp * nrm[i, c]
                    sdir[i, c] -= sp * nrm[i, c]
                sn = np.sqrt(sdir[i, 0] ** 2 + sdir[i, 1] ** 2 + sdir[i, 2] ** 2)
                for c in range(3):
                    if sn > 0.0:
                        sdir[i, c] /= sn
                    neff[i, c] = nrm[i, c] + (mu * sdir[i, c] if slide[i] else 0.0)
            M = np.empty((na, na))
            rhs = np.empty(na)
            sym = True  # no sliding node: M = N^T C N is symmetric positive definite
            held = False
            for a in range(na):
                i = A[a]
                if slide[i]:
                    sym = False
                elif mu > 0.0:
                    held = True
            for a in range(na):
                i = A[a]
                acc = 0.0
                for c in range(3):
                    acc += nrm[i, c] * (cp[i, c] - X[i, c] - u0[3 * i + c])
                for b in range(na):
                    j = A[b]
                    mab = 0.0
                    for kk in range(3):
                        row = 3 * i + kk
                        nk = nrm[i, kk]
                        cn = Ce[row, 3 * j] * neff[j, 0] + Ce[row, 3 * j + 1] * neff[j, 1] + Ce[row, 3 * j + 2] * neff[j, 2]
                        mab += nk * cn
                        if held and not slide[j]:
                            acc -= nk * (Ce[row, 3 * j] * t[j, 0] + Ce[row, 3 * j + 1] * t[j, 1] + Ce[row, 3 * j + 2] * t[j, 2])
                    M[a, b] = mab
                rhs[a] = acc
            if sym:
                lamA = _spd_solve(M, rhs)
            else:
                lamA = np.linalg.solve(M, rhs)
            for i in range(n):
                f[i, 0] = 0.0
                f[i, 1] = 0.0
                f[i, 2] = 0.0
            nold = np.empty((na, 3))
            for a in range(na):
                for c in range(3):
                    nold[a, c] = nrm[A[a], c]
            lmax = 1.0
            for a in range(na):
                lmax = max(lmax, abs(lamA[a]))
            for a in range(na):
                i = A[a]
                for c in range(3):
                    f[i, c] = lamA[a] * neff[i, c] + (0.0 if slide[i] else t[i, c])
            _disp(Ce, u0, f, u)
            for i in range(n):
                for c in range(3):
                    x[i, c] = X[i, c] + u[i, c]
            _sdist(kind, parts, radius, p, Rm, x, g, nrm, cp)
            any_rel = False
            for a in range(na):
                if lamA[a] < -1e-12 * lmax:
                    i = A[a]
                    any_rel = True
                    released[i] = True
                    active[i] = False
                    slide[i] = False
                    for c in range(3):
                        f[i, c] = 0.0
                        t[i, c] = 0.0
            if any_rel:
                nh = 0
                for i in range(n):
                    for c in range(3):
                        xin[i, c] = x[i, c]
                continue
            pend = False
            gmax = 0.0
            for i in range(n):
                if active[i]:
                    gmax = max(gmax, abs(g[i]))
                else:
                    thr = -0.5 * max_pen if released[i] else -tol
                    if g[i] < thr:
                        pend = True
            turn = 0.0
            for a in range(na):
                for c in range(3):
                    turn = max(turn, abs(nrm[A[a], c] - nold[a, c]))
            if not pend and gmax <= tol and turn <= normal_tol:
                normal_ok = True
                break
            # not converged: next linearisation point of the active nodes (Anderson step)
            L = 3 * na
            for a in range(na):
                i = A[a]
                for c in range(3):
                    ar[3 * a + c] = x[i, c] - xin[i, c]
                    ago[3 * a + c] = x[i, c]
            nh, acc_ok = _anderson(hr, hg, nh, ar, ago, L, axn)
            for i in range(n):
                for c in range(3):
                    xin[i, c] = x[i, c]
            if acc_ok:
                xa = np.empty((na, 3))
                for a in range(na):
                    for c in range(3):
                        xa[a, c] = axn[3 * a + c]
                        xin[A[a], c] = axn[3 * a + c]
                ga = np.empty(na)
                nra = np.empty((na, 3))
                cpa = np.empty((na, 3))
                _sdist(kind, parts, radius, p, Rm, xa, ga, nra, cpa)
                for a in range(na):
                    i = A[a]
                    g[i] = ga[a]
                    for c in range(3):
                        nrm[i, c] = nra[a, c]
                        cp[i, c] = cpa[a, c]
        if not normal_ok:
            return 1, passes, 0.0, rounds, u, g
        if mu <= 0.0 or final_done:
            converged = True
            break
        # tangential Coulomb problem in the tangent planes, normal forces held
        na = 0
        for i in range(n):
            if active[i]:
                na += 1
        if na == 0:
            converged = True
            break
        A = np.empty(na, dtype=np.int64)
        k = 0
        for i in range(n):
            if active[i]:
                A[k] = i
                k += 1
        TT = np.empty((na, 3, 2))
        lamv = np.empty(na)
        lim = np.empty(na)
        fn = np.zeros((n, 3))
        for a in range(na):
            i = A[a]
            lamv[a] = max(_dot3(f, i, nrm, i), 0.0)
            lim[a] = mu * lamv[a]
            _basis(nrm[i], T)
            TT[a] = T
            for c in range(3):
                fn[i, c] = lamv[a] * nrm[i, c]
        W = np.empty((2 * na, 2 * na))
        bvec = np.empty(2 * na)
        tau = np.empty((na, 2))
        for a in range(na):
            i = A[a]
            # stick target minus the displacement of u0 and the normal forces
            r3 = np.empty(3)
            for c in range(3):
                tg = p[c] + Rm[c, 0] * xi[i, 0] + Rm[c, 1] * xi[i, 1] + Rm[c, 2] * xi[i, 2]
                acc = tg - X[i, c] - u0[3 * i + c]
                for b in range(na):
                    j = A[b]
                    acc -= Ce[3 * i + c, 3 * j] * fn[j, 0] + Ce[3 * i + c, 3 * j + 1] * fn[j, 1] + Ce[3 * i + c, 3 * j + 2] * fn[j, 2]
                r3[c] = acc
            for q in range(2):
                bvec[2 * a + q] = TT[a, 0, q] * r3[0] + TT[a, 1, q] * r3[1] + TT[a, 2, q] * r3[2]
                tau[a, q] = TT[a, 0, q] * f[i, 0] + TT[a, 1, q] * f[i, 1] + TT[a, 2, q] * f[i, 2]
            for b in range(na):
                j = A[b]
                for q in range(2):
                    for s in range(2):
                        acc = 0.0
                        for kk in range(3):
                            row = 3 * i + kk
                            cb = Ce[row, 3 * j] * TT[b, 0, s] + Ce[row, 3 * j + 1] * TT[b, 1, s] + Ce[row, 3 * j + 2] * TT[b, 2, s]
                            acc += TT[a, kk, q] * cb
                        W[2 * a + q, 2 * b + s] = acc
        rounds += _tresca_w(W, bvec, lim, tau)
        dz = 0.0
        fmax = 1e-12
        for a in range(na):
            i = A[a]
            fmax = max(fmax, lamv[a])
            for c in range(3):
                tc = TT[a, c, 0] * tau[a, 0] + TT[a, c, 1] * tau[a, 1]
                dz = max(dz, abs(tc - (f[i, c] - fn[i, c])))
                f[i, c] = fn[i, c] + tc
        _disp(Ce, u0, f, u)
        for i in range(n):
            for c in range(3):
                x[i, c] = X[i, c] + u[i, c]
        _sdist(kind, parts, radius, p, Rm, x, g, nrm, cp)
        if dz <= force_tol * fmax or outer + 1 >= friction_passes:
            final = True
        if final_done:
            converged = True
            break
    if not converged:
        return 1, passes, 0.0, rounds, u, g
    res = 0.0
    for i in range(n):
        if active[i]:
            res = max(res, abs(g[i]))
        elif g[i] < 0.0:
            res = max(res, -g[i])
    if mu > 0.0:
        for i in range(n):
            if active[i]:
                lam = _dot3(f, i, nrm, i)
                tn2 = 0.0
                for c in range(3):
                    tn2 += (f[i, c] - lam * nrm[i, c]) ** 2
                tn = np.sqrt(tn2)
                if tn > 0.0 and tn >= mu * lam * (1.0 - 1e-6):
                    c0 = cp[i, 0] - p[0]
                    c1 = cp[i, 1] - p[1]
                    c2 = cp[i, 2] - p[2]
                    for k in range(3):
                        xi[i, k] = c0 * Rm[0, k] + c1 * Rm[1, k] + c2 * Rm[2, k]
    status = 2 if res > max_pen else 0
    return status, passes, res, rounds, u, g


@njit(cache=True)
def shadow_distance(parts, p, Rm, xy, z_top, out):
    """Compiled twin of ``probes.probe_shadow_distance`` for a union of capsules ``parts``
    (k, 7: a, b in the probe frame [m], radius [m]); writes ``out`` (n,) [m]."""
    n = xy.shape[0]
    for i in range(n):
        out[i] = INF
    for k in range(parts.shape[0]):
        A = np.empty(3)
        B = np.empty(3)
        for c in range(3):
            A[c] = p[c] + Rm[c, 0] * parts[k, 0] + Rm[c, 1] * parts[k, 1] + Rm[c, 2] * parts[k, 2]
            B[c] = p[c] + Rm[c, 0] * parts[k, 3] + Rm[c, 1] * parts[k, 4] + Rm[c, 2] * parts[k, 5]
        r = parts[k, 6]
        za = A[2] - r
        zb = B[2] - r
        if za >= z_top and zb >= z_top:
            continue
        t0 = 0.0
        t1 = 1.0
        if za >= z_top:
            t0 = (za - z_top) / (za - zb)
        elif zb >= z_top:
            t1 = (z_top - za) / (zb - za)
        P0 = A[0] + t0 * (B[0] - A[0])
        P1 = A[1] + t0 * (B[1] - A[1])
        d0 = (A[0] + t1 * (B[0] - A[0])) - P0
        d1 = (A[1] + t1 * (B[1] - A[1])) - P1
        L2 = d0 * d0 + d1 * d1
        for i in range(n):
            e0 = xy[i, 0] - P0
            e1 = xy[i, 1] - P1
            t = 0.0
            if L2 > 0.0:
                t = (e0 * d0 + e1 * d1) / L2
                t = min(max(t, 0.0), 1.0)
            q0 = xy[i, 0] - (P0 + t * d0)
            q1 = xy[i, 1] - (P1 + t * d1)
            dist = np.sqrt(q0 * q0 + q1 * q1) - r
            if dist < out[i]:
                out[i] = dist


@njit(cache=True)
def lowest_z(parts, p, Rm):
    """Lowest z [m] of a union of capsules ``parts`` (k, 7; probe frame) at pose p, Rm,
    as ``probes.probe_lowest_z``."""
    zmin = INF
    for k in range(parts.shape[0]):
        za = Rm[2, 0] * parts[k, 0] + Rm[2, 1] * parts[k, 1] + Rm[2, 2] * parts[k, 2]
        zb = Rm[2, 0] * parts[k, 3] + Rm[2, 1] * parts[k, 4] + Rm[2, 2] * parts[k, 5]
        z = p[2] + min(za, zb) - parts[k, 6]
        if z < zmin:
            zmin = z
    return zmin


# ---------------------------------------------------------------------------------------
# One whole phantom step of the default path (geometry="reference"), compiled: the glue
# of ``Phantom.step`` around :func:`contact_step` (working-set test, viscoelastic memory,
# state write-back, Prony update, memory images, wrench) in one call. ``Phantom.step``
# uses it while the working set and its cached blocks hold (most steps) and runs its
# Python path otherwise; both do the same arithmetic in the same order (a test compares
# them step by step).


@njit(cache=True)
def step_reference(kind, radius, half, parts, p, Rm, Xxy, work_margin, work_mask, widx, Xw, Cw, Czw, Rbw, rim,
                   active, xi, f, touched, h, f_el, ge, ggam, e, gam, alpha, memY, memZ,
                   mu, tol, max_pen, max_it, friction_passes, force_tol):
    """One phantom step on the kept working set ``widx`` (all state arrays in place).

    Returns (status, passes, residual, rounds, rim_hit, n_active, F, T, base, u, u0w, released):
    status 0 ok, 1 not converged, 2 residual (state untouched after the solve's own
    arrays), 3 the working set no longer covers the probe's shadow (nothing modified:
    the caller rebuilds it on its Python path).
    """
    nc = Xxy.shape[0]
    nw = widx.shape[0]
    K = h.shape[0]
    # working-set coverage: a candidate outside the set under the widened shadow
    sh = np.empty(nc)
    shadow_distance(parts, p, Rm, Xxy, work_margin, sh)
    for i in range(nc):
        if not work_mask[i] and (active[i] or sh[i] < work_margin):
            return 3, 0, 0.0, 0, False, 0, np.zeros(3), np.zeros(3), np.zeros(6), np.zeros((nw, 3)), np.zeros(3 * nw), 0
    # displacement of the viscoelastic memory on the working set: -C[w, :] b / alpha
    m3 = 3 * nw
    memCb = np.zeros(m3)
    u0w = np.zeros(m3)
    if K > 0:
        for r in range(m3):
            acc = 0.0
            for k in range(K):
                acc += ge[k] * memY[k, r]
            memCb[r] = acc - ggam * memZ[r]
            u0w[r] = memCb[r] * (-1.0 / alpha)
    act_w = np.empty(nw, dtype=np.bool_)
    xi_w = np.empty((nw, 3))
    f_w = np.empty((nw, 3))
    for a in range(nw):
        i = widx[a]
        act_w[a] = active[i]
        for c in range(3):
            xi_w[a, c] = xi[i, c]
            f_w[a, c] = f[i, c]
    status, it, res, rounds, u, phi, nmiss = contact_step(kind, radius, half, p, Rm, Xw, Cw, Czw, u0w, act_w, xi_w, f_w,
                                                          mu, tol, max_pen, max_it, friction_passes, force_tol)
    if status != 0:
        return status, it, res, rounds, False, 0, np.zeros(3), np.zeros(3), np.zeros(6), u, u0w, nmiss
    for a in range(nw):
        if not np.isfinite(f_w[a, 0] + f_w[a, 1] + f_w[a, 2]):
            return 2, it, res, rounds, False, 0, np.zeros(3), np.zeros(3), np.zeros(6), u, u0w, nmiss
    # write back (outside the set: inactive, zero force, xi kept)
    n_active = 0
    rim_hit = False
    for a in range(nw):
        i = widx[a]
        active[i] = act_w[a]
        for c in range(3):
            xi[i, c] = xi_w[a, c]
            f[i, c] = f_w[a, c]
        if act_w[a]:
            n_active += 1
            touched[i] = True
            if rim[i]:
                rim_hit = True
    # Prony state: b = sum_k g_k e_k h_k - ggam f_el; f_el' = (f - b) / alpha;
    # h_k' = e_k h_k + gam_k (f_el' - f_el)
    for j in range(3 * nc):
        fj = f[j // 3, j % 3]
        if K > 0:
            acc = 0.0
            for k in range(K):
                acc += ge[k] * h[k, j]
            b = acc - ggam * f_el[j]
            fn = (fj - b) / alpha
            for k in range(K):
                h[k, j] = h[k, j] * e[k] + gam[k] * (fn - f_el[j])
        else:
            fn = fj / alpha
        f_el[j] = fn
    # memory images: Z' = C[w, :] f_el' = (alpha (u_w - u0_w) - C[w, :] b) / alpha
    if K > 0:
        for r in range(m3):
            zn = (alpha * (u[r // 3, r % 3] - u0w[r]) - memCb[r]) / alpha
            for k in range(K):
                memY[k, r] = memY[k, r] * e[k] + gam[k] * (zn - memZ[r])
            memZ[r] = zn
    F, T, base = wrench(Xw, u, f_w, p, Rbw)
    return 0, it, res, rounds, rim_hit, n_active, F, T, base, u, u0w, nmiss
