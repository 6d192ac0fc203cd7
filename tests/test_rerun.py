"""Rerun recordings: sink parsing, headless .rrd saving, read back with the Rerun SDK."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from palpsim.campaign import load_campaign
from palpsim.campaign.runner import run_campaign
from palpsim.errors import ConfigError
from palpsim.viz.rerun import RerunSink, parse_rerun_arg

rrchunk = pytest.importorskip("rerun.chunk")


def entities(path: Path) -> dict[str, tuple[bool, set]]:
    """entity path -> (static, timelines) from an .rrd file, via the Rerun SDK."""
    reader = rrchunk.RrdReader(path)
    out: dict[str, tuple[bool, set]] = {}
    for c in reader.stream():
        st, tl = out.get(c.entity_path, (True, set()))
        out[c.entity_path] = (st and c.is_static, tl | set(c.timeline_names))
    return out


def test_parse_rerun_arg():
    assert parse_rerun_arg("off") == RerunSink() and not parse_rerun_arg(None).enabled
    assert parse_rerun_arg("save:/tmp/x.rrd") == RerunSink("save", "/tmp/x.rrd")
    assert parse_rerun_arg("spawn").mode == "spawn"
    assert parse_rerun_arg("connect:127.0.0.1:9877").target == "rerun+http://127.0.0.1:9877/proxy"
    assert parse_rerun_arg("connect:rerun+http://h:1/proxy").target == "rerun+http://h:1/proxy"
    for bad in ("save", "save:", "connect:nohost", "stream"):
        with pytest.raises(ConfigError, match="allowed off, save:PATH"):
            parse_rerun_arg(bad)
    assert RerunSink("save", "/d/x.rrd").for_campaign(3).trial_path("t1") == Path("/d/x/t1.rrd")


def test_recorder_saves_readable_rrd(tmp_path):
    path = tmp_path / "one.rrd"
    rec = RerunSink("save", str(path)).open("t000000000001", trial_index=4)
    assert not path.exists()  # written under a temporary name until closed
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float) * 1e-2
    rec.log_mesh("world/phantom/surface", v, [[0, 1, 2]], normals=np.tile([0, 0, 1.0], (3, 1)), static=True)
    t = np.linspace(0, 1, 11)
    rec.log_scalars("sensors/ft/base/force", t, np.stack([t, 2 * t, 3 * t], axis=1))
    rec.log_transforms("world/probe", t, np.stack([0 * t, 0 * t, 0.01 - t * 1e-3], axis=1))
    rec.set_time(0.5)
    rec.log_transform("world/robot/link1", [0, 0, 0.1], np.eye(3))
    rec.log_image("oct/bscan", np.random.default_rng(0).random((32, 16)).astype(np.float32))
    rec.log_tensor("oct/volume", np.zeros((4, 8, 16), np.float32), dim_names=("bscan", "ascan", "depth"))
    rec.log_scalar("estimator/force", 0.3)
    rec.close()
    ents = entities(path)
    for e in ("/world/phantom/surface", "/sensors/ft/base/force/x", "/sensors/ft/base/force/z", "/world/probe",
              "/world/robot/link1", "/oct/bscan", "/oct/volume", "/estimator/force"):
        assert e in ents, (e, sorted(ents))
    assert ents["/world/phantom/surface"][0] is True  # static geometry
    assert {"sim_time", "trial"} <= ents["/sensors/ft/base/force/z"][1]
    reader = rrchunk.RrdReader(path)
    assert [r.recording_id for r in reader.recordings()] == ["t000000000001"]
    assert reader.blueprints(), "a default blueprint is stored with the recording"


def test_campaign_writes_one_recording_per_trial(tmp_path):
    cfg = tmp_path / "rr.toml"
    cfg.write_text('name = "rr"\nseed = 1\ntrial = "hertz_analytic"\n[base]\nn_steps = 60\nonline_fit = true\n'
                   "[sweep]\nE_kpa = [18.1, 38.0]\n")
    c = load_campaign(cfg)
    r = run_campaign(c, tmp_path / "out", workers=1, rerun=f"save:{tmp_path / 'rrd'}", progress=False)
    assert r.n_ok == 2
    files = sorted((tmp_path / "rrd").glob("*.rrd"))
    assert [f.stem for f in files] == sorted(t.trial_id for t in c.trials)
    ents = entities(files[0])
    for e in ("/world/phantom/base", "/world/phantom/surface", "/world/probe", "/world/probe/sphere",
              "/sensors/ft/probe/force/z", "/ground_truth/force", "/controller/tip_z_command", "/estimator/E"):
        assert e in ents, (e, sorted(ents))
    assert ents["/world/phantom/base"][0] and not ents["/world/phantom/surface"][0]


def test_palpation_trial_streams_surface_probe_and_forces(tmp_path):
    # seed 001 trials stream the deformed surface, the probe and the forces (20 Hz) when asked
    cfg = tmp_path / "k.toml"
    cfg.write_text('name = "k"\nseed = 3\ntrial = "konstantinova2017_palpation"\n[base]\nduration_s = 0.3\n'
                   'friction = 0.0\nviscoelastic = false\n[sweep]\nlocation = ["none"]\n')
    c = load_campaign(cfg)
    r = run_campaign(c, tmp_path / "out", workers=1, rerun=f"save:{tmp_path / 'rrd'}", progress=False)
    assert r.n_ok == 1
    ents = entities(next((tmp_path / "rrd").glob("*.rrd")))
    for e in ("/world/phantom/surface", "/world/probe", "/sensors/ft/nano17/force/z", "/ground_truth/force_z"):
        assert e in ents, (e, sorted(ents))


class _Capture:
    """Stand-in recorder: keeps what the trial kinds log (path -> arguments)."""

    enabled = True

    def __init__(self):
        self.logged: dict[str, tuple] = {}

    def set_time(self, t):
        pass

    def __getattr__(self, name):
        def log(path, *args, **kw):
            self.logged[path] = args
        return log


@pytest.mark.parametrize("rig", ["arm", "hexapod"])
def test_world_entity_is_the_phantom_frame_for_both_rigs(rig):
    """`world` is the phantom frame (origin at the centre of its top surface, z up): the
    seed 001 observer and the seed 000 pose logger put the undeformed surface at z = 0 and
    the probe / instrument and tip within a few cm of that origin (in MuJoCo world
    coordinates the phantom top is 0.2-0.33 m up and the arm's site 0.7 m out)."""
    rec = _Capture()
    if rig == "arm":
        from palpsim.scenes.robotic_palpation import location_simulation
        from palpsim.sensors.ft import FTSensor
        from palpsim.trials.konstantinova2017 import rerun_observer

        import mujoco

        sim, _ = location_simulation("none", friction=0.0, viscoelastic=False)
        mujoco.mj_resetDataKeyframe(sim.model, sim.data, sim.model.key("home").id)  # probe 10 mm above the top
        mujoco.mj_forward(sim.model, sim.data)
        ctx = type("Ctx", (), {"rerun": rec})()
        observe = rerun_observer(ctx, FTSensor("nano17", 1000.0, rng=np.random.default_rng(0)))
        observe(sim)
        pos = rec.logged["world/probe"][0]
    else:
        from palpsim.scenes.oct_indentation import indentation_simulation
        from palpsim.trials.otte2016 import _log_pose

        sim = indentation_simulation(38.0, mesh_size_mm=1.5)
        o, R = sim.phantom_pose()
        inst = sim.model.body(sim.scene.probe_body).id
        tip = R.T @ (sim.data.site_xpos[sim.probe_site_id] - o)  # the trial passes the tip in the phantom frame
        vol = type("Vol", (), {"data": np.zeros((4, 4, 8), np.float32)})()
        _log_pose(rec, sim, vol, np.zeros(3), np.zeros(3), tip, inst, last=False)
        pos = rec.logged["world/instrument"][0]
        np.testing.assert_allclose(rec.logged["world/tip"][0][0], tip, atol=1e-12)
    v = np.asarray(rec.logged["world/phantom/surface"][0])
    assert np.abs(v[:, 2]).max() < 1e-9 and np.abs(v[:, :2]).max() < 0.1  # undeformed top at z = 0
    assert np.linalg.norm(pos) < 0.15 and pos[2] > 0, pos  # above the top, within 15 cm of its centre
    sim.close()
