"""Nodule layouts for global palpation: sampled from a seed within stated ranges, or given.

A layout is a tuple of :class:`palpsim.tissue.spec.Nodule` in the phantom frame (origin at
the centre of the top surface). The sampler draws the count, then each nodule's diameter,
depth and lateral centre uniformly within :class:`LayoutRanges`, rejecting a draw that
leaves the footprint (with ``edge_margin``), reaches the base, or comes closer than
``min_gap`` to a nodule already placed; a layout that cannot be completed in
``max_tries`` draws is an error naming the ranges (never a silently smaller layout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, check_range
from ..tissue.spec import Nodule, PhantomSpec

__all__ = ["LayoutRanges", "sample_layout", "layout_phantom", "nodules_from_dicts"]


@dataclass(frozen=True)
class LayoutRanges:
    """Ranges of the layout sampler (SI).

    Defaults: the issue's ranges for tumour models in breast/prostate-like phantoms
    (assumed: 1-4 nodules of 3-15 mm, tops 3-8 mm below the surface); ``edge_margin`` keeps
    a nodule's edge 5 mm inside the footprint (the bonded side walls stiffen the surface
    near them); ``min_gap`` 2 mm between nodule surfaces (assumed: two nodules closer than
    that read as one to an 8 mm probe).
    """

    n_min: int = 1
    n_max: int = 4
    diameter_min: float = 3e-3
    diameter_max: float = 15e-3
    depth_min: float = 3e-3
    depth_max: float = 8e-3
    edge_margin: float = 5e-3
    min_gap: float = 2e-3
    max_tries: int = 10_000

    def __post_init__(self) -> None:
        if not (isinstance(self.n_min, int) and isinstance(self.n_max, int) and 0 <= self.n_min <= self.n_max <= 20):
            raise ConfigError("layout.n_min/n_max", (self.n_min, self.n_max), "integers 0 <= n_min <= n_max <= 20")
        check_range("layout.diameter_min", self.diameter_min, 0.0, 0.05, lo_inclusive=False, unit="m")
        check_range("layout.diameter_max", self.diameter_max, self.diameter_min, 0.05, unit="m")
        check_range("layout.depth_min", self.depth_min, 0.0, 0.05, lo_inclusive=False, unit="m")
        check_range("layout.depth_max", self.depth_max, self.depth_min, 0.05, unit="m")
        check_range("layout.edge_margin", self.edge_margin, 0.0, 0.05, unit="m")
        check_range("layout.min_gap", self.min_gap, 0.0, 0.05, unit="m")


def _fits(ph: PhantomSpec, n: Nodule, placed: list[Nodule], r: LayoutRanges) -> bool:
    if n.depth + n.diameter >= ph.thickness:
        return False
    if not ph.contains_xy(n.x, n.y, margin=0.5 * n.diameter + r.edge_margin):
        return False
    return all(math.dist(n.centre, m.centre) > 0.5 * (n.diameter + m.diameter) + r.min_gap for m in placed)


def sample_layout(rng: np.random.Generator, phantom: PhantomSpec, ranges: LayoutRanges | None = None,
                  material: str = "rtv615") -> tuple[Nodule, ...]:
    """Draw a non-overlapping layout inside ``phantom``'s footprint (its own nodules ignored)."""
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", rng, "a numpy.random.Generator")
    r = ranges or LayoutRanges()
    n = int(rng.integers(r.n_min, r.n_max + 1))
    if phantom.shape == "box":
        hx, hy = 0.5 * phantom.size_x, 0.5 * phantom.size_y
    else:
        hx = hy = 0.5 * phantom.diameter
    placed: list[Nodule] = []
    tries = 0
    while len(placed) < n:
        tries += 1
        if tries > r.max_tries:
            raise ConfigError("layout", f"{n} nodules in {r.max_tries} draws",
                              f"ranges that fit the {phantom.shape} footprint ({r})")
        d = float(rng.uniform(r.diameter_min, r.diameter_max))
        z = float(rng.uniform(r.depth_min, r.depth_max))
        x = float(rng.uniform(-hx, hx))
        y = float(rng.uniform(-hy, hy))
        cand = Nodule(d, z, x, y, material)
        if _fits(phantom, cand, placed, r):
            placed.append(cand)
    return tuple(placed)


def layout_phantom(phantom: PhantomSpec, nodules: tuple[Nodule, ...]) -> PhantomSpec:
    """``phantom`` with its nodules replaced by ``nodules`` (validated)."""
    from dataclasses import replace

    return replace(phantom, nodules=tuple(nodules))  # PhantomSpec validates itself


def nodules_from_dicts(items, material: str = "rtv615") -> tuple[Nodule, ...]:
    """``[{x_mm, y_mm, depth_mm, diameter_mm}, ...]`` (a campaign file's ``nodules``) -> Nodules [m]."""
    out = []
    need = ("x_mm", "y_mm", "depth_mm", "diameter_mm")
    for k, it in enumerate(items):
        if not isinstance(it, dict) or set(it) - set(need) - {"material"} or any(key not in it for key in need):
            raise ConfigError(f"nodules[{k}]", it, f"a table with keys {need} (and optional material)")
        out.append(Nodule(float(it["diameter_mm"]) * 1e-3, float(it["depth_mm"]) * 1e-3, float(it["x_mm"]) * 1e-3,
                          float(it["y_mm"]) * 1e-3, it.get("material", material)))
    return tuple(out)
