"""CPU time per stage of one OCT volume of the `bench oct` indentation scene.

``palpsim bench oct --profile`` prints it for this tree. The file only needs
``palpsim.bench.oct.indentation_scene`` and ``palpsim.sensors.oct.scan_simulation`` and
reads the stage functions' cumulative times from cProfile (CPU clock), so an older tree
is profiled the same way by running this file with that tree first on the path:
``PYTHONPATH=<old tree>/src python src/palpsim/bench/oct_profile.py``.
"""

from __future__ import annotations

import cProfile
import os
import pstats
import time

__all__ = ["profile_stages", "main"]

STAGES = (
    ("synthesis kernel (synthesize)", "synthesize", None),
    ("material coordinates + u(X) (_material_coords)", "_material_coords", None),
    ("  of which u(X) (Phantom.displacement)", "displacement", "phantom.py"),
    ("rigid ray cast (cast_rigid)", "cast_rigid", None),
    ("tissue ray cast (cast_surface)", "cast_surface", None),
)


def profile_stages(n_volumes: int = 7, seed: int = 0) -> dict:
    """Mean CPU seconds per volume of each stage, the rest and the total, after two
    warm-up volumes; ``load`` the 1/5/15 min load averages."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from palpsim.bench import oct as bo
    from palpsim.sensors.oct import OCTConfig, OCTScanner, scan_simulation

    bo.single_thread_blas()
    sim, _ = bo.indentation_scene()
    sc = OCTScanner(OCTConfig(), seed)
    for _ in range(2):
        scan_simulation(sim, sc)
    pr = cProfile.Profile(time.process_time)
    pr.enable()
    for _ in range(n_volumes):
        scan_simulation(sim, sc)
    pr.disable()
    st = pstats.Stats(pr).stats

    def cum(name, file):
        return sum(ct for (f, _, fn), (_, _, _, ct, _) in st.items()
                   if fn == name and (file is None or f.endswith(file))) / n_volumes

    out = {label: cum(fn, f) for label, fn, f in STAGES}
    total = cum("scan_simulation", None)
    out["rest (optics, arrays, truth, adapter)"] = total - sum(v for k, v in out.items() if not k.startswith("  "))
    out["total scan_simulation"] = total
    with open("/proc/loadavg") as f:
        load = f.read().split()[:3]
    return {"cpu_s": out, "volumes": n_volumes, "load": load}


def main() -> int:
    r = profile_stages()
    print(f"CPU per volume, mean of {r['volumes']} (cProfile, process_time), load {' '.join(r['load'])}")
    for k, v in r["cpu_s"].items():
        print(f"  {k:<48} {1e3 * v:7.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
