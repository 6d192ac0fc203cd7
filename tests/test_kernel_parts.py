"""The contact kernel's reorganised loops (issue 19, session 8) give bit-identical values to
the one-row-at-a-time loops they replaced (written out here as the reference), so that the
speed change cannot move any result."""

import numpy as np
import pytest

from numba import njit

from palpsim.tissue import _kernel as K


@njit(cache=True)
def _numba_solve(M, r):
    return np.linalg.solve(M, r)


@njit(cache=True)
def _numba_cholesky(S):
    return np.linalg.cholesky(S)


def _sym(rng, n):
    A = rng.standard_normal((3 * n, 3 * n))
    C = A @ A.T / (3 * n) + np.eye(3 * n)
    return np.ascontiguousarray(0.5 * (C + C.T))


def _forces(rng, n, loaded):
    f = rng.standard_normal((n, 3)) * 0.1
    f[~loaded] = 0.0
    return f


@pytest.mark.parametrize("n", [1, 7, 30])
def test_disp_z_equals_the_strided_column_loop(n):
    rng = np.random.default_rng(n)
    Ce = _sym(rng, n)
    u0 = rng.standard_normal(3 * n)
    f = _forces(rng, n, rng.random(n) < 0.6)
    ref = np.empty(n)
    for i in range(n):  # the previous _disp_z: Ce read through a stride of 3
        ref[i] = u0[3 * i + 2]
    for j in range(n):
        if not f[j].any():
            continue
        for i in range(n):
            r = 3 * i + 2
            ref[i] += Ce[3 * j, r] * f[j, 0] + Ce[3 * j + 1, r] * f[j, 1] + Ce[3 * j + 2, r] * f[j, 2]
    u = np.zeros((n, 3))
    K._disp_z(K.z_columns(Ce), u0, f, u)
    assert np.array_equal(u[:, 2], ref)
    full = np.zeros((n, 3))
    K._disp(Ce, u0, f, full)  # and the z column of the full field is the same numbers
    assert np.array_equal(full[:, 2], ref)


@pytest.mark.parametrize("na", [1, 3, 4, 9, 21])
def test_normal_system_equals_the_row_loop(na):
    rng = np.random.default_rng(100 + na)
    n = na + 5
    Ce = _sym(rng, n)
    A = np.sort(rng.choice(n, na, replace=False)).astype(np.int64)
    slide = rng.random(n) < 0.4
    f = rng.standard_normal((n, 3))
    tau = rng.standard_normal((n, 2))
    cpz, X, u0, mu = rng.standard_normal(n), rng.standard_normal((n, 3)), rng.standard_normal(3 * n), 0.5
    MF, rhs = np.empty((na, na)), np.empty(na)
    K._normal_system(Ce, A, slide, f, tau, mu, cpz, X, u0, MF, rhs)
    M_ref, r_ref = np.empty((na, na)), np.empty(na)
    for a in range(na):  # the previous build, one row at a time
        i = A[a]
        zi = 3 * i + 2
        acc = cpz[i] - X[i, 2] - u0[zi]
        for b in range(na):
            j = A[b]
            if not slide[j]:
                acc -= Ce[zi, 3 * j] * f[j, 0] + Ce[zi, 3 * j + 1] * f[j, 1]
            val = -Ce[zi, 3 * j + 2]
            if slide[j]:
                val += mu * (Ce[zi, 3 * j] * tau[j, 0] + Ce[zi, 3 * j + 1] * tau[j, 1])
            M_ref[a, b] = val
        r_ref[a] = acc
    assert np.array_equal(MF.T, M_ref)
    assert np.array_equal(rhs, r_ref)
    # and the column-order LAPACK solve equals np.linalg.solve on the row-order matrix, as
    # compiled code calls it (numba's binding; numpy's own LAPACK may round differently)
    x = rhs.copy()
    K._solve_cols(MF.copy(), x)
    assert np.array_equal(x, _numba_solve(M_ref, r_ref))


