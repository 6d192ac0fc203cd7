"""The OCT force estimator of the closed loops: a GRNN on the features of (reference volume,
current volume), trained on seed 000 style data (features + Nano43 labels).

Used by the ``closed_loop_indentation`` (hexapod) and ``oct_ar_palpation`` (arm) trial kinds;
it sees only OCT volumes, never the simulator's geometry.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError

__all__ = ["OCTForceEstimator", "ESTIMATOR_FEATURES"]

ESTIMATOR_FEATURES = ("C", "A_depth")
"""``"C"``: the paper's 108 block features; ``"A_depth"``: one scalar, the deepest ΔS block
(-min over the 36 blocks of feature set A [m])."""


class OCTForceEstimator:
    """F = GRNN(features of (reference volume, current volume)); trained on seed 000 data.
    ``features``: ``"C"`` (default, the paper's) or ``"A_depth"`` (``-min`` over the 36 ΔS blocks of feature set A: the deepest block, one scalar)."""

    def __init__(self, X, y, voxel_size, spread: float, roi_size: int = 30, features: str = "C",
                 axes=("y", "x", "depth")):
        from .grnn import fit_grnn

        if features not in ESTIMATOR_FEATURES:
            raise ConfigError("features", features, f"one of {list(ESTIMATOR_FEATURES)}")
        self.features = features
        self.model = fit_grnn(X, y, spread)
        self.voxel = tuple(float(v) for v in voxel_size)  # along ``axes`` (an OCTVolume's: y, x, depth)
        self.axes = tuple(axes)
        self.roi = int(roi_size)
        self.ref = None

    def set_reference(self, volume: np.ndarray) -> None:
        self.ref = np.asarray(volume)

    def estimate(self, volume: np.ndarray) -> float:
        from .pipeline import process_sequence

        if self.ref is None:
            raise ConfigError("OCTForceEstimator.reference", None, "set_reference(volume at P0) first")
        fs = "C" if self.features == "C" else "A"
        sf = process_sequence(np.stack([self.ref, np.asarray(volume)]), self.voxel, fs, roi_size=self.roi,
                              axes=self.axes)
        x = sf.X if self.features == "C" else -sf.X.min(axis=1, keepdims=True)
        return float(self.model.predict(x)[0])
