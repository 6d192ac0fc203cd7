"""A user's CI: the example PI force controller runs headless and reaches its force."""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np

from palpsim.control.base import Controller, run_controller
from palpsim.scenes.robotic_palpation import arm_kinematics
from palpsim.sensors.ft import FTSensor
from palpsim.trials.konstantinova2017 import KonstantinovaParams, build_location

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "custom_controller.py"


def test_pi_controller_reaches_its_force():
    spec = importlib.util.spec_from_file_location("custom_controller", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ctrl = mod.PIForceController(target_n=0.25)
    assert isinstance(ctrl, Controller)
    sim, site = build_location(KonstantinovaParams(location="d9", friction=0.0))
    rng = np.random.default_rng(7)
    ft = {"nano17": FTSensor("nano17", 1000.0, rng=rng, filter_span=21)}
    log = run_controller(sim, ctrl, 1.5, ft, arm_kinematics(), site_xy=site, rng=rng)
    assert log.reason == "duration"
    f_meas = -log.ft["nano17"]["force"][-200:, 2]
    f_true = log.ground_truth["force"][-200:, 2]
    assert abs(f_meas.mean() - 0.25) < 0.02
    assert abs(f_true.mean() - 0.25) < 0.03
