"""Seed 000 trajectory library (Table I) and its execution on the hexapod scene."""

import math

import mujoco
import numpy as np
import pytest

from palpsim.control.trajectories import KINDS, TABLE_I, direction, execute_set, seed000_library
from palpsim.errors import ConfigError
from palpsim.scene import build_scene


def test_library_counts_follow_table_i():
    lib = seed000_library(np.random.default_rng(0))
    assert len(lib) == sum(c for _, _, c in TABLE_I) == 45
    count = {k: sum(t.kind == k for t in lib) for k in KINDS}
    assert count == {"forward": 15, "left": 10, "right": 10, "downwards": 10}
    for a in (5.0, 10.0, 15.0):
        assert sum(t.kind == "forward" and t.angle_deg == a for t in lib) == 5
    for t in lib:
        assert len(t.poses) == 11
        steps = np.diff([p.as_array()[:3] for p in t.poses], axis=0)
        np.testing.assert_allclose(np.linalg.norm(steps, axis=1), 1e-4, rtol=1e-12)
        assert all(p.u == p.v == p.w == 0.0 for p in t.poses)
        assert math.hypot(*t.start_xy) <= 2e-3


def test_library_seeded():
    a = seed000_library(np.random.default_rng(7))
    b = seed000_library(np.random.default_rng(7))
    c = seed000_library(np.random.default_rng(8))
    assert [t.start_xy for t in a] == [t.start_xy for t in b]
    assert [t.start_xy for t in a] != [t.start_xy for t in c]


def test_directions():
    np.testing.assert_allclose(direction("downwards"), [0, 0, -1])
    for kind, along in (("forward", [0, 1, 0]), ("left", [-1, 0, 0]), ("right", [1, 0, 0])):
        for a in (5.0, 10.0, 15.0):
            d = direction(kind, a)
            assert np.isclose(np.linalg.norm(d), 1.0)
            assert math.degrees(math.acos(d @ along)) == pytest.approx(a)  # angle from the x-y plane
            assert d[2] < 0  # always deeper into the surface
    with pytest.raises(ConfigError):
        direction("backwards")


@pytest.mark.parametrize("index", [0, 20, 40])  # forward 5 deg, left, downwards
def test_executed_set_moves_tip_along_direction(index):
    scene = build_scene("oct_indentation")
    data = mujoco.MjData(scene.model)
    t = seed000_library(np.random.default_rng(0))[index]
    rec = execute_set(scene, data, t)
    # the holder (rigid-rod tip) follows the commanded direction exactly
    disp = rec.rigid_tip - rec.rigid_tip[0]
    ideal = np.arange(11)[:, None] * 1e-4 * t.direction
    assert np.abs(disp - ideal).max() < 10e-6
    assert np.linalg.norm(disp[-1]) == pytest.approx(1e-3, abs=10e-6)
    # the compliant rod's true tip follows it, less what the trocar sleeve takes where the
    # translation closes its clearance (tissue-free: the sleeve is the only lateral load)
    tip = rec.tip - rec.tip[0]
    assert np.abs(tip - ideal).max() < 0.35e-3
    assert tip[-1] @ t.direction > 0.7e-3
    # P0 puts the holder's rigid tip on the surface at the drawn location (phantom frame)
    ph = data.xpos[scene.model.body(scene.phantom_body).id]
    np.testing.assert_allclose(rec.rigid_tip[0] - ph, [*t.start_xy, 0.0], atol=10e-6)
    assert sum(w.number for w in data.warning) == 0
