"""Trial kind ``global_palpation``: find the nodules of a phantom with a planner of probe sites.

One trial = one phantom (a box of silicone with a seeded or given nodule layout) searched
with one strategy (``raster`` or ``gp``, :mod:`palpsim.search.planners`) within a probe
budget. Each probe is a static indentation of the seed 001 probe (8 mm sphere) to
``depth_mm`` at the proposed site: the FE contact solve (frictionless, long-term modulus:
the static baseline of seed 001 reads the relaxed tissue), its normal force read through
the Nano17 model (noise, 1/320 N quantisation, MA-21), and seed 001's eq. 2 stiffness
``E = 3 F (1 + nu) / (8 d sqrt(R d))`` with nu = 0.5 as the value the planner sees.

The phantom's FE model is factorised once per trial on a mesh refined over the whole search
region (or not at all when the worker's previous trial had the same phantom and mesh); each
new site's contact operators come from that factorisation
(:class:`palpsim.tissue.sites.SiteCondenser`), vertical-load columns only (the probe is
frictionless on the reference geometry). After the last probe a GP map of the values
over a 1 mm grid is thresholded at ``level_factor`` x the median probe value, its connected
components are the detected nodules, and :func:`palpsim.search.metrics.evaluate` scores
them against the true layout (cells inside a nodule's lateral disc).

The robot is not simulated here (the probe is placed kinematically at each site): what a
global strategy needs from a probe is its stiffness reading; the arm's dynamics and the
local controllers are seed 001's trial kind. A probe with the AR palpation as the local
measurement is not implemented yet.
"""

from __future__ import annotations

import functools
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..campaign.trials import TrialContext, TrialParams, TrialResult, merge_case, register_trial_kind
from ..contact_theory import hertz_stiffness_konstantinova

__all__ = ["GlobalPalpationParams", "NoduleParams", "run_global_palpation", "measure_site"]



@functools.lru_cache(maxsize=1)
def probe_radius() -> float:
    """Radius [m] of seed 001's spherical indenter, from the compiled part model
    (models/probe_sphere8mm: the 8 mm sphere of the paper)."""
    from ..scenes._common import load_part

    return float(load_part("probe_sphere8mm").compile().geom("sphere").size[0])


