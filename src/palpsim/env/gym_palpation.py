"""``palpsim/Palpation-v0``: the seed 001 arm palpating a silicone phantom, as a Gymnasium env.

Observation (``Box``, float32, SI): Nano17 force [N] (3), torque [N m] (3), in the ATI
sensing frame (z down the probe: pressing reads Fz < 0), tared before the episode with a
21-sample moving average; probe bottom position relative to the site on the undeformed
surface [m] (3; z < 0 is below the surface), from the arm's kinematics.

Action (``Box``, float32): TCP setpoint increment per control period [m], each axis within
``+- max_increment`` (default 0.5 mm per 20 ms). The arm's IK, joint servos and the runner's
speed limits act below it.

Reward: ``reward_fn(result) -> float`` (a :class:`~palpsim.env.core.StepResult`). The
default is an example, not part of the physics: force regulation at ``target_force``,
``-|F_n - F_target| / F_target``, minus 1 on a safety termination. Write your own for search,
stiffness mapping or nodule detection.

Ends: ``terminated`` on a safety stop of the trial runner's chain (:class:`palpsim.env.arm.ArmCore`):
``force_limit`` (the normal force within the 0.2 N guard of ``force_limit``, or a step
predicted to reach it), ``max_indentation`` (depth over ``max_indentation``, or an action whose
target lies deeper than ``max_indentation`` less the 0.05 mm tracking margin, refused before
it is commanded), IK or joint-velocity failure, a diverged simulation (``info["reason"]``);
``truncated`` at ``duration_s``.

Rendering: ``render_mode="rgb_array"`` through MuJoCo's offscreen renderer with the deformed
phantom surface (headless machines need ``MUJOCO_GL=egl`` or ``osmesa``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gymnasium import spaces

from ._gym_base import CoreEnv, force_reward

from .core import PalpationCore, PalpationEnvConfig, StepResult

__all__ = ["PalpationEnv", "default_reward"]

_POS_RANGE = 0.05  # [m] observation bound on the probe position (workspace <= 20 mm, start <= 20 mm up)


def default_reward(res: StepResult, target_force: float) -> float:
    """Example reward: regulate the normal force at ``target_force`` [N]."""
    return force_reward(res, target_force, 1e-3)


class PalpationEnv(CoreEnv):
    """See the module docstring. ``**config`` are :class:`PalpationEnvConfig` fields."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, reward_fn: Callable[[StepResult], float] | None = None,
                 width: int = 480, height: int = 360, **config) -> None:
        self._check_render_mode(render_mode)
        self.cfg = PalpationEnvConfig(**config)
        self.core = PalpationCore(self.cfg)
        self._init_render(render_mode, width, height, self.cfg.control_period_s)
        self._reward = reward_fn or (lambda res: default_reward(res, self.cfg.target_force))
        # force/torque bounds: the sensor model's full scale (palpsim.sensors.ft calibration)
        hi = np.concatenate([self.core.ft_range, np.full(3, _POS_RANGE)]).astype(np.float32)
        self.observation_space = spaces.Box(-hi, hi, dtype=np.float32)
        a = np.float32(self.cfg.max_increment)
        self.action_space = spaces.Box(-a, a, shape=(3,), dtype=np.float32)

    def _camera(self):
        return self.core.surface_point, 0.12, 135.0, -25.0
