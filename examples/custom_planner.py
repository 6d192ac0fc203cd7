"""A user's own palpation planner, plugged into the ``global_palpation`` trial kind.

``HillClimbPlanner`` probes a coarse raster first, then keeps probing around the stiffest
site found so far on a shrinking ring (a greedy local search: fast on one nodule, blind to
a second one). Register it under a name and list this module in a campaign's ``imports``::

    trial = "global_palpation"
    imports = ["custom_planner"]          # this file on PYTHONPATH (e.g. the campaign folder)
    [sweep]
    strategy = ["raster", "hill_climb"]

Any class with ``reset(region, budget, rng)`` and ``propose(history) -> (x, y) | None`` works.
"""

from __future__ import annotations

import math

import numpy as np

from palpsim.search import Probe, Region, raster_sites, register_planner


class HillClimbPlanner:
    def __init__(self, n_init: int = 9, ring0: float = 6e-3, shrink: float = 0.7) -> None:
        self.n_init, self.ring0, self.shrink = n_init, ring0, shrink

    def reset(self, region: Region, budget: int, rng: np.random.Generator) -> None:
        self.region, self.budget, self.rng = region, budget, rng
        self.init = raster_sites(region, min(self.n_init, budget))

    def propose(self, history: list[Probe]) -> tuple[float, float] | None:
        k = len(history)
        if k >= self.budget:
            return None
        if k < len(self.init):
            return float(self.init[k, 0]), float(self.init[k, 1])
        best = max(history, key=lambda p: p.value)
        j = k - len(self.init)
        r = self.ring0 * self.shrink ** (j // 6)  # six sites per ring, then a smaller ring
        a = 2 * math.pi * (j % 6) / 6 + self.rng.uniform(0, 0.5)
        x = min(max(best.x + r * math.cos(a), self.region.x0), self.region.x1)
        y = min(max(best.y + r * math.sin(a), self.region.y0), self.region.y1)
        return x, y


register_planner("hill_climb", HillClimbPlanner, replace=True)
