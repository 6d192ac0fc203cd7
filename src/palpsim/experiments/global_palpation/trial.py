"""Trial kind ``global_palpation``: find the nodules of a phantom with a planner of probe sites.

One trial = one phantom (a box of silicone with a seeded or given nodule layout) searched
with one strategy (``raster`` or ``gp``, :mod:`palpsim.search.planners`) within a probe
budget. The local measurement per site (``measurement``):

- ``static`` (default): the seed 001 probe (8 mm sphere) indents ``depth_mm`` at the site,
  placed kinematically: the FE contact solve (frictionless, long-term modulus: the static
  baseline of seed 001 reads the relaxed tissue), its normal force read through the Nano17
  model (noise, 1/320 N quantisation, MA-21), and seed 001's eq. 2 stiffness
  ``E = 3 F (1 + nu) / (8 d sqrt(R d))`` with nu = 0.5 as the value the planner sees.
- ``ar``: seed 001's AR palpation (combined mode) by the simulated arm at the site, with
  friction and Prony relaxation, for ``ar_duration_s``; the value is the mean eq. 2
  stiffness of its resolved iterations (:func:`measure_site_ar`).

The phantom's FE model is factorised once per layout in a worker (the campaign runner gives
a worker the next trial of the layout it holds: the kind's ``affinity``); each new site's
contact operators come from that factorisation (:class:`palpsim.tissue.sites.SiteCondenser`):
for ``static`` by forward substitutions only, vertical loads and displacements
(``loads="zz"``); for ``ar`` every load column. After the last probe a GP map of the values
over a 1 mm grid is thresholded by the detection rule (``detection``): ``reference`` (default)
detects the cells whose stiffness exceeds the nodule-free layer's contact-theory reading
with one-sided confidence Phi(``detection_z``), :func:`palpsim.search.reference_mask`;
``median`` is session 3-4's ``level_factor`` x the median probe value. Connected components
are the detected nodules, and :func:`palpsim.search.metrics.evaluate` scores them against the
true layout (cells inside a nodule's lateral disc).
"""

from __future__ import annotations

import functools
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ...campaign.trials import TrialContext, TrialParams, TrialResult, merge_case, register_trial_kind
from ...contact_theory import hertz_stiffness_konstantinova
from ...errors import ConfigError

__all__ = ["GlobalPalpationParams", "NoduleParams", "run_global_palpation", "measure_site", "reference_stiffness",
           "REFERENCE_UNCERTAINTY"]



REFERENCE_UNCERTAINTY = 0.085
"""Relative uncertainty [-] of the nodule-free reference of the 'reference' detection rule
(:func:`reference_stiffness`): the RMS deviation of the eq. 2 readings of a nodule-free FE box
from contact theory over the search region, measured with this trial's probe (20 sites on a
5 x 4 grid to the region's edges, FE force; docs/global_palpation.md): 40 x 40 x 20 mm at 2 mm,
FE / theory 0.864-0.990 (median 0.918: the free side walls 8 mm from the region's edge
soften it), RMS deviation 0.085. Measured once on nodule-free phantoms, not chosen from any
detection result."""


