"""Uniform lateral bucket grids in CSR form (shared by the OCT ray cast and the u(X) interpolator).

:func:`bucket_lists` turns each item's clipped bucket range (columns i0..i1, rows j0..j1 of
an ``nbx`` x ``nby`` grid) into CSR lists: ``start`` (nbx*nby + 1,) and ``items`` (item
indices, ascending within each bucket). The callers keep their own rule for the ranges
(``sensors.oct.raycast`` truncates (x - x0) / cell, ``tissue.tri_interp`` floors
(x - x0) * (1 / h) of a widened box), so their grids are the ones they built before the
builder was shared (issue 19 review).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bucket_lists"]


@njit(cache=True)
def bucket_lists(ranges, nbx, nby):
    """CSR bucket lists of items f with ``ranges[f] = (i0, i1, j0, j1)`` (inclusive, already
    clipped to the grid; i0 < 0: item left out). Returns (start, items) int64."""
    m = ranges.shape[0]
    start = np.zeros(nbx * nby + 1, dtype=np.int64)
    for f in range(m):
        if ranges[f, 0] < 0:
            continue
        for j in range(ranges[f, 2], ranges[f, 3] + 1):
            for i in range(ranges[f, 0], ranges[f, 1] + 1):
                start[j * nbx + i + 1] += 1
    for b in range(nbx * nby):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    items = np.empty(start[-1], dtype=np.int64)
    for f in range(m):
        if ranges[f, 0] < 0:
            continue
        for j in range(ranges[f, 2], ranges[f, 3] + 1):
            for i in range(ranges[f, 0], ranges[f, 1] + 1):
                b = j * nbx + i
                items[fill[b]] = f
                fill[b] += 1
    return start, items
