"""OCT volume → deformation features, as in Otte et al. 2016 (seed 000), Sec. II-B.

Every step is a pure function on arrays. Conventions (the estimator sees only these):

* A volume is indexed ``volume[ix, iy, iz]``, shape ``(n_x, n_y, n_z)``: two lateral axes,
  then the axial (A-scan) axis with the depth index ``iz`` growing away from the probe.
  ``ix`` and ``iy`` are the volume's own first and second axes, whatever the scanner calls
  them: an :class:`palpsim.sensors.oct.OCTVolume` is ``[y, x, depth]``, so for it ``ix`` is the
  scanner's y (slow) axis. :func:`process_sequence` takes the names (``axes``) with the voxel
  sizes in the same order, checks the third is ``"depth"``, and reports the tip positions
  along those names (:attr:`SequenceFeatures.lateral_axes`). The lateral pitch must be
  isotropic, so the lateral order never changes a feature's value.
* Lateral positions are ``(x, y)`` in pixel indices (floats), i.e. ``(ix, iy)``. OpenCV works
  in ``(col, row)`` = ``(iy, ix)``; the conversion happens only inside this module.
* Surface heights from :func:`segment_surface` are *depths* in axial pixels (continuous, voxel
  ``k``'s centre at ``k``). :func:`elevation` turns them into an elevation in metres,
  ``S = -h * dz`` (up, towards the probe, is positive, so an indentation gives ``ΔS < 0``).

Parameters from the paper (Otte 2016, Sec. II-B): MIP Gaussian 5 px / σ 0.5 px, ROI 60 × 60 px,
surface Gaussian 11 px / σ 1 px. Everything else is marked "assumed" where it is defined.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from ..errors import ConfigError, check_positive

__all__ = [
    "MIP_KERNEL_PX",
    "MIP_SIGMA_PX",
    "ROI_SIZE_PX",
    "SURFACE_KERNEL_PX",
    "SURFACE_SIGMA_PX",
    "AXIAL_SMOOTH_PX",
    "TEMPLATE_HALF_PX",
    "FEATURE_GRID",
    "FEATURE_SETS",
    "TipDetection",
    "TipTemplate",
    "Roi",
    "SequenceFeatures",
    "mip",
    "smooth_mip",
    "otsu_threshold",
    "segment_tip",
    "make_template",
    "track_tip",
    "roi_in_front",
    "extract_roi",
    "segment_surface",
    "fill_invalid",
    "smooth_surface",
    "elevation",
    "surface_normals",
    "features",
    "n_features",
    "process_sequence",
    "process_sequences",
]

MIP_KERNEL_PX = 5  # Otte 2016 Sec. II-B: Gaussian on the MIP, size 5 px
MIP_SIGMA_PX = 0.5  # Otte 2016 Sec. II-B
ROI_SIZE_PX = 60  # Otte 2016 Sec. II-B: 60 x 60 px ROI in front of the instrument
SURFACE_KERNEL_PX = 11  # Otte 2016 Sec. II-B: 2D Gaussian on the segmentation, size 11 px
SURFACE_SIGMA_PX = 1.0  # Otte 2016 Sec. II-B
# assumed: centred axial median before the per-A-scan threshold; 5 px ≈ 26 µm ≈ 3-4 speckle
# grains (axial resolution ≈ 7.5 µm / n). A median keeps the air/tissue step where it is and
# ignores 1-2 px spikes (a speckle spike in air; the specular surface peak, whose PSF tails a
# mean would smear 2-3 px upwards in dB data).
AXIAL_SMOOTH_PX = 5
# assumed: in "auto" mode the instrument is what deviates from the MIP's median (the tissue,
# which covers most of P0's field) by more than 6 robust standard deviations (1.4826 · MAD).
TIP_DEVIATION_SIGMAS = 6.0
# assumed: a specular surface peak is a raw maximum within 4 px below the threshold crossing
# that stands > 10 dB above the median of the 7 samples after it (dB speckle exceeds its
# median by 10 dB with probability ~1e-3 per sample). Its PSF skirt in log data crosses the
# threshold ~2 px above the surface, so the peak, not the crossing, marks the surface.
SPECULAR_WINDOW_PX = 4
SPECULAR_CONTRAST_DB = 10.0
# assumed: NCC template half-size; 49 × 49 px ≈ 3.1 mm holds the tip and 1.5 mm of shaft.
TEMPLATE_HALF_PX = 24
# assumed: the template is weighted by P0's instrument mask dilated by 1 px (the tool and its
# edge). Unweighted, the tissue around the tip — whose MIP changes as a dimple forms (the
# specular peak fades on its slopes) — pulled the match 18 px off on an emulated volume.
TEMPLATE_MASK_DILATION_PX = 1
# assumed: the paper does not give the GRNN input layout; ΔS and Δn are block-averaged on a
# 6 × 6 grid of 10 × 10 px cells (0.64 mm at 64 µm) → 36 values per scalar field.
FEATURE_GRID = 6
# assumed: mask pixels within 1 px of the extreme projection form an instrument "end".
TIP_END_TOLERANCE_PX = 1.0
FEATURE_SETS = ("A", "B", "C")  # Otte 2016 Sec. II-C: indentation, normals, both


@dataclass(frozen=True)
class TipDetection:
    """Instrument tip found in a (smoothed) MIP.

    Attributes:
        position_px: tip ``(x, y)`` [px]: mean of the mask pixels at the tip end.
        orientation_rad: angle of the unit axis pointing from the shaft to the tip,
            ``atan2(e_y, e_x)`` in the ``(x, y)`` pixel plane [rad].
        mask: instrument mask, bool ``(n_x, n_y)``.
        contour: the instrument's outer contour, int ``(k, 2)`` in ``(x, y)`` [px].
    """

    position_px: np.ndarray
    orientation_rad: float
    mask: np.ndarray
    contour: np.ndarray

    @property
    def axis(self) -> np.ndarray:
        """Unit vector ``(e_x, e_y)`` from shaft to tip."""
        return np.array([np.cos(self.orientation_rad), np.sin(self.orientation_rad)])


@dataclass(frozen=True)
class TipTemplate:
    """NCC template cut from the reference MIP.

    Attributes:
        patch: float32 ``(h, w)`` image patch.
        tip_offset_px: tip ``(x, y)`` relative to the patch's first pixel [px].
        weight: float32 ``(h, w)`` 0/1 pixels that take part in the match, or None (all).
    """

    patch: np.ndarray
    tip_offset_px: np.ndarray
    weight: np.ndarray | None = None


@dataclass(frozen=True)
class Roi:
    """A ``size × size`` lateral sampling grid ahead of the tip.

    ``ix[a, b], iy[a, b]`` are the A-scan indices of grid point ``(a, b)``: ``a`` runs forward
    along the instrument axis ``u`` (row 0 through the tip), ``b`` across it along ``v`` (``u``
    turned by +90° in the ``(x, y)`` plane). ``shift_px`` is how far the grid was moved to fit
    the scan field (``border="shift"``).
    """

    ix: np.ndarray
    iy: np.ndarray
    axis: np.ndarray
    shift_px: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.ix.shape


@dataclass(frozen=True)
class SequenceFeatures:
    """Result of :func:`process_sequence` for one set (P0, P1 … PN).

    Attributes:
        X: features of poses 1 … N, ``(N, n_features)``.
        feature_set: "A", "B" or "C".
        tip0: detection in the reference pose P0.
        tip_px: tracked tip ``(x, y)`` of every pose, ``(N + 1, 2)``; row 0 is P0 [px].
        depth0_px: P0 surface depth in each pose's ROI, ``(N, size, size)`` [axial px].
        depth_px: Pi surface depth in the same ROI, ``(N, size, size)`` [axial px].
        roi_shift_px: ROI border shifts, ``(N, 2)`` [px].
        lateral_axes: names of the volume axes ``tip_px`` columns run along (the volume's
            first two; ``("y", "x")`` for an :class:`palpsim.sensors.oct.OCTVolume`).
    """

    X: np.ndarray
    feature_set: str
    tip0: TipDetection
    tip_px: np.ndarray
    depth0_px: np.ndarray
    depth_px: np.ndarray
    roi_shift_px: np.ndarray
    lateral_axes: tuple[str, str] = ("ix", "iy")


# --------------------------------------------------------------------------- projections


def _check_volume(volume, field: str = "volume") -> np.ndarray:
    v = np.asarray(volume)
    if v.ndim != 3 or min(v.shape) < 1 or not np.issubdtype(v.dtype, np.number):
        raise ConfigError(field, getattr(v, "shape", v), "a real 3-D array (n_x, n_y, n_z)")
    return v


def _check_image(img, field: str) -> np.ndarray:
    a = np.asarray(img, dtype=np.float64)
    if a.ndim != 2 or min(a.shape) < 2:
        raise ConfigError(field, np.shape(img), "a 2-D array with at least 2 x 2 pixels")
    if not np.all(np.isfinite(a)):
        raise ConfigError(field, "non-finite values", "finite values")
    return a


def mip(volume) -> np.ndarray:
    """Maximum intensity projection along the axial axis: ``(n_x, n_y, n_z) → (n_x, n_y)``."""
    return _check_volume(volume).max(axis=2).astype(np.float64)


def smooth_mip(img) -> np.ndarray:
    """Gaussian filter of the MIP, 5 × 5 px, σ = 0.5 px (Otte 2016); borders reflected (OpenCV default)."""
    a = _check_image(img, "mip_img")
    return cv2.GaussianBlur(a, (MIP_KERNEL_PX, MIP_KERNEL_PX), MIP_SIGMA_PX, borderType=cv2.BORDER_REFLECT_101)


def _axial_median(v: np.ndarray, k: int) -> np.ndarray:
    """Running median of ``k`` samples along the last axis, edges repeated: exactly
    ``ndimage.median_filter(v, size=(1, ..., 1, k), mode="nearest")`` (tested), compiled
    per A-scan for odd k (the median is one of the inputs: the same bits)."""
    if k % 2 == 0:
        return ndimage.median_filter(v, size=(1,) * (v.ndim - 1) + (k,), mode="nearest")
    from ._kernels import axial_median_rows

    v2 = np.ascontiguousarray(v, dtype=np.float64).reshape(-1, v.shape[-1])
    out = np.empty_like(v2)
    axial_median_rows(v2, k, out)
    return out.reshape(v.shape)


def otsu_threshold(values, axis: int = -1) -> np.ndarray | float:
    """Otsu's threshold (maximum between-class variance) of the values along ``axis``.

    Exact over the sample values (a histogram with one bin per distinct value), vectorised over
    the other axes. The threshold is the midpoint between the last value of the low class and
    the first of the high class, so ``values > t`` is the high class. Returns a float for 1-D
    input, else an array without ``axis``.
    """
    x = np.moveaxis(np.asarray(values, dtype=np.float64), axis, -1)
    if x.shape[-1] < 2:
        raise ConfigError("values", x.shape, "at least 2 values along the axis")
    s = np.sort(x, axis=-1)
    n = s.shape[-1]
    c = np.cumsum(s, axis=-1)
    k = np.arange(1, n, dtype=np.float64)
    mu0 = c[..., :-1] / k
    mu1 = (c[..., -1:] - c[..., :-1]) / (n - k)
    w0 = k / n
    var_b = w0 * (1.0 - w0) * (mu0 - mu1) ** 2
    var_b = np.where(s[..., 1:] > s[..., :-1], var_b, -1.0)  # no split between equal values
    kk = np.argmax(var_b, axis=-1)[..., None]
    t = 0.5 * (np.take_along_axis(s, kk, -1) + np.take_along_axis(s, kk + 1, -1))[..., 0]
    return float(t) if t.ndim == 0 else t


# --------------------------------------------------------------------------- instrument


def _border_distance(pts: np.ndarray, shape: tuple[int, int]) -> float:
    """Smallest distance of any of ``pts`` (x, y) to the image border [px]."""
    d = np.minimum.reduce([pts[:, 0], pts[:, 1], shape[0] - 1 - pts[:, 0], shape[1] - 1 - pts[:, 1]])
    return float(d.min())


def segment_tip(mip_img, threshold: float | None = None, polarity: str = "auto") -> TipDetection:
    """Segment the instrument in a smoothed MIP and find its tip and orientation.

    1. Instrument pixels. ``polarity="bright"`` / ``"dark"``: above / below ``threshold``
       (default Otsu of the MIP). ``"auto"`` (default): pixels deviating from the MIP's median
       by more than ``threshold`` (default 6 robust σ = 6 · 1.4826 · MAD, assumed; the tissue
       covers most of P0's field, so the median is the tissue). A resin tool can appear
       bright (its reflection dominates) or dark (the tissue's specular surface peak outshines
       the out-of-focus tool, which shadows the tissue under it) or both along its length —
       ``palpsim.sensors.oct`` renders a dark shaft and a dimmer-than-tissue tip.
    2. ``cv2.findContours`` (external), largest contour by area, filled to a mask.
    3. PCA of the mask pixels: the principal axis is the instrument axis in ``x–y``.
    4. Which end is the tip: the shaft comes from the trocar outside the scan field, so the
       shaft end touches (or is nearer to) the field border; the tip is the end whose pixels
       are farthest from the border. The axis is signed to point from shaft to tip.
    5. Tip position: mean of the mask pixels within 1 px (assumed) of the extreme projection
       at the tip end — the centre of the tip's front, not a corner of it.
    """
    img = _check_image(mip_img, "mip_img")
    if polarity not in ("auto", "bright", "dark"):
        raise ConfigError("polarity", polarity, "'auto', 'bright' or 'dark'")
    if polarity == "auto":
        med = float(np.median(img))
        dev = np.abs(img - med)
        t = TIP_DEVIATION_SIGMAS * 1.4826 * float(np.median(dev)) if threshold is None else float(threshold)
        binary = (dev > t).astype(np.uint8)
    else:
        t = otsu_threshold(img.ravel()) if threshold is None else float(threshold)
        binary = ((img > t) if polarity == "bright" else (img <= t)).astype(np.uint8)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ConfigError("mip_img", f"nothing above threshold {t:g}", "an image showing the instrument")
    c = max(contours, key=cv2.contourArea)
    mask = np.zeros_like(binary)
    cv2.drawContours(mask, [c], -1, 1, thickness=cv2.FILLED)
    pts = np.argwhere(mask > 0).astype(np.float64)  # (ix, iy) = (x, y)
    if len(pts) < 3:
        raise ConfigError("mip_img", f"largest bright region has {len(pts)} px", "an instrument of >= 3 px")
    centre = pts.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((pts - centre).T))
    e = v[:, int(np.argmax(w))]
    proj = (pts - centre) @ e
    plus = pts[proj >= proj.max() - TIP_END_TOLERANCE_PX]
    minus = pts[proj <= proj.min() + TIP_END_TOLERANCE_PX]
    if _border_distance(minus, img.shape) > _border_distance(plus, img.shape):
        e, plus = -e, minus
    return TipDetection(
        position_px=plus.mean(axis=0),
        orientation_rad=float(np.arctan2(e[1], e[0])),
        mask=mask.astype(bool),
        contour=c[:, 0, ::-1].astype(np.int64),
    )


def make_template(mip_img, tip_px, half_size: int = TEMPLATE_HALF_PX, mask=None) -> TipTemplate:
    """Cut a ``(2·half_size + 1)²`` patch around the tip (clipped at the field border).

    ``mask`` (bool, image shape; e.g. :attr:`TipDetection.mask`): only the instrument,
    dilated by :data:`TEMPLATE_MASK_DILATION_PX`, takes part in the match.
    """
    img = _check_image(mip_img, "mip_img")
    if int(half_size) != half_size or half_size < 2:
        raise ConfigError("half_size", half_size, "an integer >= 2 [px]")
    p = np.rint(np.asarray(tip_px, dtype=np.float64)).astype(int)
    lo = np.maximum(p - half_size, 0)
    hi = np.minimum(p + half_size + 1, img.shape)
    if np.any(hi - lo < 3):
        raise ConfigError("tip_px", tuple(tip_px), f"a position inside the {img.shape} image")
    patch = img[lo[0] : hi[0], lo[1] : hi[1]].astype(np.float32)
    weight = None
    if mask is not None:
        m = np.asarray(mask, dtype=np.uint8)
        if m.shape != img.shape:
            raise ConfigError("mask", m.shape, f"a mask of the image's shape {img.shape}")
        k = 2 * TEMPLATE_MASK_DILATION_PX + 1
        weight = cv2.dilate(m, np.ones((k, k), np.uint8))[lo[0] : hi[0], lo[1] : hi[1]].astype(np.float32)
        if weight.sum() < 3:
            raise ConfigError("mask", int(weight.sum()), "an instrument mask with >= 3 px in the template")
    return TipTemplate(patch=patch, tip_offset_px=np.asarray(tip_px, dtype=np.float64) - lo, weight=weight)


def _parabola_peak(r_m: float, r_0: float, r_p: float) -> float:
    den = r_m - 2.0 * r_0 + r_p
    return 0.0 if den >= 0 else float(np.clip(0.5 * (r_m - r_p) / den, -0.5, 0.5))


def track_tip(template: TipTemplate, mip_img) -> np.ndarray:
    """Locate the template in a later pose's smoothed MIP by normalised cross-correlation.

    ``cv2.matchTemplate`` with ``TM_CCOEFF_NORMED`` (zero-mean NCC, robust to the overall
    brightness change between poses), weighted by the template's mask if it has one; the peak is refined to sub-pixel by a parabola through
    the peak and its neighbours along each axis. Returns the tip ``(x, y)`` [px].
    """
    img = _check_image(mip_img, "mip_img").astype(np.float32)
    if template.patch.shape[0] > img.shape[0] or template.patch.shape[1] > img.shape[1]:
        raise ConfigError("template", template.patch.shape, f"a patch no larger than the image {img.shape}")
    r = cv2.matchTemplate(img, template.patch, cv2.TM_CCOEFF_NORMED, mask=template.weight)
    r = np.nan_to_num(r, nan=-1.0, posinf=-1.0, neginf=-1.0)
    i, j = np.unravel_index(int(np.argmax(r)), r.shape)
    di = _parabola_peak(r[i - 1, j], r[i, j], r[i + 1, j]) if 0 < i < r.shape[0] - 1 else 0.0
    dj = _parabola_peak(r[i, j - 1], r[i, j], r[i, j + 1]) if 0 < j < r.shape[1] - 1 else 0.0
    return np.array([i + di, j + dj]) + template.tip_offset_px


# --------------------------------------------------------------------------- ROI + surface


def roi_in_front(
    tip_px,
    orientation_rad: float,
    field_shape: tuple[int, int],
    size: int = ROI_SIZE_PX,
    border: str = "shift",
) -> Roi:
    """The ``size × size`` px grid ahead of the tip, aligned with the instrument axis.

    Grid point ``(a, b)`` sits at ``tip + a·u + (b − (size − 1)/2)·v`` and takes the nearest
    A-scan (no interpolation of speckle; the rounding moves samples by ≤ 0.5 px, identically
    for S0 and Si, so it cancels in ΔS). Borders: ``"shift"`` moves the whole grid the least
    distance that puts every point inside the scan field (``shift_px`` records it);
    ``"raise"`` raises :class:`ConfigError` when any point falls outside.
    """
    if int(size) != size or size < 2:
        raise ConfigError("size", size, "an integer >= 2 [px]")
    if border not in ("shift", "raise"):
        raise ConfigError("border", border, "'shift' or 'raise'")
    nx, ny = (int(field_shape[0]), int(field_shape[1]))
    u = np.array([np.cos(orientation_rad), np.sin(orientation_rad)])
    v = np.array([-u[1], u[0]])
    a = np.arange(size, dtype=np.float64)
    b = a - 0.5 * (size - 1)
    p = np.asarray(tip_px, dtype=np.float64) + a[:, None, None] * u + b[None, :, None] * v
    lo, hi = p.reshape(-1, 2).min(axis=0), p.reshape(-1, 2).max(axis=0)
    limit = np.array([nx - 1, ny - 1], dtype=np.float64)
    if np.any(hi - lo > limit):
        raise ConfigError("size", size, f"a rotated ROI that fits the {nx} x {ny} px scan field")
    shift = np.maximum(-lo, 0.0) - np.maximum(hi - limit, 0.0)
    if border == "raise" and np.any(shift != 0):
        raise ConfigError("tip_px", tuple(np.asarray(tip_px).tolist()), "a ROI inside the scan field (border='raise')")
    q = np.clip(np.floor(p + shift + 0.5), 0, limit).astype(np.intp)  # halves round up
    return Roi(ix=q[..., 0], iy=q[..., 1], axis=u, shift_px=shift)


def extract_roi(volume, roi: Roi) -> np.ndarray:
    """The ROI's A-scans, ``(size, size, n_z)``."""
    v = _check_volume(volume)
    if roi.ix.max() >= v.shape[0] or roi.iy.max() >= v.shape[1]:
        raise ConfigError("roi", roi.shape, f"a grid inside the volume's {v.shape[:2]} scan field")
    return v[roi.ix, roi.iy, :]


def segment_surface(volume_roi, exclude=None, axial_smooth_px: int = AXIAL_SMOOTH_PX) -> np.ndarray:
    """Tissue surface depth per A-scan by a histogram (Otsu) threshold [axial px].

    Per A-scan: centred median of ``axial_smooth_px`` along z (assumed, :data:`AXIAL_SMOOTH_PX`),
    Otsu threshold of that A-scan's own histogram (separates air/noise floor and deep,
    attenuated tissue from the bright band under the surface), then the first sample from the
    top above the threshold, refined by linear interpolation between it and the sample above.
    For a step of height A and a threshold of A/2 this gives the air/tissue interface between
    voxels. If a specular surface peak follows within :data:`SPECULAR_WINDOW_PX`
    (> :data:`SPECULAR_CONTRAST_DB` above the tissue after it), the surface is the peak's
    parabolic sub-pixel position instead. Input: log-compressed intensity [dB], as OCT devices
    and ``palpsim.sensors.oct`` deliver (convert linear data with ``10·log10``). A-scans flagged in ``exclude`` (bool, e.g. the instrument mask: the instrument is
    opaque and shadows the tissue, so the first crossing there would be the instrument's
    reflection) and A-scans with no crossing are NaN — see :func:`fill_invalid`.
    """
    v = np.asarray(volume_roi, dtype=np.float64)
    if v.ndim < 2 or v.shape[-1] < 3:
        raise ConfigError("volume_roi", v.shape, "an array (..., n_z) with n_z >= 3")
    if int(axial_smooth_px) != axial_smooth_px or axial_smooth_px < 1:
        raise ConfigError("axial_smooth_px", axial_smooth_px, "an integer >= 1 [px]")
    a = _axial_median(v, int(axial_smooth_px))
    t = np.asarray(otsu_threshold(a, axis=-1))[..., None]
    above = a > t
    above[..., : int(axial_smooth_px) // 2] = False  # the median's padded edge is no surface
    k = np.argmax(above, axis=-1)
    found = above.any(axis=-1)
    a_k = np.take_along_axis(a, k[..., None], -1)[..., 0]
    a_km = np.take_along_axis(a, np.maximum(k - 1, 0)[..., None], -1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(k > 0, (t[..., 0] - a_km) / (a_k - a_km), 0.0)
    depth = np.where(k > 0, k - 1 + np.clip(frac, 0.0, 1.0), 0.0)
    depth = _specular_refine(v, k, depth)
    bad = ~found
    if exclude is not None:
        ex = np.asarray(exclude, dtype=bool)
        if ex.shape != depth.shape:
            raise ConfigError("exclude", ex.shape, f"a bool mask of shape {depth.shape}")
        bad |= ex
    return np.where(bad, np.nan, depth)


def _specular_refine(v: np.ndarray, k: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Move the surface to a specular peak just below the crossing ``k`` (see segment_surface)."""
    nz = v.shape[-1]
    W, after = SPECULAR_WINDOW_PX, 7
    kk = np.clip(k[..., None] + np.arange(W + 1), 0, nz - 1)
    win = np.take_along_axis(v, kk, -1)
    p = np.take_along_axis(kk, np.argmax(win, axis=-1)[..., None], -1)[..., 0]
    tail = np.take_along_axis(v, np.clip(p[..., None] + 1 + np.arange(after), 0, nz - 1), -1)
    peak = np.take_along_axis(v, p[..., None], -1)[..., 0]
    ok = (peak - np.median(tail, axis=-1) > SPECULAR_CONTRAST_DB) & (p > 0) & (p < nz - 1)
    pm = np.take_along_axis(v, np.maximum(p - 1, 0)[..., None], -1)[..., 0]
    pp = np.take_along_axis(v, np.minimum(p + 1, nz - 1)[..., None], -1)[..., 0]
    den = pm - 2.0 * peak + pp
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, np.clip(0.5 * (pm - pp) / den, -0.5, 0.5), 0.0)
    return np.where(ok, p + off, depth)


def fill_invalid(h) -> np.ndarray:
    """Replace NaN heights by the nearest valid one (Euclidean, in px)."""
    h = np.asarray(h, dtype=np.float64)
    bad = ~np.isfinite(h)
    if bad.all():
        raise ConfigError("h", "all NaN", "a height map with at least one valid A-scan")
    if not bad.any():
        return h.copy()
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return h[tuple(idx)]


def smooth_surface(h) -> np.ndarray:
    """2D Gaussian of the height map, 11 × 11 px, σ = 1 px (Otte 2016); borders replicated.

    Replicated borders (assumed) keep the ROI's edge rows from being pulled towards values
    mirrored from inside the dimple.
    """
    a = _check_image(h, "h")
    return cv2.GaussianBlur(a, (SURFACE_KERNEL_PX, SURFACE_KERNEL_PX), SURFACE_SIGMA_PX, borderType=cv2.BORDER_REPLICATE)


def elevation(depth_px, dz: float) -> np.ndarray:
    """Surface elevation ``S = −depth · dz`` [m] from a depth map in axial px."""
    dz = check_positive("dz", dz, "m")
    return -np.asarray(depth_px, dtype=np.float64) * dz


def surface_normals(h, dx: float, dz: float) -> np.ndarray:
    """Unit surface normals ``(..., 3)`` of a depth map ``h`` [axial px] on a grid of pitch ``dx``.

    With the elevation ``S = −h·dz`` [m], ``n = (−∂S/∂u, −∂S/∂v, 1) / ‖·‖`` in the grid's
    own frame (``u`` along axis 0, ``v`` along axis 1, third component up, towards the probe).
    Derivatives: central differences inside, one-sided at the edges (``numpy.gradient``).
    """
    dx = check_positive("dx", dx, "m")
    s = elevation(_check_image(h, "h"), dz)
    gu, gv = np.gradient(s, dx)
    n = np.stack([-gu, -gv, np.ones_like(s)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- features


def _block_mean(a: np.ndarray, grid: int) -> np.ndarray:
    nu, nv = a.shape
    return a.reshape(grid, nu // grid, grid, nv // grid).mean(axis=(1, 3))


def n_features(feature_set: str, grid: int = FEATURE_GRID) -> int:
    """Length of the feature vector: A: grid², B: 2·grid², C: 3·grid²."""
    if feature_set not in FEATURE_SETS:
        raise ConfigError("feature_set", feature_set, f"one of {FEATURE_SETS}")
    return {"A": 1, "B": 2, "C": 3}[feature_set] * grid * grid


def features(S0, Si, n0, ni, feature_set: str = "C", grid: int = FEATURE_GRID) -> np.ndarray:
    """Feature vector of one pose.

    ``ΔS = Si − S0`` [m] and ``Δn = ni − n0`` (in-plane components ``u, v``; ``Δn_z`` is
    second order in the slope and carries no direction, Otte 2016 Fig. 4 shows the x–y
    projection) are block-averaged on a ``grid × grid`` grid (assumed, :data:`FEATURE_GRID`)
    and flattened row-major (``a`` forward along the instrument, then ``b`` across):

    * A: ``[ΔS]`` (grid²) — indentation only
    * B: ``[Δn_u, Δn_v]`` (2·grid²) — normals only
    * C: ``[ΔS, Δn_u, Δn_v]`` (3·grid²)

    The fields mix units (m and 1); the GRNN z-scores every feature (see ``grnn``).
    """
    k = n_features(feature_set, grid)  # validates feature_set
    if int(grid) != grid or grid < 1:
        raise ConfigError("grid", grid, "a positive integer")
    S0, Si = np.asarray(S0, dtype=np.float64), np.asarray(Si, dtype=np.float64)
    n0, ni = np.asarray(n0, dtype=np.float64), np.asarray(ni, dtype=np.float64)
    if S0.ndim != 2 or Si.shape != S0.shape:
        raise ConfigError("Si", Si.shape, f"a 2-D map with the shape of S0 {S0.shape}")
    if n0.shape != S0.shape + (3,) or ni.shape != n0.shape:
        raise ConfigError("ni", ni.shape, f"normals of shape {S0.shape + (3,)} like n0")
    if S0.shape[0] % grid or S0.shape[1] % grid:
        raise ConfigError("grid", grid, f"a divisor of the ROI shape {S0.shape}")
    parts = []
    if feature_set in ("A", "C"):
        parts.append(_block_mean(Si - S0, grid).ravel())
    if feature_set in ("B", "C"):
        dn = ni - n0
        parts += [_block_mean(dn[..., 0], grid).ravel(), _block_mean(dn[..., 1], grid).ravel()]
    out = np.concatenate(parts)
    assert out.size == k
    return out


def _surface(volume, roi: Roi, exclude: np.ndarray) -> np.ndarray:
    h = segment_surface(extract_roi(volume, roi), exclude=exclude[roi.ix, roi.iy])
    return smooth_surface(fill_invalid(h))


def _raw_depth_on(volume: np.ndarray, rois: Sequence[Roi]) -> np.ndarray:
    """:func:`segment_surface` (no exclusion) of the A-scans any of ``rois`` samples, as a
    full ``(nx, ny)`` map (NaN elsewhere)."""
    cover = np.zeros(volume.shape[:2], dtype=bool)
    for roi in rois:
        if roi.ix.max() >= volume.shape[0] or roi.iy.max() >= volume.shape[1]:
            raise ConfigError("roi", roi.shape, f"a grid inside the volume's {volume.shape[:2]} scan field")
        cover[roi.ix, roi.iy] = True
    ii, jj = np.nonzero(cover)
    out = np.full(volume.shape[:2], np.nan)
    if len(ii):
        out[ii, jj] = segment_surface(volume[ii, jj, :])
    return out


def _shift_mask(mask: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Translate a bool mask by the integer offset ``d`` (x, y), zero-filled."""
    out = np.zeros_like(mask)
    dx, dy = (int(v) for v in np.rint(d))
    nx, ny = mask.shape
    xs, xd = (slice(0, nx - dx), slice(dx, nx)) if dx >= 0 else (slice(-dx, nx), slice(0, nx + dx))
    ys, yd = (slice(0, ny - dy), slice(dy, ny)) if dy >= 0 else (slice(-dy, ny), slice(0, ny + dy))
    out[xd, yd] = mask[xs, ys]
    return out


def process_sequence(
    volumes: Sequence[np.ndarray] | np.ndarray,
    voxel_size: tuple[float, float, float],
    feature_set: str = "C",
    roi_size: int = ROI_SIZE_PX,
    grid: int = FEATURE_GRID,
    border: str = "shift",
    axes: Sequence[str] | None = None,
) -> SequenceFeatures:
    """Features of poses P1 … PN of one set from its OCT volumes ``[P0, P1, …, PN]``.

    P0 (instrument on the undeformed surface): MIP → smoothing → tip segmentation + PCA, and
    an NCC template around the tip. Each later pose: MIP → smoothing → NCC tracking. The ROI
    of pose i is placed ahead of the tracked tip along P0's orientation; S0 and Si are
    segmented in that same ROI from the P0 and Pi volumes (so ΔS is the displacement at fixed
    scan positions), with the instrument's A-scans excluded (P0's mask, moved by the tracked
    offset for Pi) and filled from their neighbours, then smoothed; normals follow.

    ``voxel_size = (dx, dy, dz)`` [m] along the volume's axes; the lateral pitch must be
    isotropic (the ROI is rotated). ``axes``: the names of the volume's three axes in the
    same order (an :class:`palpsim.sensors.oct.OCTVolume`'s ``axes``, ``("y", "x",
    "depth")``); the third must be ``"depth"``. None: the module's ``(ix, iy, depth)``.
    Several feature sets of the same volumes: :func:`process_sequences` (segments once).
    """
    return process_sequences(volumes, voxel_size, (feature_set,), roi_size, grid, border, axes)[feature_set]


def process_sequences(
    volumes: Sequence[np.ndarray] | np.ndarray,
    voxel_size: tuple[float, float, float],
    feature_sets: Sequence[str] = ("A", "B", "C"),
    roi_size: int = ROI_SIZE_PX,
    grid: int = FEATURE_GRID,
    border: str = "shift",
    axes: Sequence[str] | None = None,
) -> dict[str, SequenceFeatures]:
    """:func:`process_sequence` for several feature sets at once: the tracking, ROIs,
    surfaces and normals are computed once and shared (they do not depend on the feature
    set), so each set equals its own :func:`process_sequence` call exactly, at the cost
    of one. Returns feature set -> :class:`SequenceFeatures`."""
    feature_sets = tuple(feature_sets)
    if not feature_sets:
        raise ConfigError("feature_sets", feature_sets, "at least one of 'A', 'B', 'C'")
    if axes is not None:
        axes = tuple(str(a) for a in axes)
        if len(axes) != 3 or axes[2] != "depth" or len(set(axes)) != 3:
            raise ConfigError("axes", axes, "three distinct names, the third 'depth' (e.g. ('y', 'x', 'depth'))")
    dx = check_positive("voxel_size[0]", voxel_size[0], "m")
    dy = check_positive("voxel_size[1]", voxel_size[1], "m")
    dz = check_positive("voxel_size[2]", voxel_size[2], "m")
    if abs(dx - dy) > 1e-9 * dx:
        raise ConfigError("voxel_size", tuple(voxel_size), "equal lateral pitches dx == dy")
    for fs in feature_sets:
        n_features(fs, grid)
    vols = [_check_volume(v, f"volumes[{i}]") for i, v in enumerate(volumes)]
    if len(vols) < 2:
        raise ConfigError("volumes", len(vols), "P0 and at least one later pose")
    if any(v.shape != vols[0].shape for v in vols):
        raise ConfigError("volumes", [v.shape for v in vols], "volumes of one shape")
    mips = [smooth_mip(mip(v)) for v in vols]
    tip0 = segment_tip(mips[0])
    template = make_template(mips[0], tip0.position_px, mask=tip0.mask)
    tips = [tip0.position_px] + [track_tip(template, m) for m in mips[1:]]
    mask0 = tip0.mask
    shape = vols[0].shape[:2]
    X: dict[str, list] = {fs: [] for fs in feature_sets}
    d0s, dis, shifts = [], [], []
    rois = [roi_in_front(tips[i], tip0.orientation_rad, shape, roi_size, border) for i in range(1, len(vols))]
    # P0's surface is needed in every pose's ROI: the segmentation is per A-scan, so the
    # union of the ROIs is segmented once and each ROI reads its A-scans from it (the
    # same values as segmenting each ROI; then excluded, filled and smoothed per ROI)
    raw0 = _raw_depth_on(vols[0], rois)
    for i, roi in enumerate(rois, start=1):
        maski = _shift_mask(mask0, tips[i] - tips[0])
        h0 = smooth_surface(fill_invalid(np.where(mask0[roi.ix, roi.iy], np.nan, raw0[roi.ix, roi.iy])))
        hi = _surface(vols[i], roi, maski)
        S0, Si = elevation(h0, dz), elevation(hi, dz)
        n0, ni = surface_normals(h0, dx, dz), surface_normals(hi, dx, dz)
        for fs in feature_sets:
            X[fs].append(features(S0, Si, n0, ni, fs, grid))
        d0s.append(h0)
        dis.append(hi)
        shifts.append(roi.shift_px)
    return {fs: SequenceFeatures(
        X=np.array(X[fs]),
        feature_set=fs,
        tip0=tip0,
        tip_px=np.array(tips),
        depth0_px=np.array(d0s),
        depth_px=np.array(dis),
        roi_shift_px=np.array(shifts),
        lateral_axes=("ix", "iy") if axes is None else (axes[0], axes[1]),
    ) for fs in feature_sets}
