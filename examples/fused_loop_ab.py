"""The fused control loop against the Python step path, alternating in one process.

    python examples/fused_loop_ab.py [strategy=combined] [duration_s=4] [pairs=8]

Runs the seed 001 d9 trial (1.5 mm mesh, the trial kind's generator streams) ``pairs``
times on each path (``palpsim.env._fused.ENABLED`` True / False), alternating the order
per pair, after one warm-up trial of each, and prints each path's median and best wall time
per physics step and the paired difference. Both paths give the same trial bit for bit
(tests/test_fused_loop.py); on a host whose speed drifts between minutes, pairs run back
to back are the fair comparison (docs/architecture.md, "Where the time goes", session 10).
The wall time includes the settle and approach phases, which take the Python path.
"""

import sys
import time

import numpy as np

import palpsim.env._fused as fused_loop
from palpsim.experiments.konstantinova2017.trial import KonstantinovaParams, prepare_trial


def step_ms(p: KonstantinovaParams, fused: bool) -> float:
    """Wall time per physics step [ms] of one trial on the chosen path."""
    fused_loop.ENABLED = fused
    t = prepare_trial(p, np.random.default_rng(0))
    t0 = time.perf_counter()
    log = t.run(p.duration_s)
    return (time.perf_counter() - t0) / len(log.poses["time"]) * 1e3


def main() -> None:
    strategy = sys.argv[1] if len(sys.argv) > 1 else "combined"
    dur = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0
    pairs = int(sys.argv[3]) if len(sys.argv) > 3 else 8
    p = KonstantinovaParams(location="d9", strategy=strategy, duration_s=dur, mesh_size_mm=1.5)
    step_ms(p, True), step_ms(p, False)  # warm-up: JIT caches, FE operators
    res = {True: [], False: []}
    for i in range(pairs):
        for f in ((True, False) if i % 2 == 0 else (False, True)):
            res[f].append(step_ms(p, f))
    fz, py = np.array(res[True]), np.array(res[False])
    d = py - fz
    print(f"{strategy}, {dur:g} s trials, {pairs} pairs: fused {np.median(fz):.4f} ms per step (best {fz.min():.4f}), "
          f"Python path {np.median(py):.4f} (best {py.min():.4f}); Python - fused per pair: median {np.median(d):.4f} ms, "
          f"fused faster in {int((d > 0).sum())} of {pairs}")


if __name__ == "__main__":
    main()
