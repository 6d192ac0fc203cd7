"""Compiled (numba) per-sample arithmetic of :class:`palpsim.sensors.ft.FTSensor`.

One call does what ``FTSensor._emit`` did with ~20 numpy calls on (6,) arrays (about 1 us
each, the 1 kHz path's largest Python cost after the contact kernel): noise, saturation
flag and rail, quantisation, tare and the causal moving average. The arithmetic is the
numpy code's, operation by operation and in the same order, so the samples are
bit-identical (``tests/test_ft_kernel.py`` compares both on random wrenches):

- raw = (w + bias) + sigma * z, z the sensor's standard normal draws (drawn by numpy);
- saturated = |raw| > range; the rail: min(max(raw, -range), range);
- reading = resolution * rint(rail / resolution) (rint: ties to even, as ``np.rint``);
- y = reading - tare;
- moving average over a ring of the last ``span`` outputs with a running sum, re-summed
  at each window wrap as ``ring.sum(axis=0)`` does (row 0, then rows 1.. in order).

:func:`ati_wrench` is ``ArmRig.sample_ft``'s read of a sensor's MuJoCo force and torque
(adjacent in ``sensordata``) in the ATI convention of its tool side (``-1.0 * w``, what
``mujoco_to_ati_wrench`` computes) with the finite check ``FTSensor.sample`` makes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["emit", "smooth", "ati_wrench"]


@njit(cache=True)
def emit(w, z, lim, res, sigma, bias, tare, ring, ring_sum, n, span, raw, y, sat):
    """One sample. Inputs (6,) float64: true wrench ``w``, standard normal draws ``z``,
    range ``lim``, resolution ``res``, noise ``sigma``, ``bias``, ``tare``; the filter's
    ``ring`` (span, 6) and ``ring_sum`` (6,) (updated in place), ``n`` samples filtered
    since the last reset, ``span`` (0: no filter). Outputs: ``raw`` (6,) the reading
    before tare, ``y`` (6,) the output (tared, filtered), ``sat`` (6,) bool. Returns 1 if
    any axis saturated, else 0."""
    nsat = 0
    for c in range(6):
        r = w[c] + bias[c] + sigma[c] * z[c]
        lc = lim[c]
        s = abs(r) > lc
        sat[c] = s
        if s:
            nsat = 1
        rail = min(max(r, -lc), lc)
        q = res[c] * np.rint(rail / res[c])
        raw[c] = q
        y[c] = q - tare[c]
    if span > 0:
        smooth(y, ring, ring_sum, n, span)
    return nsat


@njit(cache=True)
def smooth(y, ring, ring_sum, n, span):
    """The causal moving average of :func:`emit` on its own (y (6,) in place: the mean of
    the last ``span`` values; ``ring`` / ``ring_sum`` updated, ``n`` values filtered before
    this one), for a sensor that transforms to a tool frame before filtering."""
    slot = n % span
    if slot == 0:  # re-sum once per window wrap (bounded round-off), as ring.sum(axis=0)
        if n:
            for c in range(6):
                ring_sum[c] = ring[0, c]
            for i in range(1, span):
                for c in range(6):
                    ring_sum[c] = ring_sum[c] + ring[i, c]
        else:
            for c in range(6):
                ring_sum[c] = 0.0
    full = n >= span
    k = min(n + 1, span)
    for c in range(6):
        v = y[c]
        if full:
            ring_sum[c] = ring_sum[c] + (v - ring[slot, c])
        else:
            ring_sum[c] = ring_sum[c] + v
        ring[slot, c] = v
        y[c] = ring_sum[c] / k


@njit(cache=True)
def ati_wrench(sensordata, adr, out):
    """``out`` (6,) = -1.0 * sensordata[adr:adr + 6] (:func:`palpsim.sensors.ft.mujoco_to_ati_wrench`
    of a tool-side site); returns whether the six are finite (their sum, as the sensor checks)."""
    s = 0.0
    for c in range(6):
        v = -1.0 * sensordata[adr + c]
        out[c] = v
        s += v
    return np.isfinite(s)
