"""Both rig scenes: compile, 0 MuJoCo warnings, pinned sizes, Scene contract, determinism."""

import json

import mujoco
import numpy as np
import pytest

from palpsim.cli import main
from palpsim.robots.hexapod import HexapodPose
from palpsim.scene import build_scene
from palpsim.scene_cli import check_scene, exercise_ctrl, home_key, warning_count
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
    np.testing.assert_allclose(d.site_xpos[m.site("trocar").id], d.site_xpos[m.site(s.hexapod_rig.pivot_site).id], atol=1e-12)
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
        if home_key(s) is not None:
            mujoco.mj_resetDataKeyframe(s.model, d, s.model.key(home_key(s)).id)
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
    top = np.array(s.arm_rig.phantom_top)
    tcp = d.site_xpos[m.site(s.probe_site).id]
    np.testing.assert_allclose(tcp, top + [0, 0, 0.014], atol=1e-6)  # 10 mm hover + 4 mm radius
    assert warning_count(d) == 0


def test_scenes_carry_typed_rigs(scenes):
    """The builders return their rig as a typed description whose names are the compiled
    model's (no string-keyed extras); the runtime rigs read it and refuse the wrong rig."""
    from palpsim.errors import ConfigError
    from palpsim.scene import ArmRigSpec, HexapodRigSpec, ProbeRigSpec
    from types import SimpleNamespace

    from palpsim.scenes import ArmRig, arm_kinematics

    arm, hexa = scenes["robotic_palpation"], scenes["oct_indentation"]
    assert isinstance(arm.rig, ArmRigSpec) and isinstance(hexa.rig, HexapodRigSpec)
    assert arm.extras == {} and hexa.extras == {}  # nothing built in uses the escape hatch
    m = arm.model
    a = arm.arm_rig
    assert [m.joint(j).id for j in a.joints] == [m.actuator(n).trnid[0] for n in a.actuators]
    np.testing.assert_array_equal(m.key(a.home_key).qpos, a.home_q)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(a.home_key).id)
    mujoco.mj_forward(m, d)
    r = d.site_xmat[m.site(a.tool0_site).id].reshape(3, 3)
    tcp = d.site_xpos[m.site(a.tool0_site).id] + r @ np.array(a.tcp_in_tool0)
    np.testing.assert_allclose(tcp, d.site_xpos[m.site(arm.probe_site).id], atol=1e-12)  # TCP = probe site
    np.testing.assert_allclose(a.phantom_top, d.xpos[m.body(arm.phantom_body).id], atol=1e-12)
    h = hexa.hexapod_rig
    mh = hexa.model
    for b in (h.base_body, h.platform_body, h.instrument_root_body, h.trocar_body):
        mh.body(b)
    for s_ in (h.pivot_site, h.trocar_site, h.tip_site, h.oct_frame):
        mh.site(s_)
    assert mh.geom(h.rod_geom).bodyid[0] == mh.body(hexa.probe_body).id
    assert len(h.actuators) == 6 and all(mh.actuator(n).id >= 0 for n in h.actuators)
    with pytest.raises(ConfigError, match="arm rig"):
        hexa.arm_rig
    with pytest.raises(ConfigError, match="hexapod rig"):
        arm.hexapod_rig
    with pytest.raises(ConfigError, match="hexapod rig"):
        HexapodRig(arm)
    minimal = build_scene("minimal_indentation")
    assert isinstance(minimal.rig, ProbeRigSpec) and minimal.extras == {}
    with pytest.raises(ConfigError, match="arm rig"):  # checked before anything is read from the model
        ArmRig(SimpleNamespace(scene=minimal, model=minimal.model), arm_kinematics())


def test_nothing_in_palpsim_reads_scene_extras():
    """``Scene.extras`` is an escape hatch for user scenes: palpsim's own code reads the
    typed rig (a source scan: a string-keyed read of it is a regression)."""
    import re
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src" / "palpsim"
    pat = re.compile(r"\bscene\.extras\b|\.extras\s*\[|\.extras\.get\(|\"extras\"\s*,\s*\{\}")
    hits = [f"{p.relative_to(src)}:{i}" for p in sorted(src.rglob("*.py"))
            for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert hits == []
