"""`palpsim bench grnn`: time of the paper's spread search (25 spreads × 1000 RRSV repeats).

With ``--data`` it uses a campaign's design matrix (``.npz``, see
:mod:`palpsim.estimation.data`); without, a seeded synthetic dataset of the seed 000
campaign's size (3 moduli × 45 sets × 10 poses = 1350 samples, feature set C), and the table
says so. Target (issue 6): under 10 s.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ...estimation.data import load_dataset, synthetic_dataset
from ...estimation.validation import N_REPEATS, SPREADS, spread_search
from ...bench._table import emit, print_table

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser, command: str = "grnn") -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--data", default=None, help="a seed 000 campaign directory (palpsim campaign run --out DIR), or a .npz with X, y, modulus, trajectory")
    parser.add_argument("--repeats", type=int, default=N_REPEATS, help="RRSV repeats per spread (paper: 1000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the splits (and of the synthetic data)")


def _load(path):
    """A campaign directory through the campaign loader, else a design-matrix file."""
    from pathlib import Path

    p = Path(path)
    if p.is_dir() and (p / "trials").is_dir() and not (p / "features.npz").is_file():
        from .trial import load_design

        return load_design(p)
    return load_dataset(p)


def run(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    ds = synthetic_dataset(rng) if args.data is None else _load(args.data)
    t0 = time.perf_counter()
    res = spread_search(ds.X, ds.y, rng, spreads=SPREADS, n_repeats=args.repeats)
    seconds = time.perf_counter() - t0
    i = int(np.argmin(res.median))
    data = {
        "seconds": seconds,
        "n_samples": int(ds.X.shape[0]),
        "n_features": int(ds.X.shape[1]),
        "n_spreads": int(len(res.spreads)),
        "n_repeats": int(args.repeats),
        "best_spread": res.best_spread,
        "median_rmse_n": float(res.median[i]),
        "data": ds.source,
    }
    emit(data, args.json, _table)
    return 0


def _table(d: dict) -> None:
    print(f"GRNN spread search, RRSV 3:1 — data: {d['data']}")
    print_table(
        ["seconds", "n_samples", "n_features", "spreads", "repeats", "best spread", "median RMSE [mN]"],
        [[d["seconds"], d["n_samples"], d["n_features"], d["n_spreads"], d["n_repeats"], d["best_spread"], 1e3 * d["median_rmse_n"]]],
    )
    print("target: < 10 s for 25 spreads x 1000 repeats (issue 6)")
