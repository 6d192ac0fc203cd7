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

import numpy as np
from gymnasium import spaces

from ._gym_base import CoreEnv, force_reward

from .oct_core import OCTIndentationConfig, OCTIndentationCore, OCTStepResult

__all__ = ["OCTIndentationEnv", "default_reward"]

_FEATURE_RANGE = 5e-3  # [m] bound on ΔS: larger than the volume's 3.5 mm depth range


def default_reward(res: OCTStepResult, target_force: float) -> float:
    """Example reward: regulate the Nano43 normal force at ``target_force`` [N]."""
    return force_reward(res, target_force, 1e-4)


class OCTIndentationEnv(CoreEnv):
    """See the module docstring. ``**config`` are :class:`OCTIndentationConfig` fields."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(self, render_mode: str | None = None, reward_fn: Callable[[OCTStepResult], float] | None = None,
                 width: int = 480, height: int = 360, **config) -> None:
        self._check_render_mode(render_mode)
        self.cfg = OCTIndentationConfig(**config)
        self.core = OCTIndentationCore(self.cfg)
        self._init_render(render_mode, width, height, self.cfg.control_period_s)
        self._reward = reward_fn or (lambda res: default_reward(res, self.cfg.target_force))
        c = self.cfg
        pos = np.array([c.workspace_radius, c.workspace_radius, max(c.max_height, c.max_depth + c.max_increment)])
        hi = np.concatenate([self.core.ft_range, pos, np.full(self.core.n_features, _FEATURE_RANGE)]).astype(np.float32)
        self.observation_space = spaces.Box(-hi, hi, dtype=np.float32)
        a = np.float32(c.max_increment)
        self.action_space = spaces.Box(-a, a, shape=(3,), dtype=np.float32)

    def _camera(self):
        return self.core.sim.phantom_pose()[0], 0.15, 45.0, -25.0
