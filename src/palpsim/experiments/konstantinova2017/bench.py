"""`palpsim bench palpation`: wall time of one seed 001 AR palpation trial.

Builds the ``konstantinova2017_palpation`` trial (combined strategy) for a location,
excludes the FE phantom build (cached on disk after the first), and times
:func:`palpsim.control.base.run_controller`: the approach, the first indentation, the
AR initialisation and ``--duration-s`` of palpation at 1 kHz, with the Nano17 model.
``realtime_factor`` = simulated seconds / wall seconds (>= 1: faster than real time).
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
    parser.add_argument("--breakdown", action="store_true",
                        help="also time the 1 kHz path's parts (inclusive ms per step; adds ~1 us per timed call)")


def _median_mm(ctrl) -> float | None:
    it = getattr(ctrl, "iterations", [])
    return float(np.median([i.indentation for i in it]) * 1e3) if it else None


def run(args) -> int:
    from ...control.base import RunnerConfig
    from ...env.runner import run_controller
    from ...scenes.robotic_palpation import arm_kinematics
    from ...sensors.ft import FTSensor
    from .trial import KonstantinovaParams, build_location, make_controller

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
    t0 = time.perf_counter()
    sim, site = build_location(p)
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    ft = {"nano17": FTSensor("nano17", 1000.0, p.noise_scale, rng=rng, filter_span=p.filter_span)}
    ctrl = make_controller(p)
    cfg = RunnerConfig(max_indentation=p.max_indentation_mm * 1e-3, force_limit=p.force_limit_N)
    import contextlib

    from ...bench._breakdown import Breakdown

    timers = Breakdown() if getattr(args, "breakdown", False) else None
    with timers if timers is not None else contextlib.nullcontext():
        t0 = time.perf_counter()
        log = run_controller(sim, ctrl, p.duration_s, ft, arm_kinematics(), site_xy=site, rng=rng, config=cfg)
        wall = time.perf_counter() - t0
    sim_s = float(log.poses["time"][-1]) if len(log.poses["time"]) else 0.0
    data = {
        "trial_wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else float("nan"),
        "simulated_s": sim_s,
        "step_ms": 1e3 * wall / max(1, len(log.poses["time"])),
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
    }
    if timers is not None:
        data["breakdown_ms_per_step"] = timers.per_step_ms(len(log.poses["time"]))

    def table(d):
        d = dict(d)
        parts = d.pop("breakdown_ms_per_step", None)
        print_table(list(d), [list(d.values())])
        if parts:
            print()
            print_table(["part (inclusive)", "ms per step"], [[k, round(v, 4)] for k, v in parts.items()])

    emit(data, args.json, table)
    return 0
