"""Palpation planners: propose the next probe site from what has been measured.

One interface (:class:`Planner`) for every strategy, as :class:`palpsim.control.base.Controller`
is for the local controllers: ``reset(region, budget, rng)`` once per phantom, then
``propose(history)`` until it returns None; ``history`` is the list of
:class:`Probe` measured so far (site and value, e.g. an eq. 2 stiffness in Pa).

- :class:`RasterPlanner`: the baseline, a serpentine grid of ``budget`` sites over the region.
- :class:`GPPlanner`: Gaussian-process adaptive sampling in the spirit of Garg et al. 2016's
  ILS-UCB: a GP (scikit-learn, Matern 5/2 + white noise, hyper-parameters by marginal
  likelihood) on the measured values, and the next site maximises the level-set
  "straddle" acquisition ``beta * sigma(x) - |mu(x) - level|`` (Bryan et al. 2005) over a
  candidate grid, where ``level`` is the nodule threshold estimated from the data (``factor``
  x the median of the values: the median site is most likely nodule-free). The first
  ``n_init`` sites are a coarse raster.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError, check_range

__all__ = ["Region", "Probe", "Planner", "RasterPlanner", "GPPlanner", "raster_sites", "PLANNERS", "make_planner",
           "register_planner", "fit_gp"]


@dataclass(frozen=True)
class Region:
    """The rectangle of the top surface to search, phantom frame [m]."""

    x0: float
    x1: float
    y0: float
    y1: float

    def __post_init__(self) -> None:
        if not (self.x1 > self.x0 and self.y1 > self.y0):
            raise ConfigError("region", (self.x0, self.x1, self.y0, self.y1), "x1 > x0 and y1 > y0 [m]")

    def grid(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates (xs, ys) of a grid of about ``spacing`` [m]."""
        nx = max(1, int(round((self.x1 - self.x0) / spacing)))
        ny = max(1, int(round((self.y1 - self.y0) / spacing)))
        xs = self.x0 + (np.arange(nx) + 0.5) * (self.x1 - self.x0) / nx
        ys = self.y0 + (np.arange(ny) + 0.5) * (self.y1 - self.y0) / ny
        return xs, ys


@dataclass(frozen=True)
class Probe:
    """One local measurement: site (x, y) [m] and its value (stiffness [Pa] or similar)."""

    x: float
    y: float
    value: float


@runtime_checkable
class Planner(Protocol):
    """Proposes probe sites. ``propose`` returns (x, y) [m] or None when done."""

    def reset(self, region: Region, budget: int, rng: np.random.Generator) -> None: ...

    def propose(self, history: list[Probe]) -> tuple[float, float] | None: ...


def raster_sites(region: Region, n: int) -> np.ndarray:
    """(n, 2) serpentine grid with about the region's aspect ratio, exactly ``n`` sites
    (the last row may be partial)."""
    if n < 1:
        raise ConfigError("budget", n, ">= 1")
    w, h = region.x1 - region.x0, region.y1 - region.y0
    nx = max(1, int(round(math.sqrt(n * w / h))))
    ny = int(math.ceil(n / nx))
    xs = region.x0 + (np.arange(nx) + 0.5) * w / nx
    ys = region.y0 + (np.arange(ny) + 0.5) * h / ny
    pts = []
    for j, y in enumerate(ys):
        row = xs if j % 2 == 0 else xs[::-1]
        pts.extend((x, y) for x in row)
    return np.array(pts[:n])


class RasterPlanner:
    """``budget`` sites on a serpentine grid over the region (the baseline)."""

    name = "raster"

    def reset(self, region: Region, budget: int, rng: np.random.Generator) -> None:
        self._sites = raster_sites(region, budget)

    def propose(self, history: list[Probe]) -> tuple[float, float] | None:
        k = len(history)
        return None if k >= len(self._sites) else (float(self._sites[k, 0]), float(self._sites[k, 1]))


