"""Global palpation building blocks: layout sampler, planners, map metrics (no FE here)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.search import (GPPlanner, LayoutRanges, Probe, RasterPlanner, Region, detect, evaluate,
                            layout_phantom, make_planner, nodules_from_dicts, reference_mask, sample_layout,
                            stiffness_map, truth_mask)
from palpsim.tissue.spec import Nodule, PhantomSpec

BOX = PhantomSpec(shape="box", size_x=0.060, size_y=0.060, thickness=0.030, material="rtv6166")


def test_layout_sampler_respects_ranges_and_never_overlaps():
    r = LayoutRanges()
    counts = set()
    for seed in range(200):
        lay = sample_layout(np.random.default_rng(seed), BOX, r)
        counts.add(len(lay))
        assert r.n_min <= len(lay) <= r.n_max
        for n in lay:
            assert r.diameter_min <= n.diameter <= r.diameter_max and r.depth_min <= n.depth <= r.depth_max
            assert BOX.contains_xy(n.x, n.y, margin=0.5 * n.diameter + r.edge_margin)
        for i, a in enumerate(lay):
            for b in lay[:i]:
                assert math.dist(a.centre, b.centre) > 0.5 * (a.diameter + b.diameter) + r.min_gap
        layout_phantom(BOX, lay)  # the phantom's own validation accepts every layout
    assert counts == {1, 2, 3, 4}
    a = sample_layout(np.random.default_rng(5), BOX)
    assert a == sample_layout(np.random.default_rng(5), BOX)
    with pytest.raises(ConfigError, match="layout"):
        sample_layout(np.random.default_rng(0), BOX, LayoutRanges(n_min=20, n_max=20, diameter_min=14e-3))
    with pytest.raises(ConfigError, match="layout.depth_max"):
        LayoutRanges(depth_min=5e-3, depth_max=4e-3)
    got = nodules_from_dicts([{"x_mm": 5, "y_mm": -3, "depth_mm": 4, "diameter_mm": 10}])
    assert got == (Nodule(0.010, 0.004, 0.005, -0.003, "rtv615"),)
    with pytest.raises(ConfigError, match=r"nodules\[0\]"):
        nodules_from_dicts([{"x_mm": 5, "y_mm": -3, "depth_mm": 4}])


REGION = Region(-0.02, 0.02, -0.02, 0.02)


def _field(x, y, nod=Nodule(0.010, 0.004, 0.006, -0.004), base=15e3, bump=20e3):
    """Synthetic stiffness: a smooth bump over a nodule's disc (stand-in for eq. 2 E)."""
    r2 = (x - nod.x) ** 2 + (y - nod.y) ** 2
    return base + bump * np.exp(-r2 / (2 * (0.5 * nod.diameter) ** 2 / 2))


def _run(planner, budget, f=_field):
    planner.reset(REGION, budget, np.random.default_rng(0))
    hist = []
    while (s := planner.propose(hist)) is not None:
        hist.append(Probe(s[0], s[1], float(f(*s))))
    return hist


def test_hand_made_map_metrics():
    xs = ys = (np.arange(40) + 0.5) * 1e-3 - 0.02
    nod = [Nodule(0.010, 0.004, 0.005, 0.0), Nodule(0.006, 0.004, -0.010, -0.010)]
    truth = truth_mask(nod, xs, ys)
    gx, gy = np.meshgrid(xs, ys)
    mean = np.full(truth.shape, 10.0)
    # the first nodule mapped exactly, a false spot far from both, the second missed
    mean[(gx - 0.005) ** 2 + gy**2 <= 0.005**2] = 30.0
    mean[(gx + 0.015) ** 2 + (gy - 0.015) ** 2 <= 0.002**2] = 30.0
    dets = detect(mean, xs, ys, level=20.0)
    assert len(dets) == 2 and abs(dets[0].x - 0.005) < 1e-4 and abs(dets[0].y) < 1e-4
    assert dets[0].diameter == pytest.approx(0.010, rel=0.1)
    m = evaluate(dets, nod, mean > 20.0, truth)
    c = m["cells"]
    assert c["tp"] == int(((gx - 0.005) ** 2 + gy**2 <= 0.005**2).sum()) and c["fn"] == int(truth.sum()) - c["tp"]
    assert m["sensitivity"] == pytest.approx(c["tp"] / truth.sum())
    assert m["specificity"] == pytest.approx(1 - c["fp"] / (~truth).sum()) and c["fp"] > 0
    assert (m["n_found"], m["n_nodules"], m["n_false"]) == (1, 2, 1)
    assert m["localisation_error_mm"] < 0.1
    assert evaluate([], [], np.zeros((2, 2), bool), np.zeros((2, 2), bool))["sensitivity"] is None