@functools.lru_cache(maxsize=1)
def probe_radius() -> float:
    """Radius [m] of seed 001's spherical indenter, from the compiled part model
    (models/probe_sphere8mm: the 8 mm sphere of the paper)."""
    from ...scenes._common import load_part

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
    detection: Literal["reference", "median"] = Field(
        "reference", description="detection rule: 'reference' (a cell is nodule when the GP map exceeds the "
        "nodule-free layer's contact-theory stiffness with one-sided confidence Phi(detection_z), "
        "palpsim.search.reference_mask) or 'median' (mean above level_factor x the median probe value: "
        "session 3-4's rule, kept for comparison)")
    detection_z: float = Field(1.96, gt=0, le=10, description="z of the 'reference' rule (1.96: 97.5 % one-sided)")
    reference_uncertainty: float = Field(
        REFERENCE_UNCERTAINTY, ge=0, le=1, description="relative uncertainty of the nodule-free reference [-] "
        "(default: the largest FE-vs-theory deviation measured on nodule-free boxes, see REFERENCE_UNCERTAINTY)")
    level_factor: float = Field(1.3, gt=1, le=5, description="'median' rule: level = factor x median probe value")
    measurement: Literal["static", "ar"] = Field(
        "static", description="local measurement per probed site: 'static' (a quasi-static frictionless "
        "indentation to depth_mm, eq. 2 of its Nano17 force) or 'ar' (seed 001's AR palpation by the arm, "
        "combined mode, friction and Prony relaxation: the mean of its resolved eq. 2 iterations)")
    ar_duration_s: float = Field(4.0, gt=0, le=60, description="'ar': palpation time per site after touch [s] "
                                 "(seed 001: 55 s; assumed 4 s: ~12 AR iterations of 0.3 s)")
    ar_contact_radius_mm: float = Field(6.0, ge=3, le=10, description="'ar': candidate radius [mm] (seed 001's 6 mm: "
                                        "the Hertz contact radius at its 5.75 mm deepest command is 4.8 mm)")
    friction: float = Field(0.5, ge=0, le=2, description="'ar': Coulomb mu silicone/steel [-] (seed 001: assumed 0.5)")
    noise_scale: float = Field(1.0, ge=0, le=20, description="Nano17 noise in resolution counts")

    @field_validator("strategy")
    @classmethod
    def _known_strategy(cls, v: str) -> str:
        from ...search import PLANNERS

        if v not in PLANNERS:
            raise ValueError(f"one of {sorted(PLANNERS)} (or a planner registered by a module in imports)")
        return v

    @model_validator(mode="before")
    @classmethod
    def _case(cls, data):
        """``case = {layout_seed = ..., strategy = ...}``: chosen combinations in a sweep."""
        return merge_case(data, {"layout_seed", "nodules", "strategy", "budget"})


def _phantom(p: GlobalPalpationParams):
    from ...search import LayoutRanges, layout_phantom, nodules_from_dicts, sample_layout
    from ...tissue.spec import PhantomSpec

    s = p.size_mm * 1e-3
    base = PhantomSpec(shape="box", size_x=s, size_y=s, thickness=p.thickness_mm * 1e-3, material=p.material)
    if p.nodules is not None:
        nods = nodules_from_dicts([n.model_dump() for n in p.nodules])
    else:
        nods = sample_layout(np.random.default_rng(p.layout_seed), base, LayoutRanges())
    return layout_phantom(base, nods)


def reference_stiffness(p: GlobalPalpationParams) -> float:
    """The eq. 2 stiffness [Pa] a nodule-free phantom of ``p`` reads by contact theory (the
    exact sphere of Sneddon x Dimitriadis's bonded layer for the matrix's long-term E and
    nu, :func:`palpsim.contact_theory.homogeneous_eq2_stiffness`): 16.01 kPa for the 60 x
    30 mm RTV6166 box, 16.98 kPa for the 40 x 20 mm one (8 mm sphere, 2 mm)."""
    from ...contact_theory import homogeneous_eq2_stiffness
    from ...materials import get_material

    m = get_material(p.material)
    return homogeneous_eq2_stiffness(m.E, m.nu, probe_radius(), p.depth_mm * 1e-3, p.thickness_mm * 1e-3)


def measure_site(condenser, spec, site, p: GlobalPalpationParams, ft) -> tuple[float, float, float]:
    """One static probe at ``site`` (x, y) [m]: (E [Pa], Nano17 normal force [N], FE force [N])."""
    from ...tissue import MeshSpec, SphereProbe
    from ...tissue.phantom import ContactOptions, Phantom

    rc = p.contact_radius_mm * 1e-3
    ops = condenser.operators(site, rc, loads="zz")  # frictionless: vertical loads and displacements (see loads)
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


