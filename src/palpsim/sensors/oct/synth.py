"""Per-voxel A-scan synthesis (numba, one core): complex field -> intensity -> dB / 8 bit.

The scanner (``scanner.py``) reduces the geometry to per-A-scan numbers (surface and
rigid-hit optical paths, Fresnel terms, focus depth, material coordinates sampled
along the refracted ray); this kernel walks each A-scan once, adding in the complex
domain the specular surface peak, the single-scattering tissue signal times the
material-attached speckle field, the rigid-geom reflection and its subsurface tail,
and the complex Gaussian noise floor. Only tissue/rigid voxels evaluate the speckle
lattice, and neighbouring voxels reuse the lattice planes they share.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .speckle import column_start, fmix, hash3

__all__ = ["synthesize", "to_db", "to_uint8"]

# fast-math without the no-NaN/no-Inf assumptions: inf marks "no hit" here
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
_NOISE_TAG = 0x5EED
_RIGID_TAG = 0x0B1D


# [lattice cells] shift making lattice coordinates positive (|X| < 2^22 cells ~ 20 m)
_OFF = float(1 << 22)
_C1 = np.uint64(0x9E3779B97F4A7C15)
_C2 = np.uint64(0xC2B2AE3D27D4EB4F)


@njit(cache=True, fastmath=_FAST)
def synthesize(
    out, nz, s_surf, spec_amp, spec_phase, trans2, dfocus, Xc, inv_dpc,
    s_rig, rig_amp, rig_X0, rig_d, rig_in_tissue,
    mat_mu_t, mat_ref, mat_ng, nod_c, nod_r2, nod_m,
    rolloff, dz, zr_t, zr_air, s_focus, mu_t_r, ref_r, ng_r,
    noise_sigma, table, noise_table, seed_t, seed_r, seed_n, inv_cell_t, inv_cell_r, psf_a,
    do_speckle, do_noise,
):
    """Fill ``out`` (n_ascans, nz) with linear intensity re a perfect reflector.

    Per A-scan a: s_surf/s_rig are optical paths in pixels (inf: none); spec_amp,
    rig_amp field amplitudes of the surface and rigid peaks; trans2 two-way Fresnel
    transmission; dfocus focus depth below the surface [m]; Xc (a, J, 3) material
    coordinates at physical path j/inv_dpc below the surface [m]. mat_* per material
    (0: matrix): μ_t [1/m], μ_b·l_c [-], n_g. nod_*: spherical regions (reference frame).
    """
    na = s_surf.shape[0]
    J = Xc.shape[1]
    mask = np.uint64(table.shape[0] - 1)
    imask = table.shape[0] - 1
    ntab = noise_table.shape[0] - 1
    nmat = mat_mu_t.shape[0]
    step = np.empty(nmat)
    fstep = np.empty(nmat)
    for m in range(nmat):
        step[m] = dz / mat_ng[m]
        fstep[m] = math.exp(-2.0 * mat_mu_t[m] * step[m])
    step_r = dz / ng_r
    bre = np.zeros(nz)
    bim = np.zeros(nz)
    nn = nod_c.shape[0]
    seed_t = np.uint64(seed_t)
    for a in range(na):
        ss = s_surf[a]
        sr = s_rig[a]
        has_t = math.isfinite(ss)
        has_r = math.isfinite(sr)
        shadow = has_r and sr < ss
        # noise floor: a random start in the noise table per A-scan, consecutive entries
        if do_noise:
            n0 = int(fmix(np.uint64(seed_n) ^ (np.uint64(a) * _C1)) & np.uint64(ntab))
            for k in range(nz):
                e = (n0 + k) & ntab
                bre[k] = noise_sigma * noise_table[e, 0]
                bim[k] = noise_sigma * noise_table[e, 1]
        else:
            bre[:] = 0.0
            bim[:] = 0.0
        k_t0 = nz
        k_t1 = nz
        rig_T = 1.0
        if has_t and not shadow:
            k_t0 = min(nz, max(0, int(math.ceil(ss))))
            if has_r:
                k_t1 = min(nz, max(0, int(math.ceil(sr))))
            # specular surface peak (coherent, phase from the optical path)
            sp_c = spec_amp[a] * math.cos(spec_phase[a])
            sp_s = spec_amp[a] * math.sin(spec_phase[a])
            for k in range(max(0, int(ss) - 3), min(nz, int(ss) + 5)):
                dk = k - ss
                g = math.exp(-psf_a * dk * dk)
                bre[k] += g * sp_c
                bim[k] += g * sp_s
        if k_t0 < k_t1:
            tr2 = trans2[a]
            df = dfocus[a]
            p = (k_t0 - ss) * step[0]
            T = math.exp(-2.0 * mat_mu_t[0] * p)
            pcx = -(1 << 62)
            pcy = 0
            pcz = 0
            k0 = k1 = k2 = k3 = 0
            l0r = l1r = l2r = l3r = l0i = l1i = l2i = l3i = np.float32(0.0)
            u0r = u1r = u2r = u3r = u0i = u1i = u2i = u3i = np.float32(0.0)
            for k in range(k_t0, k_t1):
                jf = p * inv_dpc
                j0 = int(jf)
                if j0 > J - 2:
                    j0 = J - 2
                f = jf - j0
                X0 = Xc[a, j0, 0] + f * (Xc[a, j0 + 1, 0] - Xc[a, j0, 0])
                X1 = Xc[a, j0, 1] + f * (Xc[a, j0 + 1, 1] - Xc[a, j0, 1])
                X2 = Xc[a, j0, 2] + f * (Xc[a, j0 + 1, 2] - Xc[a, j0, 2])
                m = 0
                for q in range(nn):
                    d0 = X0 - nod_c[q, 0]
                    d1 = X1 - nod_c[q, 1]
                    d2 = X2 - nod_c[q, 2]
                    if d0 * d0 + d1 * d1 + d2 * d2 < nod_r2[q]:
                        m = nod_m[q]
                qf = (p - df) / zr_t
                I = mat_ref[m] * T * tr2 * rolloff[k]
                den = 1.0 + qf * qf
                if do_speckle:
                    # floor via truncation of a positive-shifted value (math.floor is a libm call)
                    gx = X0 * inv_cell_t[0] + _OFF
                    gy = X1 * inv_cell_t[1] + _OFF
                    gz = X2 * inv_cell_t[2] + _OFF
                    cx = int(gx)
                    cy = int(gy)
                    cz = int(gz)
                    fx0 = float(cx)
                    fy0 = float(cy)
                    fz0 = float(cz)
                    # lattice values of the cell: planes cz (l*) and cz + 1 (u*), kept in
                    # registers; walking down a column reuses one plane per step
                    if cx != pcx or cy != pcy:
                        k0 = column_start(seed_t, cx, cy, mask)
                        k1 = column_start(seed_t, cx + 1, cy, mask)
                        k2 = column_start(seed_t, cx, cy + 1, mask)
                        k3 = column_start(seed_t, cx + 1, cy + 1, mask)
                        pcz = cz + 1000
                    if cz == pcz - 1:
                        u0r, u1r, u2r, u3r = l0r, l1r, l2r, l3r
                        u0i, u1i, u2i, u3i = l0i, l1i, l2i, l3i
                        e0, e1, e2, e3 = (int(k0) + int(cz)) & imask, (int(k1) + int(cz)) & imask, (int(k2) + int(cz)) & imask, (int(k3) + int(cz)) & imask
                        l0r, l1r, l2r, l3r = table[e0, 0], table[e1, 0], table[e2, 0], table[e3, 0]
                        l0i, l1i, l2i, l3i = table[e0, 1], table[e1, 1], table[e2, 1], table[e3, 1]
                    elif cz != pcz:
                        e0, e1, e2, e3 = (int(k0) + int(cz)) & imask, (int(k1) + int(cz)) & imask, (int(k2) + int(cz)) & imask, (int(k3) + int(cz)) & imask
                        l0r, l1r, l2r, l3r = table[e0, 0], table[e1, 0], table[e2, 0], table[e3, 0]
                        l0i, l1i, l2i, l3i = table[e0, 1], table[e1, 1], table[e2, 1], table[e3, 1]
                        e0, e1, e2, e3 = (int(e0) + 1) & imask, (int(e1) + 1) & imask, (int(e2) + 1) & imask, (int(e3) + 1) & imask
                        u0r, u1r, u2r, u3r = table[e0, 0], table[e1, 0], table[e2, 0], table[e3, 0]
                        u0i, u1i, u2i, u3i = table[e0, 1], table[e1, 1], table[e2, 1], table[e3, 1]
                    pcx = cx
                    pcy = cy
                    pcz = cz
                    fx = gx - fx0
                    fy = gy - fy0
                    fz = gz - fz0
                    ax0 = 1.0 - fx
                    ay0 = 1.0 - fy
                    az0 = 1.0 - fz
                    w00 = ax0 * ay0
                    w10 = fx * ay0
                    w01 = ax0 * fy
                    w11 = fx * fy
                    lo_re = w00 * l0r + w10 * l1r + w01 * l2r + w11 * l3r
                    lo_im = w00 * l0i + w10 * l1i + w01 * l2i + w11 * l3i
                    hi_re = w00 * u0r + w10 * u1r + w01 * u2r + w11 * u3r
                    hi_im = w00 * u0i + w10 * u1i + w01 * u2i + w11 * u3i
                    den *= (ax0 * ax0 + fx * fx) * (ay0 * ay0 + fy * fy) * (az0 * az0 + fz * fz)
                    s = math.sqrt(I / den)
                    bre[k] += s * (az0 * lo_re + fz * hi_re)
                    bim[k] += s * (az0 * lo_im + fz * hi_im)
                else:
                    bre[k] += math.sqrt(I / den)
                p += step[m]
                T *= fstep[m]
            rig_T = T
        if has_r:
            tfac = rig_T * trans2[a] if rig_in_tissue[a] else 1.0
            e = int(fmix(np.uint64(seed_r) ^ (np.uint64(int(math.floor(rig_X0[a, 0] * inv_cell_r[0])) & 0x1FFFFF) * _C1)
                          ^ (np.uint64(int(math.floor(rig_X0[a, 1] * inv_cell_r[1])) & 0x1FFFFF) * _C2)) & mask)
            g0 = rig_amp[a] * math.sqrt(tfac)
            if sr > -8.0:
                for k in range(max(0, int(sr) - 3), min(nz, int(sr) + 5)):
                    dk = k - sr
                    g = g0 * math.exp(-psf_a * dk * dk)
                    bre[k] += g * table[e, 0]
                    bim[k] += g * table[e, 1]
            k_r0 = min(nz, max(0, int(math.ceil(sr))))
            for k in range(k_r0, nz):
                pr = (k - sr) * step_r
                att = 2.0 * mu_t_r * pr
                if att > 70.0:
                    break
                qa = (k * dz - s_focus) / zr_air
                I = ref_r * tfac * math.exp(-att) * rolloff[k] / (1.0 + qa * qa)
                amp = math.sqrt(I)
                gx = (rig_X0[a, 0] + pr * rig_d[a, 0]) * inv_cell_r[0]
                gy = (rig_X0[a, 1] + pr * rig_d[a, 1]) * inv_cell_r[1]
                gz = (rig_X0[a, 2] + pr * rig_d[a, 2]) * inv_cell_r[2]
                e2 = int(hash3(seed_r, int(math.floor(gx)), int(math.floor(gy)), int(math.floor(gz))) & mask)
                bre[k] += amp * table[e2, 0]
                bim[k] += amp * table[e2, 1]
        for k in range(nz):
            out[a, k] = bre[k] * bre[k] + bim[k] * bim[k]


def _log2_mantissa_coeffs(degree: int = 7) -> np.ndarray:
    # least-squares polynomial of log2(1 + t) on t in [0, 1] at Chebyshev nodes;
    # degree 7 keeps the error below 1e-6 in log2 (< 1e-5 dB)
    t = 0.5 - 0.5 * np.cos(np.pi * (np.arange(400) + 0.5) / 400)
    return np.polyfit(t, np.log2(1.0 + t), degree)


_LOG2_COEFFS = _log2_mantissa_coeffs()


@njit(cache=True, fastmath=_FAST)
def _log10_inplace(x, bits, c, top):
    # 10 log10 via IEEE-754 exponent + degree-7 polynomial log2 of the mantissa; clips at top
    c0, c1, c2, c3, c4, c5, c6, c7 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    for q in range(x.shape[0]):
        b = bits[q]
        e = np.float32(((b >> 23) & 0xFF) - 127)
        t = np.float32(b & 0x7FFFFF) * np.float32(1.0 / 8388608.0)
        l2 = ((((((c0 * t + c1) * t + c2) * t + c3) * t + c4) * t + c5) * t + c6) * t + c7
        v = np.float32(3.010299956639812) * (e + l2)
        x[q] = min(v, top)


def to_db(intensity: np.ndarray, top_db: float) -> np.ndarray:
    """In place: linear float32 intensity -> 10·log10 [dB], clipped at ``top_db``."""
    flat = intensity.reshape(-1)
    _log10_inplace(flat, flat.view(np.int32), _LOG2_COEFFS.astype(np.float32), np.float32(top_db))
    return intensity


@njit(cache=True, fastmath=_FAST)
def _u8(x, lo, scale, out):
    for q in range(x.shape[0]):
        v = (x[q] - lo) * scale
        v = 0.0 if v < 0.0 else (255.0 if v > 255.0 else v)
        out[q] = np.uint8(v + 0.5)


def to_uint8(db_values: np.ndarray, floor_db: float, range_db: float) -> np.ndarray:
    """dB -> uint8 with ``floor_db`` -> 0 and ``floor_db + range_db`` -> 255."""
    out = np.empty(db_values.shape, dtype=np.uint8)
    _u8(db_values.reshape(-1), np.float32(floor_db), np.float32(255.0 / range_db), out.reshape(-1))
    return out