def test_reference_rule_on_a_hand_made_map():
    """The 'reference' detection rule cell by cell: (mean - E_ref) / sqrt(std^2 + (u E_ref)^2) > z."""
    xs = ys = (np.arange(40) + 0.5) * 1e-3 - 0.02
    gx, gy = np.meshgrid(xs, ys)
    ref, u, z = 16e3, 0.05, 1.96  # threshold at std -> 0: 16 kPa x 1.098 = 17.57 kPa
    mean = np.full(gx.shape, 16.4e3)  # nodule-free cells read 2.5 % above the reference: never detected
    std = np.full(gx.shape, 200.0)
    a = (gx - 0.005) ** 2 + gy**2 <= 0.004**2  # a nodule read 30 % high with a certain map: detected
    mean[a], std[a] = 20.8e3, 300.0
    b = (gx + 0.012) ** 2 + (gy + 0.012) ** 2 <= 0.003**2  # as high, but unprobed (std 3 kPa): not detected
    mean[b], std[b] = 20.8e3, 3000.0
    c = (gx + 0.012) ** 2 + (gy - 0.012) ** 2 <= 0.003**2  # 8 % high with a certain map: below u z, not detected
    mean[c], std[c] = 17.3e3, 50.0
    mask = reference_mask(mean, std, ref, u, z)
    # by hand: a: (20.8 - 16) / sqrt(0.3^2 + 0.8^2) = 5.6 > 1.96; b: 4.8 / sqrt(3^2 + 0.8^2) = 1.55;
    # c: 1.3 / sqrt(0.05^2 + 0.8^2) = 1.62; elsewhere 0.4 / sqrt(0.2^2 + 0.8^2) = 0.49
    np.testing.assert_array_equal(mask, a)
    m0 = reference_mask(mean, std, ref, 0.0, z)  # u = 0: the certain 8 % is a nodule, the unprobed one still not
    assert m0[c].all() and not m0[b].any()
    nod = [Nodule(0.008, 0.004, 0.005, 0.0), Nodule(0.006, 0.004, -0.012, -0.012)]
    dets = detect(mean, xs, ys, ref, mask=mask)
    assert len(dets) == 1 and abs(dets[0].x - 0.005) < 1e-4 and abs(dets[0].y) < 1e-4
    m = evaluate(dets, nod, mask, truth_mask(nod, xs, ys))
    assert (m["n_found"], m["n_false"]) == (1, 0) and m["specificity"] == 1.0
    assert m["sensitivity"] == pytest.approx(a.sum() / truth_mask(nod, xs, ys).sum())
    with pytest.raises(ConfigError, match="rel_uncertainty"):
        reference_mask(mean, std, ref, -0.1)
    with pytest.raises(ConfigError, match="reference"):
        reference_mask(mean, std, 0.0, 0.05)


def test_raster_covers_budget_and_finds_a_large_nodule_at_a_fine_budget():
    for budget in (10, 20, 30, 50):
        h = _run(RasterPlanner(), budget)
        pts = np.array([[p.x, p.y] for p in h])
        assert len(h) == budget and len({tuple(p) for p in pts}) == budget
        assert np.all((pts[:, 0] > REGION.x0) & (pts[:, 0] < REGION.x1) & (pts[:, 1] > REGION.y0) & (pts[:, 1] < REGION.y1))
    h = _run(RasterPlanner(), 50)
    xs, ys, mu, sd = stiffness_map(h, REGION)
    dets = detect(mu, xs, ys, level=1.3 * np.median([p.value for p in h]))
    nod = Nodule(0.010, 0.004, 0.006, -0.004)
    m = evaluate(dets, [nod], mu > 1.3 * np.median([p.value for p in h]), truth_mask([nod], xs, ys))
    assert m["n_found"] == 1 and m["localisation_error_mm"] < 2.0 and sd.max() > 0
    # a coarse raster (4 probes, ~20 mm apart) does not resolve it: the check can fail
    h4 = _run(RasterPlanner(), 4)
    xs, ys, mu, _ = stiffness_map(h4, REGION)
    lvl = 1.3 * np.median([p.value for p in h4])
    assert evaluate(detect(mu, xs, ys, lvl), [nod], mu > lvl, truth_mask([nod], xs, ys))["n_found"] == 0


