"""Lateral/normal force analysis of palpation demonstrations and a synthetic generator.

Seed 001 (Konstantinova et al. 2017) human-study measures: least-squares ellipse fitted
to the (Fx, Fy) scatter (its area characterises the lateral force), the lateral
modulation frequency (mean 22.3 Hz), the Fx–Fy correlation (94 % of trials significant,
mostly negative) and the lateral-magnitude vs normal-force correlation (mean -0.45).

Frame of the arrays here: the paper's Fig 1, Fz = normal force *into* the tissue,
positive while pressing (the negative of Fz of an ATI sensor under the phantom).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from ..errors import ConfigError, check_positive, check_range
from ..sensors.ft import get_calibration, measure, moving_average
from .ar_models import PAPER_AR_RATE_HZ, PAPER_REACTIVE_AR2, simulate_ar

__all__ = [
    "PAPER_LATERAL_FREQ_HZ",
    "PAPER_MEAN_NORMAL_N",
    "PAPER_MA_SPAN",
    "ROBOT_LOOP_S",
    "Ellipse",
    "fit_ellipse",
    "dominant_frequency",
    "force_correlations",
    "moving_average_gain",
    "sample_at_ar_rate",
    "synthetic_demonstration",
]

PAPER_LATERAL_FREQ_HZ = 22.3
"""Mean lateral modulation frequency [Hz] (seed 001, C)."""
PAPER_MEAN_NORMAL_N = 3.2
"""Mean normal force [N] (seed 001, C)."""
PAPER_MEAN_LATERAL_N = 1.0
"""Mean lateral force magnitude [N] (seed 001, "~1 N", C)."""
PAPER_MA_SPAN = 21
"""Moving-average span [samples at 1 kHz] of the seed 001 recordings (C)."""
ROBOT_LOOP_S = 0.120
"""Seed 001 robot control loop [s] (C); AR step of the robot implementation."""

DEFAULT_NORMAL_STD_N = 0.5
"""Assumed σ of the normal force about its mean [N]: the paper gives only the normalised
σ = 0.16 (by the trial maximum); 0.5 N keeps Fz > 0 by > 6σ at a 3.2 N mean."""
DEFAULT_ELLIPSE_AXES_N = (1.0, 0.5)
"""Assumed true lateral ellipse semi-axes [N] (paper: lateral magnitude ~1 N; one
direction constrained by the finger joint, Fig 4)."""
DEFAULT_ELLIPSE_ANGLE_RAD = np.deg2rad(-30.0)
"""Assumed major-axis angle [rad]: a negative slope gives the paper's mostly negative
Fx–Fy correlation."""
DEFAULT_LATERAL_NORMAL_COUPLING = -0.115
"""Relative change of the lateral amplitude per σ of normal force [-]. Chosen so that
the true (pre-filter) correlation of √(Fx²+Fy²) with Fz is the paper's mean -0.45 for
the default ellipse: r = κ E[ρ] / √((1+κ²) E[ρ²] - E[ρ]²), ρ the ellipse radius over a
uniform phase (E[ρ] = 0.771 N, E[ρ²] = 0.625 N² for 1 × 0.5 N)."""


@dataclass(frozen=True)
class Ellipse:
    """An ellipse in the (Fx, Fy) plane.

    Attributes:
        centre: (2,) [N].
        semi_major, semi_minor: semi-axes, semi_major >= semi_minor [N].
        angle_rad: angle of the major axis from +x, in (-π/2, π/2] [rad].
    """

    centre: NDArray[np.float64]
    semi_major: float
    semi_minor: float
    angle_rad: float

    @property
    def area(self) -> float:
        """π a b [N²] — the paper's single-number lateral magnitude."""
        return float(np.pi * self.semi_major * self.semi_minor)


def _xy(x: ArrayLike, y: ArrayLike) -> tuple[NDArray, NDArray]:
    xa, ya = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    if xa.shape != ya.shape or len(xa) < 6 or not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise ConfigError("x, y", (xa.shape, ya.shape), "two finite arrays of the same length >= 6")
    return xa, ya


