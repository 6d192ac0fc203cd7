"""Generalized regression neural network (Specht 1991), vectorised.

    ŷ(x) = Σ_i y_i exp(−D_i² / 2σ²) / Σ_i exp(−D_i² / 2σ²),   D_i² = ‖x − x_i‖²

on z-scored features. ``σ`` is the *spread* of the paper's search (0.2 … 5). Note: MATLAB's
``newgrnn(P, T, spread)`` uses ``exp(−ln 2 · D² / spread²)`` (weight ½ at ``D = spread``), i.e.
``σ = spread / √(2 ln 2) ≈ spread / 1.177``; the paper does not say which it used, we use σ.

Feature normalisation: every feature is z-scored, ``(x − mean) / std``, with mean and std
fitted on the training samples only (:func:`fit_grnn`); a feature with zero spread keeps
scale 1. The mean cancels in D²; only the per-feature scale matters.

Numerical safety: for each query the smallest D² over the training set is subtracted before
the exponential (a log-sum-exp shift), so the largest weight is exactly 1 and no query ends
in 0/0 however small σ is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, check_positive

__all__ = ["GRNNModel", "zscore_fit", "sq_distances", "grnn_predict_d2", "grnn_predict", "fit_grnn"]


def _as_X(X, field: str) -> np.ndarray:
    a = np.asarray(X, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ConfigError(field, np.shape(X), "a 2-D array (n_samples, n_features)")
    if not np.all(np.isfinite(a)):
        raise ConfigError(field, "non-finite values", "finite values")
    return a


def _as_y(y, n: int, field: str = "y") -> np.ndarray:
    a = np.asarray(y, dtype=np.float64)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ConfigError(field, np.shape(y), f"finite values of shape ({n},)")
    return a


def zscore_fit(X) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature ``(mean, scale)``; scale = population std, 1 where a feature is constant."""
    X = _as_X(X, "X")
    mean = X.mean(axis=0)
    std = X.std(axis=0)
    return mean, np.where(std > 0, std, 1.0)


def sq_distances(A, B) -> np.ndarray:
    """Squared Euclidean distances ``(n_A, n_B)``, clipped at 0 against round-off."""
    A, B = _as_X(A, "A"), _as_X(B, "B")
    if A.shape[1] != B.shape[1]:
        raise ConfigError("B", B.shape, f"{A.shape[1]} features like A")
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * (A @ B.T)
    return np.maximum(d2, 0.0)


def grnn_predict_d2(d2, y_train, spread: float) -> np.ndarray:
    """GRNN output from precomputed squared distances ``d2`` (n_train, n_query)."""
    spread = check_positive("spread", spread)
    d2 = np.asarray(d2, dtype=np.float64)
    y_train = _as_y(y_train, d2.shape[0], "y_train")
    w = np.exp(-(d2 - d2.min(axis=0, keepdims=True)) / (2.0 * spread * spread))
    return (y_train @ w) / w.sum(axis=0)


def grnn_predict(X_train, y_train, X_query, spread: float) -> np.ndarray:
    """GRNN on features that are already normalised (no z-scoring here)."""
    return grnn_predict_d2(sq_distances(X_train, X_query), y_train, spread)


@dataclass(frozen=True)
class GRNNModel:
    """A fitted GRNN: the (z-scored) training patterns, their targets and the scaling.

    Attributes:
        Z: z-scored training features ``(n, d)``.
        y: training targets ``(n,)`` (e.g. force [N]).
        mean, scale: per-feature normalisation fitted on the training set.
        spread: σ of the Gaussian kernel, in z-score units.
    """

    Z: np.ndarray
    y: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    spread: float

    def transform(self, X) -> np.ndarray:
        X = _as_X(X, "X")
        if X.shape[1] != self.Z.shape[1]:
            raise ConfigError("X", X.shape, f"{self.Z.shape[1]} features")
        return (X - self.mean) / self.scale

    def predict(self, X) -> np.ndarray:
        return grnn_predict(self.Z, self.y, self.transform(X), self.spread)


def fit_grnn(X, y, spread: float, normalise: bool = True) -> GRNNModel:
    """Store the training set (a GRNN has no iterative training) with its z-score scaling."""
    X = _as_X(X, "X")
    y = _as_y(y, X.shape[0])
    spread = check_positive("spread", spread)
    if normalise:
        mean, scale = zscore_fit(X)
    else:
        mean, scale = np.zeros(X.shape[1]), np.ones(X.shape[1])
    return GRNNModel(Z=(X - mean) / scale, y=y, mean=mean, scale=scale, spread=spread)
