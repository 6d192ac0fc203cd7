"""Compiled linear interpolation over a fixed 2-D Delaunay triangulation (issue 19).

:class:`TriangleInterpolator` evaluates what ``scipy.interpolate.LinearNDInterpolator``
on the same ``scipy.spatial.Delaunay`` gives (``fill_value=0``, then ``np.nan_to_num``):
the same triangles, the same barycentric weights from the triangulation's own
``transform`` (c_i = T_i . (x - r), c_2 = 1 - c_0 - c_1), the same summation order
(0 + c_0 v_0 + c_1 v_1 + c_2 v_2) and the same tolerances (a point belongs to a
triangle where every c_i lies in [-eps, 1 + eps], eps = 100 DBL_EPSILON; a point
outside the bounding box by more than eps, or NaN, gets 0). Point location: the
previous point's triangle first, else the candidates of a uniform lateral bucket grid
built once per triangulation (each bucket lists the triangles whose bounding box,
slightly widened, touches it), instead of scipy's walk from the previous point; the
loop over the points is numba code.

Where the two can differ (measured by tests/test_oct_displacement.py): a point within
eps of an edge, or a vertex, may be given a different one of the triangles that hold it;
the linear interpolant is continuous, so the value differs by rounding only (the
triangle's third weight is ~eps). Points within eps outside the convex hull are
treated alike unless scipy's walk stops at another hull triangle first (then scipy
gives 0); degenerate (zero-area, NaN transform) triangles are skipped, scipy gives
their points to a neighbour with a wider tolerance (sqrt(DBL_EPSILON)): the same
value to rounding again, since such points lie on the neighbour's edge.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._buckets import bucket_lists

__all__ = ["TriangleInterpolator", "EPS", "top_surface_displacement"]

EPS = 100.0 * np.finfo(np.float64).eps  # scipy's inside tolerance (qhull._find_simplex, eps)
_MAX_CELLS = 1 << 21  # bucket grid size limit (cells)
_MAX_ENTRIES = 1 << 24  # bucket list size limit (triangle entries)
SMALL_QUANTILE = 0.1  # the "small" triangles: this quantile of the bounding-box sizes [-]
CELL_PER_TRIANGLE = 0.5  # bucket cell / small triangle bounding box [-]


@njit(cache=True, inline="always")
def _cells(bb, s, x0, y0, inv_h, nbx, nby):
    """Bucket columns i0..i1 and rows j0..j1 (clipped to the grid) of triangle s's box bb[s]."""
    i0 = min(nbx - 1, max(0, int(math.floor((bb[s, 0] - x0) * inv_h))))
    i1 = min(nbx - 1, max(0, int(math.floor((bb[s, 2] - x0) * inv_h))))
    j0 = min(nby - 1, max(0, int(math.floor((bb[s, 1] - y0) * inv_h))))
    j1 = min(nby - 1, max(0, int(math.floor((bb[s, 3] - y0) * inv_h))))
    return i0, i1, j0, j1


@njit(cache=True)
def _count_entries(bb, ok, x0, y0, inv_h, nbx, nby):
    n = 0
    for s in range(bb.shape[0]):
        if not ok[s]:
            continue
        i0, i1, j0, j1 = _cells(bb, s, x0, y0, inv_h, nbx, nby)
        n += (i1 - i0 + 1) * (j1 - j0 + 1)
    return n


@njit(cache=True)
def _ranges(bb, ok, x0, y0, inv_h, nbx, nby):
    # each triangle's clipped bucket range (_cells); i0 = -1 for the degenerate ones (left out)
    nt = bb.shape[0]
    lo = np.full((nt, 4), -1, dtype=np.int64)
    for s in range(nt):
        if ok[s]:
            lo[s, 0], lo[s, 1], lo[s, 2], lo[s, 3] = _cells(bb, s, x0, y0, inv_h, nbx, nby)
    return lo


def _build(bb, ok, x0, y0, inv_h, nbx, nby):
    """CSR bucket lists: start (nbx*nby + 1,), items (triangle indices, ascending per cell)."""
    return bucket_lists(_ranges(bb, ok, x0, y0, inv_h, nbx, nby), nbx, nby)