@pytest.mark.parametrize("m,p0", [(1, 0), (5, 2), (13, 0), (13, 7)])
def test_minus_loads_equals_the_row_loop(m, p0):
    rng = np.random.default_rng(m * 10 + p0)
    M = rng.standard_normal((2 * m, 2 * m))
    r0 = rng.standard_normal(2 * m)
    ts = rng.standard_normal(2 * m)
    slide = rng.random(m) < 0.5
    r = np.empty(2 * m)
    K._minus_loads(M, r0, slide, ts, p0, r)
    ref = np.empty(2 * m)
    for q in range(2 * m):
        acc = r0[q]
        for a in range(p0, m):
            if slide[a]:
                acc -= M[q, 2 * a] * ts[2 * a] + M[q, 2 * a + 1] * ts[2 * a + 1]
        ref[q] = acc
    assert np.array_equal(r, ref)


def test_singular_normal_system_raises():
    MF = np.zeros((3, 3))
    with pytest.raises(np.linalg.LinAlgError):
        K._solve_cols(MF, np.ones(3))


@pytest.mark.parametrize("n", [1, 6, 40])
def test_cholesky_in_place_equals_numpy_cholesky(n):
    rng = np.random.default_rng(7 + n)
    A = rng.standard_normal((n, n))
    S = A @ A.T + n * np.eye(n)
    L = K._cholesky_lower(S.copy())
    # the reference is np.linalg.cholesky as compiled code calls it (numba's LAPACK binding)
    assert np.array_equal(np.tril(L), _numba_cholesky(S))
    with pytest.raises(np.linalg.LinAlgError):
        K._cholesky_lower(-S.copy())


def _probe_pose(rng):
    """A tilted probe pose above a 20 x 20 mm patch of nodes: (p [m], R probe -> phantom)."""
    a = rng.standard_normal(3) * 0.3  # rotation vector [rad]
    th = np.linalg.norm(a)
    k = a / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rm = np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx  # Rodrigues
    return np.array([0.5e-3, -0.3e-3, 2.0e-3]), np.ascontiguousarray(Rm)


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_gap_misses_do_not_depend_on_the_deformation(kind):
    """contact_step restricts its passes to the nodes whose vertical ray meets the probe,
    found once per call: that set must not depend on the displacement (session 9)."""
    rng = np.random.default_rng(7 + kind)
    n = 400
    X = np.zeros((n, 3))
    X[:, :2] = rng.uniform(-10e-3, 10e-3, (n, 2))
    p, Rm = _probe_pose(rng)
    radius, half = 4e-3, 2e-3
    phi0, cpz0 = np.empty(n), np.empty(n)
    K._gap(kind, radius, half, p, Rm, X, X.copy(), phi0, cpz0)
    miss = phi0 == np.inf
    assert 0 < miss.sum() < n  # both kinds of node in the patch
    x = X.copy()
    x[:, 2] += rng.standard_normal(n) * 2e-3
    phi1, cpz1 = np.empty(n), np.empty(n)
    K._gap(kind, radius, half, p, Rm, X, x, phi1, cpz1)
    assert np.array_equal(phi1 == np.inf, miss)
    # and _gap_on computes exactly _gap's values on its nodes, leaving the rest
    S = np.nonzero(~miss)[0].astype(np.int64)
    phi2, cpz2 = np.full(n, -1.0), np.full(n, -1.0)
    K._gap_on(kind, radius, half, p, Rm, X, x, phi2, cpz2, np.concatenate([S, [0, 0]]), len(S))
    assert np.array_equal(phi2[S], phi1[S]) and np.array_equal(cpz2[S], cpz1[S])
    assert np.all(phi2[miss] == -1.0)


@pytest.mark.parametrize("n", [1, 5, 40])
def test_tangential_of_normal_equals_the_full_rows(n):
    rng = np.random.default_rng(300 + n)
    Ce = _sym(rng, n)
    act = rng.random(n) < 0.5
    act[0] = True
    f = _forces(rng, n, act)
    f[np.nonzero(act)[0][-1], 2] = 0.0  # an active node with no normal force is skipped
    vfull = np.zeros(3 * n)  # the previous loop: whole rows, every loaded node in order
    for j in range(n):
        if f[j, 2] != 0.0:
            for q in range(3 * n):
                vfull[q] += Ce[3 * j + 2, q] * f[j, 2]
    AA = np.nonzero(act)[0].astype(np.int64)
    vn = np.zeros((len(AA), 2))
    K._tangential_of_normal(Ce, f, AA, vn)
    assert np.array_equal(vn[:, 0], vfull[3 * AA]) and np.array_equal(vn[:, 1], vfull[3 * AA + 1])
