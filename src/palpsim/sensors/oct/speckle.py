"""Material-attached scatterer field for fully developed speckle.

The random phasor sum of many sub-resolution scatterers in one resolution cell is a
circular complex Gaussian (central limit theorem; Goodman, *Speckle Phenomena in
Optics*, 2007): Rayleigh amplitude, exponential intensity, intensity contrast 1. We
model its result directly: an i.i.d. CN(0, 1) value on every node of a lattice in
MATERIAL (reference) coordinates whose spacing is the resolution cell (lateral and
axial FWHM), interpolated trilinearly and renormalised by √Σw² so every point is
exactly CN(0, 1). Interpolation gives a grain of one resolution cell and makes the
field a continuous function of the material point, so speckle is identical when
nothing moves and is carried by the tissue when it deforms.

The lattice is infinite and costs no memory: a node's value is a table entry picked
by hashing (seed, lattice column) to a start offset in a table of 2^20 CN(0, 1)
samples; the nodes down a column are consecutive entries. Table and seed come from
an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["TABLE_BITS", "QUANT_BITS", "ScattererField", "gaussian_table", "packed_table", "fmix", "hash3",
           "column_start", "sample_field"]

TABLE_BITS = 20  # 2^20 CN(0,1) samples (8 MiB): columns overlap with probability ~5e-4 per pair
# table values are multiples of 2^-QUANT_BITS (16-bit fixed point, |value| < 8: a component
# of CN(0, 1) has sigma 0.71, so 8 is 11 sigma; quantisation step 2.4e-4, i.e. its noise lies
# 75 dB below the value's power). The synthesis kernel reads the tables as int16 pairs:
# half the memory traffic of float32, the same values (see packed_table).
QUANT_BITS = 12
_C1 = np.uint64(0x9E3779B97F4A7C15)
_C2 = np.uint64(0xC2B2AE3D27D4EB4F)
_C3 = np.uint64(0x165667B19E3779F9)


def gaussian_table(rng: np.random.Generator, bits: int = TABLE_BITS) -> np.ndarray:
    """(2^bits, 2) float32 table of CN(0, 1) samples (re, im), normalised to mean power 1,
    rounded to multiples of 2^-:data:`QUANT_BITS` (exact in float32 and in int16)."""
    z = rng.standard_normal((1 << bits, 2))
    z -= z.mean(axis=0)
    z /= np.sqrt(np.mean(np.sum(z * z, axis=1)))
    q = np.clip(np.rint(z * float(1 << QUANT_BITS)), -32767, 32767)
    return np.ascontiguousarray(q / float(1 << QUANT_BITS), dtype=np.float32)


def packed_table(table: np.ndarray, pad: int = 0) -> np.ndarray:
    """(n + pad,) int32 of a :func:`gaussian_table` ``table`` (n, 2): entry e holds
    table[e] as 16-bit fixed point, re in the low half, im in the high half (value =
    int16 · 2^-QUANT_BITS, exact); the first ``pad`` entries repeated at the end."""
    q = np.rint(np.asarray(table, dtype=np.float64) * float(1 << QUANT_BITS)).astype(np.int64)
    if np.any(np.abs(q) > 32767) or not np.array_equal(q / float(1 << QUANT_BITS), np.asarray(table, np.float64)):
        raise ValueError("packed_table: the table is not on the 16-bit grid of gaussian_table")
    w = ((q[:, 1] << 16) | (q[:, 0] & 0xFFFF)).astype(np.int32)  # im * 2^16 + (re mod 2^16)
    return np.ascontiguousarray(np.concatenate([w, w[:pad]]))


@njit(cache=True, inline="always")
def fmix(h):
    """murmur3 64-bit finaliser (avalanche mix of a 64-bit key)."""
    h ^= h >> np.uint64(33)
    h *= np.uint64(0xFF51AFD7ED558CCD)
    h ^= h >> np.uint64(33)
    h *= np.uint64(0xC4CEB9FE1A85EC53)
    h ^= h >> np.uint64(33)
    return h


@njit(cache=True, inline="always")
def hash3(seed, i, j, k):
    """64-bit hash of an integer triple."""
    h = np.uint64(seed) ^ (np.uint64(i & 0x1FFFFF) * _C1)
    h ^= np.uint64(j & 0x1FFFFF) * _C2
    h ^= np.uint64(k & 0x1FFFFF) * _C3
    return fmix(h)


@njit(cache=True, inline="always")
def column_start(seed, i, j, mask):
    """Table offset of lattice column (i, j); node (i, j, k) is entry (start + k) & mask.

    Hashing columns only (nodes along a column are consecutive table entries) keeps
    the per-voxel cost to loads while the beam walks down a column.
    """
    h = np.uint64(seed) ^ (np.uint64(i & 0x1FFFFF) * _C1) ^ (np.uint64(j & 0x1FFFFF) * _C2)
    return int(fmix(h) & mask)


@njit(cache=True)
def sample_field(table, seed, X, inv_cell):
    """CN(0, 1) field at material points ``X`` (n,3) [m]; ``inv_cell`` (3,) [1/m]. Returns (n,2)."""
    n = X.shape[0]
    out = np.empty((n, 2), dtype=np.float64)
    mask = np.uint64(table.shape[0] - 1)  # table size is a power of two
    im_ = table.shape[0] - 1
    for r in range(n):
        gx, gy, gz = X[r, 0] * inv_cell[0], X[r, 1] * inv_cell[1], X[r, 2] * inv_cell[2]
        ix, iy, iz = int(np.floor(gx)), int(np.floor(gy)), int(np.floor(gz))
        fx, fy, fz = gx - ix, gy - iy, gz - iz
        wx = (1.0 - fx, fx)
        wy = (1.0 - fy, fy)
        wz = (1.0 - fz, fz)
        re = 0.0
        im = 0.0
        for b in range(2):
            for a in range(2):
                c0 = column_start(seed, ix + a, iy + b, mask)
                for c in range(2):
                    w = wx[a] * wy[b] * wz[c]
                    e = (c0 + iz + c) & im_
                    re += w * table[e, 0]
                    im += w * table[e, 1]
        norm = np.sqrt((wx[0] ** 2 + wx[1] ** 2) * (wy[0] ** 2 + wy[1] ** 2) * (wz[0] ** 2 + wz[1] ** 2))
        out[r, 0] = re / norm
        out[r, 1] = im / norm
    return out


class ScattererField:
    """A seeded, infinite CN(0, 1) scatterer field with a given grain.

    Args:
        rng: source of the table and the hash seed.
        cell: (3,) lattice spacing [m] (lateral x, y and axial resolution FWHM).
        table: share another field's table (an independent seed still gives an
            independent field).
    """

    def __init__(self, rng: np.random.Generator, cell, table: np.ndarray | None = None):
        self.table = gaussian_table(rng) if table is None else table
        self.seed = int(rng.integers(0, 2**63 - 1))
        self.cell = np.asarray(cell, dtype=float)
        self.inv_cell = 1.0 / self.cell

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Complex field at material points ``X`` (n,3) [m] -> (n,) complex128."""
        v = sample_field(self.table, np.uint64(self.seed), np.ascontiguousarray(X, dtype=float), self.inv_cell)
        return v[:, 0] + 1j * v[:, 1]
