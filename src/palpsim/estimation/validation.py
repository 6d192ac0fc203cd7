"""Validation protocols of Otte et al. 2016 (Sec. II-C, III) for the GRNN.

* :func:`spread_search` — repeated random sub-sampling validation (RRSV), train:test = 3:1,
  1000 repeats, spreads 0.2 … 5 in steps of 0.2; per spread the RMSE of every repeat, with
  median, 25 / 75 % quantiles, min and max (paper Fig. 6).
* :func:`rrsv` — RRSV at one spread (feature sets A/B/C, Fig. 7); :func:`rrsv_per_modulus` —
  RRSV within each modulus (Fig. 9).
* :func:`leave_one_group_out` with :func:`leave_one_trajectory_out` /
  :func:`leave_one_modulus_out` (Fig. 8). Folds come from group labels, so a held-out
  trajectory or modulus never has a sample in training.

Normalisation. Group hold-outs (few folds) fit the z-score on each fold's training samples
only. RRSV by default z-scores once on the full design matrix (``normalisation="global"``):
it uses the test samples' *feature* statistics (never their labels) to fix the per-feature
scales, which lets the squared-distance matrix be computed once and every repeat be
evaluated as a matrix product. ``normalisation="per_split"`` refits on each training split
(exact, slower); docs/estimation.md gives the measured difference.

Speed: per spread, ``K = exp(−(D² − m)/2σ²)`` (``m`` = each column's smallest off-diagonal
``D²``) is formed once in float32 and the numerators and denominators of all repeats come
from one product ``[M; M∘y] @ K`` with the 0/1 train masks ``M``. Where a test sample's
training weights underflow (tiny σ, isolated samples), that sample is recomputed exactly in
float64 with its own shift, so the result equals the per-repeat reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, check_positive
from .grnn import _as_X, _as_y, fit_grnn, sq_distances, zscore_fit

__all__ = [
    "SPREADS",
    "TRAIN_FRACTION",
    "N_REPEATS",
    "RRSVResult",
    "HoldoutResult",
    "rrsv_masks",
    "scale_fields",
    "spread_search",
    "rrsv",
    "rrsv_per_modulus",
    "group_splits",
    "leave_one_group_out",
    "leave_one_trajectory_out",
    "leave_one_modulus_out",
]

SPREADS = np.round(0.2 * np.arange(1, 26), 10)  # Otte 2016 Sec. II-C: 0.2 … 5, step 0.2
TRAIN_FRACTION = 0.75  # Otte 2016 Sec. II-C: training : test = 3 : 1
N_REPEATS = 1000  # Otte 2016 Sec. II-C
# assumed: kernel values below e^-60 ≈ 9e-27 are set to 0 (subnormal float32 operands slow
# the matrix product ~10x); a denominator below 1e-10 is then recomputed exactly in float64,
# so the dropped terms change any kept result by < n · 9e-27 / 1e-10 ≈ 1e-13 (relative).
_EXP_CUT = -60.0
_UNDERFLOW = 1e-10


@dataclass(frozen=True)
class RRSVResult:
    """RMSE of every RRSV repeat for each spread.

    Attributes:
        spreads: ``(S,)`` σ values.
        rmse: ``(S, R)`` test RMSE per spread and repeat [unit of y].
        n_train, n_test: samples per split (of the first repeat when splitting by groups).
    """

    spreads: np.ndarray
    rmse: np.ndarray
    n_train: int
    n_test: int

    @property
    def median(self) -> np.ndarray:
        return np.median(self.rmse, axis=1)

    @property
    def q25(self) -> np.ndarray:
        return np.quantile(self.rmse, 0.25, axis=1)

    @property
    def q75(self) -> np.ndarray:
        return np.quantile(self.rmse, 0.75, axis=1)

    @property
    def min(self) -> np.ndarray:
        return self.rmse.min(axis=1)

    @property
    def max(self) -> np.ndarray:
        return self.rmse.max(axis=1)

    @property
    def best_spread(self) -> float:
        """Spread with the smallest median RMSE (the paper's choice rule)."""
        return float(self.spreads[int(np.argmin(self.median))])


@dataclass(frozen=True)
class HoldoutResult:
    """Leave-one-group-out result.

    Attributes:
        labels: ``(G,)`` held-out group labels, sorted.
        rmse: ``(G,)`` RMSE on each held-out group.
        predictions: ``(n,)`` every sample predicted by the fold that held it out.
    """

    labels: np.ndarray
    rmse: np.ndarray
    predictions: np.ndarray


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", type(rng).__name__, "a numpy.random.Generator (e.g. np.random.default_rng(seed))")
    return rng


def _check_groups(groups, n: int, field: str) -> np.ndarray:
    g = np.asarray(groups)
    if g.shape != (n,):
        raise ConfigError(field, g.shape, f"one label per sample, shape ({n},)")
    return g


def rrsv_masks(
    n: int,
    n_repeats: int,
    rng: np.random.Generator,
    train_fraction: float = TRAIN_FRACTION,
    groups=None,
) -> np.ndarray:
    """Boolean train masks ``(n_repeats, n)``; ``~mask`` is the test set.

    Without ``groups`` each repeat draws ``round(train_fraction · n)`` samples; with
    ``groups`` it draws ``round(train_fraction · G)`` of the ``G`` groups, so a group is never
    split between training and test.
    """
    rng = _check_rng(rng)
    if int(n_repeats) != n_repeats or n_repeats < 1:
        raise ConfigError("n_repeats", n_repeats, "a positive integer")
    check_positive("train_fraction", train_fraction)
    if groups is None:
        units, inverse = n, np.arange(n)
    else:
        labels, inverse = np.unique(_check_groups(groups, n, "groups"), return_inverse=True)
        units = len(labels)
    k = int(round(train_fraction * units))
    if not 1 <= k < units:
        raise ConfigError("train_fraction", train_fraction, f"a fraction leaving >= 1 of {units} units on each side")
    order = rng.random((int(n_repeats), units)).argsort(axis=1)
    chosen = np.zeros((int(n_repeats), units), dtype=bool)
    np.put_along_axis(chosen, order[:, :k], True, axis=1)
    return chosen[:, inverse]


def _check_spreads(spreads) -> np.ndarray:
    s = np.atleast_1d(np.asarray(spreads, dtype=np.float64))
    if s.ndim != 1 or s.size < 1 or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ConfigError("spreads", spreads, "positive finite values")
    return s


def _rmse_fast(d2: np.ndarray, y: np.ndarray, masks: np.ndarray, spreads: np.ndarray) -> np.ndarray:
    """RMSE (S, R) of all repeats via masked matrix products; see the module docstring."""
    n = len(y)
    off = d2 + np.diag(np.full(n, np.inf))
    shift = off.min(axis=0)  # ≤ the training minimum of every column: weights ≤ 1
    e = (off - shift[None, :]).astype(np.float32)
    ys = float(np.max(np.abs(y))) or 1.0
    yn = (y / ys).astype(np.float32)
    M = masks.astype(np.float32)
    T = ~masks
    n_test = T.sum(axis=1)
    W = np.vstack([M, M * yn[None, :]])
    R = len(masks)
    out = np.empty((len(spreads), R))
    for s, sigma in enumerate(spreads):
        a = e * np.float32(-0.5 / sigma**2)
        K = np.exp(a)
        K[a < _EXP_CUT] = 0.0
        P = W @ K
        den, num = P[:R], P[R:]
        with np.errstate(divide="ignore", invalid="ignore"):
            pred = num / den
        low = T & ~(den > _UNDERFLOW)
        if low.any():
            r_idx, j_idx = np.nonzero(low)
            pred[r_idx, j_idx] = _exact_pred(d2, yn, masks, r_idx, j_idx, sigma)
        err = np.where(T, pred - yn[None, :], 0.0).astype(np.float64)
        out[s] = ys * np.sqrt((err * err).sum(axis=1) / n_test)
    return out


def _exact_pred(d2, yn, masks, r_idx, j_idx, sigma, chunk: int = 256) -> np.ndarray:
    """float64 GRNN output for the (repeat, sample) pairs, each shifted by its training minimum."""
    out = np.empty(len(r_idx))
    for a in range(0, len(r_idx), chunk):
        r, j = r_idx[a : a + chunk], j_idx[a : a + chunk]
        dd = np.where(masks[r], d2[:, j].T, np.inf)  # (c, n): training distances only
        w = np.exp(-(dd - dd.min(axis=1, keepdims=True)) / (2.0 * sigma * sigma))
        out[a : a + chunk] = (w @ yn.astype(np.float64)) / w.sum(axis=1)
    return out


def _rmse_per_split(X: np.ndarray, y: np.ndarray, masks: np.ndarray, spreads: np.ndarray) -> np.ndarray:
    out = np.empty((len(spreads), len(masks)))
    for r, m in enumerate(masks):
        mean, scale = zscore_fit(X[m])
        d2 = sq_distances((X[m] - mean) / scale, (X[~m] - mean) / scale)
        base = d2 - d2.min(axis=0, keepdims=True)
        for s, sigma in enumerate(spreads):
            w = np.exp(-base / (2.0 * sigma * sigma))
            pred = (y[m] @ w) / w.sum(axis=0)
            out[s, r] = np.sqrt(np.mean((pred - y[~m]) ** 2))
    return out


def spread_search(
    X,
    y,
    rng: np.random.Generator,
    spreads=SPREADS,
    n_repeats: int = N_REPEATS,
    train_fraction: float = TRAIN_FRACTION,
    groups=None,
    normalisation: str = "global",
) -> RRSVResult:
    """RRSV of the GRNN for every spread, the same ``n_repeats`` splits for all spreads.

    ``groups`` (optional) splits whole groups (e.g. sets) instead of samples; the paper's
    RRSV splits samples. ``normalisation``: ``"global"`` (fast, default), ``"per_split"``, or
    ``"none"`` (X used as given, e.g. after :func:`scale_fields`; fast path).
    """
    X = _as_X(X, "X")
    y = _as_y(y, X.shape[0])
    spreads = _check_spreads(spreads)
    if normalisation not in ("global", "per_split", "none"):
        raise ConfigError("normalisation", normalisation, "'global', 'per_split' or 'none'")
    masks = rrsv_masks(X.shape[0], n_repeats, rng, train_fraction, groups)
    if normalisation in ("global", "none"):
        mean, scale = zscore_fit(X) if normalisation == "global" else (np.zeros(X.shape[1]), np.ones(X.shape[1]))
        Z = (X - mean) / scale
        rmse = _rmse_fast(sq_distances(Z, Z), y, masks, spreads)
    else:
        rmse = _rmse_per_split(X, y, masks, spreads)
    n_train = int(masks[0].sum())
    return RRSVResult(spreads=spreads, rmse=rmse, n_train=n_train, n_test=X.shape[0] - n_train)


def scale_fields(X, bounds) -> np.ndarray:
    """Whole-field scaling: each field (columns ``bounds[k]:bounds[k+1]``, e.g. the 36 ΔS
    blocks and the 72 Δn components) is centred per column and divided by ONE scale, the
    field's pooled standard deviation, so the blocks of a field keep their relative sizes
    (far-field blocks that barely move stay small) instead of each being z-scored on its own.
    ``bounds``: increasing column indices starting at 0 and ending at ``X.shape[1]``."""
    X = _as_X(X, "X")
    b = [int(v) for v in bounds]
    if b[0] != 0 or b[-1] != X.shape[1] or any(c >= d for c, d in zip(b, b[1:])):
        raise ConfigError("bounds", bounds, f"increasing column indices from 0 to {X.shape[1]}")
    out = X - X.mean(axis=0)
    for c, d in zip(b, b[1:]):
        sd = float(np.sqrt(np.mean(out[:, c:d] ** 2)))
        out[:, c:d] /= sd if sd > 0 else 1.0
    return out


def rrsv(X, y, spread: float, rng: np.random.Generator, n_repeats: int = N_REPEATS, **kwargs) -> np.ndarray:
    """RMSE of ``n_repeats`` RRSV splits at one spread, ``(n_repeats,)``."""
    return spread_search(X, y, rng, spreads=[check_positive("spread", spread)], n_repeats=n_repeats, **kwargs).rmse[0]


def rrsv_per_modulus(
    X, y, modulus, spread: float, rng: np.random.Generator, n_repeats: int = N_REPEATS, **kwargs
) -> dict:
    """RRSV restricted to the samples of each modulus: ``{modulus: rmse (n_repeats,)}``."""
    X = _as_X(X, "X")
    mod = _check_groups(modulus, X.shape[0], "modulus")
    y = _as_y(y, X.shape[0])
    return {m.item(): rrsv(X[mod == m], y[mod == m], spread, rng, n_repeats, **kwargs) for m in np.unique(mod)}


def group_splits(groups) -> list[tuple[object, np.ndarray, np.ndarray]]:
    """``[(label, train_idx, test_idx)]``, one fold per distinct label (sorted)."""
    g = np.asarray(groups)
    if g.ndim != 1 or g.size < 2:
        raise ConfigError("groups", g.shape, "a 1-D array of labels")
    labels = np.unique(g)
    if len(labels) < 2:
        raise ConfigError("groups", labels.tolist(), "at least 2 distinct labels")
    return [(lab.item(), np.flatnonzero(g != lab), np.flatnonzero(g == lab)) for lab in labels]


def leave_one_group_out(X, y, groups, spread: float) -> HoldoutResult:
    """Train on all groups but one (z-score fitted on those), test on the held-out group."""
    X = _as_X(X, "X")
    y = _as_y(y, X.shape[0])
    g = _check_groups(groups, X.shape[0], "groups")
    pred = np.empty_like(y)
    labels, rmse = [], []
    for lab, tr, te in group_splits(g):
        pred[te] = fit_grnn(X[tr], y[tr], spread).predict(X[te])
        labels.append(lab)
        rmse.append(float(np.sqrt(np.mean((pred[te] - y[te]) ** 2))))
    return HoldoutResult(labels=np.array(labels), rmse=np.array(rmse), predictions=pred)


def leave_one_trajectory_out(X, y, trajectory, spread: float) -> HoldoutResult:
    """Leave-one-trajectory-out: folds by the data's trajectory labels (see docs/estimation.md)."""
    return leave_one_group_out(X, y, trajectory, spread)


def leave_one_modulus_out(X, y, modulus, spread: float) -> HoldoutResult:
    """Leave-one-modulus-out: train on two moduli, test on the third."""
    return leave_one_group_out(X, y, modulus, spread)
