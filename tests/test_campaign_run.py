"""Campaign execution: determinism over worker counts and schedulers, failures, SIGKILL + resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from palpsim.campaign import load_campaign, read_index, read_manifest, read_trial
from palpsim.campaign.runner import run_campaign
from palpsim.campaign.store import trial_status
from palpsim.cli import main
from palpsim.errors import ConfigError

# 8 trials of ~0.2 s each (online estimator on): long enough to kill a run part-way.
CAMPAIGN = """
name = "det"
seed = 11
trial = "hertz_analytic"
repetitions = 2
[base]
n_steps = 600
noise_N = 0.003
noise_Nm = 1e-5
online_fit = true
fit_window = 100
[sweep]
E_kpa = [18.1, 38.0]
depth_mm = [1.0, 2.0]
"""


@pytest.fixture(scope="module")
def cfile(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("cfg") / "det.toml"
    p.write_text(CAMPAIGN)
    return p


@pytest.fixture(scope="module")
def reference(cfile, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref1")
    r = run_campaign(load_campaign(cfile), out, workers=1, progress=False)
    assert (r.n_ok, r.n_failed) == (8, 0)
    return out


def trial_data(out: Path) -> dict:
    data = {}
    for p in sorted((out / "trials").glob("*.h5")):
        td = read_trial(p)
        data[td.attrs["trial_id"]] = (td.attrs["seed"], td.status, td.arrays, td.summary)
    return data


def assert_same_data(a: Path, b: Path) -> None:
    da, db = trial_data(a), trial_data(b)
    assert sorted(da) == sorted(db) and len(da) == 8
    for tid, (seed, status, arrays, summary) in da.items():
        seed2, status2, arrays2, summary2 = db[tid]
        assert (seed, status) == (seed2, status2)
        assert sorted(arrays) == sorted(arrays2)
        for k in arrays:
            np.testing.assert_array_equal(arrays[k], arrays2[k], err_msg=f"{tid}:{k}")
        assert summary == summary2


def test_reference_dataset_layout(reference):
    rows = read_index(reference)
    assert [r["status"] for r in rows] == ["ok"] * 8
    m = read_manifest(reference)
    assert m["config_sha256"] and m["packages"]["numpy"] and m["platform"]["python"]
    run = m["runs"][-1]
    assert run["status"] == "finished"
    # the trials' CPU time (summed in the workers) and the host's steal are recorded
    assert 0.0 < run["trials_cpu_s"] and (run["host_steal_pct"] is None or 0.0 <= run["host_steal_pct"] <= 100.0)
    td = read_trial(reference / rows[0]["file"])
    assert 0.0 < td.attrs["cpu_s"] <= 2.0 * td.attrs["wall_s"] + 1.0
    f = td.arrays["ft/probe/force"]
    assert f.shape == (600, 3) and td.units["ft/probe/force"] == "N"
    # noise is there, and it is noise on the true force
    gt = td.arrays["ground_truth/force"]
    resid = f[:, 2] - gt
    assert 0.002 < resid.std() < 0.004
    assert abs(td.summary["E_fit"][0] / 18.1e3 - 1) < 0.05 if td.params["E_kpa"] == 18.1 else True
    with h5py.File(reference / rows[0]["file"]) as h:
        assert h.attrs["complete"] == 1 and h["ft/probe"].attrs["noise_std_N"] == 0.003
        assert h["ft/probe/force"].compression == "gzip"


def test_two_workers_give_identical_data(cfile, reference, tmp_path):
    r = run_campaign(load_campaign(cfile), tmp_path / "w2", workers=2, progress=False)
    assert r.n_ok == 8
    assert_same_data(reference, tmp_path / "w2")


def test_sigkill_then_resume_gives_the_same_data(cfile, reference, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "palpsim.cli", "campaign", "run", str(cfile), "--out", str(out), "--workers", "1",
         "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            done = [p for p in (out / "trials").glob("*.h5")] if (out / "trials").is_dir() else []
            if len(done) >= 2:
                break
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)  # the runner and its workers, no cleanup
    finally:
        proc.wait(timeout=30)
    complete = [p for p in (out / "trials").glob("*.h5") if trial_status(p)]
    assert 2 <= len(complete) < 8, "the run must be killed part-way"
    # a truncated file under a final name is not taken as a result
    victim = complete[0]
    victim.write_bytes(victim.read_bytes()[:200])
    assert trial_status(victim) is None
    with pytest.raises(ConfigError):
        run_campaign(load_campaign(cfile), out, workers=1, progress=False)  # without --resume: refused
    assert main(["campaign", "run", str(cfile), "--out", str(out), "--resume", "--workers", "2", "--no-progress"]) == 0
    assert not list((out / "trials").glob(".*tmp*"))
    assert_same_data(reference, out)
    m = read_manifest(out)
    assert m["runs"][-1]["resume"] and m["runs"][-1]["n_to_run"] <= 8 - len(complete) + 1


def test_diverging_trial_is_recorded_and_others_complete(tmp_path, capsys):
    cfg = tmp_path / "div.toml"
    cfg.write_text(
        'name = "div"\nseed = 3\ntrial = "hertz_analytic"\n[base]\nE_kpa = 38.0\ndiverge_at_step = 60\n'
        "[sweep]\nn_steps = [40, 100, 50]\n"
    )
    out = tmp_path / "out"
    assert main(["campaign", "run", str(cfg), "--out", str(out), "--workers", "2", "--no-progress"]) == 1
    rows = {r["index"]: r for r in read_index(out)}
    assert [rows[str(i)]["status"] for i in range(3)] == ["ok", "failed", "ok"]
    assert rows["1"]["reason"] == "diverged: ground_truth/force is not finite at index 60 (1 non-finite value(s))"
    td = read_trial(out / rows["1"]["file"])
    assert td.status == "failed" and "SimulationDiverged" in td.attrs["traceback"] and not td.arrays
    assert read_trial(out / rows["0"]["file"]).arrays["ground_truth/force"].shape == (40,)
    capsys.readouterr()
    assert main(["campaign", "summary", str(out)]) == 0
    s = capsys.readouterr().out
    assert "3 trials: 2 ok, 1 failed, 0 pending" in s and "diverged" in s
    # resume keeps the failure unless asked to retry it
    r = run_campaign(load_campaign(cfg), out, resume=True, workers=1, progress=False)
    assert (r.n_skipped, r.n_run) == (3, 0)
    r = run_campaign(load_campaign(cfg), out, resume=True, retry_failed=True, workers=1, progress=False)
    assert (r.n_run, r.n_failed) == (1, 1)


def test_resume_refuses_a_changed_config(cfile, reference, tmp_path):
    changed = tmp_path / "changed.toml"
    changed.write_text(CAMPAIGN.replace("noise_N = 0.003", "noise_N = 0.004"))
    with pytest.raises(ConfigError, match="same config"):
        run_campaign(load_campaign(changed), reference, resume=True, progress=False)


def test_dask_local_cluster(cfile, reference, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        r = run_campaign(load_campaign(cfile), tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert r.n_ok == 8
    assert_same_data(reference, tmp_path / "dask")


def test_affinity_gives_a_finished_workers_key_its_next_trial():
    """With a kind's affinity keys the pool hands the idle worker (the one whose trial just finished) the next
    queued trial of the same key, starts new keys on the other workers, and falls back to the queue's order."""
    from types import SimpleNamespace

    from palpsim.campaign.runner import _next_task

    tasks = [SimpleNamespace(trial_id=f"{k}{i}") for i in range(3) for k in "ABC"]  # A0 B0 C0 A1 B1 C1 A2 ...
    keys = {t.trial_id: t.trial_id[0] for t in tasks}
    queue = list(reversed(tasks))
    got = [_next_task(queue, keys, set(), [])]  # first worker: the front
    got.append(_next_task(queue, keys, {"A"}, []))  # second worker: the first trial of another key
    got.append(_next_task(queue, keys, {"B"}, ["A"]))  # A's worker finished: A's next trial
    got.append(_next_task(queue, keys, {"A"}, ["B"]))
    got.append(_next_task(queue, keys, {"B"}, ["A"]))
    got.append(_next_task(queue, keys, {"B"}, ["A"]))  # no A left: the first key nobody runs
    assert [t.trial_id for t in got] == ["A0", "B0", "A1", "B1", "A2", "C0"]
    assert [t.trial_id for t in reversed(queue)] == ["C1", "B2", "C2"]
    assert _next_task(queue, None, set(), []).trial_id == "C1"  # no affinity: the queue's order
    with pytest.raises(TypeError, match="affinity"):
        from palpsim.campaign.trials import TrialParams, register_trial_kind

        register_trial_kind("bad_affinity", TrialParams, lambda p, r, c: None, affinity="layout")
