"""closed_loop_indentation: parameter checks, the estimator's contract, the report on a stored trial."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from palpsim.campaign.trials import TrialResult, get_trial_kind
from palpsim.errors import ConfigError
from palpsim.trials.closed_loop import ClosedLoopParams, OCTForceEstimator


def test_kind_registered_and_fields_checked(tmp_path):
    kind = get_trial_kind("closed_loop_indentation")
    assert kind.params_model is ClosedLoopParams
    f = tmp_path / "manifest.json"
    f.write_text("{}")
    ctx = {"base_dir": str(tmp_path)}
    p = ClosedLoopParams.model_validate({"training": "manifest.json"}, context=ctx)
    assert p.target_force_mN == 10.0 and p.period_ms == 120.0 and p.oct == "fast64"
    with pytest.raises(ValidationError, match="training"):
        ClosedLoopParams.model_validate({"training": "missing.json"}, context=ctx)
    with pytest.raises(ValidationError, match="oct"):  # telesto (216 ms per volume) does not fit 120 ms
        ClosedLoopParams.model_validate({"training": "manifest.json", "oct": "telesto"}, context=ctx)
    with pytest.raises(ValidationError, match="target_force_mN"):
        ClosedLoopParams.model_validate({"training": "manifest.json", "target_force_mN": -1.0}, context=ctx)


def test_estimator_needs_reference_and_interpolates():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20, 108))
    y = np.linspace(0.0, 0.02, 20)
    est = OCTForceEstimator(X, y, (128e-6, 128e-6, 5e-6), spread=1.0)
    with pytest.raises(ConfigError, match="reference"):
        est.estimate(np.zeros((64, 64, 32)))
    # the GRNN part: a training pattern maps near its own label, inside the label range
    pred = est.model.predict(X[[3, 17]])
    assert np.all((pred >= y.min()) & (pred <= y.max()))
    assert abs(pred[1] - y[17]) < abs(pred[1] - y[3])


def test_report_on_stored_trial(tmp_path):
    from palpsim.campaign.store import write_trial
    from palpsim.report.closed_loop import write_report

    t = np.arange(1, 11) * 0.12
    F = 0.01 * (1 - np.exp(-t / 0.3))
    res = TrialResult()
    res.attrs["stop_reason"] = "complete"
    res.add("estimator/time", t, "s")
    res.add("estimator/force", F + 5e-4, "N")
    res.add("estimator/nano43_force", F, "N")
    res.add("estimator/true_force", F - 5e-4, "N")
    res.add("ground_truth/time", t, "s")
    res.add("ground_truth/force_magnitude", F, "N")
    res.add("controller/time", t, "s")
    res.add("controller/depth", 1e-4 * np.arange(10), "m")
    for k, v in {"target_force": 0.01, "rmse_oct_vs_nano43": 5e-4, "rmse_oct_vs_true": 1e-3,
                 "hold_mean_true_force": 0.0095, "hold_error_true": -5e-4, "max_true_force": 0.0099}.items():
        res.add_scalar(k, v, "N")
    (tmp_path / "trials").mkdir()
    (tmp_path / "training.json").write_text("{}")  # the loader re-validates the params: training must exist
    meta = {"trial_id": "t0", "index": 0, "campaign": "c", "kind": "closed_loop_indentation", "seed": 1,
            "repetition": 0, "status": "ok", "reason": "", "failure_type": "", "traceback": "",
            "params": {"training": "training.json"},
            "point": {}, "identity": {}, "wall_s": 1.0, "started_utc": "", "finished_utc": "",
            "palpsim_version": "0", "pid": 0}
    write_trial(tmp_path / "trials" / "t0.h5", meta, res)
    s = write_report(tmp_path, tmp_path / "report")
    assert s["n_trials_ok"] == 1
    assert s["rmse_oct_vs_nano43_mN"] == pytest.approx(0.5)
    assert (tmp_path / "report" / "closed_loop_0.png").is_file()
    assert "RMSE OCT vs Nano43" in (tmp_path / "report" / "report.md").read_text()


def test_training_adds_zero_force_samples_and_normal_label(tmp_path):
    """load_training: P1..PN plus one zero-force sample per set (depth 0); label "normal" is
    -Fz of the tared Nano43, "magnitude" |F|."""
    from palpsim.campaign.store import write_trial
    from palpsim.trials.closed_loop import load_training

    (tmp_path / "trials").mkdir()
    rng = np.random.default_rng(0)
    for k in range(2):
        F = np.zeros((4, 3))
        F[:, 2] = -1e-3 * np.arange(4)  # pressing down reads Fz < 0 (ATI convention)
        F[:, 0] = 2e-4
        res = TrialResult()
        X = rng.normal(size=(3, 108))
        res.add("features/A", X[:, :36], "m")
        res.add("features/B", X[:, 36:], "1")
        res.add("features/C", X, "m")
        for fs, n in (("A", 36), ("B", 72), ("C", 108)):
            res.add(f"features/{fs}_zero", np.zeros((1, n)), "1")
        res.add("ft/nano43/force", F, "N", columns="x,y,z")
        res.add("ft/nano43/force_magnitude", np.linalg.norm(F, axis=1), "N")
        res.add("ft/nano43/zero_force", np.array([[3e-4, 0.0, 1e-4]]), "N", columns="x,y,z")
        write_trial(tmp_path / "trials" / f"t{k}.h5",
                    {"trial_id": f"t{k}", "status": "ok", "params": {"E_kpa": 38.0, "trajectory": "downwards",
                                                                     "set_index": k, "step_mm": 0.1}}, res)
    tr = load_training(tmp_path, zero_samples=True, label="normal")
    assert tr["n_zero"] == 2 and tr["X"]["C"].shape == (8, 108)
    np.testing.assert_allclose(tr["y"], [1e-3, 2e-3, 3e-3] * 2 + [-1e-4, -1e-4])
    np.testing.assert_allclose(tr["depth"][-2:], 0.0)
    mag = load_training(tmp_path, zero_samples=False, label="magnitude")
    assert mag["n_zero"] == 0 and len(mag["y"]) == 6 and mag["y"][0] == pytest.approx(np.hypot(2e-4, 1e-3))
    with pytest.raises(ConfigError, match="label"):
        load_training(tmp_path, label="fz")


def test_scalar_depth_features():
    """A_depth: one feature, the deepest block of A (-min dS); C: the 108 paper features."""
    from palpsim.trials.closed_loop import closed_loop_features

    A = np.array([[-1e-5, -3e-5, 2e-6] + [0.0] * 33, [0.0] * 36])
    ds = {"X": {"A": A, "C": np.hstack([A, np.ones((2, 72))])}}
    np.testing.assert_allclose(closed_loop_features(ds, "A_depth"), [[3e-5], [0.0]])
    assert closed_loop_features(ds, "C").shape == (2, 108)
    with pytest.raises(ConfigError, match="features"):
        closed_loop_features(ds, "B")
    with pytest.raises(ConfigError, match="features"):
        OCTForceEstimator(A[:, :1], np.zeros(2), (1e-4, 1e-4, 5e-6), spread=1.0, features="D")
