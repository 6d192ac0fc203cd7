"""arm_oct_training + oct_ar_palpation (issue 8): AR palpation on the OCT force estimate.

One short training campaign (1 site, 0.5 mm steps to 3 mm, frictionless for speed) and
one short OCT-driven palpation trial on it (1.6 s: first indentation to 2 mm, the AR init
increments and a few 120 ms iterations). Measured: r(OCT, Nano17) = 0.977, RMSE 23.5 mN.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from palpsim.campaign.spec import campaign_from_dict
from palpsim.campaign.runner import run_campaign
from palpsim.campaign.trials import TrialContext, get_trial_kind
from palpsim.errors import ConfigError
from palpsim.trials import oct_palpation as op

TRAIN = {"location": "none", "friction": 0.0, "step_mm": 0.5, "max_depth_mm": 3.0, "return_mm": 2.0,
         "move_ms": 30.0, "hold_ms": 40.0, "scan_after_ms": 20.0, "scans_per_pose": 1, "lateral_range_mm": 0.0}


@pytest.fixture(scope="module")
def training(tmp_path_factory):
    out = tmp_path_factory.mktemp("oct_train")
    camp = campaign_from_dict({"name": "t", "seed": 4, "trial": "arm_oct_training",
                               "imports": ["palpsim.trials.oct_palpation"], "base": TRAIN,
                               "sweep": {"site_dy_mm": [0.0]}}, base_dir=out)
    r = run_campaign(camp, out / "run", workers=1, progress=False)
    assert r.n_ok == 1
    return out / "run"


def test_kinds_params_and_pattern_timing(tmp_path):
    assert get_trial_kind("arm_oct_training").params_model is op.ArmOCTTrainingParams
    kind = get_trial_kind("oct_ar_palpation")
    (tmp_path / "manifest.json").write_text("{}")
    p = kind.params_model.model_validate(
        {"training": "manifest.json", "case": {"location": "d9", "strategy": "combined", "force_source": "ft"}},
        context={"base_dir": str(tmp_path)})
    assert (p.location, p.strategy, p.force_source, p.pattern, p.period_ms) == ("d9", "combined", "ft", "oct32", 20.0)
    with pytest.raises(ValidationError, match="force_source"):
        kind.params_model.model_validate({"training": "manifest.json", "location": "none", "force_source": "x"},
                                         context={"base_dir": str(tmp_path)})
    # 32 x 32 A-scans at 76 kA/s fit the 20 ms increment cycle; fast64 and the telesto pattern do not
    assert op.acquisition_s("oct32") == pytest.approx(1024 / 76e3) and op.acquisition_s("oct32") < 0.020
    assert op.acquisition_s("fast64") > 0.050
    with pytest.raises(ConfigError, match="period_ms"):
        op.OCTForceSource(None, None, None, 0.010, op.acquisition_s("oct32"), 0.0, None, None)
    d = op._depth_schedule(op.ArmOCTTrainingParams(location="none"))
    assert len(d) == 23 + 7 and max(d) == pytest.approx(5.75e-3) and d[-1] == pytest.approx(4.0e-3)


def test_training_labels_monotonic_features_finite(training):
    tr = op.load_arm_training(training / "manifest.json")
    X, y, depth = tr["X"], tr["y"], tr["depth"]
    assert X.shape == (len(y), 108) and np.all(np.isfinite(X))
    down = np.r_[True, np.diff(depth) > 0] & (np.arange(len(depth)) < int(np.argmax(depth)) + 1)
    assert np.all(np.diff(y[down]) > 0)  # Nano17 label grows with every 0.5 mm step down
    assert 0.2 < y.max() < 1.0  # N at 3 mm into RTV6166 with the 8 mm sphere (measured 0.33 N)
    dS = X[:, :36].mean(axis=1)
    assert np.all(np.diff(dS[down]) < 0)  # the surface beside the sphere goes down with it
    assert np.allclose(tr["y"], tr["true"], atol=0.03)  # labels track the FE force within the Nano17 noise


def test_short_oct_driven_palpation(training, tmp_path):
    p = op.OCTPalpationParams.model_validate(
        {"training": str(training / "manifest.json"), "location": "none", "strategy": "combined", "duration_s": 1.6,
         "friction": 0.0, "first_indentation_mm": 2.0, "max_depth_mm": 2.75, "fixed_depth_mm": 2.5},
        context={"base_dir": str(tmp_path)})
    res = op.run_oct_ar_palpation(p, np.random.default_rng(5), TrialContext("t0", 0, 1, 0, None, None, tmp_path))
    s = {k: v[0] for k, v in res.scalars.items()}
    assert res.attrs["stop_reason"] == "duration" and res.attrs["force_source"] == "oct"
    # it worked in contact: the 2 mm first indentation was reached and the tissue carried force
    # (the 6 mm / 10 N limits are enforced by the runner, so asserting them tests nothing)
    assert s["max_kinematic_indentation"] > 1.9e-3 and s["max_true_force"] > 0.05
    assert len(res.arrays["ft/nano17/force"].data) > 1500  # Nano17 recorded at 1 kHz as ground truth
    t = res.arrays["estimator/time"].data
    assert np.allclose(np.diff(t), 0.020, atol=1.5e-3)  # one volume per 20 ms
    assert s["estimate_rate_hz"] == pytest.approx(50.0, rel=0.02)
    assert len(res.arrays["controller/iterations/E"].data) >= 2
    e, f = res.arrays["estimator/force"].data, res.arrays["estimator/ft_force"].data
    assert s["corr_oct_vs_ft"] > 0.9 and np.corrcoef(e, f)[0, 1] == pytest.approx(s["corr_oct_vs_ft"])
    assert s["rmse_oct_vs_ft"] < 0.1  # N, over 0 ... ~0.3 N
