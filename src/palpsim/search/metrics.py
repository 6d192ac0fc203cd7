"""Stiffness maps, detected nodules and the detection metrics of the palpation literature.

- :func:`stiffness_map`: a GP posterior (mean, std) of the probed values on a grid of
  surface cells; both strategies are mapped the same way, so they compare on equal terms.
- :func:`detect`: cells whose mean exceeds the level (or the cells of a given mask),
  grouped into 8-connected components; each component is a detected nodule with its
  value-weighted centre and an equivalent diameter ``2 sqrt(area / pi)``.
- :func:`reference_mask`: the detection rule of the ``global_palpation`` trials. A cell is
  nodule when the map says, with one-sided confidence Phi(z) (z = 1.96: 97.5 %), that its
  stiffness exceeds the reading a nodule-free phantom would give:
  ``(mean - E_ref) / sqrt(std^2 + (u E_ref)^2) > z``, with ``E_ref`` the homogeneous
  layer's eq. 2 stiffness from contact theory, ``u`` that reference's relative
  uncertainty and ``std`` the GP posterior std (a z-test of "no nodule here").
- :func:`truth_mask`: the cells above a nodule (inside its lateral disc).
- :func:`evaluate`: cell sensitivity TP / (TP + FN) and specificity TN / (TN + FP) on the
  grid (as Nichols & Okamura and Yan et al. report them); per nodule, found when a detected
  centre lies within its radius plus ``tolerance`` of its lateral centre (each detection
  matches at most one nodule, nearest first); localisation error = mean lateral distance of
  the matched centres [m]; ``n_false`` = detections matching no nodule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .planners import Probe, Region, fit_gp

__all__ = ["Detection", "stiffness_map", "detect", "reference_mask", "truth_mask", "match", "evaluate"]


@dataclass(frozen=True)
class Detection:
    """A detected nodule: lateral centre [m], equivalent diameter [m], cells, peak value."""

    x: float
    y: float
    diameter: float
    n_cells: int
    peak: float


def stiffness_map(history: list[Probe], region: Region, spacing: float = 1e-3, length_scale: float = 5e-3):
    """(xs, ys, mean (ny, nx), std (ny, nx)) of the GP fitted to ``history``."""
    xs, ys = region.grid(spacing)
    gx, gy = np.meshgrid(xs, ys)
    gp = fit_gp(history, length_scale)
    mu, sd = gp.predict(np.column_stack([gx.ravel(), gy.ravel()]), return_std=True)
    return xs, ys, mu.reshape(gx.shape), sd.reshape(gx.shape)


def reference_mask(mean: np.ndarray, std: np.ndarray, reference: float, rel_uncertainty: float,
                   z: float = 1.96) -> np.ndarray:
    """(ny, nx) bool: ``(mean - reference) / sqrt(std^2 + (rel_uncertainty reference)^2) > z``.

    A one-sided z-test per cell of "this cell reads like the nodule-free phantom": the
    null's spread is the map's own posterior std and the reference's stated uncertainty.
    Args: ``mean``, ``std`` [Pa] (the GP map), ``reference`` [Pa] (> 0), ``rel_uncertainty``
    [-] (>= 0), ``z`` [-] (> 0)."""
    from ..errors import check_range

    check_range("reference", reference, 0.0, None, lo_inclusive=False, unit="Pa")
    check_range("rel_uncertainty", rel_uncertainty, 0.0, 1.0, unit="(dimensionless)")
    check_range("z", z, 0.0, 10.0, lo_inclusive=False, unit="(dimensionless)")
    mean, std = np.asarray(mean, float), np.asarray(std, float)
    if mean.shape != std.shape:
        raise ValueError(f"mean {mean.shape} and std {std.shape} differ in shape")
    sigma = np.sqrt(std**2 + (rel_uncertainty * reference) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.where(sigma > 0, (mean - reference) / sigma, np.where(mean > reference, np.inf, -np.inf))
    return score > z


def detect(mean: np.ndarray, xs: np.ndarray, ys: np.ndarray, level: float, min_cells: int = 1,
           mask: np.ndarray | None = None) -> list[Detection]:
    """Components of ``mean > level`` (8-connected), or of ``mask`` when given (e.g.
    :func:`reference_mask`; ``level`` is then the reference the centres are weighted
    above), as :class:`Detection` (largest first)."""
    from scipy import ndimage

    mask = np.asarray(mean) > level if mask is None else np.asarray(mask, bool)
    lab, n = ndimage.label(mask, structure=np.ones((3, 3), int))
    cell = abs(float(xs[1] - xs[0])) * abs(float(ys[1] - ys[0])) if len(xs) > 1 and len(ys) > 1 else 0.0
    gx, gy = np.meshgrid(xs, ys)
    out = []
    for k in range(1, n + 1):
        sel = lab == k
        if sel.sum() < min_cells:
            continue
        w = np.clip(np.asarray(mean)[sel] - level, 0.0, None)
        w = w / w.sum() if w.sum() > 0 else np.full(w.shape, 1.0 / w.size)
        out.append(Detection(float((gx[sel] * w).sum()), float((gy[sel] * w).sum()),
                             2.0 * math.sqrt(sel.sum() * cell / math.pi), int(sel.sum()), float(np.asarray(mean)[sel].max())))
    return sorted(out, key=lambda d: -d.n_cells)


def truth_mask(nodules, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(ny, nx) bool: cells whose centre lies inside a nodule's lateral disc."""
    gx, gy = np.meshgrid(xs, ys)
    m = np.zeros(gx.shape, bool)
    for n in nodules:
        m |= (gx - n.x) ** 2 + (gy - n.y) ** 2 <= (0.5 * n.diameter) ** 2
    return m


def match(detections, nodules, tolerance: float = 2e-3) -> list[tuple[int, int, float]]:
    """Detections paired one-to-one with nodules, nearest pairs first: (detection index,
    nodule index, centre distance [m]) for each pair closer than the nodule's radius +
    ``tolerance`` [m]. Anything with ``x``, ``y`` (and ``diameter`` for nodules) [m]."""
    pairs = sorted(((math.hypot(d.x - n.x, d.y - n.y), i, j) for i, d in enumerate(detections)
                    for j, n in enumerate(nodules)), key=lambda t: t[0])
    used_d, used_n, out = set(), set(), []
    for dist, i, j in pairs:
        if i in used_d or j in used_n or dist > 0.5 * nodules[j].diameter + tolerance:
            continue
        used_d.add(i)
        used_n.add(j)
        out.append((i, j, dist))
    return out


def evaluate(detections: list[Detection], nodules, predicted: np.ndarray, truth: np.ndarray,
             tolerance: float = 2e-3) -> dict:
    """Cell and nodule metrics (see the module docstring). Missing rates are None."""
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    tp = int((predicted & truth).sum())
    fn = int((~predicted & truth).sum())
    tn = int((~predicted & ~truth).sum())
    fp = int((predicted & ~truth).sum())
    pairs = match(detections, nodules, tolerance)
    used_d, used_n, errs = {i for i, _, _ in pairs}, {j for _, j, _ in pairs}, [d for _, _, d in pairs]
    return {
        "sensitivity": tp / (tp + fn) if tp + fn else None,
        "specificity": tn / (tn + fp) if tn + fp else None,
        "n_nodules": len(nodules),
        "n_found": len(used_n),
        "n_false": len(detections) - len(used_d),
        "nodule_sensitivity": len(used_n) / len(nodules) if nodules else None,
        "localisation_error_mm": float(np.mean(errs)) * 1e3 if errs else None,
        "cells": {"tp": tp, "fn": fn, "tn": tn, "fp": fp},
    }
