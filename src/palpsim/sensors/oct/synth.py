"""Per-voxel A-scan synthesis (numba, one core): complex field -> intensity -> dB.

The scanner (``scanner.py``) reduces the geometry to per-A-scan numbers (surface and
rigid-hit optical paths, Fresnel terms, focus depth, material coordinates sampled
along the refracted ray); this kernel walks each A-scan once, adding in the complex
domain the specular surface peak, the single-scattering tissue signal times the
material-attached speckle field, the rigid-geom reflection and its subsurface tail,
and the complex Gaussian noise floor, and writes 10·log10 of the intensity (the log
compression runs on the A-scan while it is in cache). An A-scan whose material
samples cannot reach a region (bounding box) takes the matrix-only path: amplitudes
from an attenuation table in a loop of their own, lattice coordinates linear per
sample interval, the speckle lattice per run of constant lattice column (run ends
solved from the linear coordinates; four column hashes per run, the nodes down a
column are consecutive entries of the padded table). The others walk voxel by voxel
with the region test, then sample the lattice per run. Contributions bounded below
``NEGLIGIBLE_DB`` under the noise amplitude are not computed (early exit). The
matrix path's lattice runs in blocks of ``_BLOCK`` voxels into stack buffers, which
LLVM vectorises (the stores cannot alias the table); the speckle and noise tables are
read packed (two int16 per int32, :func:`~.speckle.packed_table`).
``to_db`` / ``to_uint8`` convert whole arrays (uint8 output, external use).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from ..._numba_cache import depend_on
from . import speckle as _speckle
from .speckle import QUANT_BITS, column_start, fmix, hash3

depend_on(__file__, _speckle.__file__)  # synthesize's cache holds speckle's inlined hashes

__all__ = ["synthesize", "to_db", "to_uint8", "LOG2_COEFFS", "NEGLIGIBLE_DB"]

# fast-math without the no-NaN/no-Inf assumptions: inf marks "no hit" here
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
_NOISE_TAG = 0x5EED
_RIGID_TAG = 0x0B1D
# [dB] a tissue/rigid contribution whose amplitude bound lies this far below the mean
# noise power is not computed (its effect on a voxel is < 1e-4 of the noise amplitude)
NEGLIGIBLE_DB = 80.0


# voxels of one speckle block: the lattice walk runs 16 voxels at a time (AVX-512 width
# for float32; LLVM vectorises the block with gathers from the table)
_BLOCK = 16
# [voxels] per-A-scan stack buffers of the speckle blocks: n_z <= 8192 (config) plus a block
_NBUF = 8192 + 2 * _BLOCK


@intrinsic
def _stack_f32(typingctx):
    """A float32 buffer of :data:`_NBUF` entries on the kernel's stack (an alloca in its
    entry block). LLVM knows stack memory does not alias the argument arrays, so the
    block loop that reads the table and writes here is vectorised; a heap buffer (np.empty)
    or the field arrays themselves might alias the table, which keeps that loop scalar."""
    sig = types.CPointer(types.float32)()

    def codegen(context, builder, signature, args):
        return cgutils.alloca_once(builder, ir.FloatType(), size=ir.Constant(ir.IntType(64), _NBUF))

    return sig, codegen


# [lattice cells] shift making lattice coordinates positive (|X| < 2^22 cells ~ 20 m)
_OFF = float(1 << 22)
_C1 = np.uint64(0x9E3779B97F4A7C15)
_C2 = np.uint64(0xC2B2AE3D27D4EB4F)


@njit(cache=True, fastmath=_FAST)
def _may_hit_nodule(Xc, a, j_hi, nod_c, nod_r2):
    """True where the bounding box of A-scan ``a``'s material samples 0..j_hi touches a
    nodule sphere (conservative: False means every voxel of the A-scan is matrix)."""
    nn = nod_c.shape[0]
    if nn == 0:
        return False
    lo0 = hi0 = Xc[a, 0, 0]
    lo1 = hi1 = Xc[a, 0, 1]
    lo2 = hi2 = Xc[a, 0, 2]
    for j in range(1, j_hi + 1):
        lo0 = min(lo0, Xc[a, j, 0])
        hi0 = max(hi0, Xc[a, j, 0])
        lo1 = min(lo1, Xc[a, j, 1])
        hi1 = max(hi1, Xc[a, j, 1])
        lo2 = min(lo2, Xc[a, j, 2])
        hi2 = max(hi2, Xc[a, j, 2])
    for q in range(nn):
        d0 = max(lo0 - nod_c[q, 0], 0.0, nod_c[q, 0] - hi0)
        d1 = max(lo1 - nod_c[q, 1], 0.0, nod_c[q, 1] - hi1)
        d2 = max(lo2 - nod_c[q, 2], 0.0, nod_c[q, 2] - hi2)
        if d0 * d0 + d1 * d1 + d2 * d2 <= nod_r2[q]:
            return True
    return False


@njit(cache=True, fastmath=_FAST, inline="always")
def _run_end(a0, b0, c0, i, i_hi):
    # first index i' > i (<= i_hi) where int(a0 + b0 * i') leaves c0 (a0 + b0 i linear)
    if b0 > 0.0:
        t = (c0 + 1.0 - a0) / b0
        if t >= i_hi:
            return i_hi
        r = int(math.ceil(t))
    elif b0 < 0.0:
        t = (c0 - a0) / b0
        if t >= i_hi:
            return i_hi
        r = int(math.floor(t)) + 1
    else:
        return i_hi
    return min(max(r, i + 1), i_hi)


@njit(cache=True, inline="always")
def _lo(w):
    # low int16 of a packed table entry (re), as float32
    return np.float32(np.int16(w))


@njit(cache=True, inline="always")
def _hi(w):
    # high int16 of a packed table entry (im), as float32 (arithmetic shift)
    return np.float32(w >> 16)


@njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _speckle_run(ore, oim, i0, i1, ax, bx, ay, by, az, bz, cx, cy, q0, q1, q2, q3, umask, tab, att, srol, k0,
                 amp0, qa, qb):
    """Speckle terms of voxels i in [i0, i1) of one lattice column pair (cx, cy) into
    ore/oim[i] (float32; the blocks of :data:`_BLOCK` voxels overrun i1 by up to a block
    minus one, harmless: the next run starts at i1 and writes over them, the caller reads
    only below the last run's end): lattice coordinates (a + b i), trilinear CN(0,1)
    renormalised by √Σw², times the voxel's amplitude amp0 · att[i] · srol[k0 + i] /
    √(1 + qf²) with qf = qa + qb i (float32 attenuation, roll-off and confocal factor,
    one square root for the confocal factor and the renormalisation).

    ``tab``: the table packed (:func:`~.speckle.packed_table`, int32 = two int16, re low,
    im high, in units of 2^-QUANT_BITS: the caller folds that scale into amp0) with entry
    0 repeated at the end, so node e and the one below it are entries e and e + 1 (q*:
    column starts, umask = table size - 1). The weights and the sum run in float32
    (relative error ~1e-7, far below the 1e-5 dB of the log compression); coordinates
    in float64.
    ``ore``/``oim`` are stack buffers (:func:`_stack_f32`): the block loop has no store
    that may alias the table and is vectorised (gathers).
    """
    fx0 = ax - cx
    fy0 = ay - cy
    u1 = np.uint64(1)
    one = np.float32(1.0)
    for blk in range((i1 - i0 + _BLOCK - 1) // _BLOCK):
        base = i0 + _BLOCK * blk
        for lane in range(_BLOCK):
            i = base + lane
            gz = az + bz * i
            cz = int(gz)
            fz = np.float32(gz - cz)
            fx = np.float32(fx0 + bx * i)
            fy = np.float32(fy0 + by * i)
            # unsigned indices: no negative-index wraparound test per load
            c = np.uint64(cz)
            e0 = (q0 + c) & umask
            e1 = (q1 + c) & umask
            e2 = (q2 + c) & umask
            e3 = (q3 + c) & umask
            # nodes (re low, im high) of the four columns at cz and cz + 1
            n0l = tab[e0]
            n0h = tab[e0 + u1]
            n1l = tab[e1]
            n1h = tab[e1 + u1]
            n2l = tab[e2]
            n2h = tab[e2 + u1]
            n3l = tab[e3]
            n3h = tab[e3 + u1]
            ax0 = one - fx
            ay0 = one - fy
            az0 = one - fz
            w00 = ax0 * ay0
            w10 = fx * ay0
            w01 = ax0 * fy
            w11 = fx * fy
            a00 = w00 * az0
            a10 = w10 * az0
            a01 = w01 * az0
            a11 = w11 * az0
            b00 = w00 * fz
            b10 = w10 * fz
            b01 = w01 * fz
            b11 = w11 * fz
            re = a00 * _lo(n0l) + b00 * _lo(n0h) + a10 * _lo(n1l) + b10 * _lo(n1h) \
                + a01 * _lo(n2l) + b01 * _lo(n2h) + a11 * _lo(n3l) + b11 * _lo(n3h)
            im = a00 * _hi(n0l) + b00 * _hi(n0h) + a10 * _hi(n1l) + b10 * _hi(n1h) \
                + a01 * _hi(n2l) + b01 * _hi(n2h) + a11 * _hi(n3l) + b11 * _hi(n3h)
            qf = qa + qb * np.float32(i)
            wn = (ax0 * ax0 + fx * fx) * (ay0 * ay0 + fy * fy) * (az0 * az0 + fz * fz) * (one + qf * qf)
            sv = amp0 * att[i] * srol[k0 + i] / math.sqrt(wn)
            ore[i] = sv * re
            oim[i] = sv * im


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def synthesize(
    out, nz, s_surf, spec_amp, spec_phase, trans2, dfocus, Xc, inv_dpc,
    s_rig, rig_amp, rig_X0, rig_d, rig_in_tissue,
    mat_mu_t, mat_ref, mat_ng, nod_c, nod_r2, nod_m,
    srolloff, dz, zr_t, zr_air, s_focus, mu_t_r, ref_r, ng_r,
    noise_sigma, table, noise_w, seed_t, seed_r, seed_n, inv_cell_t, inv_cell_r, psf_a,
    do_speckle, do_noise, field_max, cut, log_c, top_db, tab,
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
    non-increasing with depth, the confocal factor <= 1) falls below it. tab: ``table``
    packed (:func:`~.speckle.packed_table`, 16-bit re/im per int32) with entry 0
    repeated at the end (a node and the one below it are read without wrapping);
    noise_w: the noise table packed the same way (CN(0, 1) samples, scaled by
    noise_sigma). Both tables are on the 16-bit grid (:data:`~.speckle.QUANT_BITS`),
    so the packed entries are the float32 table values exactly.

    A-scans whose material samples cannot reach a nodule (bounding box test) take the
    matrix-only path: attenuation from a table of exp(−μ_t·step)^i, the material
    coordinates linear within each sample interval, the speckle lattice per run of
    constant lattice column with the run ends solved from the linear coordinates. The
    others walk voxel by voxel (region test per voxel).
    """
    na = s_surf.shape[0]
    J = Xc.shape[1]
    umask = np.uint64(table.shape[0] - 1)
    nnoise = noise_w.shape[0]
    qscale = 1.0 / float(1 << QUANT_BITS)  # packed units -> value (exact power of two)
    sig_q = noise_sigma * qscale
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
    # matrix: sqrt of the two-way attenuation i pixels below the first tissue pixel
    att = np.empty(nz + 1)
    for i in range(nz + 1):
        att[i] = math.exp(-mat_mu_t[0] * step[0] * i)
    step0 = step[0]
    inv_zr = 1.0 / zr_t
    bound_t = smref_max * (field_max if do_speckle else 1.0)
    step_r = dz / ng_r
    sref_r = math.sqrt(ref_r)
    rfac = math.exp(-mu_t_r * step_r)  # rigid: sqrt of the two-way loss per pixel
    bre = np.zeros(nz)
    bim = np.zeros(nz)
    ib = np.empty(nz, dtype=np.float32)
    sa = np.zeros(nz)
    sd = np.ones(nz)
    sgx = np.zeros(nz)
    sgy = np.zeros(nz)
    sgz = np.zeros(nz)
    G = np.empty((J, 3))
    # float32 attenuation and roll-off for the speckle blocks (they read up to a block past
    # the run's end: padded with zeros)
    att32 = np.zeros(nz + 2 * _BLOCK, dtype=np.float32)
    srol32 = np.zeros(nz + 2 * _BLOCK, dtype=np.float32)
    for i in range(nz + 1):
        att32[i] = att[i]
    for k in range(nz):
        srol32[k] = srolloff[k]
    if nz + 2 * _BLOCK > _NBUF:
        raise ValueError("synthesize: nz exceeds the speckle buffers (n_z <= 8192)")
    ore = carray(_stack_f32(), _NBUF)
    oim = carray(_stack_f32(), _NBUF)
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
                w = noise_w[n0 + k]
                bre[k] = sig_q * _lo(w)
                bim[k] = sig_q * _hi(w)
            for k in range(kk, nz):
                w = noise_w[k - kk]
                bre[k] = sig_q * _lo(w)
                bim[k] = sig_q * _hi(w)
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
        if k_t0 < k_t1 and not _may_hit_nodule(Xc, a, J - 1, nod_c, nod_r2):
            # ---- matrix only: closed-form recurrences, runs solved from linear coordinates
            st2 = math.sqrt(trans2[a])
            pk0 = (k_t0 - ss) * step0
            amp_c = smref[0] * st2 * math.exp(-mat_mu_t[0] * pk0)  # amplitude at i = 0 (x att[i] srolloff[k])
            n_all = k_t1 - k_t0
            rig_T = (amp_c / (smref[0] * st2) * att[n_all]) ** 2
            # the walk ends at the first voxel whose bound falls below the cut (monotone:
            # bisection); without speckle or the cut, at k_t1
            n_run = n_all
            if cut > 0.0:
                b0 = bound_t / smref[0] * amp_c
                if b0 * att[n_all - 1] * srolloff[k_t1 - 1] < cut:
                    lo, hi = -1, n_all - 1  # bound(lo) >= cut (lo = -1: none), bound(hi) < cut
                    while hi - lo > 1:
                        mid = (lo + hi) // 2
                        if b0 * att[mid] * srolloff[k_t0 + mid] < cut:
                            hi = mid
                        else:
                            lo = mid
                    n_run = hi
            if not do_speckle:
                df = dfocus[a]
                for i in range(n_run):
                    k = k_t0 + i
                    qf = (pk0 + step0 * i - df) * inv_zr
                    bre[k] += amp_c * att[i] * srolloff[k] / math.sqrt(1.0 + qf * qf)
            else:
                # confocal term qf = qa + qb i (i: voxels below the first tissue voxel)
                qa = np.float32((pk0 - dfocus[a]) * inv_zr)
                qb = np.float32(step0 * inv_zr)
                amp0 = np.float32(amp_c * qscale)  # the packed table's unit folded in
                for j in range(J):
                    G[j, 0] = Xc[a, j, 0] * inv_cell_t[0] + _OFF
                    G[j, 1] = Xc[a, j, 1] * inv_cell_t[1] + _OFF
                    G[j, 2] = Xc[a, j, 2] * inv_cell_t[2] + _OFF
                # sample interval j holds the voxels with j <= path * inv_dpc < j + 1 (the
                # last one extends to the end); lattice coordinates are linear in i there
                sj = step0 * inv_dpc
                i = 0
                while i < n_run:
                    j = int((pk0 + step0 * i) * inv_dpc)
                    if j > J - 2:
                        j = J - 2
                    if j >= J - 2:
                        i_hi = n_run
                    else:
                        i_hi = min(n_run, max(i + 1, int(math.ceil(((j + 1) / inv_dpc - pk0) / step0))))
                    u0 = pk0 * inv_dpc - j
                    ax = G[j, 0] + u0 * (G[j + 1, 0] - G[j, 0])
                    ay = G[j, 1] + u0 * (G[j + 1, 1] - G[j, 1])
                    az = G[j, 2] + u0 * (G[j + 1, 2] - G[j, 2])
                    bx = sj * (G[j + 1, 0] - G[j, 0])
                    by = sj * (G[j + 1, 1] - G[j, 1])
                    bz = sj * (G[j + 1, 2] - G[j, 2])
                    while i < i_hi:
                        cx = int(ax + bx * i)
                        cy = int(ay + by * i)
                        r = min(_run_end(ax, bx, float(cx), i, i_hi), _run_end(ay, by, float(cy), i, i_hi))
                        q0 = np.uint64(column_start(seed_t, cx, cy, umask))
                        q1 = np.uint64(column_start(seed_t, cx + 1, cy, umask))
                        q2 = np.uint64(column_start(seed_t, cx, cy + 1, umask))
                        q3 = np.uint64(column_start(seed_t, cx + 1, cy + 1, umask))
                        _speckle_run(ore, oim, i, r, ax, bx, ay, by, az, bz, float(cx), float(cy),
                                     q0, q1, q2, q3, umask, tab, att32, srol32, k_t0, amp0, qa, qb)
                        i = r
                for i in range(n_run):
                    bre[k_t0 + i] += ore[i]
                    bim[k_t0 + i] += oim[i]
        elif k_t0 < k_t1:
            # ---- general walk (a nodule may lie on the ray): region test per voxel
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
                q0 = np.uint64(column_start(seed_t, cx, cy, umask))
                q1 = np.uint64(column_start(seed_t, cx + 1, cy, umask))
                q2 = np.uint64(column_start(seed_t, cx, cy + 1, umask))
                q3 = np.uint64(column_start(seed_t, cx + 1, cy + 1, umask))
                fx0 = float(cx)
                fy0 = float(cy)
                for k in range(kq, r):
                    gz = sgz[k]
                    cz = int(gz)
                    ucz = np.uint64(cz)
                    e0 = (q0 + ucz) & umask
                    e1 = (q1 + ucz) & umask
                    e2 = (q2 + ucz) & umask
                    e3 = (q3 + ucz) & umask
                    h0 = (e0 + one) & umask
                    h1 = (e1 + one) & umask
                    h2 = (e2 + one) & umask
                    h3 = (e3 + one) & umask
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
                          ^ (np.uint64(int(math.floor(rig_X0[a, 1] * inv_cell_r[1])) & 0x1FFFFF) * _C2)) & umask)
            g0 = rig_amp[a] * math.sqrt(tfac)
            if sr > -8.0:
                for k in range(max(0, int(sr) - 3), min(nz, int(sr) + 5)):
                    dk = k - sr
                    g = g0 * math.exp(-psf_a * dk * dk)
                    bre[k] += g * table[e, 0]
                    bim[k] += g * table[e, 1]
            k_r0 = min(nz, max(0, int(math.ceil(sr))))
            stf = sref_r * math.sqrt(tfac)
            # subsurface tail: the attenuation by recurrence from its first pixel
            sA = math.exp(-mu_t_r * (k_r0 - sr) * step_r)
            for k in range(k_r0, nz):
                pr = (k - sr) * step_r
                if 2.0 * mu_t_r * pr > 70.0:
                    break
                amp0 = stf * sA * srolloff[k]
                sA *= rfac
                if amp0 * field_max < cut:  # every factor falls with depth (confocal <= 1)
                    break
                qa = (k * dz - s_focus) / zr_air
                amp = amp0 / math.sqrt(1.0 + qa * qa)
                gx = (rig_X0[a, 0] + pr * rig_d[a, 0]) * inv_cell_r[0]
                gy = (rig_X0[a, 1] + pr * rig_d[a, 1]) * inv_cell_r[1]
                gz = (rig_X0[a, 2] + pr * rig_d[a, 2]) * inv_cell_r[2]
                e2 = int(hash3(seed_r, int(math.floor(gx)), int(math.floor(gy)), int(math.floor(gz))) & umask)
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
