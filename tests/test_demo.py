"""`palpsim demo --size small`: the end-to-end run writes datasets, reports, recordings and a summary."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import h5py
import pytest


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    env = dict(os.environ)
    p = subprocess.run([sys.executable, "-m", "palpsim.cli", "demo", "--size", "small", "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, env=env, timeout=1200)
    return out, p


def test_demo_exits_ok_and_prints_table(demo):
    out, p = demo
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    for name in ("demo_otte2016", "demo_konstantinova2017", "demo_closed_loop_training", "demo_closed_loop"):
        assert name in p.stdout
    assert "RMSE OCT vs Nano43" in p.stdout and "total wall time" in p.stdout


def test_demo_dataset_and_reports(demo):
    out, _ = demo
    s = json.loads((out / "summary.json").read_text())
    for name, n in (("demo_otte2016", 4), ("demo_konstantinova2017", 4), ("demo_closed_loop", 1),
                    ("demo_oct_palpation", 6)):
        rows = list(csv.DictReader(open(out / name / "index.csv")))
        assert len(rows) == n and all(r["status"] == "ok" for r in rows), rows
        assert s["campaigns"][name]["ok"] == n
        rep = out / name / "report"
        assert (rep / "report.md").is_file() and (rep / "summary.json").is_file()
        assert list(rep.glob("*.png")), f"no figures in {rep}"
        with h5py.File(out / name / rows[0]["file"]) as f:
            assert f.attrs["complete"] == 1 and f.attrs["status"] == "ok"
    # the closed loops' own training campaigns (same rigs): data only, no report
    for name, n in (("demo_closed_loop_training", 10), ("demo_oct_palpation_training", 2)):
        rows = list(csv.DictReader(open(out / name / "index.csv")))
        assert len(rows) == n and all(r["status"] == "ok" for r in rows)
    camp = (out / "campaigns" / "demo_closed_loop.toml").read_text()
    assert "demo_closed_loop_training/manifest.json" in camp


def test_closed_loop_holds_target_within_safety(demo):
    out, _ = demo
    cl = json.loads((out / "demo_closed_loop" / "report" / "summary.json").read_text())
    t = cl["trials"][0]
    assert t["stop_reason"] == "complete"  # never hit the safety force limit
    assert t["max_true_mN"] < 40.0
    # held on the OCT estimate alone: the true force, as the Nano43 reads it (mean over the
    # hold), within 10 % of the target (issue 14); the FE force too
    assert abs(t["hold_mean_nano43_mN"] - t["target_mN"]) < 0.1 * t["target_mN"], t
    assert abs(t["hold_mean_true_mN"] - t["target_mN"]) < 0.1 * t["target_mN"], t
    # no boundary bias: the estimate on the undeformed surface (first period, at P0) reads ~0
    assert abs(t["estimate_at_p0_mN"]) < 1.0, t
    assert 0 < t["rmse_oct_vs_nano43_mN"] < 40.0
    md = (out / "demo_closed_loop" / "report" / "report.md").read_text()
    assert "RMSE OCT vs Nano43" in md


def test_rerun_recordings(demo):
    out, _ = demo
    rrd = list((out / "rerun").rglob("*.rrd"))
    assert len(rrd) >= 9  # one per trial
    assert (out / "demo.rrd").is_file() and (out / "demo.rrd").stat().st_size > 10_000
    from rerun import chunk as rrchunk

    reader = rrchunk.RrdReader(out / "demo.rrd")
    paths = {c.entity_path for c in reader.stream()}
    assert any(p.startswith("/estimator/demo_closed_loop") for p in paths), sorted(paths)[:20]
    assert any(p.startswith("/sensors/ft/demo_konstantinova2017") for p in paths)
    assert reader.blueprints(), "the default blueprint is stored with the recording"
    cl = list((out / "rerun" / "demo_closed_loop").glob("*.rrd"))
    assert len(cl) == 1 and "/estimator/force_oct" in {c.entity_path for c in rrchunk.RrdReader(cl[0]).stream()}


def test_demo_refuses_finished_out(demo):
    out, _ = demo
    p = subprocess.run([sys.executable, "-m", "palpsim.cli", "demo", "--size", "small", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--out" in p.stderr


def test_oct_driven_palpation_within_safety_and_side_by_side(demo):
    out, _ = demo
    s = json.loads((out / "demo_oct_palpation" / "report" / "summary.json").read_text())
    oct_trials = [t for t in s["trials"] if t["force_source"] == "oct"]
    assert len(oct_trials) == 3
    for t in s["trials"]:
        # ran to the end (duration / static complete), never a safety stop
        assert t["stop_reason"] in ("duration", "complete"), t
        # the OCT estimate follows the Nano17 (measured r = 0.98-0.99 in the small demo)
        assert t["corr_oct_vs_ft"] > 0.9 and 0 < t["rmse_oct_vs_ft"] < 0.2
    det = s["detection"]
    for src in ("oct", "ft"):
        assert det[src]["n_nodule"] == 1 and det[src]["n_free"] == 1
        # the rates are the threshold rule applied to the listed per-trial means
        tr = det[src]["trials"]
        assert all(t["nodule_predicted"] == (t["E_mean_kPa"] > det[src]["threshold_kPa"]) for t in tr)
        hit = [t["nodule_predicted"] for t in tr if t["nodule_true"]]
        ok_free = [not t["nodule_predicted"] for t in tr if not t["nodule_true"]]
        assert det[src]["sensitivity"] == pytest.approx(sum(hit) / len(hit))
        assert det[src]["specificity"] == pytest.approx(sum(ok_free) / len(ok_free))
    # on the Nano17 (the true force) the 9 mm nodule site reads stiffer than the nodule-free one
    ft = {t["location"]: t["E_mean_kPa"] for t in det["ft"]["trials"]}
    assert ft["d9"] > ft["none"], ft
    md = (out / "demo_oct_palpation" / "report" / "report.md").read_text()
    assert "OCT force vs F/T force" in md and "RMSE OCT-Nano17" in md


def _strict(const):
    raise ValueError(f"non-strict JSON constant {const}")


def test_every_json_written_is_strict(demo):
    """summary.json of each report and of the demo, manifest.json of each campaign: no NaN/inf."""
    out, _ = demo
    files = sorted(out.rglob("*.json"))
    names = {f.name for f in files}
    assert {"summary.json", "manifest.json"} <= names and len(files) >= 11, files
    for f in files:
        json.loads(f.read_text(), parse_constant=_strict)
    md = (out / "demo_konstantinova2017" / "report" / "report.md").read_text()
    assert "nan" not in md.lower().replace("nano", ""), "a table row for a location that was not run"
