"""The konstantinova2017_palpation trial kind: parameters, one short trial, the case table."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from palpsim.campaign.trials import TrialContext, get_trial_kind
from palpsim.trials.konstantinova2017 import KonstantinovaParams, run_konstantinova2017


def test_kind_registered_and_case_table():
    kind = get_trial_kind("konstantinova2017_palpation")
    p = kind.params_model.model_validate({"case": {"location": "d3", "strategy": "lateral_only"}})
    assert (p.location, p.strategy) == ("d3", "lateral_only")
    with pytest.raises(ValidationError, match="location"):
        KonstantinovaParams(location="d4")


def test_short_static_trial(tmp_path):
    from palpsim.contact_theory import dimitriadis_factor, sneddon_sphere_force
    from palpsim.materials import MATERIALS
    from palpsim.tissue.spec import konstantinova2017_phantom

    out = {}
    for loc in ("none", "d9"):
        p = KonstantinovaParams(location=loc, strategy="static", friction=0.0, static_depth_mm=2.0)
        ctx = TrialContext("t0", 0, 1, 0, None, None, tmp_path)
        out[loc] = res = run_konstantinova2017(p, np.random.default_rng(1), ctx)
        assert res.attrs["stop_reason"] == "complete"
        assert res.scalars["max_true_indentation"][0] < 2.3e-3
    # nodule-free site: the force at the true depth lies between the exact sphere x bonded-layer
    # solution for the relaxed (E) and the instantaneous (E (1 + sum g)) RTV6166 modulus
    # (measured 0.187 N between 0.173 and 0.216 N at 2.10 mm)
    s = {k: v[0] for k, v in out["none"].scalars.items()}
    m, ph = MATERIALS["rtv6166"], konstantinova2017_phantom()
    d, R = s["max_true_indentation"], 4e-3
    lo, hi = (float(np.ravel(sneddon_sphere_force(E, m.nu, R, d) * dimitriadis_factor(R, d, ph.thickness))[0])
              for E in (m.E, m.E_instant))
    assert 0.97 * lo < s["max_true_force"] < 1.03 * hi, (lo, s["max_true_force"], hi)
    # the 9 mm RTV615 nodule 5 mm below stiffens the site (measured E_static 22.0 vs 18.2 kPa)
    assert out["d9"].scalars["E_static"][0] > 1.1 * s["E_static"]
    assert "ground_truth/force" in res.arrays and "ft/nano17/force" in res.arrays


def test_ar_mean_field_validated_and_passed():
    from palpsim.trials.konstantinova2017 import make_controller

    with pytest.raises(ValidationError, match="ar_mean"):
        KonstantinovaParams(location="d3", ar_mean="mean")
    with pytest.raises(ValidationError, match="ar_mean_window"):
        KonstantinovaParams(location="d3", ar_mean="running", ar_mean_window=1)
    for strategy in ("combined", "lateral_only", "normal_only"):
        c = make_controller(KonstantinovaParams(location="d3", strategy=strategy, ar_mean="running", ar_mean_window=7))
        assert (c.cfg.mode, c.cfg.ar_mean, c.cfg.ar_mean_window) == (strategy, "running", 7)


def test_init_field_validated_and_passed():
    from palpsim.trials.konstantinova2017 import make_controller

    with pytest.raises(ValidationError, match="init"):
        KonstantinovaParams(location="d3", init="surface")
    c = make_controller(KonstantinovaParams(location="d3", init="paper", static_depth_mm=5.0))
    assert (c.cfg.init, c.cfg.static_depth) == ("paper", 5.0e-3)
    assert (c.cfg.static_ramp_s, c.cfg.hold_s) == (2.0, 0.120)  # the static baseline's protocol


def test_resolved_depth_is_where_the_hertz_contact_spans_two_elements():
    from palpsim.contact_theory import hertz_contact_radius
    from palpsim.trials.konstantinova2017 import resolved_depth

    d = resolved_depth(1.5e-3, 4e-3)
    assert d == pytest.approx(0.5625e-3)
    assert 2 * hertz_contact_radius(4e-3, d) == pytest.approx(2 * 1.5e-3)  # diameter = two elements
    assert hertz_contact_radius(4e-3, 0.25e-3) == pytest.approx(1.0e-3)  # the 1 mm at 0.25 mm


def test_short_combined_trial_flags_unresolved_samples_and_names_contact_model(tmp_path):
    from palpsim.trials.konstantinova2017 import CONTACT_MODEL, make_controller

    assert make_controller(KonstantinovaParams(location="d3", filter_span=1)).cfg.settle_s == pytest.approx(1e-3)
    p = KonstantinovaParams(location="d9", strategy="combined", friction=0.0, duration_s=2.3, first_indentation_mm=0.5,
                            ar_mean="zero")
    ctx = TrialContext("t0", 0, 1, 0, None, None, tmp_path)
    res = run_konstantinova2017(p, np.random.default_rng(2), ctx)
    assert res.attrs["contact_model"] == CONTACT_MODEL
    a, sc = res.arrays, res.scalars
    ind = a["controller/iterations/indentation"].data
    f = a["controller/iterations/force"].data
    flag = a["controller/iterations/resolved"].data.astype(bool)
    assert len(ind) >= 8 and len(flag) == len(ind)  # every sample kept, flagged or not
    np.testing.assert_array_equal(flag, (ind >= sc["resolved_depth"][0]) & (f >= sc["force_resolution"][0]))
    assert sc["force_resolution"][0] == pytest.approx(1 / 320)
    assert sc["n_unresolved"][0] == np.sum(~flag)
    assert 0.0 <= sc["reached_fraction"][0] <= 1.0


def test_seed001_campaign_files_run_both_readings():
    from pathlib import Path

    from palpsim.campaign import load_campaign
    from palpsim.report.konstantinova2017 import reading_name

    root = Path(__file__).resolve().parents[1] / "scenes"
    for name, reps in (("konstantinova2017.toml", 5), ("konstantinova2017_reduced.toml", 2)):
        camp = load_campaign(root / name)
        ps = [camp.validated_params(t) for t in camp.trials]
        assert camp.spec.repetitions == reps
        ar = [p for p in ps if p.strategy in ("combined", "normal_only")]
        assert all(p.init == "paper" for p in ps)
        names = {reading_name(p.model_dump()) for p in ar}
        assert names == {"literal", "operating_force", "operating_force_ma1"}
        for reading in ("literal", "operating_force"):
            locs = {p.location for p in ar if p.strategy == "combined" and reading_name(p.model_dump()) == reading}
            assert locs == {"none", "d3", "d6", "d9", "d12", "d15"}
        assert {p.location for p in ps if p.strategy == "static"} == {"none", "d3", "d6", "d9", "d12", "d15"}


def test_bench_palpation_bad_reading_names_the_field():
    import subprocess
    import sys

    for args, field in ((["--ar-mean", "mean"], "--ar-mean"), (["--init", "surface"], "--init"),
                        (["--filter-span", "0"], "--filter-span")):
        out = subprocess.run([sys.executable, "-m", "palpsim.cli", "bench", "palpation", *args],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and field in out.stderr


def test_bench_palpation_repeats_report_median_best_spread_and_load(capsys):
    """`bench palpation --repeats 2`: the headline fields are the median run's, the best is
    no slower, both runs simulate the same trial (same seed: same steps and iterations)."""
    import argparse
    import json

    from palpsim.bench import palpation

    args = argparse.Namespace(json=True, duration_s=0.05, location="d9", strategy="combined", mesh_size_mm=1.5,
                              seed=0, ar_mean="zero", init="project", filter_span=21, breakdown=False,
                              repeats=2, warmup=0)
    assert palpation.run(args) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["runs"] == 2 and d["warmup"] == 0
    assert 0 < d["trial_wall_s_best"] <= d["trial_wall_s"] and d["realtime_factor_best"] >= d["realtime_factor"]
    assert d["step_ms_best"] <= d["step_ms"] and d["spread"] >= 0.0
    assert len(d["load_before"]) == 3 and len(d["load_after"]) == 3
    assert d["simulated_s"] > 0.05 and d["stop_reason"] == "duration"
    with pytest.raises(Exception, match="--repeats"):
        palpation.run(argparse.Namespace(**{**vars(args), "repeats": 0}))


def test_campaign_estimate_has_a_measured_rate_for_every_strategy_and_reading():
    """`campaign plan` rates every seed 001 case from the measured table: a strategy or AR
    reading without a rate is a KeyError here, not a silent guess; lateral-only (no AR) has one
    rate for all readings, and the finer mesh costs more."""
    from palpsim.control.ar_palpation import AR_MEANS
    from palpsim.experiments.konstantinova2017 import trial as k17

    for strategy in k17.STRATEGIES:
        for ar_mean in AR_MEANS:
            p = k17.KonstantinovaParams(location="d9", strategy=strategy, ar_mean=ar_mean)
            est = k17._estimate_s(p)
            assert est > 0.0
            fine = k17._estimate_s(p.model_copy(update={"mesh_size_mm": 1.0}))
            assert fine > est
    rates = {k17._wall_per_sim_s("lateral_only", a) for a in AR_MEANS}
    assert len(rates) == 1
    assert k17._wall_per_sim_s("combined", "running") == k17._wall_per_sim_s("combined", "initial")
