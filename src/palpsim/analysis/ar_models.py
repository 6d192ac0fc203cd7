"""Autoregressive models of the palpation normal force (seed 001, Konstantinova et al. 2017).

Paper eq. 1: X_t = c + Σ_{i=1..n} a_i X_{t±i} + ε_t, c = 0; "(t - n)" is *reactive*
(the next force is planned from forces already felt), "(t + n)" is *predictive* (the
force is explained by the forces that follow it, i.e. by the planned/predicted force).

Coefficient convention (paper: "a0 = 1, a1 = -1.706, a2 = 0.721"): the polynomial form
of MATLAB ``ar`` / System Identification, A(q) X_t = ε_t with A = a0 + a1 q⁻¹ + … ,

    reactive:   X_t + a1 X_{t-1} + … + an X_{t-n} = ε_t
    predictive: X_t + a1 X_{t+1} + … + an X_{t+n} = ε_t

i.e. X_t = -a1 X_{t-1} - a2 X_{t-2} … . Read with the other sign (X_t = a1 X_{t-1} + …)
the paper's AR(2) would have a pole at -2.06, so the polynomial reading is the only
stable one: its poles are 0.934 and 0.772.

Interpretation notes (documented in docs/analysis.md):
- For a stationary process the backward (predictive) least-squares fit converges to the
  same coefficients as the forward (reactive) one, because the autocovariance is
  symmetric; the paper's different predictive AR(3) (a1 = -1.980, a2 = 0.819,
  a3 = -0.164, which has a root at 1.51) can only come from non-stationary trials and
  from taking centroids of per-trial coefficients.
- The paper fitted at the sensor rate: "The frequency of the force data is 1000 Hz.
  Thus, each time frame is 1 ms long", prediction horizons 5–25 ms.
- The mean is removed before fitting (``demean=True``), which is how c = 0 is obtained
  from a force with a 3.2 N mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from ..errors import ConfigError, check_positive

__all__ = [
    "PAPER_REACTIVE_AR2",
    "PAPER_PREDICTIVE_AR3",
    "PAPER_AR_RATE_HZ",
    "PAPER_HORIZONS_S",
    "PAPER_FIT_ACCEPT_PERCENT",
    "ARFit",
    "OrderSelection",
    "fit_ar",
    "aic",
    "select_order",
    "k_step_prediction",
    "nrmse_fit",
    "simulate_ar",
]

PAPER_REACTIVE_AR2: tuple[float, float, float] = (1.0, -1.706, 0.721)
"""Seed 001 reactive AR(2) centroid coefficients a0, a1, a2 [-] (C)."""
PAPER_PREDICTIVE_AR3: tuple[float, float, float, float] = (1.0, -1.980, 0.819, -0.164)
"""Seed 001 predictive AR(3) centroid coefficients a0..a3 [-] (C)."""
PAPER_AR_RATE_HZ = 1000.0
"""Sampling of the seed 001 AR fit [Hz]: "each time frame is 1 ms long" (C)."""
PAPER_HORIZONS_S: tuple[float, ...] = (0.005, 0.010, 0.015, 0.020, 0.025)
"""Seed 001 prediction horizons 5–25 ms [s] (Fig 8, C); 5 ms steps assumed."""
PAPER_FIT_ACCEPT_PERCENT = 70.0
"""Seed 001 NRMSE-fit acceptance threshold [%] (C)."""

_KINDS = ("reactive", "predictive")


@dataclass(frozen=True)
class ARFit:
    """A least-squares AR fit.

    Attributes:
        a: (order+1,) polynomial coefficients, a[0] = 1 (module convention) [-].
        kind: "reactive" | "predictive".
        sigma2: innovation variance, mean squared residual [unit²].
        n: number of equations (residuals) used [-].
        mean: mean removed before fitting [unit] (0 when ``demean=False``).
    """

    a: NDArray[np.float64]
    kind: str
    sigma2: float
    n: int
    mean: float

    @property
    def order(self) -> int:
        return len(self.a) - 1

    @property
    def phi(self) -> NDArray[np.float64]:
        """(order,) regression form: X_t = Σ phi_i X_{t∓i} + ε_t; phi = -a[1:]."""
        return -self.a[1:]


def _series(x: ArrayLike, field: str = "x") -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise ConfigError(field, f"array of shape {a.shape}", "a 1-D array of finite values")
    return a


def _check_order(order: int, n: int | None = None) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ConfigError("order", order, "an integer >= 1")
    if n is not None and n < 2 * order + 2:
        raise ConfigError("x", f"{n} samples", f">= {2 * order + 2} samples for order {order}")
    return int(order)


def _check_kind(kind: str) -> str:
    if kind not in _KINDS:
        raise ConfigError("kind", kind, f"one of {list(_KINDS)}")
    return kind


def _lagged(x: NDArray, order: int, kind: str) -> tuple[NDArray, NDArray]:
    """Design matrix (rows: equations, cols: lags 1..order) and target vector."""
    n = len(x)
    if kind == "reactive":
        X = np.column_stack([x[order - i : n - i] for i in range(1, order + 1)])
        y = x[order:]
    else:
        X = np.column_stack([x[i : n - order + i] for i in range(1, order + 1)])
        y = x[: n - order]
    return X, y


def fit_ar(x: ArrayLike, order: int, kind: str = "reactive", *, demean: bool = True) -> ARFit:
    """Least-squares AR fit of a uniformly sampled series (paper eq. 1, c = 0).

    Args:
        x: (N,) series, e.g. the normal force [N] at the AR sampling.
        order: model order n >= 1.
        kind: "reactive" (past samples) or "predictive" (future samples).
        demean: remove the mean first (the paper's c = 0 on a force with a mean).
    Returns:
        :class:`ARFit` with a[0] = 1.
    """
    kind = _check_kind(kind)
    xs = _series(x)
    order = _check_order(order, len(xs))
    mu = float(xs.mean()) if demean else 0.0
    X, y = _lagged(xs - mu, order, kind)
    phi, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ phi
    return ARFit(a=np.concatenate([[1.0], -phi]), kind=kind, sigma2=float(r @ r / len(y)), n=len(y), mean=mu)


def aic(fit: ARFit, normalised: bool = True) -> float:
    """Akaike Information Criterion of an AR fit.

    ``normalised=True``: ln(σ²) + 2k/N (MATLAB ``aic`` for idpoly models before
    R2015; per sample, so trials of different length compare). ``False``: the raw
    Gaussian AIC N ln(σ²) + 2k + N (ln 2π + 1). k = order (c is fixed at 0).
    """
    k, n = fit.order, fit.n
    if normalised:
        return float(np.log(fit.sigma2) + 2.0 * k / n)
    return float(n * np.log(fit.sigma2) + 2.0 * k + n * (np.log(2.0 * np.pi) + 1.0))


@dataclass(frozen=True)
class OrderSelection:
    """Result of :func:`select_order`.

    Attributes:
        orders: (m,) orders tried.
        aic: (n_trials, m) normalised AIC per trial and order.
        p_values: (m-1,) Wilcoxon p-value of orders[i] vs orders[i+1] across trials.
        selected: the chosen order.
        best_per_trial: (n_trials,) order of minimum AIC per trial.
        test: "ranksum" | "signedrank".
    """

    orders: NDArray[np.int64]
    aic: NDArray[np.float64]
    p_values: NDArray[np.float64]
    selected: int
    best_per_trial: NDArray[np.int64]
    test: str


def select_order(
    trials: Sequence[ArrayLike],
    orders: Sequence[int] = (1, 2, 3, 4, 5, 6),
    kind: str = "reactive",
    *,
    alpha: float = 0.05,
    test: str = "ranksum",
    demean: bool = True,
) -> OrderSelection:
    """Choose the AR order as seed 001 Table 1 does.

    AIC is computed per trial and order; consecutive orders are compared across trials
    with a Wilcoxon test; the selected order is the first n whose step to the next
    order is not a significant AIC decrease (p >= alpha or the median AIC does not
    fall). The paper names the rank-sum test (``scipy.stats.ranksums``, default) but
    also says "pairing between model orders was used"; ``test="signedrank"`` runs the
    paired ``scipy.stats.wilcoxon`` instead.

    Args:
        trials: sequence of (N_i,) series (at least 3 for a rank test to mean anything).
        orders: increasing orders to compare.
        kind: "reactive" | "predictive".
        alpha: significance level [-], (0, 1).
        test: "ranksum" | "signedrank".
    """
    kind = _check_kind(kind)
    if test not in ("ranksum", "signedrank"):
        raise ConfigError("test", test, "one of ['ranksum', 'signedrank']")
    if not 0.0 < float(alpha) < 1.0:
        raise ConfigError("alpha", alpha, "(0, 1)")
    ords = np.array([_check_order(o) for o in orders], dtype=np.int64)
    if len(ords) < 2 or np.any(np.diff(ords) <= 0):
        raise ConfigError("orders", list(orders), "at least two strictly increasing orders")
    if len(trials) < 3:
        raise ConfigError("trials", f"{len(trials)} trials", ">= 3 trials")
    table = np.array([[aic(fit_ar(tr, int(o), kind, demean=demean)) for o in ords] for tr in trials])
    p = np.empty(len(ords) - 1)
    for i in range(len(ords) - 1):
        lo, hi = table[:, i], table[:, i + 1]
        if test == "ranksum":
            p[i] = stats.ranksums(lo, hi).pvalue
        else:
            p[i] = stats.wilcoxon(lo, hi).pvalue if np.any(lo != hi) else 1.0
    selected = int(ords[-1])
    for i in range(len(ords) - 1):
        improves = np.median(table[:, i + 1]) < np.median(table[:, i])
        if not (p[i] < alpha and improves):
            selected = int(ords[i])
            break
    return OrderSelection(
        orders=ords, aic=table, p_values=p, selected=selected,
        best_per_trial=ords[np.argmin(table, axis=1)], test=test,
    )


def _k_step_gain(a: NDArray, k: int) -> NDArray:
    """Row of C^k: the k-step predictor as a combination of the last n samples."""
    phi = -np.asarray(a[1:], dtype=float)
    n = len(phi)
    C = np.zeros((n, n))
    C[0] = phi
    if n > 1:
        C[1:, :-1] = np.eye(n - 1)
    return np.linalg.matrix_power(C, k)[0]


def k_step_prediction(
    x: ArrayLike, a: ArrayLike, k: int, kind: str = "reactive", mean: float = 0.0
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """k-step-ahead prediction with an AR polynomial (MATLAB ``predict(sys, data, k)``).

    Reactive: X̂_{t+k} from X_t, X_{t-1}, …; predictive: X̂_{t-k} from X_t, X_{t+1}, …
    (the same recursion run backwards in time). Unknown intermediate samples are
    replaced by their predictions.

    Args:
        x: (N,) series.
        a: (n+1,) polynomial, a[0] = 1.
        k: horizon [samples] >= 1.
        mean: level the model is about (``ARFit.mean``).
    Returns:
        (idx, pred): target indices into x and their predictions.
    """
    kind = _check_kind(kind)
    xs = _series(x) - float(mean)
    av = np.asarray(a, dtype=float)
    if av.ndim != 1 or len(av) < 2 or av[0] != 1.0:
        raise ConfigError("a", a, "a 1-D polynomial with a[0] = 1 and order >= 1")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ConfigError("k", k, "an integer >= 1 [samples]")
    n = len(av) - 1
    N = len(xs)
    if N < n + k:
        raise ConfigError("x", f"{N} samples", f">= order + k = {n + k} samples")
    g = _k_step_gain(av, int(k))
    if kind == "predictive":
        xs = xs[::-1]
    # origin t = n-1 .. N-1-k; predictor sum_j g_j x_{t-j}
    origins = np.arange(n - 1, N - k)
    pred = sum(g[j] * xs[origins - j] for j in range(n)) + float(mean)
    idx = origins + k
    if kind == "predictive":
        idx = (N - 1 - idx)[::-1]
        pred = pred[::-1]
    return idx.astype(np.int64), np.asarray(pred, dtype=float)


def nrmse_fit(
    x: ArrayLike,
    fit: ARFit,
    rate_hz: float = PAPER_AR_RATE_HZ,
    horizons_s: Sequence[float] = PAPER_HORIZONS_S,
    normalisation: str = "range",
) -> NDArray[np.float64]:
    """Goodness of k-step prediction, 100 % = perfect, per horizon.

    fit% = 100 (1 - RMSE / norm), with norm the range (max - min) of the observed
    targets (``"range"``, the paper's wording: "dividing RMSE by the range of the
    observed data") or their standard deviation (``"std"``, MATLAB ``compare``:
    ‖y - ŷ‖ / ‖y - ȳ‖). Values can be negative for predictions worse than the mean.

    Args:
        x: (N,) validation series, sampled at ``rate_hz``.
        fit: the model (its kind and mean are used).
        rate_hz: sampling of x [Hz]; horizon h -> k = round(h · rate_hz) samples.
        horizons_s: prediction horizons [s], each >= one sample.
    Returns:
        (len(horizons_s),) fits [%].
    """
    rate = check_positive("rate_hz", rate_hz, "Hz")
    if normalisation not in ("range", "std"):
        raise ConfigError("normalisation", normalisation, "one of ['range', 'std']")
    xs = _series(x)
    out = []
    for h in horizons_s:
        k = int(round(float(h) * rate))
        if k < 1:
            raise ConfigError("horizons_s", h, f">= one sample = {1.0 / rate:g} s")
        idx, pred = k_step_prediction(xs, fit.a, k, fit.kind, fit.mean)
        y = xs[idx]
        rmse = float(np.sqrt(np.mean((y - pred) ** 2)))
        norm = float(np.ptp(y)) if normalisation == "range" else float(np.std(y))
        out.append(100.0 * (1.0 - rmse / norm) if norm > 0 else (100.0 if rmse == 0 else -np.inf))
    return np.array(out)


def simulate_ar(
    a: ArrayLike, n: int, rng: np.random.Generator, sigma: float = 1.0, burn_in: int = 1000
) -> NDArray[np.float64]:
    """Reactive AR process A(q) X = ε, ε ~ N(0, sigma²); ``burn_in`` samples dropped.

    Args:
        a: (p+1,) polynomial, a[0] = 1, stable (all roots inside the unit circle).
        n: samples returned.
        rng: the randomness.
        sigma: innovation σ [unit].
    Returns:
        (n,) samples [unit].
    """
    from scipy.signal import lfilter

    av = np.asarray(a, dtype=float)
    if av.ndim != 1 or len(av) < 2 or av[0] != 1.0:
        raise ConfigError("a", a, "a 1-D polynomial with a[0] = 1 and order >= 1")
    if np.any(np.abs(np.roots(av)) >= 1.0):
        raise ConfigError("a", a, "a stable polynomial (all roots |z| < 1)")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", rng, "a numpy.random.Generator")
    check_positive("sigma", sigma)
    e = float(sigma) * rng.standard_normal(int(n) + int(burn_in))
    return lfilter([1.0], av, e)[int(burn_in):]
