"""Compiled (numba) per-A-scan step of the surface segmentation: the axial running median.

It equals ``scipy.ndimage.median_filter(mode="nearest")`` along the rows bit for bit
(tested): a median selects one of its inputs. (A compiled Otsu threshold was tried and was
2.5x slower than numpy's vectorised sort, so it stays numpy.)
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["axial_median_rows"]


@njit(cache=True)
def axial_median_rows(v, k, out):
    """Running median of ``k`` (odd) samples along each row of ``v`` (m, n), edges
    repeated (``ndimage.median_filter(mode="nearest")``); writes ``out`` (m, n)."""
    m, n = v.shape
    h = k // 2
    w = np.empty(k)
    for r in range(m):
        for j in range(n):
            for q in range(k):
                idx = min(max(j + q - h, 0), n - 1)
                x = v[r, idx]
                # insertion into the sorted window
                p = q
                while p > 0 and w[p - 1] > x:
                    w[p] = w[p - 1]
                    p -= 1
                w[p] = x
            out[r, j] = w[h]
