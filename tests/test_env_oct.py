"""palpsim/OCTIndentation-v0: the seed 000 hexapod with the OCT instrument as a Gymnasium env.

Small OCT volumes (32 x 32 x 384, the same 8.2 mm field) keep the test cheap; the physics
below them (rig, FE phantom, Nano43) is the trial kinds'."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import palpsim.env  # noqa: F401  (registers the ids; MUJOCO_GL=egl is set in conftest.py)
from palpsim.env import OCTIndentationConfig, OCTIndentationCore
from palpsim.errors import ConfigError

SMALL = dict(oct_n_xy=32, oct_n_z=384)
DOWN = np.array([0.0, 0.0, -0.1e-3], np.float32)


@pytest.fixture(scope="module")
def env():
    e = gym.make("palpsim/OCTIndentation-v0", duration_s=1.2, render_mode="rgb_array", **SMALL)
    yield e
    e.close()


def test_check_env_and_render(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env.unwrapped)
    env.reset(seed=3)
    img = env.render()
    assert img.shape == (360, 480, 3) and img.dtype == np.uint8 and img.std() > 5  # not a blank frame


def test_same_seed_same_episode_pressing_reads_force_and_oct(env):
    def episode(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(8):  # 0.8 mm down in 0.96 s
            obs, r, term, trunc, info = env.step(DOWN)
            out.append(obs)
        assert not term, info
        return np.array(out), info, r

    a, info, r = episode(5)
    b, _, _ = episode(5)
    c, _, _ = episode(6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)  # P0, Nano43 noise and OCT speckle come from the seed
    assert np.all(a[0, 9:] == 0.0)  # no OCT change at P0
    # pressed 0.8 mm: the tared Nano43 under the phantom reads the FE force (-Fz: the push)
    fn = -float(a[-1, 2])
    assert 0.005 < fn < 0.03, fn
    assert fn == pytest.approx(np.linalg.norm(info["true_force"]), abs=2e-3)
    assert a[-1, 8] == pytest.approx(-0.8e-3, abs=1e-9) and info["depth"] == pytest.approx(0.8e-3)
    assert info["oct_error"] == ""
    # the OCT sees the surface ahead of the tip go down (ΔS < 0), more at 0.8 mm than at 0.2 mm
    # (median over the 36 blocks: the 32 x 32 test volume has a few mis-segmented blocks)
    assert np.median(a[-1, 9:]) < np.median(a[2, 9:]) < 0.0 and np.median(a[-1, 9:]) < -5e-6
    assert r == pytest.approx(-abs(fn - 0.01) / 0.01, abs=1e-4)  # the documented default reward


def test_safety_terminates_and_time_truncates():
    e = gym.make("palpsim/OCTIndentation-v0", duration_s=0.36, max_depth=0.25e-3, **SMALL)
    e.reset(seed=0)
    for _ in range(10):
        _, _, term, trunc, info = e.step(DOWN)
        if term or trunc:
            break
    assert term and not trunc and info["reason"] == "max_depth", info
    with pytest.raises(ConfigError, match="reset"):
        e.unwrapped.core.step(np.zeros(3))
    e.reset(seed=0)
    n = 0
    while True:
        _, _, term, trunc, info = e.step(np.zeros(3, np.float32))
        n += 1
        if term or trunc:
            break
    assert trunc and not term and n == 3 and info["reason"] == "duration"  # 0.36 s / 120 ms
    e.close()


def test_bad_config_names_the_field():
    with pytest.raises(ConfigError, match="env.E_kpa"):
        OCTIndentationConfig(E_kpa=40.0)
    with pytest.raises(ConfigError, match="env.oct_n_xy"):
        OCTIndentationConfig(oct_n_xy=8)
    with pytest.raises(ConfigError, match="env.max_increment"):
        OCTIndentationConfig(max_increment=1e-3)
    core = OCTIndentationCore(OCTIndentationConfig(duration_s=0.12, **SMALL))
    with pytest.raises(ConfigError, match="options"):
        core.reset(0, {"nope": 1})
    core.reset(0)
    with pytest.raises(ConfigError, match="action"):
        core.step([np.nan, 0, 0])
    core.close()


def test_async_vector_env_of_two():
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("palpsim/OCTIndentation-v0", duration_s=0.6, **SMALL)] * 2)
    try:
        obs, _ = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 45) and obs.dtype == np.float32
        for _ in range(3):
            obs, r, term, trunc, _ = envs.step(np.tile(DOWN, (2, 1)))
        assert obs.shape == (2, 45) and r.shape == (2,) and not term.any()
        np.testing.assert_allclose(obs[:, 8], -0.3e-3, atol=1e-9)  # both went 0.3 mm down from P0
        assert np.all(-obs[:, 2] > 0.0)  # both press
        assert not np.array_equal(obs[0, :3], obs[1, :3])  # different seeds, different P0 and noise
    finally:
        envs.close()


def test_oct_only_scripted_example_stops_on_the_oct(root):
    import importlib.util

    spec = importlib.util.spec_from_file_location("gym_oct_example", root / "examples" / "gym_oct_indentation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(["--dS-um", "10", "--seconds", "1.2", "--small"])
    assert out["reason"] == "duration"
    assert 0.1 <= out["depth_mm"] < 1.0  # stopped by what the OCT saw, before the 10 steps ran out
    assert out["median_dS_um"] <= -10.0
    assert out["nano43_mN"] > 1.0 and out["nano43_mN"] == pytest.approx(out["fe_mN"], abs=2.0)
