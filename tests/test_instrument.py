"""The compliant seed 000 instrument (models/instrument_oct): beam tests of the hinge chain and
the trocar sleeve with clearance in the oct_indentation scene."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from palpsim.robots.hexapod import HexapodPose
from palpsim.scene import build_scene
from palpsim.scenes import models_dir
from palpsim.scenes.oct_indentation import (INSTRUMENT_LENGTH, INSTRUMENT_RADIUS, INSTRUMENT_TILT_DEG,
                                            TROCAR_CLEARANCE, HexapodRig, rod_bending_stiffness)

# models/instrument_oct/README.md: E_eff (calibrated), PLA density
E_EFF = 1.7e9  # Pa
RHO = 1240.0  # kg/m^3
I_ROD = math.pi * INSTRUMENT_RADIUS ** 4 / 4  # m^4


def _rod(gravity=(0.0, 0.0, 0.0)):
    m = mujoco.MjModel.from_xml_path(str(models_dir() / "instrument_oct" / "instrument_oct.xml"))
    m.opt.timestep = 0.001  # the scenes' step
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m.opt.gravity[:] = gravity
    return m, mujoco.MjData(m)


def _settle_tip_load(m, d, f, n):
    tip, site = m.body("tip").id, m.site("tip").id
    xs = []
    mujoco.mj_forward(m, d)
    for _ in range(n):
        d.xfrc_applied[tip, :3] = f
        d.xfrc_applied[tip, 3:] = np.cross(d.site_xpos[site] - d.xipos[tip], f)
        mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)
        assert not d.warning.number.any()
        xs.append(d.site_xpos[site].copy())
    return np.array(xs)


def test_model_stiffness_is_the_documented_beam():
    m, _ = _rod()
    b = rod_bending_stiffness(m, prefix="")
    assert b["n_hinges"] == 8
    assert b["EI"] == pytest.approx(E_EFF * I_ROD, rel=1e-4)
    assert b["k_tip_vertical"] == pytest.approx(2 * b["k_tip_perp"])  # 45 deg: 1 / sin^2
    assert INSTRUMENT_TILT_DEG == 45.0
    # mass of the segments = the PLA rod's
    rod = [i for i in range(m.nbody) if i > 0]
    assert m.body_mass[rod].sum() == pytest.approx(RHO * math.pi * INSTRUMENT_RADIUS ** 2 * INSTRUMENT_LENGTH, rel=1e-3)


@pytest.mark.parametrize("F", [1e-3, 20e-3])
def test_static_tip_load_deflects_as_cantilever(F):
    """Static tip load: delta = F L^3 / (3 E I) within 2 % (the midpoint-hinge chain gives
    -1 / (4 N^2) = -0.4 %), at the 1 ms step, settled and bounded over 2 s."""
    m, d = _rod()
    xs = _settle_tip_load(m, d, np.array([F, 0.0, 0.0]), 2000)
    ana = F * INSTRUMENT_LENGTH ** 3 / (3 * E_EFF * I_ROD)
    assert xs[-1, 0] == pytest.approx(ana, rel=0.02)
    assert np.all(np.isfinite(xs)) and np.abs(xs[:, 0]).max() < 1.3 * ana  # stable, bounded overshoot
    assert np.ptp(xs[-500:, 0]) < 1e-4 * ana  # at rest
    assert abs(xs[-1, 1]) < 1e-9  # no out-of-plane motion


def test_gravity_sag_is_the_distributed_load_cantilever():
    """Own weight across the rod: w L^4 / (8 E I) within 2 %."""
    m, d = _rod(gravity=(9.81, 0.0, 0.0))
    xs = _settle_tip_load(m, d, np.zeros(3), 1500)
    w = RHO * math.pi * INSTRUMENT_RADIUS ** 2 * 9.81
    assert xs[-1, 0] == pytest.approx(w * INSTRUMENT_LENGTH ** 4 / (8 * E_EFF * I_ROD), rel=0.02)


@pytest.fixture(scope="module")
def scene():
    return build_scene("oct_indentation")


def test_scene_tip_vertical_stiffness(scene):
    """In the scene (hexapod servo holding), a vertical 20 mN push on the tip lifts it by
    F / k_vertical of the rod within 3 % (hexapod struts and axial compliance add little)."""
    m = scene.model
    rig = HexapodRig(scene)
    k = rod_bending_stiffness(m)["k_tip_vertical"]
    tip, site = m.body("instrument/tip").id, m.site("instrument/tip").id
    z = []
    for F in (0.0, 0.02):
        d = mujoco.MjData(m)
        rig.set_pose(d, HexapodPose())
        mujoco.mj_forward(m, d)
        for _ in range(600):
            f = np.array([0.0, 0.0, F])
            d.xfrc_applied[tip, :3] = f
            d.xfrc_applied[tip, 3:] = np.cross(d.site_xpos[site] - d.xipos[tip], f)
            mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
        assert not d.warning.number.any()
        assert rig.trocar_force(d) == 0.0
        z.append(d.site_xpos[site, 2])
    assert (z[1] - z[0]) == pytest.approx(0.02 / k, rel=0.03)


def test_trocar_acts_only_beyond_its_clearance(scene):
    m = scene.model
    rig = HexapodRig(scene)
    out = {}
    for dx in (0.5e-3, 2.0e-3):  # platform translation across the rod at the trocar
        d = mujoco.MjData(m)
        rig.move(d, HexapodPose(dx, 0.0, 0.0), duration=0.2, settle=0.3)
        assert not d.warning.number.any()
        out[dx] = rig.trocar_force(d)
    assert TROCAR_CLEARANCE == 1.0e-3
    assert out[0.5e-3] == 0.0
    # 2 mm against a 1.0-1.12 mm gap: the wall (20 N/m) in series with the rod's bending
    # at mid-length (3 E I / (L/2)^3 = 110 N/m), 17 N/m, takes the remaining ~0.9-1 mm: ~15-17 mN
    assert 0.010 < out[2.0e-3] < 0.020
