"""Hexapod kinematics (closed form vs Newton, workspace) and simulated tracking."""

import itertools
import math

import mujoco
import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.robots.hexapod import (
    HexapodGeometry, HexapodPose, HexapodTravel, WorkspaceError, check_workspace, fk, ik,
    platform_transform, pose_from_transform, rotation_uvw,
)
from palpsim.robots.hexapod_mjcf import hexapod_spec


def _random_poses(rng, n, frac=0.5):
    half = HexapodGeometry().travel.half_ranges()
    return [HexapodPose.from_array(rng.uniform(-frac, frac, 6) * half) for _ in range(n)]


def test_rotation_is_uvw_about_moving_axes():
    u, v, w = 0.1, -0.2, 0.3
    r = rotation_uvw(u, v, w)
    # moving axes: the third rotation is about the twice-rotated z axis
    np.testing.assert_allclose(r @ np.array([0, 0, 1.0]), rotation_uvw(u, v, 0) @ np.array([0, 0, 1.0]), atol=1e-15)
    assert np.allclose(r.T @ r, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0)


def test_pivot_point_is_fixed_under_rotation():
    g = HexapodGeometry(pivot=(0.01, 0.15, -0.08))
    p, r = platform_transform(HexapodPose(0, 0, 0, 0.2, -0.1, 0.3), g)
    piv = p + r @ np.array(g.pivot)
    np.testing.assert_allclose(piv, np.array([0, 0, g.home_height]) + g.pivot, atol=1e-15)
    p, r = platform_transform(HexapodPose(0.01, -0.02, 0.003, 0.2, -0.1, 0.3), g)
    np.testing.assert_allclose(p + r @ np.array(g.pivot),
                               np.array([0.01, -0.02, g.home_height + 0.003]) + g.pivot, atol=1e-15)


def test_home_legs_equal_and_inside_stroke():
    g = HexapodGeometry()
    lengths = ik(HexapodPose(), g)
    assert np.ptp(lengths) < 1e-15
    assert g.stroke_min < lengths[0] < g.stroke_max


@pytest.mark.parametrize("pivot", [(0.0, 0.0, 0.0), (0.0, 0.2, -0.05)])
def test_ik_fk_round_trip(pivot):
    g = HexapodGeometry(pivot=pivot)
    rng = np.random.default_rng(1)
    for pose in _random_poses(rng, 20):
        lengths = ik(pose, g, check=False)
        back = fk(lengths, g)
        p0, r0 = platform_transform(pose, g)
        p1, r1 = platform_transform(back, g)
        assert np.linalg.norm(p1 - p0) < 1e-9
        assert np.abs(r1 - r0).max() < 1e-9
        np.testing.assert_allclose(back.as_array(), pose.as_array(), atol=1e-9)


def test_pose_from_transform_inverts_platform_transform():
    g = HexapodGeometry(pivot=(0.02, -0.01, 0.1))
    for pose in _random_poses(np.random.default_rng(2), 10):
        np.testing.assert_allclose(pose_from_transform(*platform_transform(pose, g), g).as_array(),
                                   pose.as_array(), atol=1e-14)


def test_stroke_covers_single_axes_and_translation_corners():
    g = HexapodGeometry()
    half = g.travel.half_ranges()
    for i, s in itertools.product(range(6), (-1, 1)):
        q = np.zeros(6)
        q[i] = s * half[i]
        check_workspace(HexapodPose.from_array(q), g)
    for s in itertools.product((-1, 1), repeat=3):
        q = np.zeros(6)
        q[:3] = np.array(s) * half[:3]
        check_workspace(HexapodPose.from_array(q), g)


@pytest.mark.parametrize("axis,pose", [
    ("X", HexapodPose.from_mm_deg(x_mm=50.1)), ("Y", HexapodPose.from_mm_deg(y_mm=-51)),
    ("Z", HexapodPose.from_mm_deg(z_mm=25.5)), ("U", HexapodPose.from_mm_deg(u_deg=15.2)),
    ("V", HexapodPose.from_mm_deg(v_deg=-16)), ("W", HexapodPose.from_mm_deg(w_deg=31)),
])
def test_outside_travel_refused_naming_axis(axis, pose):
    with pytest.raises(WorkspaceError) as exc:
        ik(pose, HexapodGeometry())
    assert exc.value.field == f"pose.{axis}"


def test_leg_outside_stroke_refused_naming_leg():
    g = HexapodGeometry(travel=HexapodTravel(z_mm=200.0))
    with pytest.raises(WorkspaceError) as exc:
        ik(HexapodPose.from_mm_deg(z_mm=120.0), g)
    assert exc.value.field.startswith("leg[") and "stroke" in exc.value.allowed


def test_geometry_validation_names_field():
    with pytest.raises(ConfigError) as exc:
        HexapodGeometry(stroke_min=0.3, stroke_max=0.2)
    assert exc.value.field == "hexapod.stroke_max"
    with pytest.raises(ConfigError) as exc:
        HexapodGeometry(home_height=0.5)
    assert exc.value.field == "hexapod.home_height"


def test_simulated_platform_tracks_commanded_poses():
    g = HexapodGeometry(pivot=(0.0, 0.1, -0.05))
    m = hexapod_spec(g).compile()
    d = mujoco.MjData(m)
    pid = m.body("platform").id
    l0 = g.home_leg_length
    rng = np.random.default_rng(3)
    worst_p = worst_r = 0.0
    for pose in _random_poses(rng, 4, frac=0.4):
        c0, c1 = d.ctrl.copy(), ik(pose, g) - l0
        for k in range(1, 301):  # quasi-static: 0.3 s ramp then 0.1 s hold
            d.ctrl[:] = c0 + (c1 - c0) * min(1.0, k / 200)
            mujoco.mj_step(m, d)
        for _ in range(100):
            mujoco.mj_step(m, d)
        p, r = platform_transform(pose, g)
        worst_p = max(worst_p, float(np.linalg.norm(d.xpos[pid] - p)))
        rm = d.xmat[pid].reshape(3, 3)
        worst_r = max(worst_r, float(np.linalg.norm(mujoco_log3(r.T @ rm))))
    assert sum(w.number for w in d.warning) == 0
    assert worst_p < 10e-6
    assert math.degrees(worst_r) < 0.01


def mujoco_log3(r):
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, r.reshape(9))
    return 2 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0])) * (q[1:] / max(np.linalg.norm(q[1:]), 1e-300))
