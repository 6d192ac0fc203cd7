"""otte2016_pose_set trial kind (one short set on a coarse FE phantom) and its report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydantic import ValidationError

from palpsim.errors import ConfigError

from palpsim.campaign.store import read_trial, write_trial
from palpsim.campaign.trials import TrialContext, TrialResult, get_trial_kind
from palpsim.report import otte2016 as report
from palpsim.trials.otte2016 import OtteParams, run_otte2016


def test_kind_registered_and_params_checked():
    assert get_trial_kind("otte2016_pose_set").params_model is OtteParams
    with pytest.raises(ConfigError, match="trial"):
        get_trial_kind("otte2016_pose_sets")
    with pytest.raises(ValidationError, match="set_index"):
        OtteParams(E_kpa=38.0, trajectory="forward5", set_index=5)  # Table I: 5 forward sets
    with pytest.raises(ValidationError, match="E_kpa"):
        OtteParams(E_kpa=40.0, trajectory="left")


def test_short_trial_stores_features_and_forces(tmp_path):
    from palpsim.viz.rerun import RerunSink
    from test_rerun import entities

    p = OtteParams(E_kpa=38.0, trajectory="downwards", n_poses=3, oct="fast64", mesh_size_mm=1.5)
    rrd = tmp_path / "t0.rrd"
    rec = RerunSink("save", str(rrd)).open("t0", trial_index=0)
    res = run_otte2016(p, np.random.default_rng(1), TrialContext("t0", 0, 1, 0, None, rec, tmp_path))
    rec.close()
    ents = entities(rrd)
    for e in ("/world/phantom/surface", "/world/instrument", "/oct/bscan", "/oct/volume",
              "/sensors/ft/nano43/force_magnitude"):
        assert e in ents and "sim_time" in ents[e][1], (e, sorted(ents))
    A = res.arrays
    assert A["features/A"].data.shape == (3, 36) and A["features/A"].units == "m"
    assert A["features/B"].data.shape == (3, 72) and A["features/C"].data.shape == (3, 108)
    assert A["ft/nano43/force"].data.shape == (4, 3) and A["ft/nano43/force"].units == "N"
    assert A["ground_truth/force"].units == "N" and A["poses/tip/position"].units == "m"
    Ft = A["ground_truth/force_magnitude"].data
    assert Ft[0] < 1e-3 and np.all(np.diff(Ft) > 0)  # P0 touches; downwards presses deeper
    depth = A["ground_truth/depth"].data
    tip_depth = A["poses/tip/depth"].data
    defl = A["poses/rod/deflection"].data
    assert depth[0] < 2e-5 and abs(tip_depth[0]) < 2e-5
    # compliant chain: 0.3 mm commanded = the tip's true depth + the rod's vertical bending
    bend_z = defl[-1, 2] - defl[0, 2]
    assert 0.0 < tip_depth[-1] < 0.15e-3 and bend_z > 0.1e-3
    assert tip_depth[-1] - tip_depth[0] + bend_z == pytest.approx(0.3e-3, rel=0.05)
    # force balance through the rod: the vertical FE force = vertical tip stiffness x bending
    from palpsim.scene import build_scene
    from palpsim.scenes.oct_indentation import rod_bending_stiffness

    k_v = rod_bending_stiffness(build_scene("oct_indentation").model)["k_tip_vertical"]
    Fz = A["ground_truth/force"].data[-1, 2]
    assert Fz == pytest.approx(k_v * bend_z, rel=0.1)
    assert A["poses/trocar/force"].data.shape == (4,)
    # the indentation shows up in the OCT features: dS < 0 (surface pushed down) in most blocks
    # of the last pose (the median: a few blocks at the bending rod's edge read the rod)
    assert np.median(A["features/A"].data[-1]) < 0
    assert "oct/volumes" not in A
    path = tmp_path / "t.h5"
    write_trial(path, {"trial_id": "t0", "status": "ok", "params": p.model_dump()}, res)
    td = read_trial(path)
    assert td.units["ft/nano43/force_magnitude"] == "N" and td.arrays["features/C"].shape == (3, 108)


def _synthetic_campaign(d, rng):
    """Trial files shaped like the kind's output (features + Nano43 labels), not physics."""
    (d / "trials").mkdir(parents=True)
    w = rng.normal(size=108)
    k = 0
    for E in (18.1, 38.0, 82.7):
        for traj in ("downwards", "forward10", "left"):
            for s in range(3):
                X = rng.normal(size=(10, 108)) * 0.1 + np.linspace(0, 1, 10)[:, None] * w[None, :]
                F = np.zeros((11, 3))
                F[1:, 2] = 2e-3 * np.arange(1, 11) * (E / 38.0) ** 0.5 + rng.normal(0, 2e-4, 10)
                res = TrialResult()
                res.add("features/A", X[:, :36], "m")
                res.add("features/B", X[:, 36:], "1")
                res.add("features/C", X, "m (first 36: dS), 1 (then dn_u, dn_v)")
                res.add("ft/nano43/force", F, "N", columns="x,y,z")
                res.add("ft/nano43/force_magnitude", np.linalg.norm(F, axis=1), "N")
                params = {"E_kpa": E, "trajectory": traj, "set_index": s}
                write_trial(d / "trials" / f"t{k:012x}.h5", {"trial_id": f"t{k:012x}", "status": "ok", "params": params}, res)
                k += 1


