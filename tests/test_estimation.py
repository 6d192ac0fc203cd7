"""Pipeline steps of Otte 2016 (seed 000) against ground truth on synthetic OCT volumes.

The volumes are built here (palpsim.sensors.oct was not available when these were written):
exponential speckle (fully developed, contrast 1) under a known surface with exponential
attenuation, a noise floor in air, and an opaque bright rod (the instrument) above the surface
that shadows the A-scans below it. Truth: the rod's tip and axis, the surface depth map.
"""

import math

import cv2
import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.estimation import (
    elevation,
    extract_roi,
    features,
    fill_invalid,
    make_template,
    mip,
    n_features,
    otsu_threshold,
    process_sequence,
    process_sequences,
    roi_in_front,
    segment_surface,
    segment_tip,
    smooth_mip,
    smooth_surface,
    surface_normals,
    track_tip,
)

DX, DZ = 64e-6, 5.19e-6  # Otte 2016: lateral and axial voxel size [m]
NX, NY, NZ = 128, 128, 160  # lateral as in the paper; fewer axial samples keep tests fast


def rod_mask(tip, angle, radius=7.0, shape=(NX, NY)):
    """Pixels of a flat-ended rod of half-width ``radius`` ending at ``tip``, shaft out of the field."""
    u = np.array([math.cos(angle), math.sin(angle)])
    v = np.array([-u[1], u[0]])
    g = np.stack(np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"), -1) - np.asarray(tip)
    along, across = g @ u, g @ v
    return (along <= 0) & (along >= -400) & (np.abs(across) <= radius)


def make_volume(rng, depth, tip=None, angle=0.0, rod_depth=25, mu_px=0.045, floor=1e-3):
    """Synthetic SD-OCT volume [dB] (NX, NY, NZ), surface depth ``depth`` [axial px], 30 dB SNR at the surface."""
    k = np.arange(NZ)[None, None, :]
    d = depth[:, :, None]
    tissue = k >= d
    mean = np.where(tissue, np.exp(-mu_px * (k - d)), floor)
    vol = mean * rng.exponential(size=(NX, NY, NZ))
    if tip is not None:
        m = rod_mask(tip, angle)
        col = np.full(NZ, floor)
        vol[m] = col * rng.exponential(size=(int(m.sum()), NZ))  # shadow below the opaque rod
        vol[m, rod_depth : rod_depth + 3] = 60.0 * (1 + 0.1 * rng.normal(size=(int(m.sum()), 3)))
    return (10.0 * np.log10(vol)).astype(np.float32)  # dB, as OCT devices and the emulator deliver


def tilted_surface(base=60.0, slope=0.08):
    x = np.arange(NX)[:, None]
    y = np.arange(NY)[None, :]
    return base + slope * x + 0.5 * slope * y + 0 * x * y


def dimple(centre, depth_px, width_px=14.0):
    x = np.arange(NX)[:, None] - centre[0]
    y = np.arange(NY)[None, :] - centre[1]
    return depth_px * np.exp(-(x**2 + y**2) / (2 * width_px**2))


def gaussian_kernel(size, sigma):
    k = np.arange(size) - size // 2
    g = np.exp(-(k**2) / (2 * sigma**2))
    g /= g.sum()
    return np.outer(g, g)


# --------------------------------------------------------------------------- projections


def test_mip_is_axial_maximum():
    vol = np.zeros((4, 5, 6))
    vol[1, 2, 4] = 7.0
    vol[3, 0, 0] = 2.0
    m = mip(vol)
    assert m.shape == (4, 5) and m[1, 2] == 7.0 and m[3, 0] == 2.0 and m.sum() == 9.0
    with pytest.raises(ConfigError, match="volume"):
        mip(np.zeros((3, 3)))


@pytest.mark.parametrize("fn, size, sigma", [(smooth_mip, 5, 0.5), (smooth_surface, 11, 1.0)])
def test_smoothing_kernels_are_the_papers_gaussians(fn, size, sigma):
    img = np.zeros((31, 31))
    img[15, 15] = 1.0
    out = fn(img)
    c = size // 2
    np.testing.assert_allclose(out[15 - c : 16 + c, 15 - c : 16 + c], gaussian_kernel(size, sigma), atol=1e-9)
    assert out.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(fn(np.full((20, 20), 3.5)), 3.5)


def test_otsu_matches_opencv_partition():
    rng = np.random.default_rng(0)
    img = np.concatenate([rng.normal(60, 12, 3000), rng.normal(170, 20, 1000)]).clip(0, 255).astype(np.uint8)
    t_cv, _ = cv2.threshold(img.reshape(40, 100), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t = otsu_threshold(img.astype(float))
    np.testing.assert_array_equal(img > t, img > t_cv)
    # vectorised along an axis: each row gets its own threshold
    rows = np.array([[0, 0, 1, 1, 1], [10, 10, 10, 30, 30]], float)
    np.testing.assert_allclose(otsu_threshold(rows), [0.5, 20.0])


# --------------------------------------------------------------------------- instrument


@pytest.mark.parametrize("tip, angle_deg", [((64, 70), 0.0), ((60, 50), 35.0), ((70, 64), 135.0), ((55, 75), -100.0)])
def test_segment_tip_against_truth(tip, angle_deg):
    rng = np.random.default_rng(1)
    angle = math.radians(angle_deg)
    vol = make_volume(rng, tilted_surface(), tip=tip, angle=angle)
    det = segment_tip(smooth_mip(mip(vol)))
    assert np.linalg.norm(det.position_px - np.asarray(tip)) < 2.0  # issue 6: within 2 px
    err = math.remainder(det.orientation_rad - angle, 2 * math.pi)
    assert abs(err) < math.radians(2.0)  # axis points from shaft to tip
    truth = rod_mask(tip, angle)
    assert (det.mask ^ truth).sum() < 0.05 * truth.sum()


def test_track_tip_against_truth():
    rng = np.random.default_rng(2)
    angle = math.radians(20)
    tip0, tip1 = np.array([60.0, 58.0]), np.array([66.0, 53.0])
    m0 = smooth_mip(mip(make_volume(rng, tilted_surface(), tip=tip0, angle=angle)))
    m1 = smooth_mip(mip(make_volume(rng, tilted_surface() + dimple(tip1, 12), tip=tip1, angle=angle)))
    det = segment_tip(m0)
    for mask in (None, det.mask):
        tracked = track_tip(make_template(m0, det.position_px, mask=mask), m1)
        assert np.linalg.norm(tracked - det.position_px - (tip1 - tip0)) < 1.0
        assert np.linalg.norm(tracked - tip1) < 2.0


# --------------------------------------------------------------------------- ROI + surface


def test_roi_geometry_and_borders():
    roi = roi_in_front((10.0, 64.0), 0.0, (NX, NY), 60)
    np.testing.assert_array_equal(roi.ix[:, 0], np.arange(10, 70))  # row 0 through the tip, forward +x
    np.testing.assert_array_equal(roi.iy[0], np.arange(35, 95))  # centred across: 64 ± 29.5, half up
    assert np.all(roi.shift_px == 0)
    up = roi_in_front((64.0, 10.0), math.pi / 2, (NX, NY), 60)
    np.testing.assert_array_equal(up.iy[:, 30], np.arange(10, 70))  # forward is +y
    np.testing.assert_array_equal(up.ix[0], np.arange(94, 34, -1))  # v = u turned +90° → −x
    edge = roi_in_front((100.0, 64.0), 0.0, (NX, NY), 60)
    assert edge.ix.max() == NX - 1 and edge.shift_px[0] == pytest.approx(-32.0)
    with pytest.raises(ConfigError, match="tip_px"):
        roi_in_front((100.0, 64.0), 0.0, (NX, NY), 60, border="raise")
    with pytest.raises(ConfigError, match="size"):
        roi_in_front((64.0, 64.0), math.pi / 4, (NX, NY), 100)


def test_segment_surface_against_truth():
    rng = np.random.default_rng(3)
    truth = tilted_surface() + dimple((80, 60), 20.0)
    vol = make_volume(rng, truth)
    roi = roi_in_front((60.0, 60.0), math.radians(10), (NX, NY), 60)
    h = segment_surface(extract_roi(vol, roi))
    t = truth[roi.ix, roi.iy]
    assert np.all(np.isfinite(h))
    assert np.sqrt(np.mean((h - t) ** 2)) < 2.0  # issue 6: within 2 axial px RMS
    assert np.sqrt(np.mean((smooth_surface(h) - t) ** 2)) < 1.0


def test_segment_surface_excludes_instrument_ascans():
    rng = np.random.default_rng(4)
    truth = tilted_surface()
    tip = (64.0, 64.0)
    vol = make_volume(rng, truth, tip=tip, angle=math.pi)  # rod enters from +x, points to −x
    roi = roi_in_front((70.0, 64.0), math.pi, (NX, NY), 60)  # ROI overlaps the rod's end
    inst = rod_mask(tip, math.pi)[roi.ix, roi.iy]
    assert inst.any()
    raw = segment_surface(extract_roi(vol, roi))
    assert np.all(np.abs(raw[inst] - 25) < 3)  # without the mask: the rod's reflection at 25 px
    h = segment_surface(extract_roi(vol, roi), exclude=inst)
    assert np.all(np.isnan(h[inst])) and np.all(np.isfinite(h[~inst]))
    filled = fill_invalid(h)
    assert np.sqrt(np.mean((filled - truth[roi.ix, roi.iy]) ** 2)) < 2.0


def test_surface_normals_of_a_plane_and_a_paraboloid():
    a, b = 0.7, -0.3  # axial px per lateral px
    u, v = np.meshgrid(np.arange(20.0), np.arange(30.0), indexing="ij")
    n = surface_normals(a * u + b * v, DX, DZ)
    # S = −dz (a u + b v) → ∂S/∂u = −a dz/dx, n ∝ (a dz/dx, b dz/dx, 1)
    ref = np.array([a * DZ / DX, b * DZ / DX, 1.0])
    np.testing.assert_allclose(n, np.broadcast_to(ref / np.linalg.norm(ref), n.shape), atol=1e-14)
    c = 0.01
    n2 = surface_normals(c * (u - 10) ** 2, DX, DZ)  # central differences are exact for quadratics
    dS_du = -2 * c * (u - 10) * DZ / DX  # S = −dz c (u − 10)², per metre of u
    ref2 = np.stack([-dS_du, np.zeros_like(u), np.ones_like(u)], -1)
    ref2 /= np.linalg.norm(ref2, axis=-1, keepdims=True)
    np.testing.assert_allclose(n2[1:-1, 1:-1], ref2[1:-1, 1:-1], atol=1e-12)
    np.testing.assert_allclose(elevation(np.array([2.0]), DZ), [-2 * DZ])


def test_features_layout_and_block_means():
    u = np.arange(60.0)[:, None] * np.ones((1, 60))
    S0 = np.zeros((60, 60))
    Si = -1e-6 * u  # ΔS linear in u: block means at the block centres
    n0 = np.zeros((60, 60, 3))
    n0[..., 2] = 1
    ni = n0.copy()
    ni[..., 0] = 0.01
    ni[..., 1] = -0.02
    A = features(S0, Si, n0, ni, "A")
    np.testing.assert_allclose(A.reshape(6, 6), -1e-6 * (np.arange(6)[:, None] * 10 + 4.5) * np.ones((1, 6)))
    B = features(S0, Si, n0, ni, "B")
    np.testing.assert_allclose(B, np.r_[np.full(36, 0.01), np.full(36, -0.02)])
    C = features(S0, Si, n0, ni, "C")
    np.testing.assert_allclose(C, np.r_[A, B])
    assert [n_features(s) for s in "ABC"] == [36, 72, 108]
    with pytest.raises(ConfigError, match="feature_set"):
        features(S0, Si, n0, ni, "D")
    with pytest.raises(ConfigError, match="grid"):
        features(S0, Si, n0, ni, "A", grid=7)


def test_process_sequence_against_truth():
    rng = np.random.default_rng(5)
    angle = math.radians(15)
    u = np.array([math.cos(angle), math.sin(angle)])
    tip0 = np.array([40.0, 50.0])
    base = tilted_surface()
    tips, truths, vols = [], [], []
    for i, depth in enumerate([0.0, 10.0, 20.0]):  # P0 on the surface, then two indentations
        tip = tip0 + 2.0 * i * u
        truth = base + dimple(tip + 8 * u, depth)
        tips.append(tip)
        truths.append(truth)
        vols.append(make_volume(rng, truth, tip=tip, angle=angle))
    out = process_sequence(vols, (DX, DX, DZ), feature_set="C")
    assert out.X.shape == (2, 108)
    assert np.linalg.norm(out.tip_px - np.array(tips), axis=1).max() < 2.0
    assert abs(out.tip0.orientation_rad - angle) < math.radians(2)
    for i in (1, 2):
        roi = roi_in_front(out.tip_px[i], out.tip0.orientation_rad, (NX, NY))
        for est, truth in ((out.depth0_px[i - 1], truths[0]), (out.depth_px[i - 1], truths[i])):
            assert np.sqrt(np.mean((est - truth[roi.ix, roi.iy]) ** 2)) < 2.0
        dS_true = -(truths[i] - truths[0])[roi.ix, roi.iy] * DZ
        dS_true = dS_true.reshape(6, 10, 6, 10).mean(axis=(1, 3)).ravel()
        assert np.max(np.abs(out.X[i - 1, :36] - dS_true)) < 2 * DZ
    assert out.X[1, :36].min() < out.X[0, :36].min() < -5 * DZ  # deeper pose, deeper dimple
    # all three sets from one segmentation equal three separate calls exactly
    many = process_sequences(vols, (DX, DX, DZ), ("A", "B", "C"))
    for fs in ("A", "B", "C"):
        one = out if fs == "C" else process_sequence(vols, (DX, DX, DZ), feature_set=fs)
        assert np.array_equal(many[fs].X, one.X) and many[fs].feature_set == fs
        assert np.array_equal(many[fs].depth_px, one.depth_px)
    assert many["A"].X.shape == (2, 36) and many["B"].X.shape == (2, 72)


@pytest.mark.parametrize("k", [1, 3, 5, 7, 4])
def test_axial_median_equals_ndimage(k):
    """The compiled axial running median of the segmentation is scipy's median filter
    along the A-scan (edges repeated), bit for bit, ties included."""
    from scipy import ndimage

    from palpsim.estimation.pipeline import _axial_median

    rng = np.random.default_rng(k)
    for shape in [(9, 7, 64), (5, 3), (4, 2)]:
        v = rng.normal(size=shape)
        v[..., ::3] = 0.25  # ties
        ref = ndimage.median_filter(v, size=(1,) * (v.ndim - 1) + (k,), mode="nearest")
        assert np.array_equal(_axial_median(v, k), ref)


def test_process_sequence_rejects_bad_input():
    with pytest.raises(ConfigError, match="volumes"):
        process_sequence([np.zeros((8, 8, 8))], (DX, DX, DZ))
    with pytest.raises(ConfigError, match="voxel_size"):
        process_sequence([np.zeros((8, 8, 8))] * 2, (DX, 2 * DX, DZ))


# --------------------------------------------------------------------------- with the OCT emulator


def _emulated(tip_m, angle, dimple_depth_m=0.0, seed=0):
    """palpsim.sensors.oct volume: a plane phantom 1 mm below the top plane (optionally with
    a Gaussian dimple 0.5 mm ahead of the tip) and a Ø 0.7 mm capsule tool touching it,
    rising 20° away from the tip. Returns (volume [y, x, depth] dB, truth, tip apex (j, i) px)."""
    mujoco = pytest.importorskip("mujoco")
    oct_ = pytest.importorskip("palpsim.sensors.oct")
    r, z_s = 0.35e-3, -1.0e-3
    u = np.array([math.cos(angle), math.sin(angle), 0.0])
    d = -u * math.cos(math.radians(20)) + np.array([0.0, 0.0, math.sin(math.radians(20))])
    a = np.array([tip_m[0], tip_m[1], z_s + r])
    b = a + 12e-3 * d
    xml = (f'<mujoco><worldbody><geom type="capsule" size="{r}" '
           f'fromto="{a[0]} {a[1]} {a[2]} {b[0]} {b[1]} {b[2]}"/></worldbody></mujoco>')
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    v, tri = oct_.plane_mesh(6e-3, 120, height=z_s)
    c = np.asarray(tip_m) + 0.5e-3 * u[:2]
    v[:, 2] -= dimple_depth_m * np.exp(-((v[:, 0] - c[0]) ** 2 + (v[:, 1] - c[1]) ** 2) / (2 * 0.6e-3**2))
    vol = oct_.OCTScanner(oct_.OCTConfig(), rng=seed).scan(oct_.TissueInput(v, tri), model, data)
    pitch = vol.metadata["voxel_size_m"][0]
    apex = np.asarray(tip_m) + r * u[:2]  # capsule footprint's extreme point along u (x, y) [m]
    return vol.data, vol.truth, np.array([apex[1], apex[0]]) / pitch + 63.5, vol.metadata


def test_pipeline_against_oct_emulator_truth():
    angle = math.radians(30)
    # P0: undeformed surface (the paper segments the tool there); P1: the same tool over a dimple
    data0, truth0, apex, meta = _emulated((0.5e-3, 0.2e-3), angle)
    data, truth, _, _ = _emulated((0.5e-3, 0.2e-3), angle, dimple_depth_m=0.1e-3, seed=1)
    assert meta["axes"] == ["y", "x", "depth"]
    det = segment_tip(smooth_mip(mip(data0)))
    assert np.linalg.norm(det.position_px - apex) < 2.0  # issue 6: tip within 2 px
    # array axes are (y, x): the angle from axis 0 towards axis 1 is 90° − angle
    assert abs(math.remainder(det.orientation_rad - (math.pi / 2 - angle), 2 * math.pi)) < math.radians(2)
    roi = roi_in_front(det.position_px, det.orientation_rad, data.shape[:2])
    inst = det.mask[roi.ix, roi.iy]
    h = segment_surface(extract_roi(data, roi), exclude=inst)
    t = truth.surface_depth_px[roi.ix, roi.iy]
    ok = ~inst & ~truth.instrument_mask[roi.ix, roi.iy]
    assert t[ok].max() - t[ok].min() > 10  # the dimple is in the ROI
    assert np.sqrt(np.mean((h[ok] - t[ok]) ** 2)) < 2.0  # issue 6: within 2 axial px RMS
    h0 = segment_surface(extract_roi(data0, roi), exclude=inst)
    assert np.sqrt(np.mean((h0[ok] - truth0.surface_depth_px[roi.ix, roi.iy][ok]) ** 2)) < 2.0
    hs = smooth_surface(fill_invalid(h))
    assert np.sqrt(np.mean((hs[ok] - t[ok]) ** 2)) < 2.0
    # NCC tracking, instrument-weighted template, while the dimple changes the tissue's MIP
    tracked = track_tip(make_template(smooth_mip(mip(data0)), det.position_px, mask=det.mask), smooth_mip(mip(data)))
    assert np.linalg.norm(tracked - det.position_px) < 2.0  # the tool did not move


def test_named_axes_from_the_oct_volume_to_the_features():
    """An OCTVolume names its axes (y, x, depth) with the voxel sizes in that order; the
    pipeline takes both, reports the tip along the same names, and the features do not
    depend on the naming (the lateral pitch is isotropic)."""
    oct_ = pytest.importorskip("palpsim.sensors.oct")
    angle = math.radians(30)
    data0, _, _, meta = _emulated((0.5e-3, 0.2e-3), angle)
    data1, _, _, _ = _emulated((0.5e-3, 0.2e-3), angle, dimple_depth_m=0.1e-3, seed=1)
    vol = oct_.OCTVolume(data0, meta, None)
    assert vol.axes == oct_.VOLUME_AXES == ("y", "x", "depth")
    assert vol.voxel_size_of("x") == vol.voxel_size[1] and vol.voxel_size_of("depth") == pytest.approx(5.19e-6)
    with pytest.raises(ConfigError, match="axis"):
        vol.voxel_size_of("z")
    named = process_sequence([data0, data1], vol.voxel_size, "A", axes=vol.axes)
    plain = process_sequence([data0, data1], vol.voxel_size, "A")
    assert named.lateral_axes == ("y", "x") and plain.lateral_axes == ("ix", "iy")
    np.testing.assert_array_equal(named.X, plain.X)
    assert named.X.min() < -5 * vol.voxel_size_of("depth")  # the dimple ahead of the tip
    with pytest.raises(ConfigError, match="axes"):
        process_sequence([data0, data1], vol.voxel_size, "A", axes=("depth", "x", "y"))
