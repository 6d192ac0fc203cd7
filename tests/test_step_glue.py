"""The 1 kHz glue rewritten on Python floats gives the numpy expressions' results bit for bit."""

import math

import numpy as np

from palpsim.control.base import RunnerConfig, normal_force, rate_limit
from palpsim.sensors.ft import FTSensor


def _rate_limit_numpy(cur, target, cfg, dt):
    """rate_limit as it was written on (3,) arrays."""
    step = target - cur
    lat = math.hypot(step[0], step[1])
    lmax = cfg.max_lateral_speed * dt
    if lat > lmax:
        step[:2] *= lmax / lat
    zmax = cfg.max_normal_speed * dt
    step[2] = min(max(float(step[2]), -zmax), zmax)
    return cur + step


def test_rate_limit_bit_identical():
    g = np.random.default_rng(0)
    cfg = RunnerConfig()
    n_lat = n_z = 0
    for i in range(20000):
        cur = g.standard_normal(3) * 0.3
        tgt = cur + g.standard_normal(3) * 10 ** g.uniform(-7, -2)
        if i % 10 == 0:
            tgt[2] = cur[2]
        ref = _rate_limit_numpy(cur.copy(), tgt.copy(), cfg, 1e-3)
        got = rate_limit(cur, tgt, cfg, 1e-3)
        assert got.tobytes() == ref.tobytes()
        n_lat += math.hypot(*(tgt - cur)[:2]) > cfg.max_lateral_speed * 1e-3
        n_z += abs(tgt[2] - cur[2]) > cfg.max_normal_speed * 1e-3
    assert n_lat > 1000 and n_z > 1000  # both limits were exercised


def test_normal_force_is_minus_fz():
    s = FTSensor("nano17", rng=np.random.default_rng(1), noise_scale=0.0)
    assert normal_force(None) == 0.0
    smp = s.sample(0.0, np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0]))[0]
    assert normal_force(smp) == float(-smp.force[2]) == 0.5
