"""The seed 001 report on stored synthetic trials: readings side by side, per-location numbers,
claims with the numbers they rest on, strict JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from palpsim.campaign.store import write_trial
from palpsim.campaign.trials import TrialResult
from palpsim.report.konstantinova2017 import reading_name, write_report

N_IT = 400  # 48 s of 120 ms iterations


def _meta(i, params, status="ok", rep=0):
    return {"trial_id": f"t{i:03d}", "index": i, "campaign": "c", "kind": "konstantinova2017_palpation", "seed": i,
            "repetition": rep, "status": status, "reason": "" if status == "ok" else "SimulationDiverged: contact residual inf",
            "failure_type": "" if status == "ok" else "diverged", "traceback": "", "params": params, "point": {},
            "identity": {}, "wall_s": 1.0, "started_utc": "", "finished_utc": "", "palpsim_version": "0", "pid": 0}


def _palp(E, depth, threshold, floor=None, reached=None, resolved=None):
    res = TrialResult()
    res.attrs.update(stop_reason="duration", contact_model="test_model")
    n = len(E)
    res.add("controller/iterations/time", 3.0 + 0.12 * np.arange(n), "s")
    res.add("controller/iterations/E", np.asarray(E, float), "Pa")
    res.add("controller/iterations/indentation", np.asarray(depth, float), "m")
    res.add("controller/iterations/force", np.full(n, 0.5), "N")
    res.add("controller/iterations/at_floor", np.zeros(n, np.int8) if floor is None else floor.astype(np.int8), "1")
    res.add("controller/iterations/at_cap", np.zeros(n, np.int8), "1")
    res.add("controller/iterations/reached", np.ones(n, np.int8) if reached is None else reached.astype(np.int8), "1")
    res.add("controller/iterations/resolved", np.ones(n, np.int8) if resolved is None else resolved.astype(np.int8), "1")
    res.add_scalar("E_threshold", threshold, "Pa")
    res.add_scalar("floor_hits", 0.0, "1")
    res.add_scalar("cap_hits", 0.0, "1")
    return res


def _static(E):
    res = TrialResult()
    res.attrs.update(stop_reason="complete", contact_model="test_model")
    res.add_scalar("E_static", E, "Pa")
    return res


def test_reading_names():
    assert reading_name({"ar_mean": "zero", "init": "paper"}) == "literal"
    assert reading_name({"ar_mean": "initial", "init": "paper", "filter_span": 1}) == "operating_force_ma1"
    assert reading_name({}) == "literal_project_init"  # the earlier campaigns' trials


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("camp")
    rng = np.random.default_rng(0)
    base = {"none": 16.5e3, "d3": 17e3, "d9": 19e3, "d12": 22e3, "d15": 25e3}
    i = 0
    for loc, Eb in base.items():
        for rep in range(5):
            write_trial(d / "trials" / f"t{i:03d}.h5", _meta(i, {"location": loc, "strategy": "static"}, rep=rep), _static(Eb))
            i += 1
            for ar_mean, scale, shift in (("zero", 10.0, -2e3), ("initial", 0.5, 1e3)):
                # operating force: variance grows with the nodule, mean above the baseline except at none
                sd = scale * (1.0 if loc == "none" else 2.0) * 1e3 ** 0.5 * (1 + rep * 0.01)
                mean = Eb + (shift if loc != "none" else -abs(shift))
                E = mean + rng.normal(0.0, sd, N_IT)
                depth = np.full(N_IT, 5e-3)
                floor = np.zeros(N_IT, bool)
                resolved = np.ones(N_IT, bool)
                if ar_mean == "zero":
                    depth[: N_IT // 4] = 0.25e-3
                    floor[: N_IT // 4] = True
                    resolved[: N_IT // 4] = False
                p = {"location": loc, "strategy": "combined", "ar_mean": ar_mean, "init": "paper"}
                write_trial(d / "trials" / f"t{i:03d}.h5", _meta(i, p, rep=rep),
                            _palp(E, depth, Eb * 0.99, floor=floor, resolved=resolved))
                i += 1
    for loc in ("d3", "d9"):
        for rep in range(3):
            for strat, ar_mean in (("lateral_only", "zero"), ("normal_only", "zero"), ("normal_only", "initial")):
                E = base[loc] - 500.0 + rng.normal(0.0, 10.0, N_IT)
                p = {"location": loc, "strategy": strat, "ar_mean": ar_mean, "init": "paper"}
                write_trial(d / "trials" / f"t{i:03d}.h5", _meta(i, p, rep=rep), _palp(E, np.full(N_IT, 5e-3), base[loc]))
                i += 1
    write_trial(d / "trials" / f"t{i:03d}.h5", _meta(i, {"location": "d12", "strategy": "combined", "ar_mean": "initial",
                                                       "init": "paper"}, status="failed"), None)
    s = write_report(d, d / "report")
    return d, s


def test_summary_readings_locations_and_strict_json(report):
    d, s = report
    text = (d / "report" / "summary.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert s["contact_model"] == "test_model"
    assert set(s["readings"]) == {"literal", "operating_force"}
    for name in ("literal", "operating_force"):
        locs = s["readings"][name]
        assert set(locs) == {"none", "d3", "d9", "d12", "d15"}  # d6 not run: left out
        for e in locs.values():
            for k in ("variance_kPa2", "std_kPa", "variance_late_kPa2", "difference_kPa", "floor_fraction",
                      "cap_fraction", "reached_fraction", "depth_median_mm"):
                assert k in e
            assert e["std_kPa"] == pytest.approx(math.sqrt(e["variance_kPa2"]), rel=0.05)
    lit = s["readings"]["literal"]["none"]
    assert lit["floor_fraction"] == pytest.approx(0.25)
    assert lit["unresolved_fraction"] == pytest.approx(0.25)  # flagged and counted
    assert lit["depth_median_mm"] == pytest.approx(5.0)
    assert s["readings"]["operating_force"]["d12"]["n_failed"] == 1
    assert s["n_trials_failed"] == 1
    # lateral_only has no AR: shared by both readings; reached is not defined there
    for name in ("literal", "operating_force"):
        lat = s["ablations"][name]["lateral_only"]["d3"]
        assert lat["n_trials"] == 3 and lat["reached_fraction"] is None


def test_claims_per_reading_with_their_numbers(report):
    _, s = report
    op, lit = s["claims"]["operating_force"], s["claims"]["literal"]
    assert op["holds"] == {"difference_negative_only_without_nodule": True, "variance_larger_for_big_nodules": True,
                           "combined_beats_either_alone": True}
    assert lit["holds"]["difference_negative_only_without_nodule"] is False
    ev = op["evidence"]["variance_larger_for_big_nodules"]
    w = ev["wilcoxon_rank_sum"]["none_vs_d12_d15"]
    assert w["n"] == [5, 10] and w["p"] < 0.05 and w["Z"] < 0
    assert "rank-sum" in ev["why"]
    assert "not positive" in lit["evidence"]["difference_negative_only_without_nodule"]["why"]
    cl = s["palpsim_metric_nodule_classifier"]
    assert "not a claim of the paper" in cl["what"] and set(cl) >= {"literal", "operating_force"}


def test_report_markdown_and_figures(report):
    d, _ = report
    md = (d / "report" / "report.md").read_text()
    assert "| claim | paper | literal | operating_force |" in md
    assert "palpsim metric (not a paper claim)" in md
    assert "Contact model: test_model" in md
    for f in ("e_vs_depth_operating_force.png", "fig11_stiffness_traces_literal.png", "fig12_variance_difference.png",
              "fig14_ablations.png", "fig15_scatter.png"):
        assert (d / "report" / f).is_file()
