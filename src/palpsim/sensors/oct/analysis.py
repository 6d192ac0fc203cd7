"""Reference measurements on volumes (used by ``palpsim bench oct`` and the tests).

Deliberately simple, volume-only estimators: they check that the emulated volumes
carry the physics the seed 000 pipeline relies on; the pipeline itself lives in
``palpsim.estimation``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["surface_from_gradient", "fit_plane_normal", "speckle_contrast", "fit_attenuation", "ncc_shift"]


def surface_from_gradient(vol_db: np.ndarray, window_px: int = 4, peak_db: float = 10.0) -> np.ndarray:
    """Per A-scan surface from the volume alone [px], shape (ny, nx).

    The surface is the brightest rise along depth: the maximum of the step detector
    mean(dB[k, k+w)) − mean(dB[k−w, k)) (a matched filter for a step, robust to
    speckle). Where a specular peak sits at that edge (its maximum exceeds the tissue
    just below by ``peak_db``), the surface is the peak's sub-pixel centre instead:
    the peak's dB flanks are wide, so the step alone would land on its leading flank.
    """
    v = np.asarray(vol_db, dtype=np.float64)
    w = window_px
    nz = v.shape[2]
    c = np.cumsum(np.pad(v, ((0, 0), (0, 0), (1, 0))), axis=2)
    k = np.arange(w, nz - w + 1)
    step = (c[..., k + w] - 2.0 * c[..., k] + c[..., k - w]) / w
    edge = np.argmax(step, axis=2) + w  # first pixel after the rise
    out = edge - 0.5
    # specular peak check in [edge - 1, edge + 3)
    idx = np.clip(edge[..., None] + np.arange(-1, 3), 1, nz - 2)
    win = np.take_along_axis(v, idx, axis=2)
    kp = np.take_along_axis(idx, np.argmax(win, axis=2)[..., None], axis=2)[..., 0]
    below = np.take_along_axis(v, np.clip(kp[..., None] + np.arange(3, 13), 0, nz - 1), axis=2)
    vp = np.take_along_axis(v, kp[..., None], axis=2)[..., 0]
    spec = vp > np.median(below, axis=2) + peak_db
    vm = np.take_along_axis(v, (kp - 1)[..., None], axis=2)[..., 0]
    vq = np.take_along_axis(v, (kp + 1)[..., None], axis=2)[..., 0]
    den = vm - 2.0 * vp + vq
    frac = np.where(den < 0, 0.5 * (vm - vq) / np.where(den < 0, den, -1.0), 0.0)
    out = np.where(spec, kp + np.clip(frac, -0.5, 0.5), out)
    return out


def fit_plane_normal(depth_px: np.ndarray, pitch_x: float, pitch_y: float, dz: float,
                     mask: np.ndarray | None = None) -> np.ndarray:
    """Unit normal (scan frame, towards the objective) of the least-squares plane
    through surface depths ``depth_px`` (ny, nx) with pixel size ``dz`` [m]."""
    ny, nx = depth_px.shape
    y, x = np.mgrid[0:ny, 0:nx]
    z = -np.asarray(depth_px, float) * dz
    m = np.isfinite(z) if mask is None else (mask & np.isfinite(z))
    A = np.stack([x[m] * pitch_x, y[m] * pitch_y, np.ones(m.sum())], axis=1)
    (a, b, _), *_ = np.linalg.lstsq(A, z[m], rcond=None)
    n = np.array([-a, -b, 1.0])
    return n / np.linalg.norm(n)


def speckle_contrast(intensity: np.ndarray) -> float:
    """σ/μ of linear intensity over A-scans, per depth slice, averaged over slices.

    ``intensity`` (n_ascans, n_depth) from a homogeneous region; normalising per depth
    removes the attenuation trend so only speckle remains.
    """
    I = np.asarray(intensity, dtype=float)
    c = I.std(axis=0) / I.mean(axis=0)
    return float(np.mean(c))


def fit_attenuation(mean_ascan: np.ndarray, depth: np.ndarray, noise_mean: float = 0.0,
                    system: np.ndarray | None = None) -> float:
    """μ_t [1/m] from a log-linear fit of (mean intensity − noise) / system response
    against physical depth ``depth`` [m] (model μ_b exp(−2 μ_t z))."""
    s = np.asarray(mean_ascan, float) - noise_mean
    if system is not None:
        s = s / system
    ok = s > 0
    slope = np.polyfit(np.asarray(depth, float)[ok], np.log(s[ok]), 1)[0]
    return float(-slope / 2.0)


def ncc_shift(a: np.ndarray, b: np.ndarray, max_shift: int = 4) -> tuple[tuple[int, int], float]:
    """Integer lateral shift (dy, dx) maximising the NCC of b against a (arrays [y, x, ...]).

    b(y + dy, x + dx) ≈ a(y, x). Returns ((dy, dx), peak NCC).
    """
    best, arg = -2.0, (0, 0)
    ny, nx = a.shape[:2]
    m = max_shift
    A = a[m:ny - m, m:nx - m]
    A = (A - A.mean()) / A.std()
    for dy in range(-m, m + 1):
        for dx in range(-m, m + 1):
            B = b[m + dy:ny - m + dy, m + dx:nx - m + dx]
            B = (B - B.mean()) / B.std()
            r = float(np.mean(A * B))
            if r > best:
                best, arg = r, (dy, dx)
    return arg, best
