"""Safety limits, 0.25 mm increments and the 120 ms loop of the seed 001 controllers, run
through the Simulation (short trials, shallow depths: the contact solver limit is < 4 mm)."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.control.ar_palpation import ARPalpationConfig, ARPalpationController
from palpsim.control.base import Command, RunnerConfig, run_controller
from palpsim.errors import ConfigError
from palpsim.scenes.robotic_palpation import arm_kinematics
from palpsim.sensors.ft import FTSensor
from palpsim.trials.konstantinova2017 import KonstantinovaParams, build_location


@pytest.fixture(scope="module")
def rig():
    sim, site = build_location(KonstantinovaParams(location="d9", friction=0.0))  # stiff 9 mm RTV615 nodule
    return sim, site, arm_kinematics()


def _ft(rng, noise=1.5):
    return {"nano17": FTSensor("nano17", 1000.0, noise, rng=rng, filter_span=21)}


class PushDown:
    """A misbehaving controller: asks for ever more depth (1 mm per 100 ms)."""

    rate_hz = 1000.0
    done = False
    reason = ""

    def reset(self, rng):
        self.t0 = None

    def tick(self, obs):
        self.t0 = obs.t if self.t0 is None else self.t0
        depth = 10e-3 * (obs.t - self.t0)
        return Command(position=np.array([*obs.setpoint[:2], obs.contact_height - depth]))


def test_force_limit_never_exceeded_under_stiff_nodule_and_noise(rig):
    sim, site, kin = rig
    rng = np.random.default_rng(3)
    cfg = RunnerConfig(force_limit=0.3, force_guard=0.05, max_indentation=3.5e-3)
    log = run_controller(sim, PushDown(), 1.0, _ft(rng, noise=5.0), kin, site_xy=site, rng=rng, config=cfg)
    assert log.reason == "force_limit"
    assert np.abs(log.ground_truth["force"][:, 2]).max() <= cfg.force_limit
    assert (-log.ft["nano17"]["force"][:, 2]).max() <= cfg.force_limit


def test_max_indentation_never_exceeded(rig):
    sim, site, kin = rig
    rng = np.random.default_rng(4)
    cfg = RunnerConfig(max_indentation=1.5e-3)
    log = run_controller(sim, PushDown(), 1.0, _ft(rng, noise=3.0), kin, site_xy=site, rng=rng, config=cfg)
    assert log.reason == "max_indentation"
    assert log.max_kinematic_indentation <= cfg.max_indentation
    ind = log.contact_height - log.poses["tcp"][:, 2]
    assert ind.max() <= cfg.max_indentation
    assert log.ground_truth["indentation"].max() <= cfg.max_indentation + 0.1e-3  # contact estimate error


def test_ar_increments_and_loop_period(rig):
    sim, site, kin = rig
    rng = np.random.default_rng(5)
    c = ARPalpationController(ARPalpationConfig(first_indentation=2.0e-3, max_depth=3.0e-3, fixed_depth=2.5e-3,
                                                first_indentation_s=0.3, hold_s=0.05))
    log = run_controller(sim, c, 1.4, _ft(rng), kin, site_xy=site, rng=rng, config=RunnerConfig(max_indentation=3.25e-3))
    assert log.reason == "duration"
    assert len(c.iterations) >= 5
    steps = np.array(c.depth_steps)
    assert len(steps) >= 3
    np.testing.assert_allclose(np.abs(steps), 0.25e-3, rtol=0, atol=1e-12)
    t = np.array([i.t for i in c.iterations])
    np.testing.assert_allclose(np.diff(t), 0.120, atol=1e-6)
    assert np.isfinite(c.threshold_E) and all(np.isfinite(i.E) for i in c.iterations)
    tcp = log.poses["tcp"]
    late = log.poses["time"] > t[0]
    assert 1.6e-3 < np.ptp(tcp[late, 0]) < 2.4e-3  # the 2 mm lateral sinusoid reaches the probe


def test_logged_tcp_is_the_forward_kinematics_of_the_current_joints(rig):
    # the runner reads the TCP from MuJoCo's site pose (kept current by Simulation.step);
    # it must equal Pinocchio FK of the joint angles at the same instant
    sim, site, kin = rig
    rng = np.random.default_rng(5)
    log = run_controller(sim, PushDown(), 0.05, _ft(rng), kin, site_xy=site, rng=rng)
    m, d = sim.model, sim.data
    q = np.array([d.qpos[m.joint(j).qposadr[0]] for j in sim.scene.arm_rig.joints])
    p, r = kin.fk(q)
    np.testing.assert_allclose(log.poses["tcp"][-1], p, atol=1e-12)
    pp, rr = sim.probe_pose()  # the contact sees the same, current pose
    np.testing.assert_allclose(sim.phantom_to_world(pp[None])[0], p, atol=1e-12)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="controller.mode"):
        ARPalpationConfig(mode="spiral")
    with pytest.raises(ConfigError, match="runner.force_limit"):
        RunnerConfig(force_limit=20.0)