def fit_ellipse(x: ArrayLike, y: ArrayLike) -> Ellipse:
    """Direct least-squares ellipse fit (Fitzgibbon 1999, Halir & Flusser 1998 form).

    Minimises the algebraic distance of the conic A x² + B xy + C y² + D x + E y + F = 0
    subject to 4AC - B² = 1, which always yields an ellipse (the paper used the MATLAB
    ``ellipse_fit`` least-squares function).

    Args:
        x, y: (N,) points, N >= 6 [N].
    """
    xa, ya = _xy(x, y)
    # centre and scale for conditioning; undone below
    mx, my = xa.mean(), ya.mean()
    s = max(np.std(xa), np.std(ya))
    if not s > 0:
        raise ConfigError("x, y", "all points equal", "points spread in the plane")
    u, v = (xa - mx) / s, (ya - my) / s
    D1 = np.column_stack([u * u, u * v, v * v])
    D2 = np.column_stack([u, v, np.ones_like(u)])
    S1, S2, S3 = D1.T @ D1, D1.T @ D2, D2.T @ D2
    T = -np.linalg.solve(S3, S2.T)
    M = S1 + S2 @ T
    M = np.array([M[2] / 2.0, -M[1], M[0] / 2.0])
    w, V = np.linalg.eig(M)
    V = np.real(V)
    cond = 4.0 * V[0] * V[2] - V[1] ** 2
    ok = np.flatnonzero(cond > 0)
    if len(ok) == 0:
        raise ConfigError("x, y", "points", "points that an ellipse can fit")
    a1 = V[:, ok[0]]
    A, B, C = a1
    Dd, Ee, F = T @ a1
    Q = np.array([[A, B / 2.0], [B / 2.0, C]])
    c = np.linalg.solve(2.0 * Q, -np.array([Dd, Ee]))
    Fc = F + 0.5 * (Dd * c[0] + Ee * c[1])
    lam, vec = np.linalg.eigh(Q)
    axes = np.sqrt(-Fc / lam)
    if not np.all(np.isfinite(axes)):
        raise ConfigError("x, y", "points", "points that an ellipse can fit")
    i_major = int(np.argmax(axes))
    d = vec[:, i_major]
    ang = float(np.arctan2(d[1], d[0]))
    if ang <= -np.pi / 2:
        ang += np.pi
    elif ang > np.pi / 2:
        ang -= np.pi
    return Ellipse(
        centre=np.array([mx + s * c[0], my + s * c[1]]),
        semi_major=float(s * axes[i_major]),
        semi_minor=float(s * axes[1 - i_major]),
        angle_rad=ang,
    )


def dominant_frequency(
    x: ArrayLike, rate_hz: float, band_hz: tuple[float, float] = (5.0, 100.0), pad_factor: int = 8
) -> float:
    """Frequency of the largest spectral peak inside ``band_hz`` [Hz].

    Hann-windowed, mean-removed periodogram, zero-padded ``pad_factor`` × (next power
    of two), peak refined by a parabola through the log power of the three top bins.
    For several channels ((N, m) input, e.g. Fx and Fy) the powers are summed.

    Args:
        x: (N,) or (N, m) samples.
        rate_hz: sampling rate [Hz].
        band_hz: search band [Hz] (assumed default 5–100 Hz: above slow normal-force
            modulation and below the 1 kHz / MA-21 roll-off).
    """
    rate = check_positive("rate_hz", rate_hz, "Hz")
    a = np.asarray(x, dtype=float)
    a = a[:, None] if a.ndim == 1 else a
    if a.ndim != 2 or a.shape[0] < 16 or not np.all(np.isfinite(a)):
        raise ConfigError("x", f"array of shape {a.shape}", "(N,) or (N, m) finite samples, N >= 16")
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not 0.0 <= lo < hi <= rate / 2:
        raise ConfigError("band_hz", band_hz, f"0 <= low < high <= Nyquist = {rate / 2:g} Hz")
    n = a.shape[0]
    nfft = int(2 ** np.ceil(np.log2(n))) * max(1, int(pad_factor))
    win = np.hanning(n)[:, None]
    P = np.sum(np.abs(np.fft.rfft((a - a.mean(axis=0)) * win, n=nfft, axis=0)) ** 2, axis=1)
    f = np.fft.rfftfreq(nfft, 1.0 / rate)
    sel = np.flatnonzero((f >= lo) & (f <= hi))
    i = int(sel[np.argmax(P[sel])])
    if 0 < i < len(P) - 1 and np.all(P[i - 1 : i + 2] > 0):
        la, lb, lc = np.log(P[i - 1 : i + 2])
        den = la - 2.0 * lb + lc
        delta = 0.5 * (la - lc) / den if den < 0 else 0.0
        return float(f[i] + delta * (f[1] - f[0]))
    return float(f[i])


