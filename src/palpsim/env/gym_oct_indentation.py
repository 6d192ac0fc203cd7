"""``palpsim/OCTIndentation-v0``: the seed 000 hexapod pressing the OCT instrument into gelatin.

Observation (``Box``, float32, SI, 45 values):

- Nano43 force [N] (3) and torque [N m] (3), ATI sensing frame of the sensor under the
  phantom (pressing reads Fz < 0), tared at P0, mean over the last ``ft_average_s`` of the
  control period;
- commanded platform offset from P0 [m] (3, robot coordinates: +y toward the phantom along
  the instrument, z up);
- OCT surface features [m] (36): the estimator's feature set A, the surface elevation change
  ΔS between the reference volume at P0 and the period's volume, block means on a 6 x 6
  grid of the ROI ahead of the tracked tip (:data:`palpsim.env.oct_core.OCT_FEATURES`); zeros
  at reset and when the tip is not found.

Action (``Box``, float32): platform translation increment per control period [m], each axis
within ``+- max_increment`` (default 0.1 mm per 120 ms). The hexapod IK and strut servos act
below it; the commanded offset is kept within ``workspace_radius`` laterally and
``max_height`` above P0.

Reward: ``reward_fn(result) -> float`` (an :class:`~palpsim.env.oct_core.OCTStepResult`). The
default is an example, not part of the physics: force regulation at ``target_force`` on the
Nano43 (the ground truth under the phantom), ``-|F_n - F_target| / F_target``, minus 1 on a
safety termination. An agent that must work from OCT alone (the closed loop's task) should
not see the force part of the observation; mask it in a wrapper.

Ends: ``terminated`` on a safety stop (FE force over ``force_limit``, commanded depth over
``max_depth``, a pose outside the hexapod's workspace, a diverged simulation:
``info["reason"]``); ``truncated`` at ``duration_s``.

Rendering: ``render_mode="rgb_array"`` through MuJoCo's offscreen renderer with the deformed
phantom surface (headless machines need ``MUJOCO_GL=egl`` or ``osmesa``).
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .oct_core import OCTIndentationConfig, OCTIndentationCore, OCTStepResult

__all__ = ["OCTIndentationEnv", "default_reward"]

_FEATURE_RANGE = 5e-3  # [m] bound on ΔS: larger than the volume's 3.5 mm depth range


def default_reward(res: OCTStepResult, target_force: float) -> float:
    """Example reward: regulate the Nano43 normal force at ``target_force`` [N]."""
    r = -abs(res.normal_force - target_force) / max(target_force, 1e-4)
    return float(r - (1.0 if res.terminated else 0.0))


class OCTIndentationEnv(gym.Env):
    """See the module docstring. ``**config`` are :class:`OCTIndentationConfig` fields."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(self, render_mode: str | None = None, reward_fn: Callable[[OCTStepResult], float] | None = None,
                 width: int = 480, height: int = 360, **config) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            from ..errors import ConfigError

            raise ConfigError("render_mode", render_mode, f"None or one of {self.metadata['render_modes']}")
        self.cfg = OCTIndentationConfig(**config)
        self.core = OCTIndentationCore(self.cfg)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, int(round(1.0 / self.cfg.control_period_s)))}
        self._reward = reward_fn or (lambda res: default_reward(res, self.cfg.target_force))
        c = self.cfg
        pos = np.array([c.workspace_radius, c.workspace_radius, max(c.max_height, c.max_depth + c.max_increment)])
        hi = np.concatenate([self.core.ft_range, pos, np.full(self.core.n_features, _FEATURE_RANGE)]).astype(np.float32)
        self.observation_space = spaces.Box(-hi, hi, dtype=np.float32)
        a = np.float32(c.max_increment)
        self.action_space = spaces.Box(-a, a, shape=(3,), dtype=np.float32)
        self._size = (int(height), int(width))
        self._renderer = None

    def _obs(self, res: OCTStepResult) -> np.ndarray:
        return np.clip(res.observation(), self.observation_space.low, self.observation_space.high)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        core_seed = int(self.np_random.integers(0, 2**63 - 1))  # the core spawns its components' rngs from it
        res = self.core.reset(core_seed, options)
        return self._obs(res), res.info

    def step(self, action):
        res = self.core.step(np.asarray(action, dtype=float))
        return self._obs(res), float(self._reward(res)), res.terminated, res.truncated, res.info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        sim = self.core.sim
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(sim.model, *self._size)
            except Exception as exc:  # no OpenGL context on a headless machine
                raise RuntimeError(f"render_mode='rgb_array' needs an offscreen OpenGL context; set MUJOCO_GL=egl "
                                   f"(or osmesa) before importing mujoco ({exc})") from exc
        mid = sim.sync_surface_mesh()
        ctx = getattr(self._renderer, "_mjr_context", None)  # mujoco.Renderer has no public mesh upload
        if mid is not None and ctx is not None:
            mujoco.mjr_uploadMesh(sim.model, ctx, mid)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = sim.phantom_pose()[0]
        cam.distance, cam.azimuth, cam.elevation = 0.15, 45.0, -25.0
        self._renderer.update_scene(sim.data, camera=cam)
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.core.close()
