"""palpsim.env: the step-level core and the Gymnasium environment palpsim/Palpation-v0."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import palpsim.env  # noqa: F401  (registers the ids; MUJOCO_GL=egl is set in conftest.py)
from palpsim.env import PalpationCore, PalpationEnvConfig
from palpsim.errors import ConfigError

DOWN = np.array([0.0, 0.0, -0.25e-3], np.float32)


@pytest.fixture(scope="module")
def env():
    e = gym.make("palpsim/Palpation-v0", location="d9", duration_s=0.6, render_mode="rgb_array")
    yield e
    e.close()


def test_check_env_and_render(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env.unwrapped)
    env.reset(seed=3)
    img = env.render()
    assert img.shape == (360, 480, 3) and img.dtype == np.uint8 and img.std() > 5  # not a blank frame


def test_same_seed_same_episode_and_press_reads_true_force(env):
    def episode(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(20):  # 0.4 s: 5 mm down at most, the probe touches after ~1 mm
            obs, r, term, trunc, info = env.step(DOWN if -obs[2] < 0.4 else np.zeros(3, np.float32))
            out.append(obs)
        return np.array(out), info, r

    a, info, r = episode(7)
    b, _, _ = episode(7)
    c, _, _ = episode(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)  # the F/T noise comes from the seed
    # pressed: the tared Nano17 reads the FE contact force (sensor z down the probe)
    fn = -float(a[-1, 2])
    assert 0.3 < fn < 0.6, fn
    assert fn == pytest.approx(info["true_force"][2], abs=0.02)
    assert info["indentation"] > 1e-3 and a[-1, 8] < -1e-3  # position z below the surface
    assert r == pytest.approx(-abs(fn - 0.5) / 0.5, abs=1e-5)  # the documented default reward


def test_safety_terminates_and_time_truncates():
    e = gym.make("palpsim/Palpation-v0", location="none", duration_s=0.3, max_indentation=1.5e-3)
    e.reset(seed=0)
    for k in range(100):
        _, _, term, trunc, info = e.step(np.array([0, 0, -0.5e-3], np.float32))
        if term or trunc:
            break
    assert term and not trunc and info["reason"] == "max_indentation", info
    # the runner's safety chain (env.arm.ArmCore): the action whose target lies deeper than
    # max_indentation - tracking_margin (1.45 mm) is refused before it is commanded
    assert info["indentation"] < 1.5e-3
    assert -info["setpoint"][2] <= 1.45e-3 < -info["setpoint"][2] + 0.5e-3, info
    with pytest.raises(ConfigError, match="reset"):
        e.unwrapped.core.step(np.zeros(3))
    e.reset(seed=0)
    n = 0
    while True:
        _, _, term, trunc, info = e.step(np.zeros(3, np.float32))
        n += 1
        if term or trunc:
            break
    assert trunc and not term and n == 15 and info["reason"] == "duration"  # 0.3 s / 20 ms
    e.close()


def test_bad_config_names_the_field():
    with pytest.raises(ConfigError, match="env.location"):
        PalpationEnvConfig(location="d4")
    with pytest.raises(ConfigError, match="env.max_increment"):
        PalpationEnvConfig(max_increment=0.1)
    core = PalpationCore(PalpationEnvConfig(location="none", duration_s=0.1))
    with pytest.raises(ConfigError, match="options"):
        core.reset(0, {"nope": 1})
    core.reset(0)
    with pytest.raises(ConfigError, match="action"):
        core.step([np.nan, 0, 0])
    core.close()


def test_async_vector_env_of_two():
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("palpsim/Palpation-v0", location="none", duration_s=0.2)] * 2)
    try:
        obs, _ = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 9) and obs.dtype == np.float32
        for _ in range(5):
            obs, r, term, trunc, _ = envs.step(np.tile(DOWN, (2, 1)))
        assert obs.shape == (2, 9) and r.shape == (2,) and not term.any()
        assert np.all(obs[:, 8] < 0.5e-3)  # both went down from 1 mm above the surface
        assert not np.array_equal(obs[0, :3], obs[1, :3])  # different seeds, different noise
    finally:
        envs.close()


def test_scripted_policy_example_holds_its_force(root):
    import importlib.util

    spec = importlib.util.spec_from_file_location("gym_example", root / "examples" / "gym_scripted_palpation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(["--location", "d9", "--seconds", "1.2"])
    assert out["reason"] == "duration"
    assert out["mean_force_N"] == pytest.approx(0.5, abs=0.05)
    assert out["mean_true_force_N"] == pytest.approx(out["mean_force_N"], abs=0.03)
