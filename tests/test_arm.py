"""M-6iB arm: MuJoCo vs Pinocchio FK, Jacobian, IK, Cartesian paths, repeatability."""

import math

import mujoco
import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.robots.arm import ArmKinematics, IKError, RepeatabilityError, rotation_error
from palpsim.scenes.robotic_palpation import PROBE_DOWN, TCP_IN_TOOL0, arm_kinematics


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


@pytest.fixture(scope="module")
def probe_kin():
    return arm_kinematics()


def test_joint_table_matches_specs(kin):
    # docs/hardware.md, Fanuc M-6iB table
    np.testing.assert_allclose(kin.lower, [-2.9670, -1.5707, -2.9670, -3.3161, -2.4434, -6.2831])
    np.testing.assert_allclose(kin.upper, [2.9670, 2.7925, 2.9670, 3.3161, 2.4434, 6.2831])
    np.testing.assert_allclose(kin.velocity_limit, [2.6179, 2.7925, 2.9670, 6.9813, 6.9813, 9.0757])
    # zero configuration: flange at x = 0.15 + 0.615 + 0.1, z = 0.45 + 0.6 + 0.1
    p, r = kin.frame_pose(np.zeros(6), "tool0")
    np.testing.assert_allclose(p, [0.865, 0.0, 1.15], atol=1e-12)
    np.testing.assert_allclose(r, [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-12)  # rpy (pi, -pi/2, 0)


def test_fk_mujoco_vs_pinocchio(kin):
    m = mujoco.MjModel.from_xml_path(str(kin.path))
    d = mujoco.MjData(m)
    sid = m.site("tool0").id
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(kin.lower, kin.upper)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        p, r = kin.fk(q)
        worst = max(worst, np.linalg.norm(d.site_xpos[sid] - p), np.abs(d.site_xmat[sid].reshape(3, 3) - r).max())
    assert worst < 1e-9


def test_fk_in_scene_matches_pinocchio(probe_kin):
    from palpsim.scene import build_scene

    s = build_scene("robotic_palpation")
    d = mujoco.MjData(s.model)
    rng = np.random.default_rng(5)
    sid = s.model.site(s.probe_site).id
    for _ in range(20):
        q = rng.uniform(probe_kin.lower, probe_kin.upper)
        d.qpos[:] = q
        mujoco.mj_kinematics(s.model, d)
        assert np.linalg.norm(d.site_xpos[sid] - probe_kin.fk(q)[0]) < 1e-9


def test_jacobian_matches_finite_differences(probe_kin):
    rng = np.random.default_rng(1)
    q = rng.uniform(0.5 * probe_kin.lower, 0.5 * probe_kin.upper)
    j = probe_kin.jacobian(q)
    h = 1e-6
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = h
        (p1, r1), (p0, r0) = probe_kin.fk(q + dq), probe_kin.fk(q - dq)
        np.testing.assert_allclose((p1 - p0) / (2 * h), j[:3, k], atol=1e-8)
        w = r1 @ r0.T
        omega = np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) / 2 / (2 * h)
        np.testing.assert_allclose(omega, j[3:, k], atol=1e-7)


def test_ik_reaches_100_poses_near_phantom(probe_kin):
    from palpsim.scenes.robotic_palpation import PHANTOM_XY, TABLE_HEIGHT

    rng = np.random.default_rng(100)
    q0 = probe_kin.ik(np.array([PHANTOM_XY[0], PHANTOM_XY[1], TABLE_HEIGHT + 0.07]), PROBE_DOWN,
                      np.array([0, 0.3, -0.5, 0, -1.3, 0])).q
    ok = 0
    for _ in range(100):
        p = np.array([PHANTOM_XY[0], PHANTOM_XY[1], TABLE_HEIGHT + 0.06]) + rng.uniform([-0.05, -0.03, -0.01], [0.05, 0.03, 0.03])
        axis = rng.normal(size=3)
        tilt = math.radians(rng.uniform(0, 15))
        rot = PROBE_DOWN @ _rotvec(axis / np.linalg.norm(axis) * tilt)
        res = probe_kin.ik(p, rot, q0)
        pp, rr = probe_kin.fk(res.q)
        assert probe_kin.within_limits(res.q)
        if np.linalg.norm(pp - p) < 10e-6 and math.degrees(rotation_error(rr, rot)) < 0.01:
            ok += 1
    assert ok == 100


def _rotvec(v):
    r = np.zeros(9)
    q = np.zeros(4)
    angle = np.linalg.norm(v)
    mujoco.mju_axisAngle2Quat(q, v / angle if angle > 0 else np.array([1.0, 0, 0]), angle)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


def test_unreachable_pose_refused_with_reason(probe_kin):
    with pytest.raises(IKError) as exc:
        probe_kin.ik(np.array([2.0, 0.0, 0.4]), PROBE_DOWN)
    assert "out of reach" in exc.value.allowed
    with pytest.raises(ConfigError):
        probe_kin.ik(np.array([0.7, 0.0, 0.4]), 2 * PROBE_DOWN)


