"""`palpsim bench palpation`: wall time of one seed 001 AR palpation trial.

Builds the ``konstantinova2017_palpation`` trial (combined strategy) for a location,
excludes the FE phantom build (cached on disk after the first), and times
:func:`palpsim.control.base.run_controller`: the approach, the first indentation, the
AR initialisation and ``--duration-s`` of palpation at 1 kHz, with the Nano17 model.
``realtime_factor`` = simulated seconds / wall seconds (>= 1: faster than real time).

Timings that hold still (issue 19): one untimed warm-up trial (0.2 s of palpation: loads
the compiled kernels and first allocations), then ``--repeats`` timed trials on fresh
simulations with the same seed (the same physics each time); the headline fields are the
median of the repeats, with the best, the spread and the load average before and after.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ...errors import check_range
from ...bench._table import emit, print_table


def add_arguments(parser: argparse.ArgumentParser, command: str = "palpation") -> None:
    parser.add_argument("--json", action="store_true", help='print JSON {"trial_wall_s", "realtime_factor", ...}')
    parser.add_argument("--duration-s", type=float, default=55.0, help="palpation time [s] (paper: 55 s)")
    parser.add_argument("--location", default="d9", help="none, d3, d6, d9, d12, d15 (default d9)")
    parser.add_argument("--strategy", default="combined", help="combined, lateral_only, normal_only")
    parser.add_argument("--mesh-size-mm", type=float, default=1.5, help="FE element size at the site [mm]")
    parser.add_argument("--seed", type=int, default=0, help="generator seed")
    parser.add_argument("--ar-mean", default="zero", help="AR mean: zero (literal), initial, running")
    parser.add_argument("--init", default="project", help="first indentation: project (4 mm) or paper (static 5 mm)")
    parser.add_argument("--filter-span", type=int, default=21, help="Nano17 moving-average span [samples]")
    parser.add_argument("--repeats", type=int, default=1, help="timed trials (median reported; default 1)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed 0.2 s warm-up trials first (default 1)")
    parser.add_argument("--breakdown", action="store_true",
                        help="also time the 1 kHz path's parts (inclusive ms per step; adds ~1 us per timed call)")


def _median_mm(ctrl) -> float | None:
    it = getattr(ctrl, "iterations", [])
    return float(np.median([i.indentation for i in it]) * 1e3) if it else None


def run(args) -> int:
    from .trial import KonstantinovaParams, prepare_trial

    from ...control.ar_palpation import AR_MEANS, INITS
    from ...errors import ConfigError

    check_range("--duration-s", args.duration_s, 0.0, 600.0, lo_inclusive=False, unit="s")
    if args.ar_mean not in AR_MEANS:
        raise ConfigError("--ar-mean", args.ar_mean, f"one of {list(AR_MEANS)}")
    if args.init not in INITS:
        raise ConfigError("--init", args.init, f"one of {list(INITS)}")
    check_range("--filter-span", args.filter_span, 1, 201, unit="samples")
    p = KonstantinovaParams(location=args.location, strategy=args.strategy, duration_s=float(args.duration_s),
                            mesh_size_mm=float(args.mesh_size_mm), ar_mean=args.ar_mean, init=args.init,
                            filter_span=args.filter_span)
    check_range("--repeats", getattr(args, "repeats", 1), 1, 100)
    check_range("--warmup", getattr(args, "warmup", 1), 0, 10)
    import contextlib

    from ...bench._breakdown import Breakdown
    from ...env import _fused
    from ...bench._timing import cpu_counters, loadavg, steal_pct

    def trial(q, timers=None):
        t0 = time.perf_counter()
        t = prepare_trial(q, np.random.default_rng(args.seed))  # the trial's streams
        build_s = time.perf_counter() - t0
        with timers if timers is not None else contextlib.nullcontext():
            t0, c0 = time.perf_counter(), time.process_time()
            log = t.run(q.duration_s)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return t.sim, t.ctrl, log, wall, cpu, build_s

    for _ in range(getattr(args, "warmup", 1)):
        trial(p.model_copy(update={"duration_s": 0.2}))
    timers = Breakdown() if getattr(args, "breakdown", False) else None
    before, ticks = loadavg(), cpu_counters()
    runs = [trial(p, timers) for _ in range(getattr(args, "repeats", 1))]
    after, steal = loadavg(), steal_pct(ticks, cpu_counters())
    walls = np.array([r[3] for r in runs])
    k = int(np.argsort(walls)[len(walls) // 2])  # the median run (the upper one of an even count)
    sim, ctrl, log, wall, cpu, build_s = runs[k]
    sim_s = float(log.poses["time"][-1]) if len(log.poses["time"]) else 0.0
    steps = max(1, len(log.poses["time"]))
    best = float(walls.min())
    data = {
        "trial_wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else float("nan"),
        "simulated_s": sim_s,
        "step_ms": 1e3 * wall / steps,
        "build_s": build_s,
        "stop_reason": log.reason,
        "iterations": len(getattr(ctrl, "iterations", [])),
        "location": p.location,
        "strategy": p.strategy,
        "fe_candidates": int(sim.phantom.nc),
        "ar_mean": p.ar_mean,
        "init": p.init,
        "filter_span": p.filter_span,
        "depth_median_mm": _median_mm(ctrl),
        "runs": len(runs),
        "warmup": getattr(args, "warmup", 1),
        "trial_wall_s_best": best,
        "realtime_factor_best": sim_s / best if best > 0 else float("nan"),
        "step_ms_best": 1e3 * best / steps,
        "spread": float((walls.max() - walls.min()) / np.median(walls)) if len(walls) > 1 else 0.0,
        "trial_cpu_s": cpu,
        "load_before": before,
        "load_after": after,
        "steal_pct": steal,
        # the runner's fused control loop (palpsim.env._fused) allowed: PALPSIM_FUSED_LOOP=0 times the Python path
        "fused_loop": bool(_fused.ENABLED),
    }
    if timers is not None:
        data["breakdown_ms_per_step"] = timers.per_step_ms(steps * len(runs))

    def table(d):
        d = dict(d)
        parts = d.pop("breakdown_ms_per_step", None)
        print_table(list(d), [list(d.values())])
        if parts:
            print()
            print_table(["part (inclusive)", "ms per step"], [[k, round(v, 4)] for k, v in parts.items()])

    emit(data, args.json, table)
    return 0