def force_correlations(fx: ArrayLike, fy: ArrayLike, fz: ArrayLike) -> dict[str, float]:
    """Pearson correlations of seed 001: Fx–Fy and lateral magnitude √(Fx²+Fy²)–Fz.

    p-values assume independent samples; consecutive 1 kHz samples of filtered data are
    not, so treat p as optimistic (the paper reports them the same way).

    Returns:
        dict with ``r_fx_fy``, ``p_fx_fy``, ``r_lateral_normal``, ``p_lateral_normal``.
    """
    x, y = _xy(fx, fy)
    z = np.asarray(fz, dtype=float).ravel()
    if z.shape != x.shape or not np.all(np.isfinite(z)):
        raise ConfigError("fz", f"array of shape {z.shape}", f"finite, same length as fx ({len(x)})")
    r1 = stats.pearsonr(x, y)
    r2 = stats.pearsonr(np.hypot(x, y), z)
    return {
        "r_fx_fy": float(r1.statistic), "p_fx_fy": float(r1.pvalue),
        "r_lateral_normal": float(r2.statistic), "p_lateral_normal": float(r2.pvalue),
    }


def moving_average_gain(f_hz: float, span: int, rate_hz: float) -> float:
    """Amplitude gain of a span-``span`` moving average at ``f_hz`` [-]:
    |sin(π f N / fs) / (N sin(π f / fs))| (0.677 for 22.3 Hz, N = 21, 1 kHz)."""
    w = np.pi * float(f_hz) / float(rate_hz)
    return 1.0 if w == 0 else float(abs(np.sin(span * w) / (span * np.sin(w))))


def _hold_length(rate_hz: float, ar_rate_hz: float) -> int:
    m = rate_hz / ar_rate_hz
    mi = int(round(m))
    if mi < 1 or abs(m - mi) > 1e-6 * m:
        raise ConfigError("ar_rate_hz", ar_rate_hz, f"rate_hz / an integer >= 1 (rate_hz = {rate_hz:g} Hz)")
    return mi