def test_joint_limit_refused_names_joint():
    kin = ArmKinematics(tcp_position=TCP_IN_TOOL0)
    # directly behind the base (azimuth 180 deg, beyond joint_1's +-170 deg): only a
    # backward lean of joint_2 past -90 deg would reach it, so IK must stop at a limit.
    with pytest.raises(IKError) as exc:
        kin.ik(np.array([-1.0, 0.0, 0.0]), PROBE_DOWN, np.zeros(6), max_iter=150)
    assert exc.value.field == "ik.q" and "beyond" in exc.value.allowed


def test_cartesian_path_straight_and_within_limits(probe_kin):
    q0 = probe_kin.ik(np.array([0.70, 0.0, 0.37]), PROBE_DOWN, np.array([0, 0.3, -0.5, 0, -1.3, 0])).q
    p0, r0 = probe_kin.fk(q0)
    target = p0 + np.array([0.0, 0.0, -0.00025])  # one 0.25 mm palpation increment
    path = probe_kin.cartesian_path(q0, target, speed=0.005, dt=0.001)
    for q, p in zip(path.q[::5], path.positions[::5]):
        pp, rr = probe_kin.fk(q)
        assert np.linalg.norm(pp - p) < 1e-6 and rotation_error(rr, r0) < 1e-6
        off = (pp - p0) - np.dot(pp - p0, [0, 0, -1.0]) * np.array([0, 0, -1.0])
        assert np.linalg.norm(off) < 1e-6  # on the straight line
    assert np.linalg.norm(probe_kin.fk(path.q[-1])[0] - target) < 1e-6
    vel = np.abs(np.diff(path.q, axis=0)) / 0.001
    assert np.all(vel <= probe_kin.velocity_limit)
    # a fast long move is slowed down to respect the velocity limits
    fast = probe_kin.cartesian_path(q0, p0 + np.array([0.0, 0.3, 0.0]), speed=5.0, dt=0.001)
    assert np.all(np.abs(np.diff(fast.q, axis=0)) / 0.001 <= probe_kin.velocity_limit)
    assert fast.times[-1] > 0.3 / 5.0


def test_repeatability_seeded_and_bounded():
    a = RepeatabilityError(np.random.default_rng(1))
    b = RepeatabilityError(np.random.default_rng(1))
    s = np.array([a.sample() for _ in range(2000)])
    np.testing.assert_array_equal(s[:5], [b.sample() for _ in range(5)])
    r = np.linalg.norm(s, axis=1)
    assert r.max() <= 0.08e-3
    assert abs(r.mean() - 0.75 * 0.08e-3) < 0.03 * 0.08e-3  # uniform ball: E|e| = 3/4 R
    assert np.abs(s.mean(axis=0)).max() < 0.1 * 0.08e-3
    with pytest.raises(ConfigError):
        RepeatabilityError(np.random.default_rng(0), bound=-1.0)


def test_compiled_ik_equals_the_pinocchio_loop(probe_kin):
    """The compiled DLS loop (the servo's path every 1 ms) gives the Pinocchio loop's joint
    angles and iteration counts: on a 22.3 Hz servo path and on 300 far targets; where the
    reference fails, the compiled path fails with the same error (it falls back to it)."""
    ref = arm_kinematics()
    ref.ik_engine = "pinocchio"
    assert probe_kin.ik_engine == "numba"
    p0, _ = ref.fk(np.array([0.0, 0.3, -0.3, 0.0, -1.2, 0.0]))
    q = ref.ik(p0, PROBE_DOWN).q
    moved = 0.0
    for k in range(300):
        p = p0 + np.array([1e-3 * np.sin(2 * np.pi * 22.3 * k * 1e-3), 0.0, -1e-6 * k])
        a, b = ref.ik(p, PROBE_DOWN, q, max_iter=50), probe_kin.ik(p, PROBE_DOWN, q, max_iter=50)
        np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-12)
        assert a.iterations == b.iterations
        moved = max(moved, float(np.abs(a.q - q).max()))
        q = a.q
    assert moved > 1e-4  # the path moved the joints: the comparison has teeth
    rng = np.random.default_rng(3)
    solved = failed = 0
    for _ in range(300):
        qa = rng.uniform(ref.lower * 0.7, ref.upper * 0.7)
        pt, rt = ref.fk(qa + rng.normal(0.0, 0.3, 6))
        try:
            a = ref.ik(pt, rt, qa)
        except IKError as exc:
            with pytest.raises(IKError) as exc2:
                probe_kin.ik(pt, rt, qa)
            assert (exc2.value.field, exc2.value.allowed) == (exc.field, exc.allowed)
            failed += 1
            continue
        b = probe_kin.ik(pt, rt, qa)
        np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-10)
        solved += 1
    assert solved > 200 and failed > 0
