"""What the Gymnasium environments share: render-mode check, seeding of the core, step,
offscreen rendering of the deformed phantom and close. A subclass sets ``core``,
``observation_space``, ``action_space`` and ``_reward`` and says where the camera looks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = ["CoreEnv", "force_reward"]


def force_reward(res, target_force: float, floor: float) -> float:
    """Example reward: ``-|F_n - F_target| / max(F_target, floor)`` [-], minus 1 on a
    safety termination (``res``: a core's step result with ``normal_force`` [N])."""
    r = -abs(res.normal_force - target_force) / max(target_force, floor)
    return float(r - (1.0 if res.terminated else 0.0))


class CoreEnv(gym.Env):
    """A Gymnasium env over a step-level core (``reset(seed, options)`` / ``step(action)``
    returning a result with ``observation()``, ``terminated``, ``truncated``, ``info``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def _check_render_mode(self, render_mode: str | None) -> None:
        """Before anything is built: the mode must be None or one of ``render_modes``."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            from ..errors import ConfigError

            raise ConfigError("render_mode", render_mode, f"None or one of {self.metadata['render_modes']}")

    def _init_render(self, render_mode: str | None, width: int, height: int, control_period_s: float) -> None:
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, int(round(1.0 / control_period_s)))}
        self._size = (int(height), int(width))
        self._renderer = None

    def _camera(self) -> tuple[np.ndarray, float, float, float]:
        """(look-at point [m], distance [m], azimuth [deg], elevation [deg])."""
        raise NotImplementedError

    def _obs(self, res) -> np.ndarray:
        return np.clip(res.observation(), self.observation_space.low, self.observation_space.high)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # one integer from the env's seeded generator seeds the core (its components spawn from it)
        core_seed = int(self.np_random.integers(0, 2**63 - 1))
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
        lookat, cam.distance, cam.azimuth, cam.elevation = self._camera()
        cam.lookat[:] = lookat
        self._renderer.update_scene(sim.data, camera=cam)
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.core.close()
