"""Both rig scenes: compile, 0 MuJoCo warnings, pinned sizes, Scene contract, determinism."""

import json

import mujoco
import numpy as np
import pytest

from palpsim.cli import main
from palpsim.robots.hexapod import HexapodPose
from palpsim.scene import build_scene
from palpsim.scene_cli import check_scene, exercise_ctrl, warning_count
from palpsim.scenes.oct_indentation import HexapodRig
from palpsim.tissue.types import CapsuleProbe, SphereProbe

SCENES = ["oct_indentation", "robotic_palpation"]
# pinned model sizes (nbody, njnt, nu, nsensor): a change here is a model change -> CHANGELOG
SIZES = {"oct_indentation": (31, 37, 6, 8), "robotic_palpation": (15, 6, 6, 4)}


@pytest.fixture(scope="module")
def scenes():
    return {n: build_scene(n) for n in SCENES}


@pytest.mark.parametrize("name", SCENES)
def test_scene_check_zero_warnings_and_sizes(name):
    r = check_scene(name)
    assert r["warnings"] == 0
    assert (r["nbody"], r["njnt"], r["nu"], r["nsensor"]) == SIZES[name]


def test_cli_check_json(capsys):
    assert main(["scene", "check", "robotic_palpation", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (s,) = out["scenes"]
    assert set(s) == {"name", "nbody", "njnt", "nu", "nsensor", "warnings", "wall_s"} and s["warnings"] == 0


def test_cli_list_and_view_without_display(capsys, monkeypatch):
    assert main(["scene", "list"]) == 0
    assert {"oct_indentation", "robotic_palpation"} <= set(capsys.readouterr().out.split())
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["scene", "view", "oct_indentation"]) == 1
    assert "no display" in capsys.readouterr().err


@pytest.mark.parametrize("name", SCENES)
def test_scene_contract(scenes, name):
    s = scenes[name]
    m = s.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    pb = m.body(s.phantom_body)
    assert m.body_jntnum[pb.id] == 0 and m.body_weldid[pb.id] == 0  # rigid, no joint
    geoms = [i for i in range(m.ngeom) if m.geom_bodyid[i] == pb.id]
    assert all(m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0 and m.geom_group[i] == 1 for i in geoms)
    # the phantom's undeformed top surface is at its frame origin
    g = m.geom("phantom_undeformed")
    assert np.isclose(g.pos[2] + g.size[2 if g.type == mujoco.mjtGeom.mjGEOM_BOX else 1], 0.0)
    # probe geom matches Scene.probe and sits at probe_site; it collides with nothing
    site = m.site(s.probe_site)
    assert m.site_bodyid[site.id] == m.body(s.probe_body).id
    pg = [i for i in range(m.ngeom) if m.geom_bodyid[i] == m.body(s.probe_body).id
          and int(m.geom_type[i]) in (int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE))]
    assert len(pg) == 1
    i = pg[0]
    assert m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0
    np.testing.assert_allclose(d.geom_xpos[i], d.site_xpos[site.id], atol=1e-12)
    if isinstance(s.probe, SphereProbe):
        assert m.geom_size[i][0] == s.probe.radius
    else:
        assert isinstance(s.probe, CapsuleProbe)
        assert (m.geom_size[i][0], m.geom_size[i][1]) == (s.probe.radius, s.probe.half_length)
        np.testing.assert_allclose(d.geom_xmat[i], d.site_xmat[site.id], atol=1e-12)  # +z along the rod
    for ft in s.ft_sensors.values():
        assert m.sensor(ft.force_sensor).type == mujoco.mjtSensor.mjSENS_FORCE
        assert m.sensor(ft.torque_sensor).type == mujoco.mjtSensor.mjSENS_TORQUE


def test_phantom_sensor_reads_applied_force(scenes):
    """Force balance: a wrench applied to the phantom body appears in the ATI under it."""
    for name, key in (("oct_indentation", "nano43"), ("robotic_palpation", "mini40")):
        s = scenes[name]
        m = s.model
        d = mujoco.MjData(m)
        ft = s.ft_sensors[key]
        sensor_body = m.site_bodyid[m.site(ft.site).id]
        weight = m.body_subtreemass[sensor_body] * 9.81
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.sensor(ft.force_sensor).data, [0, 0, weight], rtol=1e-9, atol=1e-9)
        f = np.array([0.003, -0.002, -0.02])  # 20 mN push down, some shear
        d.xfrc_applied[m.body(s.phantom_body).id, :3] = f
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.sensor(ft.force_sensor).data, np.array([0, 0, weight]) - f, atol=1e-9)


def test_oct_scene_layout(scenes):
    s = scenes["oct_indentation"]
    m = s.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    tip = d.site_xpos[m.site("instrument/tip").id]
    np.testing.assert_allclose(tip, d.xpos[m.body("phantom").id], atol=1e-12)  # tip on the surface centre
    np.testing.assert_allclose(d.site_xpos[m.site("trocar").id], d.site_xpos[m.site(s.extras["pivot_site"]).id], atol=1e-12)
    assert d.site_xmat[m.site("oct_frame").id].reshape(3, 3)[:, 2] @ [0, 0, 1] == pytest.approx(-1.0)


def test_oct_scene_tracks_pose_with_instrument(scenes):
    s = scenes["oct_indentation"]
    d = mujoco.MjData(s.model)
    rig = HexapodRig(s)
    pose = HexapodPose.from_mm_deg(2.0, -1.5, 1.0, 0.5, -0.8, 1.0)
    rig.move(d, pose, duration=0.3, settle=0.1)
    meas = rig.measured_pose(d)
    assert np.abs(meas.as_array()[:3] - pose.as_array()[:3]).max() < 10e-6
    assert np.degrees(np.abs(meas.as_array()[3:] - pose.as_array()[3:])).max() < 0.01
    assert warning_count(d) == 0


@pytest.mark.parametrize("name", SCENES)
def test_scene_is_deterministic(scenes, name):
    s = scenes[name]
    out = []
    for _ in range(2):
        d = mujoco.MjData(s.model)
        if "home_key" in s.extras:
            mujoco.mj_resetDataKeyframe(s.model, d, s.model.key(s.extras["home_key"]).id)
        for _ in range(200):
            d.ctrl[:] = exercise_ctrl(s, d.time)
            mujoco.mj_step(s.model, d)
        out.append(d.qpos.copy())
    np.testing.assert_array_equal(out[0], out[1])


def test_arm_holds_home_in_scene(scenes):
    s = scenes["robotic_palpation"]
    m = s.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    for _ in range(300):
        mujoco.mj_step(m, d)
    top = np.array(s.extras["phantom_top"])
    tcp = d.site_xpos[m.site(s.probe_site).id]
    np.testing.assert_allclose(tcp, top + [0, 0, 0.014], atol=1e-6)  # 10 mm hover + 4 mm radius
    assert warning_count(d) == 0
