"""global_palpation: per-site operators from one factorisation, and a trial that finds a nodule."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.campaign.trials import TrialContext, get_trial_kind
from palpsim.errors import ConfigError
from palpsim.tissue.fe import build_condensed_fe
from palpsim.tissue import SphereProbe
from palpsim.tissue.phantom import ContactOptions, Phantom
from palpsim.tissue.sites import SiteCondenser
from palpsim.tissue.spec import MeshSpec, otte2016_phantom


def test_site_operators_equal_the_phantom_built_for_that_site():
    ph = otte2016_phantom(38.0)
    site = (0.004, -0.003)
    ms = MeshSpec(size_local=2.0e-3, size_far=6e-3, local_radius=6e-3, contact_radius=4e-3, sites=(site,))
    ref = build_condensed_fe(ph, ms)
    sc = SiteCondenser(ph, ms)
    try:
        op = sc.operators(site, 4e-3, display_radius=1.0)  # the whole top surface, to compare G too
        assert np.array_equal(op.cand, ref.cand) and np.array_equal(op.top_nodes, ref.top_nodes)
        np.testing.assert_allclose(op.C, ref.C, rtol=0, atol=1e-10 * np.abs(ref.C).max())
        np.testing.assert_allclose(op.R, ref.R, rtol=0, atol=1e-10 * np.abs(ref.R).max())
        np.testing.assert_allclose(op.G, ref.G, rtol=0, atol=1e-6 * np.abs(ref.G).max())
        # a unit load on any candidate is carried by the base: force balance of the operators
        np.testing.assert_allclose(op.R[:3].sum(axis=0).reshape(-1, 3).sum(axis=0), [len(op.cand)] * 3, rtol=1e-6)
        # vertical loads only (frictionless reference contact): the z columns equal the full operator's
        z = sc.operators(site, 4e-3, display_radius=1.0, loads="z")
        zc = 3 * np.arange(len(op.cand)) + 2
        assert z.loads == "z" and z.C.shape == op.C.shape and z.G.shape == op.G.shape
        np.testing.assert_allclose(z.C[:, zc], op.C[:, zc], rtol=0, atol=1e-10 * np.abs(ref.C).max())
        np.testing.assert_allclose(z.C[zc, :], op.C[zc, :], rtol=0, atol=1e-10 * np.abs(ref.C).max())
        np.testing.assert_allclose(z.G[:, zc], op.G[:, zc], rtol=0, atol=1e-6 * np.abs(ref.G).max())
        np.testing.assert_allclose(z.R[:, zc], op.R[:, zc], rtol=0, atol=1e-10 * np.abs(ref.R).max())
        xy = np.setdiff1d(np.arange(3 * len(op.cand)), zc)
        assert not z.C[np.ix_(xy, xy)].any() and not z.G[:, xy].any()  # not formed, and marked so
        R8 = 4e-3
        ms1 = MeshSpec(size_local=2.0e-3, contact_radius=4e-3, sites=(site,))
        with pytest.raises(ConfigError, match="fe.loads"):
            Phantom(ph, SphereProbe(R8), ms1, ContactOptions(friction=0.3, viscoelastic=False), fe=z)
        with pytest.raises(ConfigError, match="fe.loads"):
            Phantom(ph, SphereProbe(R8), ms1, ContactOptions(friction=0.0, geometry="current", viscoelastic=False), fe=z)
        # a frictionless indentation on either operator: the same forces (1.5 mm, 10 steps)
        forces = []
        for fe in (op, z):
            pz = Phantom(ph, SphereProbe(R8), ms1, ContactOptions(friction=0.0, viscoelastic=False), fe=fe)
            for k in range(1, 11):
                r = pz.step([site[0], site[1], R8 - 1.5e-3 * k / 10])
            forces.append(np.concatenate([r.force_on_probe, r.torque_on_probe, r.base_force, r.base_torque,
                                          [r.max_indentation, r.n_active]]))
        assert forces[0][2] > 0.05 and forces[0][-1] > 10  # a real contact patch
        np.testing.assert_allclose(forces[1], forces[0], rtol=1e-9, atol=1e-12 * abs(forces[0][2]))
        # forward substitutions only (C = Y^T Y; R from equilibrium; G formed on first use): the same operators
        fw = sc.operators(site, 4e-3, display_radius=1.0, solve="forward")
        assert type(fw).__name__ == "SiteFE" and fw._G is None  # G not formed yet
        np.testing.assert_allclose(fw.C, op.C, rtol=0, atol=1e-12 * np.abs(ref.C).max())
        np.testing.assert_allclose(fw.R, op.R, rtol=0, atol=1e-12 * np.abs(ref.R).max())  # FE reactions = statics
        np.testing.assert_allclose(fw.G, op.G, rtol=0, atol=1e-6 * np.abs(ref.G).max())
        zz = sc.operators(site, 4e-3, display_radius=1.0, loads="zz")  # vertical loads, vertical rows only
        np.testing.assert_allclose(zz.C[np.ix_(zc, zc)], op.C[np.ix_(zc, zc)], rtol=0, atol=1e-12 * np.abs(ref.C).max())
        assert not np.delete(zz.C, zc, axis=0).any() and zz.loads == "zz"
        np.testing.assert_allclose(zz.R[:, zc], op.R[:, zc], rtol=0, atol=1e-12 * np.abs(ref.R).max())
        with pytest.raises(ConfigError, match="solve"):
            sc.operators(site, 4e-3, loads="zz", solve="full")
        with pytest.raises(ConfigError, match="fe.loads"):
            Phantom(ph, SphereProbe(R8), ms1, ContactOptions(friction=0.3, viscoelastic=False), fe=zz)
        pz = Phantom(ph, SphereProbe(R8), ms1, ContactOptions(friction=0.0, viscoelastic=False), fe=zz)
        for k in range(1, 11):  # off the site by 0.3 mm: an asymmetric patch
            r = pz.step([site[0] + 3e-4, site[1], R8 - 1.5e-3 * k / 10])
        pf = Phantom(ph, SphereProbe(R8), ms1, ContactOptions(friction=0.0, viscoelastic=False), fe=op)
        for k in range(1, 11):
            rf = pf.step([site[0] + 3e-4, site[1], R8 - 1.5e-3 * k / 10])
        # the vertical force, base wrench, active set and indentation of the full operator (the probe torque
        # reads the lateral displacements that "zz" does not form: not compared)
        for a, b in ((r.force_on_probe, rf.force_on_probe), (r.base_force, rf.base_force), (r.base_torque, rf.base_torque)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * abs(rf.force_on_probe[2]))
        assert (r.n_active, r.max_indentation) == (rf.n_active, rf.max_indentation) and rf.n_active > 10
        late = sc.operators((-0.005, 0.002), 4e-3, loads="zz")
        local = sc.operators((-0.005, 0.002), 4e-3)  # another site, the local surface only
        assert len(local.top_nodes) < len(ref.top_nodes) and local.G.shape == (3 * len(local.top_nodes), 3 * len(local.cand))
        with pytest.raises(ConfigError, match="site"):
            sc.operators((0.024, 0.0), 4e-3)  # closer to the edge than the contact radius
    finally:
        sc.close()
    with pytest.raises(ConfigError, match="SiteCondenser"):
        late.G  # a lazy G after the condenser's factorisation was freed: an error naming it


def test_raster_finds_one_large_shallow_nodule(tmp_path):
    kind = get_trial_kind("global_palpation")
    p = kind.params_model.model_validate(
        {"nodules": [{"x_mm": 5.0, "y_mm": -4.0, "depth_mm": 3.0, "diameter_mm": 12.0}], "strategy": "raster",
         "budget": 16, "size_mm": 40.0, "thickness_mm": 20.0, "mesh_size_mm": 2.0})
    res = kind.run_fn(p, np.random.default_rng(0), TrialContext("t0", 0, 1, 0, None, None, tmp_path))
    s = {k: v[0] for k, v in res.scalars.items()}
    # "found by the raster at a fine budget" (issue 16): a 4 x 4 raster, probes ~10 mm apart, closer than
    # the 12 mm disc is wide, so the map can delimit it. Measured (session 6, 'reference' rule): found,
    # 0.95 mm from its centre, cell sensitivity 0.964, specificity 0.963. At 9 probes (13 mm apart, wider
    # than the disc) the same rule gave sensitivity 1.0 but specificity 0.81: a coarse raster cannot
    # delimit the disc, which is why the test runs at the fine budget rather than with a looser bound.
    assert s["n_found"] == 1 and s["n_nodules"] == 1 and s["n_false"] == 0
    assert s["localisation_error_mm"] < 2.0 and s["sensitivity"] > 0.85 and s["specificity"] > 0.85
    E = res.arrays["estimator/probes/E"].data
    F, Ft = res.arrays["estimator/probes/force"].data, res.arrays["ground_truth/probes/force"].data
    assert len(E) == 16 and np.all(np.abs(F - Ft) < 0.02)  # Nano17 reads the FE force within its noise
    # the probe nearest the nodule reads stiffer than the median (RTV615 under 3 mm of RTV6166)
    x, y = res.arrays["estimator/probes/x"].data, res.arrays["estimator/probes/y"].data
    near = int(np.argmin(np.hypot(x - 0.005, y + 0.004)))
    assert E[near] > 1.2 * np.median(E)
    with pytest.raises(ValueError, match="budget"):
        kind.params_model.model_validate({"budget": 2})


def test_ar_palpation_as_the_local_measurement(tmp_path):
    """measurement = "ar": seed 001's AR palpation by the arm at each site (friction, relaxation); the
    site over the nodule reads stiffest, and a nodule-free site reads near the layer's reference."""
    from palpsim.experiments.global_palpation.trial import reference_stiffness

    kind = get_trial_kind("global_palpation")
    p = kind.params_model.model_validate(
        {"nodules": [{"x_mm": 5.0, "y_mm": -4.0, "depth_mm": 3.0, "diameter_mm": 12.0}], "strategy": "raster",
         "budget": 4, "size_mm": 40.0, "thickness_mm": 20.0, "mesh_size_mm": 2.0, "measurement": "ar",
         "ar_duration_s": 2.0})
    res = kind.run_fn(p, np.random.default_rng(0), TrialContext("t0", 0, 1, 0, None, None, tmp_path))
    E = res.arrays["estimator/probes/E"].data
    x, y = res.arrays["estimator/probes/x"].data, res.arrays["estimator/probes/y"].data
    assert len(E) == 4 and np.all(np.isfinite(E)) and "AR palpation" in res.attrs["measurement"]
    near = int(np.argmin(np.hypot(x - 0.005, y + 0.004)))
    far = int(np.argmax(np.hypot(x - 0.005, y + 0.004)))
    assert E[near] == E.max() and E[near] > 1.2 * E[far]
    assert 0.6 < E[far] / reference_stiffness(p) < 1.6, (E, reference_stiffness(p))
    with pytest.raises(ValueError, match="measurement"):
        kind.params_model.model_validate({"measurement": "tap"})
