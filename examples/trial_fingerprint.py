"""Bitwise fingerprint of a short seed 001 trial: a developer's check that a speed change
leaves the physics and the sensor stream identical.

    python examples/trial_fingerprint.py [duration_s=3] [strategy=combined] [rngs=shared]

Runs the d9 AR palpation trial (1.5 mm mesh; ``rngs=shared``: one seeded generator for the
Nano17 model and the controller, the runner's Python step path; ``rngs=streams``: one
stream each, as the trial kind spawns them, which the fused loop of
``palpsim.env._fused`` can run; ``PALPSIM_FUSED_LOOP=0`` runs that on the Python path) and prints the SHA-256 (first 16 hex digits) of the logged F/T force and
torque, TCP poses and ground-truth force, then a few summary numbers. Equal hashes before
and after a change mean bit-identical trials (docs/architecture.md, "Where the time goes").
"""

import hashlib
import sys
import time

import numpy as np

from palpsim.control.base import RunnerConfig, run_controller
from palpsim.experiments.konstantinova2017.trial import KonstantinovaParams, build_location, make_controller
from palpsim.scenes.robotic_palpation import arm_kinematics
from palpsim.sensors.ft import FTSensor


def main() -> None:
    dur = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
    strategy = sys.argv[2] if len(sys.argv) > 2 else "combined"
    p = KonstantinovaParams(location="d9", strategy=strategy, duration_s=dur, mesh_size_mm=1.5)
    sim, site = build_location(p)
    mode = sys.argv[3] if len(sys.argv) > 3 else "shared"
    rng = np.random.default_rng(0)
    if mode == "streams":
        from palpsim.experiments.konstantinova2017.trial import RNG_STREAMS
        from palpsim.rngs import spawn_streams

        streams = spawn_streams(rng, RNG_STREAMS)
        rng_ft, rng = streams["nano17"], streams["controller"]
    elif mode == "shared":
        rng_ft = rng
    else:
        raise SystemExit(f"rngs: 'shared' or 'streams', not {mode!r}")
    ft = {"nano17": FTSensor("nano17", 1000.0, p.noise_scale, rng=rng_ft, filter_span=p.filter_span)}
    ctrl = make_controller(p)
    cfg = RunnerConfig(max_indentation=p.max_indentation_mm * 1e-3, force_limit=p.force_limit_N)
    t0 = time.perf_counter()
    log = run_controller(sim, ctrl, p.duration_s, ft, arm_kinematics(), site_xy=site, rng=rng, config=cfg)
    wall = time.perf_counter() - t0
    h = hashlib.sha256()
    for k in ("force", "torque"):
        h.update(log.ft["nano17"][k].tobytes())
    h.update(log.poses["tcp"].tobytes())
    h.update(log.ground_truth["force"].tobytes())
    gf = log.ground_truth["force"]
    print(f"hash {h.hexdigest()[:16]} wall {wall:.1f}s steps {len(log.poses['time'])} reason {log.reason}")
    print(f"final gt force {gf[-1]} mean |Fz| {np.abs(gf[:, 2]).mean():.9g} final tcp {log.poses['tcp'][-1]}")


if __name__ == "__main__":
    main()
