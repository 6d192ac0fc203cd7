"""Time the contact kernel's dense factorisations at its sizes: LAPACK through numba's
bindings (what ``tissue/_kernel.py`` calls) against straightforward compiled loops (a
right-looking Cholesky on rows, a row-oriented Cholesky with reassociated dot products and
a right-looking LU with partial pivoting). A developer's check of the claim in
docs/architecture.md ("Where the time goes", session 9) that hand-written loops do not beat
LAPACK here.

    python examples/dense_solve_sizes.py [sizes=35,46,72,92,144] [reps=400]

The normal system per pass is n = active nodes (35-72 in the seed 001 d9 trials), the stick
system per step n = 2 x loaded nodes (70-144). Prints the best of 5 blocks per size in
microseconds per factorisation (and solve, for the LU), and the largest difference from
numpy's result (the loops are correct, only slower or faster).
"""

import sys
import time

import numpy as np
from numba import njit

from palpsim.tissue import _kernel as K


@njit(cache=True)
def chol_rows(A):
    """In place: the upper factor U (U^T U = A) by row updates (contiguous axpys)."""
    n = A.shape[0]
    for k in range(n):
        d = A[k, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        A[k, k] = d
        rk = A[k]
        for j in range(k + 1, n):
            rk[j] /= d
        for i in range(k + 1, n):
            c = rk[i]
            ri = A[i]
            for j in range(i, n):
                ri[j] -= c * rk[j]
    return True


@njit(cache=True, fastmath={"reassoc", "contract"})
def chol_dots(A, L):
    """L (lower, L L^T = A) row by row with vectorisable (reassociated) dot products."""
    n = A.shape[0]
    for i in range(n):
        Li = L[i]
        for j in range(i + 1):
            Lj = L[j]
            s = 0.0
            for k in range(j):
                s += Li[k] * Lj[k]
            if i == j:
                v = A[i, i] - s
                if not v > 0.0:
                    return False
                Li[i] = np.sqrt(v)
            else:
                Li[j] = (A[i, j] - s) / Lj[j]
    return True


@njit(cache=True)
def lu_rows(M, r):
    """Solve M x = r in place (x in r): right-looking LU with partial pivoting on rows."""
    n = M.shape[0]
    for k in range(n):
        p, mx = k, abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > mx:
                p, mx = i, abs(M[i, k])
        if mx == 0.0:
            return False
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            r[k], r[p] = r[p], r[k]
        rk = M[k]
        for i in range(k + 1, n):
            ri = M[i]
            m = ri[k] / rk[k]
            ri[k] = m
            if m != 0.0:
                for j in range(k + 1, n):
                    ri[j] -= m * rk[j]
                r[i] -= m * r[k]
    for i in range(n - 1, -1, -1):
        acc = r[i]
        for j in range(i + 1, n):
            acc -= M[i, j] * r[j]
        r[i] = acc / M[i, i]
    return True


@njit(cache=True)
def _t_lapack_chol(M, n):
    s = 0.0
    for _ in range(n):
        s += K._cholesky_lower(M.copy())[-1, -1]
    return s


@njit(cache=True)
def _t_rows(M, n):
    s = 0.0
    for _ in range(n):
        A = M.copy()
        chol_rows(A)
        s += A[-1, -1]
    return s


@njit(cache=True)
def _t_dots(M, n):
    s = 0.0
    L = np.zeros_like(M)
    for _ in range(n):
        chol_dots(M, L)
        s += L[-1, -1]
    return s


@njit(cache=True)
def _t_lapack_lu(MF, r, n):
    s = 0.0
    for _ in range(n):
        A = MF.copy()
        x = r.copy()
        K._solve_cols(A, x)
        s += x[0]
    return s


@njit(cache=True)
def _t_lu(M, r, n):
    s = 0.0
    for _ in range(n):
        A = M.copy()
        x = r.copy()
        lu_rows(A, x)
        s += x[0]
    return s


def main() -> None:
    sizes = [int(v) for v in (sys.argv[1] if len(sys.argv) > 1 else "35,46,72,92,144").split(",")]
    reps = int(sys.argv[2]) if len(sys.argv) > 2 else 400
    rng = np.random.default_rng(0)
    print(f"{'n':>4} {'LAPACK chol':>12} {'rows chol':>10} {'dots chol':>10} {'LAPACK LU':>10} {'rows LU':>8}  (us, best of 5)  max err")
    for n in sizes:
        A = rng.standard_normal((n, n))
        M = A @ A.T + n * np.eye(n)
        r = rng.standard_normal(n)
        U = M.copy()
        chol_rows(U)
        L = np.zeros_like(M)
        chol_dots(M, L)
        x = r.copy()
        lu_rows(M.copy(), x)
        ref = np.linalg.cholesky(M)
        err = max(np.abs(np.triu(U) - ref.T).max(), np.abs(L - ref).max(), np.abs(x - np.linalg.solve(M, r)).max())
        out = []
        for fn, args in ((_t_lapack_chol, (M,)), (_t_rows, (M,)), (_t_dots, (M,)),
                         (_t_lapack_lu, (np.ascontiguousarray(M.T), r)), (_t_lu, (M, r))):
            fn(*args, 1)
            best = np.inf
            for _ in range(5):
                t = time.perf_counter()
                fn(*args, reps)
                best = min(best, (time.perf_counter() - t) / reps)
            out.append(best * 1e6)
        print(f"{n:>4} {out[0]:>12.1f} {out[1]:>10.1f} {out[2]:>10.1f} {out[3]:>10.1f} {out[4]:>8.1f}  {err:.1e}")


if __name__ == "__main__":
    main()
