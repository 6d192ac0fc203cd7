"""Environments over the Simulation: a step-level core and Gymnasium environments.

``import palpsim.env`` registers the Gymnasium ids:

- ``palpsim/Palpation-v0``: the seed 001 arm (Fanuc M-6iB geometry, Nano17, 8 mm sphere)
  over the silicone phantom with nodules (:class:`PalpationEnv`);
- ``palpsim/OCTIndentation-v0``: the seed 000 hexapod with the OCT instrument (PI H-820,
  Nano43 under the gelatin cylinder, OCT scanner above; :class:`OCTIndentationEnv`).

>>> import gymnasium as gym, palpsim.env
>>> env = gym.make("palpsim/Palpation-v0", location="d9")  # doctest: +SKIP
"""

from __future__ import annotations

from .core import TERMINATION_REASONS, PalpationCore, PalpationEnvConfig, StepResult
from .oct_core import OCT_FEATURES, OCT_TERMINATION_REASONS, OCTIndentationConfig, OCTIndentationCore, OCTStepResult

__all__ = ["PalpationCore", "PalpationEnvConfig", "StepResult", "TERMINATION_REASONS", "register_envs",
           "PalpationEnv", "OCTIndentationCore", "OCTIndentationConfig", "OCTStepResult", "OCT_FEATURES",
           "OCT_TERMINATION_REASONS", "OCTIndentationEnv"]


def register_envs() -> None:
    """Register palpsim's Gymnasium ids (idempotent)."""
    import gymnasium as gym

    if "palpsim/Palpation-v0" not in gym.registry:
        gym.register(id="palpsim/Palpation-v0", entry_point="palpsim.env.gym_palpation:PalpationEnv",
                     disable_env_checker=False)
    if "palpsim/OCTIndentation-v0" not in gym.registry:
        gym.register(id="palpsim/OCTIndentation-v0", entry_point="palpsim.env.gym_oct_indentation:OCTIndentationEnv",
                     disable_env_checker=False)


def __getattr__(name):
    if name == "PalpationEnv":
        from .gym_palpation import PalpationEnv

        return PalpationEnv
    if name == "OCTIndentationEnv":
        from .gym_oct_indentation import OCTIndentationEnv

        return OCTIndentationEnv
    raise AttributeError(name)


register_envs()
