"""Replay recorded contact-kernel calls through two versions of ``tissue/_kernel.py`` (a
developer's A/B check of a kernel speed change: the same outputs, and the time per call).

    python examples/kernel_replay_ab.py record OUT.pkl [duration_s=4] [strategy=lateral_only] [first=3000] [count=600]
    python examples/kernel_replay_ab.py compare OLD_KERNEL.py NEW_KERNEL.py CALLS.pkl [pairs=6]

``record`` runs the seed 001 d9 bench trial (`palpsim bench palpation`'s, on the phantom's
Python path, which calls ``contact_step`` from Python) and pickles the
inputs of ``count`` consecutive ``contact_step`` calls from call ``first`` on (the first 17
arguments, without the z-column block, so either kernel version can replay them; the
working-set compliance is stored once per block). ``compare`` imports both kernel files
side by side in one process, checks that every output of every call is identical, then
times the calls in alternation (thread CPU time per call, ``pairs`` rounds) and prints
the median and best of each. Point OLD_KERNEL.py at a ``git archive`` of the old tree.
The numba cache goes to a temporary folder (two modules from one file name would clash
in the default cache).
"""

import argparse
import contextlib
import importlib.util
import io
import os
import pickle
import sys
import tempfile
import time

import numpy as np


def record(out: str, duration_s: float, strategy: str, first: int, count: int) -> None:
    from palpsim.experiments.konstantinova2017 import bench
    from palpsim.tissue import _kernel
    from palpsim.tissue.phantom import Phantom

    # the Python path of Phantom.step calls contact_step itself (the compiled whole step
    # calls it inside numba); the two paths are the same arithmetic (tests/test_tissue.py)
    Phantom._fast_ready = lambda self, dt: False
    orig = _kernel.contact_step
    calls, blocks, k = [], {}, [0]

    def wrapped(*a):
        k[0] += 1
        if first <= k[0] < first + count:
            ce = blocks.setdefault(id(a[6]), a[6].copy())
            calls.append([ce if i == 6 else (x.copy() if isinstance(x, np.ndarray) else x)
                          for i, x in enumerate(a) if i != 7])  # a[7]: the z columns
        return orig(*a)

    _kernel.contact_step = wrapped
    args = argparse.Namespace(json=True, duration_s=duration_s, location="d9", strategy=strategy, mesh_size_mm=1.5,
                              seed=0, ar_mean="zero", init="project", filter_span=21, repeats=1, warmup=0,
                              breakdown=False)
    with contextlib.redirect_stdout(io.StringIO()):
        bench.run(args)
    with open(out, "wb") as fh:
        pickle.dump(calls, fh)
    print(f"{len(calls)} calls, {len(blocks)} compliance blocks, median active nodes "
          f"{np.median([c[8].sum() for c in calls]):.0f} -> {out}")


def _load(name: str, path: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def compare(old_py: str, new_py: str, calls_pkl: str, pairs: int) -> None:
    os.environ.setdefault("NUMBA_CACHE_DIR", tempfile.mkdtemp(prefix="kernel_ab_"))
    kernels = {"old": _load("kernel_ab_old", old_py), "new": _load("kernel_ab_new", new_py)}
    with open(calls_pkl, "rb") as fh:
        calls = pickle.load(fh)
    zcols: dict = {}

    def run(K, keep=False):
        takes_z = "Cz" in K.contact_step.py_func.__code__.co_varnames[:8]
        tot, outs = 0.0, []
        for a in calls:
            args = [x.copy() if isinstance(x, np.ndarray) and i != 6 else x for i, x in enumerate(a)]
            if takes_z:
                key = (id(K), id(a[6]))
                if key not in zcols:
                    zcols[key] = K.z_columns(a[6])
                args.insert(7, zcols[key])
            t = time.thread_time()
            o = K.contact_step(*args)
            tot += time.thread_time() - t
            if keep:
                state = args[9:12] if takes_z else args[8:11]  # active, xi, f after the call
                outs.append(list(o) + state)
        return 1e3 * tot / len(calls), outs

    _, oo = run(kernels["old"], True)
    _, on = run(kernels["new"], True)
    bad = sum(0 if (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y) else 1
              for a, b in zip(oo, on) for x, y in zip(a, b))
    print(f"{len(calls)} calls; outputs that differ: {bad}")
    times: dict = {"old": [], "new": []}
    for r in range(pairs):
        for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
            times[name].append(run(kernels[name])[0])
    for name, v in times.items():
        print(f"{name}: median {np.median(v):.3f} best {min(v):.3f} ms per call  all {np.round(v, 3).tolist()}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out")
    r.add_argument("duration_s", nargs="?", type=float, default=4.0)
    r.add_argument("strategy", nargs="?", default="lateral_only")
    r.add_argument("first", nargs="?", type=int, default=3000)
    r.add_argument("count", nargs="?", type=int, default=600)
    c = sub.add_parser("compare")
    c.add_argument("old_kernel")
    c.add_argument("new_kernel")
    c.add_argument("calls")
    c.add_argument("pairs", nargs="?", type=int, default=6)
    a = p.parse_args()
    if a.cmd == "record":
        record(a.out, a.duration_s, a.strategy, a.first, a.count)
    else:
        compare(a.old_kernel, a.new_kernel, a.calls, a.pairs)


if __name__ == "__main__":
    main()