class NoduleParams(BaseModel):
    """An explicit nodule (phantom frame, mm)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    x_mm: float
    y_mm: float
    depth_mm: float = Field(gt=0, description="top below the surface [mm]")
    diameter_mm: float = Field(gt=0, le=30)


class GlobalPalpationParams(TrialParams):
    layout_seed: int = Field(0, ge=0, description="seed of the nodule layout (ignored when nodules are given)")
    nodules: list[NoduleParams] | None = Field(None, description="explicit layout; overrides the sampler")
    strategy: str = Field("raster", description="planner of probe sites: raster, gp, or one registered with "
                          "palpsim.search.register_planner (module listed in the campaign's imports)")
    budget: int = Field(20, ge=4, le=400, description="probes per phantom")
    size_mm: float = Field(60.0, ge=30, le=120, description="box footprint side [mm] (square)")
    thickness_mm: float = Field(30.0, ge=15, le=60, description="box thickness [mm]")
    material: Literal["rtv6166", "gelatin_18kPa", "gelatin_38kPa", "gelatin_83kPa"] = "rtv6166"
    margin_mm: float = Field(8.0, ge=4, le=20, description="search region inset from the box edge [mm]")
    depth_mm: float = Field(2.0, gt=0, le=6, description="static indentation depth per probe [mm]")
    contact_radius_mm: float = Field(3.5, ge=2, le=8, description="candidate-node radius per site [mm] "
                                     "(Hertz contact radius at 2 mm: 2.8 mm)")
    mesh_size_mm: float = Field(1.5, ge=0.5, le=4, description="element size over the search region [mm]")
    level_factor: float = Field(1.3, gt=1, le=5, description="detection level = factor x median probe value")
    noise_scale: float = Field(1.0, ge=0, le=20, description="Nano17 noise in resolution counts")

    @field_validator("strategy")
    @classmethod
    def _known_strategy(cls, v: str) -> str:
        from ..search import PLANNERS

        if v not in PLANNERS:
            raise ValueError(f"one of {sorted(PLANNERS)} (or a planner registered by a module in imports)")
        return v

    @model_validator(mode="before")
    @classmethod
    def _case(cls, data):
        """``case = {layout_seed = ..., strategy = ...}``: chosen combinations in a sweep."""
        return merge_case(data, {"layout_seed", "nodules", "strategy", "budget"})


def _phantom(p: GlobalPalpationParams):
    from ..search import LayoutRanges, layout_phantom, nodules_from_dicts, sample_layout
    from ..tissue.spec import PhantomSpec

    s = p.size_mm * 1e-3
    base = PhantomSpec(shape="box", size_x=s, size_y=s, thickness=p.thickness_mm * 1e-3, material=p.material)
    if p.nodules is not None:
        nods = nodules_from_dicts([n.model_dump() for n in p.nodules])
    else:
        nods = sample_layout(np.random.default_rng(p.layout_seed), base, LayoutRanges())
    return layout_phantom(base, nods)


def measure_site(condenser, spec, site, p: GlobalPalpationParams, ft) -> tuple[float, float, float]:
    """One static probe at ``site`` (x, y) [m]: (E [Pa], Nano17 normal force [N], FE force [N])."""
    from ..tissue import MeshSpec, SphereProbe
    from ..tissue.phantom import ContactOptions, Phantom

    rc = p.contact_radius_mm * 1e-3
    ops = condenser.operators(site, rc, loads="z")  # frictionless: vertical loads only (exact, see loads)
    ms = MeshSpec(size_local=p.mesh_size_mm * 1e-3, contact_radius=rc, sites=(tuple(site),))
    R = probe_radius()
    ph = Phantom(spec, SphereProbe(R), ms, ContactOptions(friction=0.0, viscoelastic=False), fe=ops)
    d = p.depth_mm * 1e-3
    n = 10
    for k in range(1, n + 1):  # quasi-static ramp (the active set grows step by step)
        res = ph.step([site[0], site[1], R - d * k / n])
    f_true = float(res.force_on_probe[2])
    ft.reset()
    for k in range(ft.filter_span or 1):  # the probe held: one filter span of samples of the true wrench
        ft.sample(k * ft.period_s, np.array([0.0, 0.0, -f_true, 0.0, 0.0, 0.0]))
    f_meas = float(-ft.latest.force[2])
    E = float(np.ravel(hertz_stiffness_konstantinova(max(f_meas, 0.0), d, R))[0])
    return E, f_meas, f_true


_CONDENSER: dict = {}  # the last condenser of this worker process (see _condenser)


def _condenser(spec, mesh):
    """The SiteCondenser of ``spec`` on ``mesh``, reused when this process's previous trial
    had the same phantom and mesh (a campaign runs each layout with several strategies and
    budgets: the factorisation is the same). Returns (condenser, reused)."""
    from ..tissue.sites import SiteCondenser

    key = f"{spec.key()}_{mesh.key()}"
    old = _CONDENSER.get("sc")
    if old is not None and old.key() == key:
        return old, True
    _CONDENSER.clear()
    if old is not None:
        old.close()
    sc = SiteCondenser(spec, mesh)
    _CONDENSER["sc"] = sc
    return sc, False


def run_global_palpation(p: GlobalPalpationParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ..search import Probe, Region, detect, evaluate, make_planner, stiffness_map, truth_mask
    from ..sensors.ft import FTSensor
    from ..tissue.sites import region_mesh

    t0 = time.perf_counter()
    spec = _phantom(p)
    h = 0.5 * p.size_mm * 1e-3 - p.margin_mm * 1e-3
    region = Region(-h, h, -h, h)
    condenser, reused = _condenser(spec, region_mesh((-h, h, -h, h), p.mesh_size_mm * 1e-3))
    t_fact = time.perf_counter() - t0
    plan_rng, ft_rng = rng.spawn(2)
    ft = FTSensor("nano17", 1000.0, p.noise_scale, rng=ft_rng, filter_span=21)
    planner = make_planner(p.strategy)
    planner.reset(region, p.budget, plan_rng)
    hist: list[Probe] = []
    rec = ctx.rerun if ctx.rerun is not None and getattr(ctx.rerun, "enabled", False) else None
    if rec is not None:
        rec.log_points("world/nodules", np.array([[n.x, n.y, n.centre[2]] for n in spec.nodules]).reshape(-1, 3),
                       radii=[0.5 * n.diameter for n in spec.nodules], static=True)
    f_meas, f_true, site_s, solve_s, solve_cpu, probe_s, plan_s = [], [], [], [], [], [], []
    try:
        while True:
            tp = time.perf_counter()
            site = planner.propose(hist)
            plan_s.append(time.perf_counter() - tp)
            if site is None:
                break
            tp = time.perf_counter()
            E, fm, fe = measure_site(condenser, spec, site, p, ft)
            probe_s.append(time.perf_counter() - tp - condenser.last_site_s)
            site_s.append(condenser.last_site_s)
            solve_s.append(condenser.last_solve_s)
            solve_cpu.append(condenser.last_solve_cpu_s)
            hist.append(Probe(site[0], site[1], E))
            f_meas.append(fm)
            f_true.append(fe)
            if rec is not None:  # each probe as it happens (time axis: probe index)
                rec.set_time(float(len(hist)))
                rec.log_points("world/probes", np.array([[q.x, q.y, 0.0] for q in hist]), radii=0.5e-3)
                rec.log_scalar("probe/E_kPa", E / 1e3)
    except BaseException:
        _CONDENSER.clear()  # a failed trial does not leave its factorisation to the next
        condenser.close()
        raise
    tm = time.perf_counter()
    xs, ys, mu, sd = stiffness_map(hist, region)
    level = p.level_factor * float(np.median([q.value for q in hist]))
    dets = detect(mu, xs, ys, level)
    if rec is not None:  # the map over the search region, 8-bit grey (min..max of the mean)
        lo, hi = float(mu.min()), float(mu.max())
        rec.log_image("map/E_mean", (255 * (mu - lo) / max(hi - lo, 1e-9)).astype(np.uint8)[::-1], static=True)
        rec.log_text("map/range", f"E {lo / 1e3:.1f} .. {hi / 1e3:.1f} kPa; level {level / 1e3:.1f} kPa")
    m = evaluate(dets, list(spec.nodules), mu > level, truth_mask(spec.nodules, xs, ys))
    map_s = time.perf_counter() - tm
    res = TrialResult()
    res.attrs.update(strategy=p.strategy, n_nodules=len(spec.nodules), layout_seed=p.layout_seed,
                     measurement="static FE indentation, Nano17 model, eq. 2 (nu = 0.5)")
    res.add("estimator/probes/x", np.array([q.x for q in hist]), "m")
    res.add("estimator/probes/y", np.array([q.y for q in hist]), "m")
    res.add("estimator/probes/E", np.array([q.value for q in hist]), "Pa", description="eq. 2 stiffness per probe")
    res.add("estimator/probes/force", np.array(f_meas), "N", description="Nano17 normal force (MA-21)")
    res.add("ground_truth/probes/force", np.array(f_true), "N", description="FE normal force")
    res.add("estimator/map/x", xs, "m")
    res.add("estimator/map/y", ys, "m")
    res.add("estimator/map/E_mean", mu, "Pa", description="GP posterior mean of the probe values")
    res.add("estimator/map/E_std", sd, "Pa", description="GP posterior std")
    res.add("estimator/detections", np.array([[d.x, d.y, d.diameter] for d in dets]).reshape(-1, 3), "m",
            description="detected nodules: x, y, equivalent diameter")
    res.add("ground_truth/nodules", np.array([[n.x, n.y, n.depth, n.diameter] for n in spec.nodules]).reshape(-1, 4),
            "m", description="true nodules: x, y, depth of the top, diameter")
    res.add("ground_truth/map/nodule", truth_mask(spec.nodules, xs, ys).astype(np.int8), "1")
    nan = float("nan")
    for k in ("sensitivity", "specificity", "nodule_sensitivity"):
        res.add_scalar(k, nan if m[k] is None else m[k], "1")
    res.add_scalar("localisation_error_mm", nan if m["localisation_error_mm"] is None else m["localisation_error_mm"],
                   "mm")
    for k in ("n_found", "n_nodules", "n_false"):
        res.add_scalar(k, m[k], "1")
    res.add_scalar("probes", len(hist), "1")
    res.add_scalar("level_Pa", level, "Pa")
    res.add_scalar("factor_s", condenser.factor_s, "s")
    res.add_scalar("site_prepare_s_median", float(np.median(site_s)), "s")
    res.add_scalar("factor_reused", int(reused), "1")  # 1: this worker's previous trial factorised it
    res.add_scalar("setup_s", t_fact, "s")  # phantom, assembly (or cache load) and factorisation in this trial
    res.add_scalar("site_prepare_s_total", float(np.sum(site_s)), "s")
    res.add_scalar("site_solve_s_median", float(np.median(solve_s)), "s")  # the PARDISO solve alone
    res.add_scalar("site_solve_cpu_s_median", float(np.median(solve_cpu)), "s")  # its CPU time (load-independent-ish)
    res.add_scalar("factorise_s", 0.0 if reused else condenser.factorise_s, "s")  # PARDISO, in this trial
    res.add_scalar("probe_s_total", float(np.sum(probe_s)), "s")  # contact solves, Nano17 model, eq. 2
    res.add_scalar("plan_s_total", float(np.sum(plan_s)), "s")  # the planner (GP fits for gp)
    res.add_scalar("map_s", map_s, "s")  # final GP map, detection, metrics
    res.add_scalar("factor_MB", nan if condenser.factor_bytes is None else condenser.factor_bytes / 1e6, "MB")
    res.add_scalar("n_dofs", condenser.n_dofs, "1")
    res.add_scalar("sim_time_s", 0.0, "s")  # quasi-static probes: no simulated time
    res.add_scalar("wall_s", time.perf_counter() - t0, "s")
    return res


def _estimate_s(p: GlobalPalpationParams) -> float:
    """Wall time of one trial [s] on the shared 2-core machine (load 4-5), from measurements
    (docs/global_palpation.md "Measured"): DOFs ~ 16.7 k + 0.102 k x (search side / mesh)^2
    (31 k at 40 mm / 2 mm, 104.5 k at 60 mm / 1.5 mm); a site's vertical-load solve costs
    18 ms CPU per candidate node at 104.5 k DOFs, scaling as DOFs^1.3, x 2.2 for the load;
    setup 8 s + 0.5 s per k DOF (the factorisation every trial, the mesh and assembly once per
    layout, shared through the disk cache by its ~4 trials); GP planning 0.45 s per probe."""
    h = p.mesh_size_mm
    n_k = 16.7 + 0.102 * (p.size_mm - 2.0 * p.margin_mm) ** 2 / h**2
    nc = 1.17 * np.pi * p.contact_radius_mm**2 / (0.5 * h) ** 2
    site = 2.2 * 0.018 * (n_k / 104.5) ** 1.3 * nc
    plan = 0.45 if p.strategy != "raster" else 0.0
    return 8.0 + 0.5 * n_k + p.budget * (site + plan)


register_trial_kind(
    "global_palpation", GlobalPalpationParams, run_global_palpation, estimate_s=_estimate_s,
    estimate_bytes=lambda p, record: 2e5,
    description="find the nodules of a seeded phantom layout with a probe-site planner (raster or GP)",
)
