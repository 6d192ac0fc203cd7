"""The compiled F/T sample path (sensors/_ft_kernel.py) against the numpy arithmetic it
replaces, bit for bit: noise, rail and saturation flag, quantisation (ties to even),
tare and the causal moving average across window wraps and a tare."""

import numpy as np
import pytest

from palpsim.sensors.ft import FTSensor, ToolTransform, _measure_arrays


def _reference(sensor_kw, wrenches, rng, tare_at):
    """The numpy path of FTSensor._emit before the kernel (one sample per call)."""
    s = FTSensor(rng=np.random.default_rng(0), **sensor_kw)  # for its calibration and settings only
    lim, res = s.calibration.range, s.calibration.resolution
    span = s.filter_span
    ring, ring_n, ring_sum = np.zeros((span or 1, 6)), 0, None
    tare, hist, out = np.zeros(6), [], []
    for i, w in enumerate(wrenches):
        if i == tare_at:
            tare = np.mean(hist[-20:], axis=0)
            ring_n = 0
        raw, sat = _measure_arrays(lim, res, w, rng, s.noise_sigma, s.bias)
        hist.append(raw)
        y = raw - tare
        if not s._tool_identity:
            f, tq = s.tool_transform.apply(y[:3], y[3:])
            y = np.concatenate([f, tq])
        if span is not None:
            slot = ring_n % span
            if slot == 0:
                ring_sum = ring.sum(axis=0) if ring_n else np.zeros(6)
            ring_sum += y - ring[slot] if ring_n >= span else y
            ring[slot] = y
            ring_n += 1
            y = ring_sum / min(ring_n, span)
        out.append((y[:3].copy(), y[3:].copy(), sat))
    return out


@pytest.mark.parametrize("span", [None, 1, 7, 21])
@pytest.mark.parametrize("tool", [False, True])
def test_kernel_bit_identical(span, tool):
    g = np.random.default_rng(11)
    n = 300
    # wrenches near the Nano17 resolution (quantisation ties at k/2 counts included),
    # and beyond the range (saturation)
    res = FTSensor("nano17", rng=np.random.default_rng(0)).calibration.resolution
    w = g.standard_normal((n, 6)) * res * 4
    w[::7] = np.round(w[::7] / res * 2) / 2 * res  # exact half counts
    w[50:60, 2] = 20.0  # beyond Fz 17 N
    w[80:85, 4] = -0.3  # beyond Ty 0.12 N·m
    kw = dict(model="nano17", rate_hz=1000.0, noise_scale=1.5, filter_span=span,
              bias=g.standard_normal(6) * res)
    if tool:
        th = 0.3
        R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
        kw["tool_transform"] = ToolTransform(R, np.array([0.0, 0.001, 0.02]))
    tare_at = 120
    ref = _reference(kw, w, np.random.default_rng(5), tare_at)
    s = FTSensor(rng=np.random.default_rng(5), **kw)
    got = []
    for i in range(n):
        if i == tare_at:
            s.tare(20)
        smp = s.sample(i * 1e-3, w[i])
        assert len(smp) == 1
        got.append(smp[0])
    for (f, tq, sat), smp in zip(ref, got):
        assert f.tobytes() == smp.force.tobytes()
        assert tq.tobytes() == smp.torque.tobytes()
        assert np.array_equal(sat, smp.saturated)
    assert s.n_saturated == sum(bool(r[2].any()) for r in ref) > 0


def test_nonfinite_wrench_still_rejected():
    s = FTSensor("nano17", rng=np.random.default_rng(0))
    for bad in ([0, 0, np.nan, 0, 0, 0], [np.inf, 0, 0, 0, 0, 0], [0.0] * 5):
        with pytest.raises(Exception, match="wrench_sensing_frame"):
            s.sample(0.0, np.array(bad, float))
    assert s.sample(0.0, [0, 0, 1, 0, 0, 0])[0].k == 0  # a list is still accepted
