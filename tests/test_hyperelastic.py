"""Finite-strain axisymmetric reference solver (palpsim.tissue.hyperelastic), coarse mesh."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.contact_theory import dimitriadis_factor, hertz_force
from palpsim.tissue.hyperelastic import AxisymIndentation, build_axisym_mesh

E, NU, R, H = 38e3, 0.49, 4e-3, 0.02


@pytest.fixture(scope="module")
def mesh():
    # coarse: ~0.6k triangles (the README results use h_fine 40 um, grade 0.05)
    return build_axisym_mesh(H, 0.025, 6e-5, 0.15, 3e-3)


@pytest.fixture(scope="module")
def curves(mesh):
    depths = [1e-4, 3e-4, 6e-4]
    out = {}
    for key, kw in {"linear": dict(model="linear"), "nh": dict(model="neo-hookean")}.items():
        s = AxisymIndentation(E, NU, R, H, mesh=mesh, **kw)
        out[key] = s.curve(depths)
    return out


def test_neo_hookean_equals_linear_at_small_depth(curves):
    f_lin, f_nh = curves["linear"][0].force, curves["nh"][0].force
    assert f_nh == pytest.approx(f_lin, rel=0.02)
    assert f_nh < f_lin  # measured: finite strain is softer (~1 % at 0.1 mm)


def test_linear_small_depth_matches_hertz_dimitriadis(curves):
    r = curves["linear"][0]
    ref = float(hertz_force(E, NU, R, r.depth) * dimitriadis_factor(R, r.depth, H))
    assert r.force == pytest.approx(ref, rel=0.05)


@pytest.mark.parametrize("key", ["linear", "nh"])
def test_reaction_equals_contact_force_and_no_penetration(curves, key):
    for r in curves[key]:
        assert r.force == pytest.approx(r.contact_force, rel=1e-6)
        assert r.max_penetration < 1e-3 * r.depth
        assert 0.5 * np.sqrt(R * r.depth) < r.contact_radius < 1.5 * np.sqrt(R * r.depth)


@pytest.mark.parametrize("key", ["linear", "nh"])
def test_force_monotonic_in_depth(curves, key):
    f = [r.force for r in curves[key]]
    assert all(b > a > 0 for a, b in zip(f[:-1], f[1:]))


def test_force_scales_with_modulus(mesh, curves):
    s = AxisymIndentation(18.1e3, NU, R, H, mesh=mesh, model="neo-hookean")
    r = s.solve_depth(1e-4)
    assert r.force / 18.1e3 == pytest.approx(curves["nh"][0].force / E, rel=1e-6)


def test_paraboloid_gap_is_stiffer_than_sphere(mesh, curves):
    s = AxisymIndentation(E, NU, R, H, mesh=mesh, model="linear", gap="paraboloid")
    r = s.solve_depth(6e-4)
    assert r.force > curves["linear"][2].force


def test_homogeneous_stretch_gives_analytic_piola_stress():
    m = build_axisym_mesh(H, 0.025, 2e-3, 0.1, 5e-3)
    s = AxisymIndentation(E, NU, R, H, mesh=m, model="neo-hookean")
    X = s.node_X
    lr, lz = 1.07, 0.85
    u = np.zeros(s.n_dofs)
    u[s.dof_r] = (lr - 1) * X[0]
    u[s.dof_z] = (lz - 1) * (X[1] + H)
    f, _, _ = s.internal_force(u)
    lnJ = np.log(lr * lr * lz)
    P = lambda lam: s.mu * (lam - 1 / lam) + s.lmbda * lnJ / lam  # noqa: E731
    top = np.abs(X[1]) < 1e-12
    side = np.abs(X[0] - s.Ro) < 1e-12
    assert f[s.dof_z[top]].sum() == pytest.approx(P(lz) * np.pi * s.Ro**2, rel=1e-10)
    assert f[s.dof_r[side]].sum() == pytest.approx(P(lr) * 2 * np.pi * s.Ro * H, rel=1e-10)


def test_tangent_matches_finite_difference():
    m = build_axisym_mesh(H, 0.025, 1e-3, 0.2, 5e-3)
    s = AxisymIndentation(E, NU, R, H, mesh=m, model="neo-hookean")
    X = s.node_X
    u = np.zeros(s.n_dofs)
    u[s.dof_r] = 5 * X[0] * np.sin(X[1] / 0.01) * (X[1] + H)
    u[s.dof_z] = 10 * X[1] * np.cos(X[0] / 0.01) * (X[1] + H)
    f, A5, jmin = s.internal_force(u)
    assert jmin > 0.5
    K = s._assemble_K(A5)
    v = np.zeros(s.n_dofs)
    v[s.free] = 1e-4 * np.random.default_rng(0).standard_normal(len(s.free))
    eps = 1e-3
    fd = (s.internal_force(u + eps * v)[0] - s.internal_force(u - eps * v)[0])[s.free] / (2 * eps)
    assert np.abs(fd - K @ v[s.free]).max() < 1e-6 * np.abs(fd).max()


@pytest.fixture(scope="module")
def noslip_linear(mesh):
    s = AxisymIndentation(E, NU, R, H, mesh=mesh, model="linear", friction="no-slip")
    return s.curve([1e-4, 3e-4])


def test_noslip_linear_equals_frictionless_at_small_depth(curves, noslip_linear):
    # linear theory: for nu = 0.49 friction hardly matters ((1 - 2 nu) effect)
    for r, r0 in zip(noslip_linear, curves["linear"][:2]):
        assert r.depth == r0.depth
        assert r.force == pytest.approx(r0.force, rel=0.02)
        assert r.force == pytest.approx(r.contact_force, rel=1e-6)
        assert r.max_penetration < 1e-3 * r.depth
        assert 0.5 * np.sqrt(R * r.depth) < r.contact_radius < 1.5 * np.sqrt(R * r.depth)


def test_noslip_neo_hookean_sticks_and_balances(mesh):
    s = AxisymIndentation(E, NU, R, H, mesh=mesh, model="neo-hookean", friction="no-slip")
    r1, r2 = s.curve([2e-4, 4e-4])
    assert r2.force == pytest.approx(r2.contact_force, rel=1e-6)
    assert r2.max_penetration < 1e-3 * r2.depth
    inside = r2.surface_r <= r1.contact_radius + 1e-12  # in contact at both depths
    ur1 = np.interp(r2.surface_r[inside], r1.surface_r, r1.surface_ur)
    assert np.abs(r2.surface_ur[inside] - ur1).max() < 1e-12  # no radial slip once stuck
    assert np.any(r2.surface_lambda_t != 0.0)  # tangential (sticking) force is carried


def test_linear_current_configuration_mode(mesh, curves):
    # issue 13: small-strain bulk, frictionless sphere in the current configuration. At
    # 0.1 mm it is the small-deformation problem (within 1.5 % of the vertical gap); by
    # 0.6 mm the radial push of the true normals makes it measurably softer (~2 %), and the
    # contact forces act along the sphere normal (reaction = sum of their vertical parts)
    s = AxisymIndentation(E, NU, R, H, mesh=mesh, model="linear", contact="current", shaft_radius=2e-3)
    res = s.curve([1e-4, 6e-4])
    lin = curves["linear"]
    assert res[0].force == pytest.approx(lin[0].force, rel=0.015)
    assert res[1].force < 0.995 * lin[2].force
    for r in res:
        assert r.force == pytest.approx(r.contact_force, rel=1e-6)
        assert r.max_penetration < 1e-3 * r.depth
    with pytest.raises(ValueError, match="shaft_radius"):
        AxisymIndentation(E, NU, R, H, mesh=mesh, model="linear", contact="reference", shaft_radius=2e-3)