def test_report_on_synthetic_campaign(tmp_path):
    _synthetic_campaign(tmp_path, np.random.default_rng(0))
    out = tmp_path / "report"
    s = report.write_report(tmp_path, out, n_repeats=20)
    for f in ("report.md", "summary.json", "fig5_characteristic.png", "fig6_spread_search.png",
              "fig7_feature_sets.png", "fig8_leave_one_out.png", "fig9_per_modulus.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    j = json.loads((out / "summary.json").read_text())
    assert set(j["rmse_mN"]) == {"A", "B", "C"}
    assert set(j["rmse_per_modulus_mN"]) == {"18.1", "38.0", "82.7"}
    assert set(j["lomo_mN"]) == {"18.1", "38.0", "82.7"} and len(j["loto_mN"]) == 3
    assert 0.2 <= j["best_spread"] <= 5.0
    lo, hi = j["force_range_mN"]
    assert 0 < lo < hi < 40 and j["n_samples"] == 270
    assert s["rmse_mN"] == j["rmse_mN"]
    md = (out / "report.md").read_text()
    assert "| quantity | paper | source of the paper's number | simulation |" in md and "2.66" in md and "6.54" in md
    assert "Fig. 5 axis" in md and "leave-one-pose-set-out" in md and "tolerance" in md
    assert set(j["paired_difference_mN"]) == {"B-A", "C-B", "C-A"} and j["tolerance_mN"] == 0.3
    assert set(j["diagnostics_mN"]) == {"C_whole_field", "A_scalar_depth"}  # no FE arrays in the synthetic trials
    assert len(j["loso_mN"]) == 3 and j["loso_labels"] == [1, 2, 3]


def test_grnn_bench_reads_a_campaign_directory(tmp_path):
    from palpsim.bench.grnn import _load
    from palpsim.estimation.data import load_dataset
    from palpsim.trials.otte2016 import load_design

    _synthetic_campaign(tmp_path, np.random.default_rng(0))
    ds = load_design(tmp_path, feature_set="B")
    assert _load(tmp_path).X.shape == (len(ds.y), 108)  # bench grnn --data DIR: features C
    with pytest.raises(ConfigError, match="load_design"):
        load_dataset(tmp_path)  # the estimation layer reads design matrices, not campaigns
    collected = report.collect(tmp_path)
    np.testing.assert_array_equal(ds.X, collected["X"]["B"])
    np.testing.assert_array_equal(ds.y, collected["y"])
    assert len(set(ds.trajectory)) > 1 and len(ds.y) == len(ds.X)