def fit_gp(history: list[Probe], length_scale: float, rng_seed: int = 0):
    """A GaussianProcessRegressor fitted to the probes (values normalised)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    X = np.array([[p.x, p.y] for p in history])
    y = np.array([p.value for p in history], float)
    kern = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(length_scale=length_scale,
                                                     length_scale_bounds=(0.2 * length_scale, 10 * length_scale),
                                                     nu=2.5) + WhiteKernel(1e-2, (1e-6, 1.0))
    gp = GaussianProcessRegressor(kern, normalize_y=True, n_restarts_optimizer=2, random_state=rng_seed)
    with warnings.catch_warnings():
        # a hyper-parameter at its bound (e.g. noise-free values) is a fit, not a failure
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(X, y)
    return gp


class GPPlanner:
    """GP level-set sampling (straddle acquisition); see the module docstring.

    Args:
        n_init: sites of the initial coarse raster.
        beta: weight of the posterior std in the acquisition (Bryan et al.: 1.96).
        factor: level = factor x median of the measured values (the nodule threshold;
            1.3 is the detection rule of the seed 001 reports, assumed).
        length_scale: prior GP length scale [m] (about a nodule radius; assumed 5 mm).
        candidate_spacing: candidate grid spacing [m].
    """

    name = "gp"

    def __init__(self, n_init: int = 6, beta: float = 1.96, factor: float = 1.3, length_scale: float = 5e-3,
                 candidate_spacing: float = 1e-3) -> None:
        if not isinstance(n_init, int) or n_init < 2:
            raise ConfigError("gp.n_init", n_init, "an integer >= 2")
        self.n_init = n_init
        self.beta = check_range("gp.beta", beta, 0.0, 10.0, unit="(dimensionless)")
        self.factor = check_range("gp.factor", factor, 1.0, 10.0, lo_inclusive=False, unit="(dimensionless)")
        self.length_scale = check_range("gp.length_scale", length_scale, 1e-4, 0.05, unit="m")
        self.spacing = check_range("gp.candidate_spacing", candidate_spacing, 1e-4, 0.01, unit="m")

    def reset(self, region: Region, budget: int, rng: np.random.Generator) -> None:
        self.region, self.budget, self.rng = region, int(budget), rng
        self._level = None
        self._init = raster_sites(region, min(self.n_init, self.budget))
        xs, ys = region.grid(self.spacing)
        gx, gy = np.meshgrid(xs, ys)
        self._cand = np.column_stack([gx.ravel(), gy.ravel()])

    def set_level(self, level: float | None) -> None:
        """Sample the boundary of ``level`` [same unit as the values] instead of ``factor`` x
        the median (the ``global_palpation`` trial passes its detection rule's threshold).
        Call after :meth:`reset`; None restores the median rule."""
        self._level = None if level is None else check_range("gp.level", level, 0.0, None, lo_inclusive=False)

    def level(self, history: list[Probe]) -> float:
        if getattr(self, "_level", None) is not None:
            return self._level
        return self.factor * float(np.median([p.value for p in history]))

    def propose(self, history: list[Probe]) -> tuple[float, float] | None:
        k = len(history)
        if k >= self.budget:
            return None
        if k < len(self._init):
            return float(self._init[k, 0]), float(self._init[k, 1])
        gp = fit_gp(history, self.length_scale, int(self.rng.integers(0, 2**31 - 1)))
        mu, sd = gp.predict(self._cand, return_std=True)
        acq = self.beta * sd - np.abs(mu - self.level(history))
        done = np.array([[p.x, p.y] for p in history])
        # never re-probe a site (within half a candidate spacing)
        d2 = ((self._cand[:, None, :] - done[None, :, :]) ** 2).sum(-1).min(axis=1)
        acq[d2 < (0.5 * self.spacing) ** 2] = -np.inf
        i = int(np.argmax(acq))
        return float(self._cand[i, 0]), float(self._cand[i, 1])


PLANNERS: dict[str, type] = {"raster": RasterPlanner, "gp": GPPlanner}


def register_planner(name: str, cls: type, replace: bool = False) -> None:
    """Make ``cls`` (a :class:`Planner` with a no-argument constructor) available as
    ``strategy = name`` in ``global_palpation`` campaigns (list its module under the
    campaign's ``imports``, so every worker registers it)."""
    if not name or not name.replace("_", "").isalnum():
        raise ConfigError("planner name", name, "letters, digits and '_'")
    if name in PLANNERS and PLANNERS[name] is not cls and not replace:
        raise ConfigError("planner name", name, "a name not registered yet (or replace=True)")
    PLANNERS[name] = cls


def make_planner(name: str, **kw) -> Planner:
    """A planner by name (``raster``, ``gp`` or one registered with :func:`register_planner`)."""
    if name not in PLANNERS:
        raise ConfigError("strategy", name, f"one of {sorted(PLANNERS)}")
    planner = PLANNERS[name](**kw)
    if not isinstance(planner, Planner):
        raise ConfigError("strategy", name, "a class with reset(region, budget, rng) and propose(history)")
    return planner