@njit(cache=True, inline="always")
def _finite(v):
    # np.nan_to_num of one float64: NaN -> 0, +-inf -> +-largest finite
    if v != v:
        return 0.0
    if v == np.inf:
        return 1.7976931348623157e308
    if v == -np.inf:
        return -1.7976931348623157e308
    return v


@njit(cache=True, inline="always")
def _weights(T, s, x, y, eps):
    """Barycentric weights (c0, c1, c2) of (x, y) in triangle s and whether all lie in
    [-eps, 1 + eps] (qhull._barycentric_coordinate_single: c_i = 0 + T[i,0](x - r0) +
    T[i,1](y - r1), c2 = 1 - c0 - c1; degenerate triangles have NaN T: never inside)."""
    dx = x - T[s, 2, 0]
    dy = y - T[s, 2, 1]
    c0 = T[s, 0, 0] * dx + T[s, 0, 1] * dy
    c1 = T[s, 1, 0] * dx + T[s, 1, 1] * dy
    c2 = 1.0 - c0 - c1
    top = 1.0 + eps
    ok = c0 >= -eps and c0 <= top and c1 >= -eps and c1 <= top and c2 >= -eps and c2 <= top
    return c0, c1, c2, ok


@njit(cache=True)
def _evaluate(pts, vals, out, start, items, T, simp, x0, y0, inv_h, nbx, nby, lo0, lo1, hi0, hi1, eps):
    """out[n] = the linear interpolant of vals (nv, m) at (pts[n, 0], pts[n, 1]) (0 outside).

    The previous point's triangle is tried first (the scanner's points come in runs down
    one A-scan: mostly the same triangle), then the bucket's candidates in order."""
    m = vals.shape[1]
    last = -1
    for n in range(pts.shape[0]):
        x = pts[n, 0]
        y = pts[n, 1]
        for k in range(m):
            out[n, k] = 0.0
        # scipy's _is_point_fully_outside (NaN fails every comparison: 0 too)
        if not (x >= lo0 - eps and x <= hi0 + eps and y >= lo1 - eps and y <= hi1 + eps):
            continue
        found = -1
        if last >= 0:
            c0, c1, c2, ok = _weights(T, last, x, y, eps)
            if ok:
                found = last
        if found < 0:
            i = min(nbx - 1, max(0, int((x - x0) * inv_h)))
            j = min(nby - 1, max(0, int((y - y0) * inv_h)))
            b = j * nbx + i
            for p in range(start[b], start[b + 1]):
                s = items[p]
                c0, c1, c2, ok = _weights(T, s, x, y, eps)
                if ok:
                    found = s
                    break
        if found < 0:
            continue
        last = found
        v0, v1, v2 = simp[found, 0], simp[found, 1], simp[found, 2]
        for k in range(m):
            out[n, k] = _finite(((0.0 + c0 * vals[v0, k]) + c1 * vals[v1, k]) + c2 * vals[v2, k])


