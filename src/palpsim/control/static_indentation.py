"""Seed 001 static (indentation-based) baseline: "the probe is indented 5 mm down into the
chosen location [...] The force is measured at this point and the corresponding stiffness
is calculated" (Konstantinova et al. 2017). Stiffness by eq. 2 (nu = 0.5, r = 4 mm)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..contact_theory import hertz_stiffness_konstantinova
from ..errors import check_range
from ..scenes.robotic_palpation import PROBE_RADIUS
from .limits import SEED001_LIMITS
from .ar_palpation import min_jerk
from .base import Command, Observation

__all__ = ["StaticIndentationConfig", "StaticIndentationController"]


@dataclass(frozen=True)
class StaticIndentationConfig:
    """Attributes (SI):
        depth: indentation [m] (paper: 5 mm).
        ramp_s: duration of the min-jerk move down [s] (assumed 2 s, 2.5 mm/s mean).
        hold_s: time at depth before the force is read [s] (assumed 120 ms, one AR loop).
        nu, radius: eq. 2 parameters (paper: 0.5, 4 mm).
        rate_hz: tick rate [Hz] (assumed 1 kHz).
    """

    depth: float = SEED001_LIMITS.static_depth_mm * 1e-3  # one source: palpsim.control.limits
    ramp_s: float = 2.0
    hold_s: float = 0.120
    nu: float = 0.5
    radius: float = PROBE_RADIUS  # the probe's sphere (compiled part model)
    rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        check_range("controller.depth", self.depth, 0.0, 30e-3, lo_inclusive=False, unit="m")
        check_range("controller.ramp_s", self.ramp_s, 0.0, 60.0, lo_inclusive=False, unit="s")
        check_range("controller.hold_s", self.hold_s, 0.0, 60.0, unit="s")
        check_range("controller.nu", self.nu, 0.0, 0.5, unit="-")
        check_range("controller.radius", self.radius, 0.0, 0.05, lo_inclusive=False, unit="m")
        check_range("controller.rate_hz", self.rate_hz, 1.0, 1000.0, unit="Hz")


class StaticIndentationController:
    """Indent to ``depth``, hold, read the force; ``E`` [Pa], ``force`` [N] and
    ``indentation`` [m] (kinematic) hold the result; ``done`` with reason ``"complete"``."""

    def __init__(self, config: StaticIndentationConfig | None = None) -> None:
        self.cfg = config or StaticIndentationConfig()
        self.rate_hz = self.cfg.rate_hz
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._t0 = math.nan
        self._done = False
        self.E = math.nan
        self.force = math.nan
        self.indentation = math.nan

    @property
    def done(self) -> bool:
        return self._done

    @property
    def reason(self) -> str:
        return "complete" if self._done else ""

    def tick(self, obs: Observation) -> Command:
        c = self.cfg
        if math.isnan(self._t0):
            self._t0 = obs.t
            self._xy = obs.setpoint[:2].copy()
        s = (obs.t - self._t0) / c.ramp_s
        state = {"depth_command": c.depth * min_jerk(s)}
        if not self._done and obs.t >= self._t0 + c.ramp_s + c.hold_s - 1e-9:
            self.force, self.indentation = obs.normal_force, obs.indentation
            self.E = float(hertz_stiffness_konstantinova(self.force, self.indentation, c.radius, c.nu))
            state["E"] = self.E
            self._done = True
        z = obs.contact_height - state["depth_command"]
        return Command(position=np.array([self._xy[0], self._xy[1], z]), state=state)