def sample_at_ar_rate(x: ArrayLike, rate_hz: float, ar_rate_hz: float) -> NDArray[np.float64]:
    """Pick one sample per AR step: the centre of each hold block of M = rate/ar_rate
    samples (indices M//2, M//2 + M, …; blocks start at index 0). For M = 1 returns x.

    At block centres a centred moving average of span <= M leaves a zero-order-held
    value unchanged, so :func:`synthetic_demonstration`'s recorded Fz at these indices
    is the AR sample plus filtered sensor noise.
    """
    a = np.asarray(x, dtype=float)
    m = _hold_length(check_positive("rate_hz", rate_hz, "Hz"), check_positive("ar_rate_hz", ar_rate_hz, "Hz"))
    n_blocks = len(a) // m
    return a[m // 2 : n_blocks * m : m]


def synthetic_demonstration(
    rng: np.random.Generator,
    duration_s: float = 10.0,
    rate_hz: float = 1000.0,
    a: tuple[float, ...] = PAPER_REACTIVE_AR2,
    mean_normal_N: float = PAPER_MEAN_NORMAL_N,
    normal_std_N: float = DEFAULT_NORMAL_STD_N,
    ar_rate_hz: float = PAPER_AR_RATE_HZ,
    lateral_axes_N: tuple[float, float] = DEFAULT_ELLIPSE_AXES_N,
    lateral_angle_rad: float = DEFAULT_ELLIPSE_ANGLE_RAD,
    lateral_centre_N: tuple[float, float] = (0.0, 0.0),
    f_lat_hz: float = PAPER_LATERAL_FREQ_HZ,
    lateral_normal_coupling: float = DEFAULT_LATERAL_NORMAL_COUPLING,
    sensor: str | None = "mini40",
    noise_scale: float = 1.5,
    ma_span: int | None = PAPER_MA_SPAN,
) -> dict[str, NDArray[np.float64] | dict]:
    """A seeded synthetic single-point palpation trial like the seed 001 recordings.

    Model (true forces, paper frame, Fz positive pressing):
      u_j  ~ reactive AR(a) at ``ar_rate_hz``, scaled to std ``normal_std_N``, held
             (zero-order) over M = rate_hz / ar_rate_hz samples;
      Fz   = mean_normal_N + u;
      g    = 1 + coupling · u / normal_std_N  (lateral amplitude, clipped at >= 0);
      [Fx, Fy] = centre + g · R(angle) [A cos(2π f t + φ), B sin(2π f t + φ)], φ random;
    then recorded = centred moving average (span ``ma_span``, MATLAB ``smooth``) of the
    ``sensor`` readings (noise, quantisation, saturation of :func:`palpsim.sensors.ft.measure`).
    The moving average scales the 22.3 Hz ellipse by :func:`moving_average_gain`.

    AR sampling: the paper fitted at 1 kHz (default). Then the recorded Fz does *not*
    carry the AR(a) signature (noise and the span-21 filter dominate the lag-1/lag-2
    structure); ``normal_ar`` does. With ``ar_rate_hz = 1 / ROBOT_LOOP_S`` (the robot's
    120 ms cycle) the recorded Fz sampled by :func:`sample_at_ar_rate` does.

    Args:
        rng: the only source of randomness.
        duration_s: trial length [s].
        rate_hz: sensor rate [Hz].
        sensor: ATI model for noise/quantisation, or None for noise-free readings.
        ma_span: odd moving-average span [samples], or None for no filter.
    Returns:
        dict of arrays: ``t`` (N,) [s]; ``Fx, Fy, Fz`` recorded [N]; ``Fx_true, Fy_true,
        Fz_true`` [N]; ``t_ar`` (M,) [s] and ``normal_ar`` (M,) AR deviations [N];
        ``saturated`` (N, 6) bool; ``params`` (dict of the values used).
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", rng, "a numpy.random.Generator")
    rate = check_range("rate_hz", rate_hz, 0.0, 7000.0, lo_inclusive=False, unit="Hz")
    dur = check_positive("duration_s", duration_s, "s")
    ar_rate = check_positive("ar_rate_hz", ar_rate_hz, "Hz")
    m = _hold_length(rate, ar_rate)
    n = int(round(dur * rate))
    n_ar = int(np.ceil(n / m))
    if n_ar < 10:
        raise ConfigError("duration_s", duration_s, f">= {10 * m / rate:g} s (10 AR steps)")
    sd = check_positive("normal_std_N", normal_std_N, "N")
    A, B = (check_positive(f"lateral_axes_N[{i}]", v, "N") for i, v in enumerate(lateral_axes_N))
    f = check_range("f_lat_hz", f_lat_hz, 0.0, rate / 2, lo_inclusive=False, unit="Hz")
    kappa = check_range("lateral_normal_coupling", lateral_normal_coupling, -1.0, 1.0)
    if ma_span is not None and (not isinstance(ma_span, (int, np.integer)) or ma_span < 1 or ma_span % 2 == 0):
        raise ConfigError("ma_span", ma_span, "None or an odd integer >= 1 [samples]")

    u_ar = simulate_ar(a, n_ar, rng)
    u_ar *= sd / np.std(u_ar)
    u = np.repeat(u_ar, m)[:n]
    t = np.arange(n) / rate
    fz = mean_normal_N + u
    g = np.clip(1.0 + kappa * u / sd, 0.0, None)
    phase = 2.0 * np.pi * f * t + rng.uniform(0.0, 2.0 * np.pi)
    ex, ey = A * np.cos(phase), B * np.sin(phase)
    c, s = np.cos(lateral_angle_rad), np.sin(lateral_angle_rad)
    fx = lateral_centre_N[0] + g * (c * ex - s * ey)
    fy = lateral_centre_N[1] + g * (s * ex + c * ey)

    w = np.zeros((n, 6))
    w[:, 0], w[:, 1], w[:, 2] = fx, fy, fz
    if sensor is None:
        rec, sat = w.copy(), np.zeros((n, 6), dtype=bool)
    else:
        cal = get_calibration(sensor)
        rec, sat = measure(cal, w, rng, check_range("noise_scale", noise_scale, 0.0) * cal.resolution)
    if ma_span is not None:
        rec = moving_average(rec, int(ma_span), mode="centred")
    return {
        "t": t,
        "Fx": rec[:, 0], "Fy": rec[:, 1], "Fz": rec[:, 2],
        "Fx_true": fx, "Fy_true": fy, "Fz_true": fz,
        "t_ar": np.arange(n_ar) * (m / rate),
        "normal_ar": u_ar,
        "saturated": sat,
        "params": {
            "a": tuple(float(v) for v in a), "ar_rate_hz": ar_rate, "hold_samples": m,
            "rate_hz": rate, "mean_normal_N": float(mean_normal_N), "normal_std_N": sd,
            "lateral_axes_N": (A, B), "lateral_angle_rad": float(lateral_angle_rad),
            "lateral_centre_N": tuple(map(float, lateral_centre_N)), "f_lat_hz": f,
            "lateral_normal_coupling": kappa, "sensor": sensor, "ma_span": ma_span,
            "ma_gain_at_f_lat": 1.0 if ma_span is None else moving_average_gain(f, int(ma_span), rate),
        },
    }