def measure_site_ar(condenser, spec, site, p: GlobalPalpationParams, ft, rng: np.random.Generator, scene_cache: dict):
    """Seed 001's AR palpation at ``site`` (x, y) [m] by the simulated arm: (E [Pa], Nano17
    normal force at the end [N], FE normal force at the end [N]).

    The scene is the seed 001 rig (Fanuc arm, Nano17, 8 mm sphere) over this trial's box
    (built once per trial, ``scene_cache``); the site's operators come from the condenser with
    every load column (friction, ``solve="forward"``) within ``ar_contact_radius_mm``; the
    controller is seed 001's ``combined`` AR palpation with its defaults
    (:func:`palpsim.trials.konstantinova2017.make_controller`), run for ``ar_duration_s``
    after touch. E = the mean eq. 2 stiffness of its iterations in resolved contact
    (:func:`~palpsim.trials.konstantinova2017.resolved_depth`, the force resolution), or of
    all finite ones when none is resolved; NaN is an error (no usable iteration)."""
    from ...control.base import RunnerConfig, run_controller
    from ...errors import SimulationDiverged
    from ...scenes.robotic_palpation import arm_kinematics, build_robotic_palpation
    from ...sim import Simulation
    from ...tissue import MeshSpec, SphereProbe
    from ...tissue.phantom import ContactOptions, Phantom
    from ..konstantinova2017.trial import KonstantinovaParams, make_controller, resolved_depth

    rc = p.ar_contact_radius_mm * 1e-3
    ops = condenser.operators(site, rc, loads="xyz", solve="forward")
    if "scene" not in scene_cache:
        scene_cache["scene"] = build_robotic_palpation(spec, mini40=False, sites=[tuple(site)])
        scene_cache["kin"] = arm_kinematics()
    scene = scene_cache["scene"]
    kp = KonstantinovaParams(location="none", strategy="combined", duration_s=p.ar_duration_s,
                             mesh_size_mm=p.mesh_size_mm, contact_radius_mm=p.ar_contact_radius_mm,
                             friction=p.friction, noise_scale=p.noise_scale)
    ms = MeshSpec(size_local=p.mesh_size_mm * 1e-3, contact_radius=rc, sites=(tuple(site),))
    ph = Phantom(spec, SphereProbe(probe_radius()), ms, ContactOptions(friction=p.friction, viscoelastic=True), fe=ops)
    sim = Simulation(scene, phantom=ph)
    try:
        ctrl = make_controller(kp)
        cfg = RunnerConfig(max_indentation=kp.max_indentation_mm * 1e-3, force_limit=kp.force_limit_N)
        ft.reset()
        log = run_controller(sim, ctrl, kp.duration_s, {"nano17": ft}, scene_cache["kin"], site_xy=tuple(site),
                             rng=rng, config=cfg)
    finally:
        sim.close()
    it = ctrl.iterations
    E = np.array([i.E for i in it], float)
    ind = np.array([i.indentation for i in it], float)
    frc = np.array([i.force for i in it], float)
    ok = np.isfinite(E)
    res_ok = ok & (ind >= resolved_depth(p.mesh_size_mm * 1e-3, probe_radius())) & \
        (frc >= float(ft.calibration.force_resolution_N[2]))
    use = res_ok if res_ok.any() else ok
    if not use.any():
        raise SimulationDiverged(f"AR palpation at ({site[0]:.4g}, {site[1]:.4g}) m gave no finite eq. 2 iteration "
                                 f"(stop: {log.reason})")
    return float(E[use].mean()), float(-ft.latest.force[2]), float(log.ground_truth["force"][-1, 2])


_CONDENSER: dict = {}  # the last condenser of this worker process (see _condenser)


def _condenser(spec, mesh):
    """The SiteCondenser of ``spec`` on ``mesh``, reused when this process's previous trial
    had the same phantom and mesh (a campaign runs each layout with several strategies and
    budgets: the factorisation is the same). Returns (condenser, reused)."""
    from ...tissue.sites import SiteCondenser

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