class TriangleInterpolator:
    """Linear interpolation of per-vertex values over a fixed ``scipy.spatial.Delaunay``
    ``tri`` of 2-D points (coordinates [m] or any unit; the bucket grid adapts).

    Build once per triangulation (the bucket grid: cell :data:`CELL_PER_TRIANGLE` times
    the :data:`SMALL_QUANTILE` quantile of the triangles' bounding-box sizes, grown if
    the grid would exceed :data:`_MAX_CELLS` cells or :data:`_MAX_ENTRIES` list
    entries); :meth:`__call__` per set of values and points.
    """

    def __init__(self, tri):
        if tri.points.shape[1] != 2:
            raise ValueError(f"TriangleInterpolator: triangulation of {tri.points.shape[1]}-D points (2-D only)")
        pts = np.ascontiguousarray(tri.points, dtype=np.float64)
        self.n_points = len(pts)
        self.simplices = np.ascontiguousarray(tri.simplices, dtype=np.int64)
        self.transform = np.ascontiguousarray(tri.transform, dtype=np.float64)
        self.lo = np.asarray(tri.min_bound, dtype=np.float64)
        self.hi = np.asarray(tri.max_bound, dtype=np.float64)
        ok = np.isfinite(self.transform).all(axis=(1, 2))  # degenerate triangles: NaN transform
        corners = pts[self.simplices]  # (nt, 3, 2)
        bb = np.concatenate([corners.min(axis=1), corners.max(axis=1)], axis=1)  # xmin, ymin, xmax, ymax
        ext = np.maximum(bb[:, 2] - bb[:, 0], bb[:, 3] - bb[:, 1])
        span = self.hi - self.lo
        size = float(np.max(span)) if np.max(span) > 0 else 1.0
        # the small triangles set the cell (a mesh graded towards a contact site keeps few
        # candidates per cell there; the large far triangles just span more cells)
        small = float(np.quantile(ext[ok], SMALL_QUANTILE)) if ok.any() else size
        h = max(CELL_PER_TRIANGLE * small, size * 1e-9)
        # widen each triangle's box by far more than eps in its own barycentric units
        pad = 1e-7 * np.maximum(ext, size * 1e-12)
        bb = bb + np.stack([-pad, -pad, pad, pad], axis=1)
        bb = np.ascontiguousarray(bb)
        while True:
            nbx = max(1, int(math.ceil(span[0] / h)) + 1)
            nby = max(1, int(math.ceil(span[1] / h)) + 1)
            if nbx * nby <= _MAX_CELLS and \
                    _count_entries(bb, ok, self.lo[0], self.lo[1], 1.0 / h, nbx, nby) <= _MAX_ENTRIES:
                break
            h *= 1.5
        self.cell = h
        self.shape = (nby, nbx)
        self._start, self._items = _build(bb, ok, self.lo[0], self.lo[1], 1.0 / h, nbx, nby)

    def __call__(self, values: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Interpolated values (n, m) at ``points`` (n, >= 2; columns 0 and 1 are read) of
        ``values`` (n_points, m) given at the triangulation's points (0 outside)."""
        v = np.ascontiguousarray(values, dtype=np.float64)
        if v.ndim != 2 or v.shape[0] != self.n_points:
            raise ValueError(f"TriangleInterpolator: values of shape {v.shape}, need ({self.n_points}, m)")
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] < 2:
            raise ValueError(f"TriangleInterpolator: points of shape {p.shape}, need (n, >= 2)")
        out = np.empty((p.shape[0], v.shape[1]))
        nby, nbx = self.shape
        _evaluate(p, v, out, self._start, self._items, self.transform, self.simplices, self.lo[0], self.lo[1],
                  1.0 / self.cell, nbx, nby, self.lo[0], self.lo[1], self.hi[0], self.hi[1], EPS)
        return out


def top_surface_displacement(owner, points_ref: np.ndarray) -> np.ndarray:
    """Displacement [m] at reference points (n, 3) of a phantom's top surface (phantom frame):
    the surface field interpolated linearly over the Delaunay triangulation of the top nodes'
    (x, y) (points outside get 0), as ``LinearNDInterpolator`` would (:class:`TriangleInterpolator`).

    ``owner``: a phantom with ``fe.top_nodes`` (m, 3), ``surface()`` (vertices, reference) and a
    state counter ``_version``; the triangulation and interpolator are built once and kept on
    it (``_tri``, ``_tri_interp``), the values once per state (``_interp_values``,
    ``_interp_version``). :meth:`Phantom.displacement` and :meth:`SurfacePhantom.displacement`."""
    pts = np.asarray(points_ref, dtype=float).reshape(-1, 3)
    if getattr(owner, "_tri_interp", None) is None:
        from scipy.spatial import Delaunay

        owner._tri = Delaunay(owner.fe.top_nodes[:, :2])
        owner._tri_interp = TriangleInterpolator(owner._tri)
    if getattr(owner, "_interp_version", None) != owner._version:  # one per state
        s = owner.surface()
        owner._interp_values = np.ascontiguousarray(s.vertices - s.reference, dtype=float)
        owner._interp_version = owner._version
    return owner._tri_interp(owner._interp_values, pts)
