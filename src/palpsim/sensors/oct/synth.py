"""Per-voxel A-scan synthesis (numba, one core): complex field -> intensity -> dB.

The scanner (``scanner.py``) reduces the geometry to per-A-scan numbers (surface and
rigid-hit optical paths, Fresnel terms, focus depth, material coordinates sampled
along the refracted ray); this kernel walks each A-scan once, adding in the complex
domain the specular surface peak, the single-scattering tissue signal times the
material-attached speckle field, the rigid-geom reflection and its subsurface tail,
and the complex Gaussian noise floor, and writes 10·log10 of the intensity (the log
compression runs on the A-scan while it is in cache). The tissue walk has two
passes: the attenuation/confocal/material-coordinate recurrence, then the speckle
lattice sampled per run of constant lattice column (four column hashes per run, the
nodes down a column are consecutive table entries). Contributions bounded below
``NEGLIGIBLE_DB`` under the noise amplitude are not computed (early exit).
``to_db`` / ``to_uint8`` convert whole arrays (uint8 output, external use).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .speckle import column_start, fmix, hash3

__all__ = ["synthesize", "to_db", "to_uint8", "LOG2_COEFFS", "NEGLIGIBLE_DB"]

# fast-math without the no-NaN/no-Inf assumptions: inf marks "no hit" here
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
_NOISE_TAG = 0x5EED
_RIGID_TAG = 0x0B1D
# [dB] a tissue/rigid contribution whose amplitude bound lies this far below the mean
# noise power is not computed (its effect on a voxel is < 1e-4 of the noise amplitude)
NEGLIGIBLE_DB = 80.0


# [lattice cells] shift making lattice coordinates positive (|X| < 2^22 cells ~ 20 m)
_OFF = float(1 << 22)
_C1 = np.uint64(0x9E3779B97F4A7C15)
_C2 = np.uint64(0xC2B2AE3D27D4EB4F)


@njit(cache=True, fastmath=_FAST)
def synthesize(
    out, nz, s_surf, spec_amp, spec_phase, trans2, dfocus, Xc, inv_dpc,
    s_rig, rig_amp, rig_X0, rig_d, rig_in_tissue,
    mat_mu_t, mat_ref, mat_ng, nod_c, nod_r2, nod_m,
    srolloff, dz, zr_t, zr_air, s_focus, mu_t_r, ref_r, ng_r,
    noise_sigma, table, noise_re, noise_im, seed_t, seed_r, seed_n, inv_cell_t, inv_cell_r, psf_a,
    do_speckle, do_noise, field_max, cut, log_c, top_db,
):
    """Fill ``out`` (n_ascans, nz) float32 with 10·log10 of the intensity re a perfect
    reflector, clipped at ``top_db`` (log compression folded in, one pass per A-scan).

    Per A-scan a: s_surf/s_rig are optical paths in pixels (inf: none); spec_amp,
    rig_amp field amplitudes of the surface and rigid peaks; trans2 two-way Fresnel
    transmission; dfocus focus depth below the surface [m]; Xc (a, J, 3) material
    coordinates at physical path j/inv_dpc below the surface [m]. mat_* per material
    (0: matrix): μ_t [1/m], μ_b·l_c [-], n_g. nod_*: spherical regions (reference frame).
    srolloff: √(roll-off) per depth pixel. field_max: bound on |S| of the scatterer
    field (√8 · largest table modulus, Cauchy–Schwarz on the renormalised trilinear
    sum). cut: amplitude below which a tissue/rigid contribution is negligible (a
    fixed fraction of the noise amplitude; 0 disables the early exit): the walk down
    an A-scan stops once the bound on every deeper contribution (all its factors are
    non-increasing with depth, the confocal factor <= 1) falls below it.
    """
    na = s_surf.shape[0]
    J = Xc.shape[1]
    mask = np.uint64(table.shape[0] - 1)
    nnoise = noise_re.shape[0]
    ntab = nnoise - 1
    nmat = mat_mu_t.shape[0]
    step = np.empty(nmat)
    sfstep = np.empty(nmat)
    smref = np.empty(nmat)
    smref_max = 0.0
    for m in range(nmat):
        step[m] = dz / mat_ng[m]
        sfstep[m] = math.exp(-mat_mu_t[m] * step[m])  # sqrt of the two-way loss per pixel
        smref[m] = math.sqrt(mat_ref[m])
        smref_max = max(smref_max, smref[m])
    bound_t = smref_max * (field_max if do_speckle else 1.0)
    step_r = dz / ng_r
    sref_r = math.sqrt(ref_r)
    bre = np.zeros(nz)
    bim = np.zeros(nz)
    ib = np.empty(nz, dtype=np.float32)
    sa = np.zeros(nz)
    sd = np.ones(nz)
    sgx = np.zeros(nz)
    sgy = np.zeros(nz)
    sgz = np.zeros(nz)
    one = np.uint64(1)
    ibits = ib.view(np.int32)
    c0, c1, c2, c3, c4, c5, c6, c7 = log_c[0], log_c[1], log_c[2], log_c[3], log_c[4], log_c[5], log_c[6], log_c[7]
    top = np.float32(top_db)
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
            kk = min(nz, nnoise - n0)
            for k in range(kk):
                bre[k] = noise_sigma * noise_re[n0 + k]
                bim[k] = noise_sigma * noise_im[n0 + k]
            for k in range(kk, nz):
                bre[k] = noise_sigma * noise_re[k - kk]
                bim[k] = noise_sigma * noise_im[k - kk]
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
            st2 = math.sqrt(tr2)
            df = dfocus[a]
            p = (k_t0 - ss) * step[0]
            sT = math.exp(-mat_mu_t[0] * p)  # sqrt of the two-way attenuation
            # below the bound: stop, or (a rigid hit deeper in the tissue needs the
            # transmission down to it) keep only the attenuation bookkeeping
            quiet = False
            need_T = k_t1 < nz
            k_end = k_t0
            for k in range(k_t0, k_t1):
                amp0 = sT * st2 * srolloff[k]
                if not quiet and amp0 * bound_t < cut:
                    if not need_T:
                        break
                    quiet = True
                m = 0
                if nn > 0 or not quiet:
                    jf = p * inv_dpc
                    j0 = int(jf)
                    if j0 > J - 2:
                        j0 = J - 2
                    f = jf - j0
                    X0 = Xc[a, j0, 0] + f * (Xc[a, j0 + 1, 0] - Xc[a, j0, 0])
                    X1 = Xc[a, j0, 1] + f * (Xc[a, j0 + 1, 1] - Xc[a, j0, 1])
                    X2 = Xc[a, j0, 2] + f * (Xc[a, j0 + 1, 2] - Xc[a, j0, 2])
                    for q in range(nn):
                        d0 = X0 - nod_c[q, 0]
                        d1 = X1 - nod_c[q, 1]
                        d2 = X2 - nod_c[q, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < nod_r2[q]:
                            m = nod_m[q]
                if not quiet:
                    qf = (p - df) / zr_t
                    amp = smref[m] * amp0
                    den = 1.0 + qf * qf
                    if do_speckle:
                        # pass 1 stores the voxel's amplitude, confocal term and lattice
                        # coordinates (shifted positive: truncation = floor); pass 2 below
                        # samples the scatterer field per run of constant lattice column
                        sa[k] = amp
                        sd[k] = den
                        sgx[k] = X0 * inv_cell_t[0] + _OFF
                        sgy[k] = X1 * inv_cell_t[1] + _OFF
                        sgz[k] = X2 * inv_cell_t[2] + _OFF
                        k_end = k + 1
                    else:
                        bre[k] += amp / math.sqrt(den)
                p += step[m]
                sT *= sfstep[m]
            rig_T = sT * sT
            # pass 2: trilinear CN(0,1) field, renormalised by sqrt(sum w^2); the four
            # lattice columns of a run are hashed once, their nodes are consecutive entries
            kq = k_t0
            while kq < k_end:
                cx = int(sgx[kq])
                cy = int(sgy[kq])
                r = kq + 1
                while r < k_end and int(sgx[r]) == cx and int(sgy[r]) == cy:
                    r += 1
                q0 = np.uint64(column_start(seed_t, cx, cy, mask))
                q1 = np.uint64(column_start(seed_t, cx + 1, cy, mask))
                q2 = np.uint64(column_start(seed_t, cx, cy + 1, mask))
                q3 = np.uint64(column_start(seed_t, cx + 1, cy + 1, mask))
                fx0 = float(cx)
                fy0 = float(cy)
                for k in range(kq, r):
                    gz = sgz[k]
                    cz = int(gz)
                    ucz = np.uint64(cz)
                    e0 = (q0 + ucz) & mask
                    e1 = (q1 + ucz) & mask
                    e2 = (q2 + ucz) & mask
                    e3 = (q3 + ucz) & mask
                    h0 = (e0 + one) & mask
                    h1 = (e1 + one) & mask
                    h2 = (e2 + one) & mask
                    h3 = (e3 + one) & mask
                    fx = sgx[k] - fx0
                    fy = sgy[k] - fy0
                    fz = gz - float(cz)
                    ax0 = 1.0 - fx
                    ay0 = 1.0 - fy
                    az0 = 1.0 - fz
                    w00 = ax0 * ay0
                    w10 = fx * ay0
                    w01 = ax0 * fy
                    w11 = fx * fy
                    lo_re = w00 * table[e0, 0] + w10 * table[e1, 0] + w01 * table[e2, 0] + w11 * table[e3, 0]
                    lo_im = w00 * table[e0, 1] + w10 * table[e1, 1] + w01 * table[e2, 1] + w11 * table[e3, 1]
                    hi_re = w00 * table[h0, 0] + w10 * table[h1, 0] + w01 * table[h2, 0] + w11 * table[h3, 0]
                    hi_im = w00 * table[h0, 1] + w10 * table[h1, 1] + w01 * table[h2, 1] + w11 * table[h3, 1]
                    den = sd[k] * ((ax0 * ax0 + fx * fx) * (ay0 * ay0 + fy * fy) * (az0 * az0 + fz * fz))
                    sv = sa[k] / math.sqrt(den)
                    bre[k] += sv * (az0 * lo_re + fz * hi_re)
                    bim[k] += sv * (az0 * lo_im + fz * hi_im)
                kq = r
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
            stf = sref_r * math.sqrt(tfac)
            for k in range(k_r0, nz):
                pr = (k - sr) * step_r
                att = 2.0 * mu_t_r * pr
                if att > 70.0:
                    break
                amp0 = stf * math.exp(-0.5 * att) * srolloff[k]
                if amp0 * field_max < cut:  # every factor falls with depth (confocal <= 1)
                    break
                qa = (k * dz - s_focus) / zr_air
                amp = amp0 / math.sqrt(1.0 + qa * qa)
                gx = (rig_X0[a, 0] + pr * rig_d[a, 0]) * inv_cell_r[0]
                gy = (rig_X0[a, 1] + pr * rig_d[a, 1]) * inv_cell_r[1]
                gz = (rig_X0[a, 2] + pr * rig_d[a, 2]) * inv_cell_r[2]
                e2 = int(hash3(seed_r, int(math.floor(gx)), int(math.floor(gy)), int(math.floor(gz))) & mask)
                bre[k] += amp * table[e2, 0]
                bim[k] += amp * table[e2, 1]
        # detection: |field|^2 (float32), then 10 log10 via the IEEE-754 exponent and a
        # degree-7 polynomial log2 of the mantissa, clipped at the saturation level
        for k in range(nz):
            ib[k] = bre[k] * bre[k] + bim[k] * bim[k]
        for k in range(nz):
            b = ibits[k]
            ex = np.float32(((b >> 23) & 0xFF) - 127)
            t = np.float32(b & 0x7FFFFF) * np.float32(1.0 / 8388608.0)
            l2 = ((((((c0 * t + c1) * t + c2) * t + c3) * t + c4) * t + c5) * t + c6) * t + c7
            v = np.float32(3.010299956639812) * (ex + l2)
            out[a, k] = min(v, top)


def _log2_mantissa_coeffs(degree: int = 7) -> np.ndarray:
    # least-squares polynomial of log2(1 + t) on t in [0, 1] at Chebyshev nodes;
    # degree 7 keeps the error below 1e-6 in log2 (< 1e-5 dB)
    t = 0.5 - 0.5 * np.cos(np.pi * (np.arange(400) + 0.5) / 400)
    return np.polyfit(t, np.log2(1.0 + t), degree)


_LOG2_COEFFS = _log2_mantissa_coeffs()
LOG2_COEFFS = _LOG2_COEFFS.astype(np.float32)  # float32 coefficients used by the kernels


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