def map_surface_mesh(xs: np.ndarray, ys: np.ndarray, values: np.ndarray, lift: float = 0.0):
    """A map on the grid ``xs`` (nx,), ``ys`` (ny,) [m] as a coloured triangle mesh over the top
    surface: (vertices (ny nx, 3) [m] at z = ``lift``, triangles (2 (ny-1)(nx-1), 3), per-vertex
    RGB uint8 on a blue (min) -> yellow (max) ramp of ``values`` (ny, nx))."""
    xs, ys, v = np.asarray(xs, float), np.asarray(ys, float), np.asarray(values, float)
    nx, ny = len(xs), len(ys)
    if v.shape != (ny, nx):
        raise ConfigError("values", v.shape, f"shape (len(ys), len(xs)) = ({ny}, {nx})")
    gx, gy = np.meshgrid(xs, ys)
    verts = np.column_stack([gx.ravel(), gy.ravel(), np.full(nx * ny, float(lift))])
    k = (np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()  # lower-left corners
    tris = np.concatenate([np.column_stack([k, k + 1, k + nx + 1]), np.column_stack([k, k + nx + 1, k + nx])])
    lo, hi = float(v.min()), float(v.max())
    t = ((v - lo) / max(hi - lo, 1e-30)).ravel()
    lo_rgb, hi_rgb = np.array([40.0, 30.0, 120.0]), np.array([250.0, 230.0, 30.0])
    colors = np.round(lo_rgb + t[:, None] * (hi_rgb - lo_rgb)).astype(np.uint8)
    return verts, tris, colors


def run_global_palpation(p: GlobalPalpationParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ...search import Probe, Region, detect, evaluate, make_planner, reference_mask, stiffness_map, truth_mask
    from ...sensors.ft import FTSensor
    t0 = time.perf_counter()
    spec = _phantom(p)
    h = 0.5 * p.size_mm * 1e-3 - p.margin_mm * 1e-3
    region = Region(-h, h, -h, h)
    condenser, reused = _condenser(spec, _region_mesh(p))
    t_fact = time.perf_counter() - t0
    plan_rng, ft_rng, ar_rng = rng.spawn(3)  # the first two as before (SeedSequence children by index)
    scene_cache: dict = {}
    ft = FTSensor("nano17", 1000.0, p.noise_scale, rng=ft_rng, filter_span=21)
    planner = make_planner(p.strategy)
    planner.reset(region, p.budget, plan_rng)
    e_ref = reference_stiffness(p)
    level = e_ref * (1.0 + p.detection_z * p.reference_uncertainty)  # the 'reference' threshold where std -> 0
    if p.detection == "reference" and callable(getattr(planner, "set_level", None)):
        planner.set_level(level)  # a level-set planner samples the boundary the rule detects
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
            if p.measurement == "ar":
                E, fm, fe = measure_site_ar(condenser, spec, site, p, ft, ar_rng, scene_cache)
            else:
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
    if p.detection == "reference":
        mask = reference_mask(mu, sd, e_ref, p.reference_uncertainty, p.detection_z)
        dets = detect(mu, xs, ys, e_ref, mask=mask)
    else:
        level = p.level_factor * float(np.median([q.value for q in hist]))
        mask = mu > level
        dets = detect(mu, xs, ys, level)
    if rec is not None:  # the map over the search region, 8-bit grey (min..max of the mean)
        lo, hi = float(mu.min()), float(mu.max())
        rec.log_image("map/E_mean", (255 * (mu - lo) / max(hi - lo, 1e-9)).astype(np.uint8)[::-1], static=True)
        rec.log_text("map/range", f"E {lo / 1e3:.1f} .. {hi / 1e3:.1f} kPa; level {level / 1e3:.1f} kPa")
        # and over the phantom's top surface in the 3-D view (phantom frame, 0.2 mm above z = 0)
        rec.log_mesh("world/map", *map_surface_mesh(xs, ys, mu, lift=0.2e-3), static=True)
    m = evaluate(dets, list(spec.nodules), mask, truth_mask(spec.nodules, xs, ys))
    map_s = time.perf_counter() - tm
    res = TrialResult()
    res.attrs.update(strategy=p.strategy, n_nodules=len(spec.nodules), layout_seed=p.layout_seed, detection=p.detection,
                     measurement="static FE indentation, Nano17 model, eq. 2 (nu = 0.5)" if p.measurement == "static"
                     else "seed 001 AR palpation (combined), Nano17 model, mean resolved eq. 2 (nu = 0.5)")
    res.add("estimator/probes/x", np.array([q.x for q in hist]), "m")
    res.add("estimator/probes/y", np.array([q.y for q in hist]), "m")
    res.add("estimator/probes/E", np.array([q.value for q in hist]), "Pa", description="eq. 2 stiffness per probe")
    res.add("estimator/probes/force", np.array(f_meas), "N", description="Nano17 normal force (MA-21)")
    res.add("ground_truth/probes/force", np.array(f_true), "N", description="FE normal force")
    res.add("estimator/map/x", xs, "m")
    res.add("estimator/map/y", ys, "m")
    res.add("estimator/map/E_mean", mu, "Pa", description="GP posterior mean of the probe values")
    res.add("estimator/map/E_std", sd, "Pa", description="GP posterior std")
    res.add("estimator/map/detected", np.asarray(mask).astype(np.int8), "1",
            description=f"cells detected as nodule (rule: {p.detection})")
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
    res.add_scalar("level_Pa", level, "Pa")  # 'median': the level; 'reference': E_ref (1 + z u), the std -> 0 limit
    res.add_scalar("reference_Pa", e_ref, "Pa")  # nodule-free layer's eq. 2 stiffness (contact theory)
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


LOAD_FACTOR = 1.0
"""Wall time per CPU second a worker gets [-] in :func:`_estimate_s`: 1 on two free cores (one
worker each). The shared machine slows niced workers down further (measured: 2-3 x at load 4,
10 x and more at load 10-13); scale the plan by hand for such a machine."""


def _estimate_s(p: GlobalPalpationParams) -> float:
    """Wall time of one trial [s] for a worker with a core to itself (x :data:`LOAD_FACTOR`),
    from CPU times measured single-threaded (docs/global_palpation.md "Measured", session 5):

    - DOFs ~ 16.7 k + 0.102 k x (search side / mesh)^2 (31 k at 40 mm / 2 mm, 104.5 k at 60 mm / 1.5 mm);
    - static site, all in (forward substitutions, probe, bookkeeping): 15.8 ms CPU per
      candidate node at 104.5 k DOFs (1.28 s per probe for 81 nodes: a 50-probe raster trial of
      layout 1 took 64.1 s CPU at load 10-20; the forward solve alone 0.80 s at load 7, 1.07-1.32 s
      at load 9-20), scaling as DOFs^1.3;
    - ``ar`` site (not measured in a campaign; assumed): every load column (3 x the nodes
      within ``ar_contact_radius_mm``, forward substitutions; the dense Y of a 60 mm site is
      ~0.6 GB) and the arm's 1 kHz loop at 2.5 ms CPU per simulated step (2 x `bench
      palpation`'s 1.27 ms) over ``ar_duration_s`` + 2 s of approach and settling;
    - per layout, shared by its trials (the runner's affinity keeps a layout in one worker; a
      campaign runs ~4 trials per layout): process start, gmsh mesh, P2 assembly (once, then
      the disk cache) and the Cholesky factorisation, 1.03 s CPU per k DOF (a layout's first
      `gp` 20-probe trial took 132.6 s CPU at load 9-20, of it ~21 s sites and ~3 s planning);
    - GP planning 1.5 s + 0.08 s CPU per proposal (budget - 6 of them; measured 2.9 s for 20
      probes, 4.9 s for 50); map 0.2 s."""
    h = p.mesh_size_mm
    n_k = 16.7 + 0.102 * (p.size_mm - 2.0 * p.margin_mm) ** 2 / h**2
    scale = (n_k / 104.5) ** 1.3

    def nodes(rc_mm: float) -> float:
        return 1.17 * np.pi * rc_mm**2 / (0.5 * h) ** 2

    if p.measurement == "ar":
        site = 0.0099 * scale * 3.0 * nodes(p.ar_contact_radius_mm) + 2.5e-3 * 1e3 * (p.ar_duration_s + 2.0)
    else:
        site = 0.0158 * scale * nodes(p.contact_radius_mm)
    per_layout = 1.03 * n_k
    plan = 1.5 + 0.08 * max(p.budget - 6, 0) if p.strategy != "raster" else 0.0
    return LOAD_FACTOR * (per_layout / 4.0 + p.budget * site + plan + 0.2)


def _region_mesh(p: GlobalPalpationParams):
    from ...tissue.sites import region_mesh

    h = 0.5 * p.size_mm * 1e-3 - p.margin_mm * 1e-3
    return region_mesh((-h, h, -h, h), p.mesh_size_mm * 1e-3)


def _affinity(p: GlobalPalpationParams) -> str:
    """The factorised system a trial needs (phantom and mesh): the campaign runner gives a
    worker the next trial of the layout it has just factorised (see ``_condenser``)."""
    return f"{_phantom(p).key()}_{_region_mesh(p).key()}"


register_trial_kind(
    "global_palpation", GlobalPalpationParams, run_global_palpation, estimate_s=_estimate_s, affinity=_affinity,
    estimate_bytes=lambda p, record: 2e5,
    description="find the nodules of a seeded phantom layout with a probe-site planner (raster or GP)",
)