def test_gp_planner_samples_the_boundary_and_never_repeats():
    h = _run(GPPlanner(n_init=6), 20)
    pts = np.array([[p.x, p.y] for p in h])
    assert len(h) == 20 and len({(round(x, 6), round(y, 6)) for x, y in pts}) == 20
    nod = Nodule(0.010, 0.004, 0.006, -0.004)
    d = np.hypot(pts[6:, 0] - nod.x, pts[6:, 1] - nod.y)
    # after the initial raster, most probes go near the nodule (within 2 radii), not uniformly
    assert np.mean(d < 2 * 0.5 * nod.diameter + 2e-3) > 0.5, d
    xs, ys, mu, _ = stiffness_map(h, REGION)
    lvl = 1.3 * np.median([p.value for p in h])
    m = evaluate(detect(mu, xs, ys, lvl), [nod], mu > lvl, truth_mask([nod], xs, ys))
    assert m["n_found"] == 1 and m["localisation_error_mm"] < 2.0
    with pytest.raises(ConfigError, match="strategy"):
        make_planner("bayes")
    with pytest.raises(ConfigError, match="gp.factor"):
        GPPlanner(factor=0.5)


def test_a_users_planner_plugs_in(root, monkeypatch):
    import importlib

    monkeypatch.syspath_prepend(str(root / "examples"))
    mod = importlib.import_module("custom_planner")
    from palpsim.experiments.global_palpation.trial import GlobalPalpationParams

    assert GlobalPalpationParams(strategy="hill_climb").strategy == "hill_climb"
    with pytest.raises(ValueError, match="strategy"):
        GlobalPalpationParams(strategy="nope")
    h = _run(make_planner("hill_climb"), 24)
    nod = Nodule(0.010, 0.004, 0.006, -0.004)
    best = max(h, key=lambda p: p.value)
    assert len(h) == 24 and math.hypot(best.x - nod.x, best.y - nod.y) < 2e-3  # climbed onto the nodule
    assert isinstance(mod.HillClimbPlanner(), mod.HillClimbPlanner)


def test_report_counts_found_nodules_by_size_and_depth():
    """The report's found-by-size table uses the trials' one-to-one matching: two detections
    on one small nodule find it once; a large deep nodule without a detection is missed."""
    from palpsim.experiments.global_palpation.report import _found_by_size

    nod = np.array([[0.0, 0.0, 0.003, 0.004],      # x, y, top depth, diameter [m]: small, shallow
                    [0.015, 0.0, 0.006, 0.013]])   # large, deep
    det = np.array([[0.0005, 0.0, 0.004], [-0.0005, 0.0, 0.004],  # both within r + 2 mm of the first
                    [0.0, 0.012, 0.004]])                         # 12 mm off: matches nothing
    rows = [{"strategy": "gp", "budget": 10, "a": {"ground_truth/nodules": nod, "estimator/detections": det}},
            {"strategy": "gp", "budget": 10, "a": {"ground_truth/nodules": nod[1:], "estimator/detections": det[:0]}}]
    (t,) = _found_by_size(rows)
    f = t["found"]
    assert (t["strategy"], t["budget"]) == ("gp", 10)
    assert f["< 6 mm"] == {"found": 1, "present": 1} and f[">= 12 mm"] == {"found": 0, "present": 2}
    assert f["top < 5 mm deep"] == {"found": 1, "present": 1} and f["top >= 5 mm deep"] == {"found": 0, "present": 2}
    assert f["6-9 mm"] == {"found": 0, "present": 0}


def test_map_surface_mesh_covers_the_grid_with_a_colour_ramp():
    """The Rerun map over the top surface: one vertex per cell at z = lift, two triangles per
    grid square (all inside the grid, none degenerate), min blue -> max yellow."""
    from palpsim.experiments.global_palpation.trial import map_surface_mesh

    xs, ys = np.linspace(-0.01, 0.01, 5), np.linspace(-0.02, 0.02, 4)
    v = np.add.outer(ys, xs)  # (4, 5), increasing in x and y
    verts, tris, col = map_surface_mesh(xs, ys, v, lift=2e-4)
    assert verts.shape == (20, 3) and np.all(verts[:, 2] == 2e-4)
    assert tris.shape == (2 * 3 * 4, 3) and tris.min() == 0 and tris.max() == 19
    area = 0.5 * np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]])[:, 2]
    assert np.allclose(area, 0.5 * 0.005 * (0.04 / 3))  # every triangle half a grid square, same orientation
    assert tuple(col[0]) == (40, 30, 120) and tuple(col[-1]) == (250, 230, 30) and col.dtype == np.uint8
    with pytest.raises(ConfigError):
        map_surface_mesh(xs, ys, v.T)
