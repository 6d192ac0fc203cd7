"""``palpsim bench campaign``: campaign throughput with 1 and 2 local workers.

The campaign is CPU-bound: ``hertz_analytic`` ramps with the online (E, contact point)
estimator run at every step, all trials the same size, an even count so two workers
share them evenly. Throughput counts trials from the first submission after the worker
processes are up (their start-up, ~1 s, is a one-off per campaign, not per trial) to the
last result written, file writing included.
"""

from __future__ import annotations

import argparse
import os
import tempfile

from ._table import emit, print_table

__all__ = ["add_arguments", "run", "bench_campaign"]


def add_arguments(parser: argparse.ArgumentParser, command: str | None = None) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--trials", type=int, default=8, help="trials per run (even; default 8)")
    parser.add_argument("--n-steps", type=int, default=2000, help="samples per trial (default 2000, ~1 s each)")


def _campaign(n_trials: int, n_steps: int):
    from ..campaign.spec import campaign_from_dict

    reps = max(1, n_trials // 2)
    return campaign_from_dict({
        "name": "bench", "seed": 1, "trial": "hertz_analytic", "repetitions": reps,
        "base": {"n_steps": n_steps, "noise_N": 0.002, "online_fit": True, "fit_window": 200, "fit_iterations": 4},
        "sweep": {"E_kpa": [18.1, 82.7]},
    })


def bench_campaign(n_trials: int = 8, n_steps: int = 2000) -> dict:
    from ..campaign.runner import run_campaign

    c = _campaign(n_trials, n_steps)
    out = {"n_trials": len(c.trials), "n_steps": n_steps, "cpu_count": os.cpu_count()}
    for w in (1, 2):
        with tempfile.TemporaryDirectory(prefix=f"palpsim-bench-{w}w-") as d:
            r = run_campaign(c, d, workers=w, progress=False)
        if r.n_ok != len(c.trials):
            raise RuntimeError(f"bench campaign: {r.n_failed} trial(s) failed: {r.failures[:1]}")
        out[f"trials_per_min_{w}"] = 60.0 * r.n_ok / r.trials_wall_s
        out[f"wall_s_{w}"] = r.trials_wall_s
    out["speedup"] = out["trials_per_min_2"] / out["trials_per_min_1"]
    # others' work on the machine caps the speedup; say how loaded it was
    out["load_avg_1min"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return out


def _table(d: dict) -> None:
    print(f"campaign throughput: {d['n_trials']} hertz_analytic trials x {d['n_steps']} steps, online fit")
    print_table(["workers", "trials/min", "wall_s"],
                [[1, d["trials_per_min_1"], d["wall_s_1"]], [2, d["trials_per_min_2"], d["wall_s_2"]]])
    load = "" if d["load_avg_1min"] is None else f", load average {d['load_avg_1min']:.2f}"
    print(f"speedup 2 vs 1 worker: {d['speedup']:.3f} (target >= 1.8; {d['cpu_count']} CPUs{load})")


def run(args: argparse.Namespace) -> int:
    d = bench_campaign(max(2, args.trials), args.n_steps)
    emit(d, args.json, _table)
    return 0
