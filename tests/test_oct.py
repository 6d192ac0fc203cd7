"""OCT emulator: optics formulas, config validation and the physics of the volumes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.sensors.oct import (
    GELATIN_TIO2,
    OCTConfig,
    OCTScanner,
    TissueInput,
    analysis,
    optics,
    plane_mesh,
    pose_matrix,
)
from palpsim.bench.oct import bench_scene

TOP = 0.7e-3  # [m] scan top plane above the flat surface


def _cfg(**kw):
    c = OCTConfig.fast64()
    # focus 0.2 mm below the surface
    return c.with_(focus_depth_um=(TOP + 0.2e-3) / c.axial_scale_index * 1e6, **kw)


@pytest.fixture(scope="module")
def flat_volume():
    cfg = _cfg()
    _, _, tissue, pose = bench_scene(instrument=False)
    return cfg, tissue, OCTScanner(cfg, 7).scan(tissue, scan_pose=pose, time=1.25)


# ---- optics: analytic values -------------------------------------------------------
def test_axial_resolution_telesto():
    # (2 ln2 / pi) * 1300^2 / 100 nm = 7.46 um in air, / n_g in tissue
    assert optics.axial_resolution(1300e-9, 100e-9) == pytest.approx(7.46e-6, rel=2e-3)
    assert optics.axial_resolution(1300e-9, 100e-9, 1.4) == pytest.approx(7.46e-6 / 1.4, rel=2e-3)


def test_gaussian_beam_lateral_and_rayleigh():
    w0 = 1300e-9 / (math.pi * 0.055)
    assert optics.lateral_resolution(1300e-9, 0.055) == pytest.approx(w0 * math.sqrt(2 * math.log(2)))
    assert optics.lateral_resolution(1300e-9, 0.055) == pytest.approx(8.9e-6, rel=0.01)
    assert optics.rayleigh_range(1300e-9, 0.055) == pytest.approx(136.8e-6, rel=0.01)


def test_confocal_half_at_rayleigh_range():
    h = optics.confocal_function(np.array([1.0, 1.0 + 0.2, 1.0 - 0.2]), 1.0, 0.2)
    np.testing.assert_allclose(h, [1.0, 0.5, 0.5])


def test_fresnel_and_snell():
    n = 1.36
    assert optics.fresnel_reflectance(1.0, 1.0, n) == pytest.approx(((1 - n) / (1 + n)) ** 2)
    assert optics.fresnel_reflectance(0.0, 1.0, n) == pytest.approx(1.0)  # grazing
    th = math.radians(30)
    d = np.array([[math.sin(th), 0.0, -math.cos(th)]])
    t = optics.refract(d, np.array([[0.0, 0.0, 1.0]]), 1.0, n)[0]
    assert math.hypot(t[0], t[1]) == pytest.approx(math.sin(th) / n)


def test_rolloff_db_linear():
    assert 10 * math.log10(optics.rolloff_factor(2e-3, 3000.0)) == pytest.approx(-6.0)


# ---- config validation ----------------------------------------------------------
@pytest.mark.parametrize(
    "kw, field",
    [
        ({"pitch_x_um": 0.0}, "oct.pitch_x_um"),
        ({"pitch_y_um": -5.0}, "oct.pitch_y_um"),
        ({"focus_depth_um": 5000.0}, "oct.focus_depth_um"),
        ({"focus_depth_um": -1.0}, "oct.focus_depth_um"),
        ({"n_x": 4096, "n_y": 4096, "n_z": 4096}, "oct.n_x*n_y*n_z"),
        ({"output": "png"}, "oct.output"),
        ({"placement": "moon"}, "oct.placement"),
        ({"numerical_aperture": 0.0}, "oct.numerical_aperture"),
        ({"n_x": 2.5}, "oct.n_x"),
    ],
)
def test_bad_config_raises(kw, field):
    with pytest.raises(ConfigError) as e:
        OCTConfig(**kw)
    assert e.value.field == field


def test_defaults_match_seed_000():
    c = OCTConfig()
    assert (c.n_y, c.n_x, c.n_z) == (128, 128, 512)
    assert c.pitch == pytest.approx((64e-6, 64e-6))
    assert c.axial_pixel == pytest.approx(5.19e-6)
    # a 128 x 128 volume at the fastest Telesto rate takes 0.216 s
    assert c.acquisition_time == pytest.approx(16384 / 76e3)


# ---- physics of the volumes --------------------------------------------------------
def test_flat_surface_found_within_one_pixel(flat_volume):
    _, _, vol = flat_volume
    det = analysis.surface_from_gradient(vol.data)
    truth = vol.truth.surface_depth_px
    # the truth is the geometry: 0.7 mm below the top plane
    assert np.nanmean(truth) * vol.metadata["axial_opl_per_px_m"] == pytest.approx(TOP, rel=1e-6)
    assert np.sqrt(np.mean((det - truth) ** 2)) <= 1.0


def test_tilted_plane_normal_within_half_degree():
    cfg = _cfg()
    _, _, tissue, pose = bench_scene(10.0, instrument=False, top_m=1.0e-3)
    vol = OCTScanner(cfg, 3).scan(tissue, scan_pose=pose)
    det = analysis.surface_from_gradient(vol.data)
    n = analysis.fit_plane_normal(det, *cfg.pitch, cfg.axial_opl_per_px)
    true_n = np.array([math.sin(math.radians(10)), 0.0, math.cos(math.radians(10))])
    assert math.degrees(math.acos(min(1.0, float(n @ true_n)))) <= 0.5
    # ground-truth normals in the scan frame agree with the plane
    gt = vol.truth.surface_normal.reshape(-1, 3)
    np.testing.assert_allclose(gt, np.broadcast_to(true_n, gt.shape), atol=1e-9)


def test_fully_developed_speckle_contrast(flat_volume):
    _, _, vol = flat_volume
    k = int(math.ceil(np.nanmax(vol.truth.surface_depth_px)))
    I = vol.intensity().reshape(-1, vol.data.shape[2])[:, k + 10:k + 40]
    assert 0.9 <= analysis.speckle_contrast(I) <= 1.1


def test_mean_ascan_recovers_attenuation(flat_volume):
    cfg, tissue, vol = flat_volume
    mat = tissue.matrix
    dz = cfg.axial_opl_per_px
    s = float(np.mean(vol.truth.surface_depth_px)) * dz
    k0 = int(math.ceil(s / dz))
    k = np.arange(k0 + 3, k0 + 150)
    z = (k * dz - s) / mat.group_index  # physical depth below the surface
    # known system response: confocal gate about the shifted focus, roll-off
    z_f = mat.phase_index * (cfg.focus_opl - s)
    zr = math.pi * mat.phase_index * (cfg.wavelength / (math.pi * cfg.numerical_aperture)) ** 2 / cfg.wavelength
    system = 1.0 / (1.0 + ((z - z_f) / zr) ** 2) * 10 ** (-cfg.rolloff_db_per_mm * 1e3 * k * dz / 10)
    mean = vol.intensity().reshape(-1, cfg.n_z)[:, k].mean(axis=0)
    mu = analysis.fit_attenuation(mean, z, cfg.noise_floor, system)
    assert mu == pytest.approx(mat.mu_t, rel=0.05)


def test_instrument_reflects_and_casts_shadow():
    cfg = _cfg()
    model, data, tissue, pose = bench_scene(instrument=True)
    vol = OCTScanner(cfg, 5).scan(tissue, model, data, scan_pose=pose)
    mask = vol.truth.instrument_mask
    assert 20 < mask.sum() < mask.size // 2
    I = vol.intensity()
    k = int(math.ceil(np.nanmax(vol.truth.surface_depth_px)))
    tissue_band = I[..., k + 5:k + 60].mean(axis=2)
    # below the instrument: only the noise floor; beside it: tissue far above it
    assert np.median(tissue_band[mask]) < 2.0 * cfg.noise_floor
    assert np.median(tissue_band[~mask]) > 100.0 * cfg.noise_floor
    # the instrument surface is a strong reflector (brighter than the tissue)
    kr = np.round(vol.truth.rigid_depth_px[mask]).astype(int)
    ok = (kr > 1) & (kr < cfg.n_z - 2)
    peak = np.take_along_axis(I[mask][ok], (kr[ok, None] + np.arange(-1, 2)), axis=1).max(axis=1)
    assert np.median(peak) > 10.0 * np.median(I[~mask][:, k + 2:k + 20].max(axis=1))


def test_same_seed_same_state_identical_volume():
    cfg = _cfg()
    model, data, tissue, pose = bench_scene()
    a = OCTScanner(cfg, 11).scan(tissue, model, data, scan_pose=pose)
    b = OCTScanner(cfg, 11).scan(tissue, model, data, scan_pose=pose)
    c = OCTScanner(cfg, 12).scan(tissue, model, data, scan_pose=pose)
    assert np.array_equal(a.data, b.data)
    assert not np.array_equal(a.data, c.data)


def _tissue_slab(vol, k):
    return vol.data[..., k + 5:k + 60]


def test_speckle_stable_and_follows_lateral_displacement():
    cfg = _cfg(n_x=48, n_y=48)
    sc = OCTScanner(cfg, 21)
    v, t = plane_mesh(0.006, 96)
    pose = pose_matrix((0, 0, TOP))
    a = sc.scan(TissueInput(v, t), scan_pose=pose)
    a2 = sc.scan(TissueInput(v, t), scan_pose=pose)  # nothing moved: new noise only
    shift = np.array([2 * cfg.pitch[0], 0.0, 0.0])  # two A-scans along +x
    moved = TissueInput(v + shift, t, reference=v, displacement=lambda X: np.broadcast_to(shift, X.shape))
    b = sc.scan(moved, scan_pose=pose)
    k = int(math.ceil(np.nanmax(a.truth.surface_depth_px)))
    (dy, dx), r_still = analysis.ncc_shift(_tissue_slab(a, k), _tissue_slab(a2, k), 3)
    assert (dy, dx) == (0, 0) and r_still > 0.8
    (dy, dx), r_moved = analysis.ncc_shift(_tissue_slab(a, k), _tissue_slab(b, k), 3)
    assert (dy, dx) == (0, 2) and r_moved > 0.8
    other = OCTScanner(cfg, 22).scan(TissueInput(v, t), scan_pose=pose)
    _, r_other = analysis.ncc_shift(_tissue_slab(a, k), _tissue_slab(other, k), 0)
    assert r_other < 0.5 * r_moved


def test_metadata_and_uint8_output(flat_volume):
    cfg, _, vol = flat_volume
    m = vol.metadata
    assert m["timestamp_s"] == 1.25
    assert m["voxel_size_m"] == pytest.approx([128e-6, 128e-6, 5.19e-6])
    assert np.allclose(np.array(m["scan_pose_world"]), pose_matrix((0, 0, TOP)))
    assert m["config"]["n_x"] == 64 and vol.data.dtype == np.float32
    _, _, tissue, pose = bench_scene(instrument=False)
    v8 = OCTScanner(cfg.with_(output="uint8"), 7).scan(tissue, scan_pose=pose)
    assert v8.data.dtype == np.uint8 and v8.data.max() > 200


def test_scan_follows_tool_pose():
    cfg = OCTConfig.bscan(n_x=32, placement="tool_position", frame_position_mm=(0.0, 0.0, 0.7))
    v, t = plane_mesh(0.006, 48)
    sc = OCTScanner(cfg, 0)
    tool = pose_matrix((1e-3, 0.0, 0.0))
    vol = sc.scan(TissueInput(v, t), tool_pose=tool)
    np.testing.assert_allclose(np.array(vol.metadata["scan_pose_world"])[:3, 3], [1e-3, 0.0, 0.7e-3])
    assert np.nanmean(vol.truth.surface_depth_m) == pytest.approx(0.7e-3)


def test_nodule_changes_signal():
    from palpsim.sensors.oct import CLEAR_GELATIN, SphereRegion

    cfg = _cfg(n_x=32, n_y=32)
    v, t = plane_mesh(0.006, 64)
    pose = pose_matrix((0, 0, TOP))
    nod = SphereRegion((0.0, 0.0, -0.5e-3), 0.3e-3, CLEAR_GELATIN)
    vol = OCTScanner(cfg, 1).scan(TissueInput(v, t, matrix=GELATIN_TIO2, regions=(nod,)), scan_pose=pose)
    dz = cfg.axial_opl_per_px
    k = int((TOP + 0.5e-3 * GELATIN_TIO2.group_index) / dz)  # nodule centre depth
    I = vol.intensity()[..., k - 3:k + 3].mean(axis=2)
    n0 = cfg.noise_floor
    # the clear nodule is dark: its signal above the noise floor is a fraction of the matrix's
    assert I[14:18, 14:18].mean() - n0 < 0.25 * (I[:6, :6].mean() - n0)


def test_mesh_cache_follows_the_state():
    # the scanner reuses its binned mesh while the arrays hold the same values and
    # rebuilds it when they change (in place or new arrays)
    cfg = _cfg(n_x=16, n_y=16)
    v, t = plane_mesh(0.006, 48)
    pose = pose_matrix((0, 0, TOP))
    sc = OCTScanner(cfg, 4)
    a = sc.scan(TissueInput(v, t), scan_pose=pose, rng=np.random.default_rng(1))
    b = sc.scan(TissueInput(v.copy(), t.copy()), scan_pose=pose, rng=np.random.default_rng(1))
    assert np.array_equal(a.data, b.data)
    v2 = v.copy()
    v2[:, 2] -= 0.1e-3  # surface 0.1 mm deeper
    c = sc.scan(TissueInput(v2, t), scan_pose=pose, rng=np.random.default_rng(1))
    dz = cfg.axial_opl_per_px
    assert np.nanmean(c.truth.surface_depth_px - a.truth.surface_depth_px) * dz == pytest.approx(0.1e-3, rel=1e-6)
    v[:, 2] -= 0.2e-3  # in place
    d = sc.scan(TissueInput(v, t), scan_pose=pose, rng=np.random.default_rng(1))
    assert np.nanmean(d.truth.surface_depth_px - a.truth.surface_depth_px) * dz == pytest.approx(0.2e-3, rel=1e-6)


def test_displacement_evaluated_only_where_used():
    # shadowed A-scans and samples below the image bottom are not passed to u(X); the
    # volume is the same as with a displacement that is zero everywhere
    cfg = _cfg()
    model, data, tissue, pose = bench_scene(instrument=True)
    n_pts = []

    def zero(X):
        n_pts.append(len(X))
        return np.zeros_like(X)

    a = OCTScanner(cfg, 9).scan(tissue, model, data, scan_pose=pose)
    moved = TissueInput(tissue.vertices, tissue.triangles, displacement=zero)
    b = OCTScanner(cfg, 9).scan(moved, model, data, scan_pose=pose)
    assert np.array_equal(a.data, b.data)
    full = cfg.n_ascans * cfg.displacement_samples
    assert len(n_pts) == cfg.displacement_iterations and 0 < n_pts[0] < full


def test_high_attenuation_stops_early_without_artefacts():
    # a very opaque material: the walk stops once the tissue signal is negligible; the
    # deep voxels are the noise floor (mean power 10^(-S/10))
    from palpsim.sensors.oct import OpticalMaterial

    cfg = _cfg(n_x=32, n_y=32)
    v, t = plane_mesh(0.006, 64)
    opaque = OpticalMaterial("opaque", mu_t_per_mm=200.0, mu_b_per_mm=2e-3)
    vol = OCTScanner(cfg, 2).scan(TissueInput(v, t, matrix=opaque), scan_pose=pose_matrix((0, 0, TOP)))
    I = vol.intensity()[..., 300:]
    assert np.isfinite(vol.data).all()
    assert I.mean() == pytest.approx(cfg.noise_floor, rel=0.05)


def test_scanner_needs_an_explicit_generator():
    with pytest.raises(ConfigError, match="oct.rng"):
        OCTScanner(OCTConfig())


# ---- issue 19: the fast paths give the volumes of the reference walk -------------------------

def test_matrix_path_equals_region_walk():
    # a region of matrix material routes the A-scans it may touch through the per-voxel
    # region walk; the others take the matrix-only path: the volume is the same
    from palpsim.sensors.oct import SphereRegion

    cfg = _cfg(n_x=32, n_y=32)
    v, t = plane_mesh(0.006, 64)
    pose = pose_matrix((0, 0, TOP))
    same = SphereRegion((0.5e-3, 0.0, -0.6e-3), 0.4e-3, GELATIN_TIO2)
    a = OCTScanner(cfg, 5).scan(TissueInput(v, t), scan_pose=pose)
    b = OCTScanner(cfg, 5).scan(TissueInput(v, t, regions=(same,)), scan_pose=pose)
    # the float32 sums of the matrix path differ from the walk's float64 sums by rounding only
    assert np.max(np.abs(a.data - b.data)) < 5e-3


def test_rigid_culling_finds_every_hit():
    # the bounding-box culling of cast_rigid gives the hits of mj_multiRay on all rays
    import mujoco

    from palpsim.sensors.oct import raycast

    model, data, _, pose = bench_scene(instrument=True)
    sc = OCTScanner(_cfg(), 0)
    o = sc.ray_grid() + pose[:3, 3] + np.array([0.0, 0.0, 20e-3])
    d = np.array([0.0, 0.0, -1.0])
    hits = raycast.cast_rigid(model, data, o, d, 25e-3)
    n = len(o)
    gid = np.full(n, -1, dtype=np.int32)
    dist = np.full(n, -1.0)
    group = np.ones(6, dtype=np.uint8)
    for r in range(n):  # brute force, one ray at a time from its own origin
        x = mujoco.mj_ray(model, data, o[r], d, group, 1, -1, gid[r:r + 1], np.zeros(3))
        dist[r] = x
    ref = np.where((gid >= 0) & (dist <= 25e-3), dist, np.inf)
    assert (hits.geom >= 0).sum() > 0
    np.testing.assert_array_equal(np.isfinite(hits.dist), np.isfinite(ref))
    ok = np.isfinite(ref)
    np.testing.assert_array_equal(hits.geom[ok], gid[ok])
    # cast_rigid's rays start at a virtual point 100 m back (angles < 1e-4 rad): a few um
    # along a 45 deg rod
    np.testing.assert_allclose(hits.dist[ok], ref[ok], atol=5e-6)


def test_coarse_displacement_grid_follows_the_exact_solve(monkeypatch):
    # a smooth field is interpolated from the coarse grid; a kinked one is solved where
    # the centre check fails; both stay within the tolerance of the exact solve
    from palpsim.sensors.oct import scanner as S

    cfg = _cfg(n_x=48, n_y=48)
    v, t = plane_mesh(0.006, 96)
    pose = pose_matrix((0, 0, TOP))

    def smooth(X):
        r2 = X[:, 0] ** 2 + X[:, 1] ** 2
        u = np.zeros_like(X)
        u[:, 0] = 20e-6 * np.exp(-r2 / (1.5e-3) ** 2)
        u[:, 2] = -30e-6 * np.exp(-r2 / (1.0e-3) ** 2)
        return u

    def kinked(X):
        u = np.zeros_like(X)
        u[:, 2] = -0.05 * np.abs(X[:, 0] - 0.1e-3)
        return u

    captured = {}
    orig = S.OCTScanner._material_coords

    def spy(self, *a, **k):
        X = orig(self, *a, **k)
        captured.setdefault(S.COARSE_STRIDE, []).append(X.copy())
        return X

    monkeypatch.setattr(S.OCTScanner, "_material_coords", spy)
    for field in (smooth, kinked):
        captured.clear()
        for stride in (4, 1):
            monkeypatch.setattr(S, "COARSE_STRIDE", stride)
            OCTScanner(cfg, 3).scan(TissueInput(v, t, displacement=field), scan_pose=pose)
        err = np.abs(captured[4][0] - captured[1][0]).max()
        # interpolation error, checked at the cells' centres against COARSE_TOL_M
        assert err < 10 * S.COARSE_TOL_M, (field.__name__, err)


# ---- issue 19, session 5: packed 16-bit tables, vectorised speckle blocks ---------------------

def test_packed_table_holds_the_table_values_exactly():
    # the kernel reads the tables as int16 pairs; they must be the float32 values the
    # other paths (region walk, rigid field, ScattererField) read, bit for bit
    from palpsim.sensors.oct import speckle

    rng = np.random.default_rng(11)
    tab = speckle.gaussian_table(rng, bits=12)
    z = np.random.default_rng(11).standard_normal((1 << 12, 2))
    z -= z.mean(axis=0)
    z /= np.sqrt(np.mean(np.sum(z * z, axis=1)))
    q = 1.0 / (1 << speckle.QUANT_BITS)
    # rounded to the 16-bit grid: within half a step of the unrounded CN(0, 1) samples
    assert np.max(np.abs(tab - z)) <= 0.5 * q + 1e-9
    # mean power still 1: the rounding moves it by sum(2 z e + e^2) / n, ~1e-6 here (|e| <= q/2)
    assert np.mean(np.sum(tab.astype(float) ** 2, axis=1)) == pytest.approx(1.0, abs=2e-5)
    w = speckle.packed_table(tab, pad=1)
    assert w.dtype == np.int32 and len(w) == len(tab) + 1
    lo = (w.astype(np.int64) & 0xFFFF).astype(np.uint16).view(np.int16) * q
    hi = (w.astype(np.int64) >> 16) * q
    np.testing.assert_array_equal(lo[:-1], tab[:, 0])
    np.testing.assert_array_equal(hi[:-1], tab[:, 1])
    assert lo[-1] == tab[0, 0] and hi[-1] == tab[0, 1]
    with pytest.raises(ValueError, match="16-bit grid"):
        speckle.packed_table(z.astype(np.float32))


def test_speckle_blocks_equal_the_field_sampler():
    # the matrix path's vectorised blocks (16 voxels, packed table, overrun past each run)
    # give the trilinear field of ScattererField at the voxels' material points: a flat
    # phantom without noise, speckle over unit reflectivity vs the same scan without speckle
    cfg = _cfg(n_x=8, n_y=8, noise=False)
    v, t = plane_mesh(0.006, 32)
    pose = pose_matrix((0, 0, TOP))
    sc = OCTScanner(cfg, 4)
    with_s = sc.scan(TissueInput(v, t), scan_pose=pose).intensity()
    without = OCTScanner(cfg.with_(speckle=False), 4).scan(TissueInput(v, t), scan_pose=pose).intensity()
    # material points of the voxels: vertical rays into the flat surface at z = 0
    c = sc.config
    mat = GELATIN_TIO2
    grid = sc.ray_grid()
    k0 = int(math.ceil(TOP / c.axial_opl_per_px))
    ks = np.arange(k0 + 8, k0 + 200)  # below the specular peak (+-4 px)
    depth = (ks * c.axial_opl_per_px - TOP) / mat.group_index  # physical path below the surface
    # the kernel's axial lattice coordinate is path x n_g / cell (the cell is the axial
    # resolution in air): the field sampler's z is the path times n_g
    zg = -depth * mat.group_index
    X = np.concatenate([np.stack([np.full_like(zg, g[0]), np.full_like(zg, g[1]), zg], 1) for g in grid])
    S = sc._tissue_field(X).reshape(len(grid), len(ks))
    ratio = with_s.reshape(len(grid), -1)[:, ks] / without.reshape(len(grid), -1)[:, ks]
    # float32 sums and the polynomial log: 1e-4 relative, far below speckle's factor-of-e spread
    np.testing.assert_allclose(ratio, np.abs(S) ** 2, rtol=2e-4, atol=1e-5)


# ---- issue 19, session 8: reused buffers, compiled post-processing ----------------------------

def test_reused_output_never_overwrites_a_held_volume():
    # the scanner reuses the kernel output of a dropped volume; one still held (or a view
    # of its data) keeps its values while later volumes are taken
    cfg = _cfg()
    model, data, tissue, pose = bench_scene()
    sc = OCTScanner(cfg, 5)
    ref = OCTScanner(cfg, 5)
    a = sc.scan(tissue, model, data, scan_pose=pose)
    a_copy = a.data.copy()
    view = sc.scan(tissue, model, data, scan_pose=pose).data[3:5]  # volume dropped, a view kept
    view_copy = view.copy()
    vols = [sc.scan(tissue, model, data, scan_pose=pose) for _ in range(3)]
    assert np.array_equal(a.data, a_copy)
    assert np.array_equal(view, view_copy)
    held = {id(np.asarray(v.data).base) for v in vols} | {id(a.data.base), id(view.base)}
    assert len(held) == 5  # five volumes held: five distinct arrays
    # the same sequence from a fresh scanner (new arrays each time) gives the same volumes
    r = [ref.scan(tissue, model, data, scan_pose=pose) for _ in range(5)]
    assert np.array_equal(r[0].data, a_copy) and np.array_equal(r[1].data[3:5], view_copy)
    for v, w in zip(vols, r[2:]):
        assert np.array_equal(v.data, w.data)
    # dropped volumes' arrays are reused: a loop that keeps only the last volume allocates two
    del vols, a, view
    bases = set()
    for _ in range(4):
        v = sc.scan(tissue, model, data, scan_pose=pose)
        bases.add(id(v.data.base))
    assert len(bases) <= 2


def test_compiled_refraction_is_numpy_refract_bit_for_bit():
    from palpsim.sensors.oct.scanner import refract_rays

    rng = np.random.default_rng(3)
    n = rng.normal(size=(5000, 3))
    n[:, 2] = np.abs(n[:, 2])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = np.array([0.03, -0.02, -1.0])
    d /= np.linalg.norm(d)
    for n1, n2 in ((1.0, 1.36), (1.36, 1.0)):  # the second has total internal reflection
        want = optics.refract(np.broadcast_to(d, n.shape), n, n1, n2)
        got = refract_rays(d, n, n1, n2)
        assert np.array_equal(got.view(np.uint64), want.view(np.uint64))


def test_triangle_box_cut_keeps_every_hit():
    # the tissue ray cast skips a cell's candidates whose x-y box misses the ray's segment;
    # on a bumpy graded-looking mesh with slanted rays the hits equal those without the cut
    from palpsim.sensors.oct.raycast import SurfaceMesh, cast_surface

    rng = np.random.default_rng(8)
    v, t = plane_mesh(0.004, 40)
    v[:, 2] += 1e-4 * np.sin(v[:, 0] * 2e3) * np.cos(v[:, 1] * 1.5e3) + rng.normal(scale=5e-6, size=len(v))
    o = np.column_stack([rng.uniform(-4.5e-3, 4.5e-3, (4000, 2)), np.full(4000, 2e-3)])
    d = np.column_stack([rng.normal(scale=0.3, size=(4000, 2)), -np.ones(4000)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:100] = [0.0, 0.0, -1.0]  # and vertical ones, some through vertices and edges
    o[:100, :2] = v[rng.integers(0, len(v), 100), :2]
    cut = SurfaceMesh.build(v, t)
    nocut = SurfaceMesh.build(v, t)
    nocut.tri_box = np.tile([-np.inf, -np.inf, np.inf, np.inf], (len(t), 1))
    a, b = cast_surface(cut, o, d), cast_surface(nocut, o, d)
    assert np.isfinite(a.t).sum() > 3000
    for f in ("t", "triangle", "bary", "normal", "point"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
