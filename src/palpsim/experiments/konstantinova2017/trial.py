"""Trial kind ``konstantinova2017_palpation``: seed 001 robotic palpation in simulation.

One trial = one location x one strategy: the Fanuc M-6iB with the Nano17 and the 8 mm
sphere over a silicone phantom, closed through :func:`palpsim.control.base.run_controller`.

Locations (the paper used several two-nodule phantoms; assumed pairing, one FE phantom
per pair so the cached operators are shared by all trials of a location): phantom A =
RTV615 nodules 3 mm (x = -25 mm) and 6 mm (x = +25 mm), phantom B = 9 and 12 mm, phantom
C = 15 and 18 mm, all tops at 5 mm depth (paper); ``none`` = the centre of phantom A,
25 mm from both nodule centres.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field, model_validator

from ...control.limits import with_limits
from ...campaign.trials import merge_case, TrialContext, TrialParams, TrialResult, register_trial_kind
from ...errors import SimulationDiverged
from ...rngs import spawn_streams
from ...scenes.robotic_palpation import LOCATIONS  # the sites live with the scene (one source)

__all__ = ["PalpationRigParams", "KonstantinovaParams", "run_konstantinova2017", "LOCATIONS", "STRATEGIES", "build_location",
           "add_palpation_outputs", "rerun_observer", "resolved_depth", "contact_model_name", "CONTACT_MODEL",
           "RNG_STREAMS", "rig_sensors", "PreparedTrial", "prepare_trial"]

RNG_STREAMS = ("nano17", "controller")
"""The trial's random streams, spawned in this order from its generator
(:func:`palpsim.rngs.spawn_streams`): the Nano17's noise, the controller's ``reset`` generator
(the seed 001 controllers draw nothing from it). A new consumer is appended at the end.
The mesh trial and the seed 001 bench use the same streams."""

CONTACT_MODEL = "signorini_vertical_gap_small_strain"
"""The tissue contact model the trials ran on, recorded with every result: the current
``palpsim.tissue.phantom`` formulation (node-to-rigid-surface small-deformation Signorini,
vertical gap at each node's reference (x, y), Coulomb stick/slip, Prony viscoelasticity).
A phantom that names its own model (a ``contact_model`` attribute) overrides it."""


def contact_model_name(sim) -> str:
    """The contact model of ``sim``'s phantom (its ``contact_model`` attribute, else :data:`CONTACT_MODEL`)."""
    return str(getattr(sim.phantom, "contact_model", CONTACT_MODEL))


def resolved_depth(element_size: float, radius: float) -> float:
    """Shallowest indentation [m] whose contact the local mesh resolves: the Hertz contact
    diameter 2 sqrt(R d) spans two elements of size h, d = h^2 / R (0.5625 mm for the 1.5 mm
    mesh and the 4 mm sphere; at 0.25 mm the contact radius is 1 mm). Eq. 2 samples below
    it (or below the sensor's force resolution) are flagged, never dropped."""
    return element_size**2 / radius

STRATEGIES = ("combined", "lateral_only", "normal_only", "static")


class PalpationRigParams(TrialParams):
    """The seed 001 rig at a location: site, FE phantom and Nano17 settings (shared by every
    trial kind on this rig, so their phantoms and operator caches match)."""

    location: Literal["none", "d3", "d6", "d9", "d12", "d15"] = Field(description="palpation site, see LOCATIONS")
    mesh_size_mm: float = Field(1.5, ge=0.3, le=5, description="FE element size under the site [mm] (assumed coarse)")
    contact_radius_mm: float = Field(6.0, ge=3, le=15, description="radius of the condensed contact region [mm]")
    friction: float = Field(0.5, ge=0, le=2, description="Coulomb mu silicone/steel [-] (assumed 0.5)")
    viscoelastic: bool = Field(True, description="RTV6166 Prony relaxation on")
    noise_scale: float = Field(1.5, ge=0, le=20, description="Nano17 noise sigma / resolution [-]")


_RigLimitParams = with_limits(PalpationRigParams, "_RigLimitParams", __name__)
"""The rig's fields plus the seed 001 depths and limits (one source: palpsim.control.limits)."""


class KonstantinovaParams(_RigLimitParams):
    """Parameters (paper defaults; mm / kPa / N at the edge, SI inside); the depths and limits
    (``first_indentation_mm`` ... ``force_limit_N``) are :class:`palpsim.control.limits.PalpationLimits`'."""

    strategy: Literal["combined", "lateral_only", "normal_only", "static"] = Field(
        "combined", description="AR palpation mode, or the static 5 mm indentation baseline")
    duration_s: float = Field(55.0, gt=0, le=600, description="palpation time after touch [s] (paper: 55 s)")
    filter_span: int = Field(21, ge=1, le=201, description="moving-average span [samples] (human study: 21)")
    ar_mean: Literal["zero", "initial", "running"] = Field(
        "zero", description="AR mean: 'zero' (paper's c = 0, literal), 'initial' (force at the end of "
                            "initialisation), 'running' (mean of the last ar_mean_window AR inputs)")
    init: Literal["project", "paper"] = Field(
        "project", description="first indentation: 'project' (first_indentation_mm, 1 s) or 'paper' (the static "
                               "static_depth_mm indentation at the location, the static baseline's ramp)")
    ar_mean_window: int = Field(50, ge=2, le=100_000, description="iterations of the 'running' AR mean [-] (6 s)")

    @model_validator(mode="before")
    @classmethod
    def _case(cls, data):
        """``case = {location = ..., strategy = ..., ar_mean = ..., init = ..., filter_span = ...}``:
        sweep them together (a campaign's sweep is a cartesian product; the ablations run on
        two locations only, the filter case on a few)."""
        return merge_case(data, {"location", "strategy", "ar_mean", "init", "filter_span"})


def build_location(p: KonstantinovaParams):
    """(Simulation, site (x, y) [m]) for the trial's location
    (:func:`palpsim.scenes.robotic_palpation.location_simulation` with the trial's rig parameters)."""
    from ...scenes.robotic_palpation import location_simulation

    return location_simulation(p.location, mesh_size_mm=p.mesh_size_mm, contact_radius_mm=p.contact_radius_mm,
                               friction=p.friction, viscoelastic=p.viscoelastic)


def make_controller(p: KonstantinovaParams):
    from ...control.ar_palpation import ARPalpationConfig, ARPalpationController
    from ...control.static_indentation import StaticIndentationConfig, StaticIndentationController

    if p.strategy == "static":
        return StaticIndentationController(StaticIndentationConfig(depth=p.static_depth_mm * 1e-3))
    static = StaticIndentationConfig()
    return ARPalpationController(ARPalpationConfig(
        mode=p.strategy, first_indentation=p.first_indentation_mm * 1e-3, max_depth=p.max_depth_mm * 1e-3,
        fixed_depth=p.fixed_depth_mm * 1e-3, ar_mean=p.ar_mean, ar_mean_window=p.ar_mean_window, init=p.init,
        static_depth=p.static_depth_mm * 1e-3, static_ramp_s=static.ramp_s, hold_s=static.hold_s,
        filter_span=p.filter_span))


def rig_sensors(p, rng: np.random.Generator):
    """The arm rig's Nano17 model ({"nano17": FTSensor}, drawing from ``rng``: the sensor's own
    stream, ``spawn_streams(trial_rng, RNG_STREAMS)["nano17"]``) and the runner's limits
    (RunnerConfig) of a seed 001-style trial's params (``noise_scale``, ``filter_span``,
    ``max_indentation_mm``, ``force_limit_N``): one place for the trial, its bench, the mesh trial and
    ``oct_ar_palpation``."""
    from ...control.base import RunnerConfig
    from ...sensors.ft import FTSensor

    ft = {"nano17": FTSensor("nano17", 1000.0, p.noise_scale, rng=rng, filter_span=p.filter_span)}
    return ft, RunnerConfig(max_indentation=p.max_indentation_mm * 1e-3, force_limit=p.force_limit_N)


class PreparedTrial(NamedTuple):
    """A seed 001 trial ready to run (:func:`prepare_trial`): the simulation, the site (x, y)
    [m], the controller, the F/T sensors ({"nano17": FTSensor}), the runner's limits and the
    controller's generator."""

    sim: object
    site: tuple
    ctrl: object
    ft: dict
    config: object
    rng: np.random.Generator

    def run(self, duration_s: float, on_step=None):
        """``run_controller`` on the arm for ``duration_s`` [s] of palpation: the RunLog."""
        from ...env.runner import run_controller
        from ...scenes.robotic_palpation import arm_kinematics

        return run_controller(self.sim, self.ctrl, duration_s, self.ft, arm_kinematics(), site_xy=self.site,
                              rng=self.rng, config=self.config, on_step=on_step)


def prepare_trial(p: KonstantinovaParams, rng: np.random.Generator) -> PreparedTrial:
    """The trial's simulation (:func:`build_location`), controller, Nano17 and limits
    (:func:`rig_sensors`) on the streams ``spawn_streams(rng, RNG_STREAMS)``: one place for
    the trial kind, ``palpsim bench palpation`` and the A/B example."""
    sim, site = build_location(p)
    ctrl = make_controller(p)
    streams = spawn_streams(rng, RNG_STREAMS)  # one stream per component (issue 15)
    ft, cfg = rig_sensors(p, streams["nano17"])
    return PreparedTrial(sim, site, ctrl, ft, cfg, streams["controller"])


def run_konstantinova2017(p: KonstantinovaParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    t = prepare_trial(p, rng)
    sim, ctrl, ft = t.sim, t.ctrl, t.ft
    duration = 60.0 if p.strategy == "static" else p.duration_s
    try:
        log = t.run(duration, on_step=rerun_observer(ctx, ft["nano17"]))
    except SimulationDiverged as exc:  # say where: the depth and phase the controller was at
        depth = getattr(ctrl, "_depth", getattr(ctrl, "indentation", math.nan))
        phase = getattr(ctrl, "_phase", "static")
        raise SimulationDiverged(f"{exc} (commanded depth {1e3 * float(depth):.3g} mm, phase {phase}, "
                                 f"contact model {contact_model_name(sim)})") from exc
    res = TrialResult()
    res.attrs.update(stop_reason=log.reason, location=p.location, strategy=p.strategy,
                     nodule_mm=LOCATIONS[p.location][2], ar_mean=p.ar_mean, init=p.init)
    res.attrs["contact_model"] = contact_model_name(sim)
    # nodes the vertical-gap model released because the sliding probe's footprint left them
    # (depth > R: the model's limit, issue 13); 0 where the trial stayed inside it
    res.add_scalar("contact_footprint_releases", int(getattr(sim.phantom, "footprint_releases", 0)), "1")
    add_palpation_outputs(res, p, log, ctrl, sim=sim, ft=ft["nano17"])
    return res


def rerun_observer(ctx: TrialContext, ft, period_s: float = 0.05):
    """``run_controller(on_step=...)`` callback streaming a palpation trial to Rerun every
    ``period_s`` of simulated time [s] (20 Hz): the deformed phantom surface and the probe
    (phantom frame, Rerun's ``world``), the F/T sensor's latest force and the FE contact force. None when the
    trial has no Rerun recording (nothing is computed then)."""
    rec = ctx.rerun if ctx.rerun is not None and getattr(ctx.rerun, "enabled", False) else None
    if rec is None:
        return None
    state = {"next": 0.0}

    def observe(sim) -> None:
        t = sim.time
        if t + 1e-9 < state["next"]:
            return
        state["next"] = t + period_s
        rec.set_time(t)
        surf = sim.surface()  # Rerun's `world` is the phantom frame (palpsim.viz.rerun)
        rec.log_mesh("world/phantom/surface", surf.vertices, surf.triangles, surf.normals)
        d = sim.data
        rec.log_transform("world/probe", *sim.world_to_phantom(d.site_xpos[sim.probe_site_id],
                                                               d.site_xmat[sim.probe_site_id]))
        if ft.latest is not None:
            rec.log_scalars("sensors/ft/nano17/force", [t], np.asarray(ft.latest.force, float)[None, :],
                            names=("x", "y", "z"))
        if sim.last is not None:
            rec.log_scalar("ground_truth/force_z", float(sim.last.force_on_probe[2]))

    return observe


def add_palpation_outputs(res: TrialResult, p: KonstantinovaParams, log, ctrl, ft_attrs: dict | None = None,
                          sim=None, ft=None) -> None:
    """Store a palpation run: Nano17, TCP poses, controller state and iterations, FE ground
    truth and the stiffness scalars the seed 001 report reads (shared with oct_ar_palpation).

    With ``sim`` and ``ft`` (the Simulation and the Nano17 model) every iteration's eq. 2
    sample is flagged ``resolved`` when its kinematic indentation is at least
    :func:`resolved_depth` of the phantom's local element size and the probe radius and its
    force at least the sensor's Fz resolution; the contact model is recorded."""
    f = log.ft["nano17"]
    res.set_group_attrs("ft/nano17", sensor="ATI Nano17 SI-12-0.12", frame="sensing (ATI convention)",
                        rate_hz=1000.0, filter_span=p.filter_span, noise_scale=p.noise_scale, **(ft_attrs or {}))
    res.add("ft/nano17/time", f["time"], "s")
    res.add("ft/nano17/force", f["force"], "N", columns="x,y,z")
    res.add("ft/nano17/torque", f["torque"], "N m", columns="x,y,z")
    res.add("poses/tcp/time", log.poses["time"], "s")
    res.add("poses/tcp/position", log.poses["tcp"], "m", columns="x,y,z", frame="arm base (world)")
    res.add("poses/tcp/setpoint", log.poses["setpoint"], "m", columns="x,y,z")
    res.add("controller/time", log.commands["time"], "s")
    res.add("controller/target", log.commands["target"], "m", columns="x,y,z")
    for k, v in log.controller.items():
        res.add(f"controller/state/{k}", v, "Pa" if "E" in k else ("N" if k.startswith(("F", "force")) else "m" if "depth" in k or "indentation" in k else "1"), allow_nan=True)
    res.add("ground_truth/time", log.ground_truth["time"], "s")
    res.add("ground_truth/force", log.ground_truth["force"], "N", columns="x,y,z", description="FE force on the probe, phantom frame")
    res.add("ground_truth/indentation", log.ground_truth["indentation"], "m", description="true depth of the indenter's lowest point")
    res.add_scalar("contact_height", log.contact_height, "m")
    res.add_scalar("max_kinematic_indentation", log.max_kinematic_indentation, "m")
    res.add_scalar("max_true_indentation", float(log.ground_truth["indentation"].max(initial=0.0)), "m")
    res.add_scalar("max_true_force", float(np.abs(log.ground_truth["force"][:, 2]).max(initial=0.0)), "N")
    if p.strategy == "static":
        res.add_scalar("E_static", ctrl.E, "Pa")
    else:
        it = ctrl.iterations
        E = np.array([i.E for i in it], float)
        res.add("controller/iterations/time", np.array([i.t for i in it], float), "s")
        res.add("controller/iterations/E", E, "Pa", allow_nan=True)
        res.add("controller/iterations/force", np.array([i.force for i in it], float), "N")
        res.add("controller/iterations/f_desired", np.array([i.f_desired for i in it], float), "N", allow_nan=True)
        res.add("controller/iterations/indentation", np.array([i.indentation for i in it], float), "m")
        res.add("controller/iterations/increments", np.array([i.increments for i in it], np.int64), "1")
        res.add("controller/iterations/mu", np.array([i.mu for i in it], float), "N", allow_nan=True,
                description=f"AR mean (ar_mean = {ctrl.cfg.ar_mean})")
        res.add_scalar("mu_initial", ctrl.mu_initial, "N")
        res.add("controller/iterations/reached", np.array([i.reached for i in it], np.int8), "1")
        res.add("controller/iterations/t_reached", np.array([i.t_reached for i in it], float), "s", allow_nan=True)
        res.add("controller/iterations/f_input", np.array([i.f_input for i in it], float), "N", allow_nan=True,
                description="force fed to the AR: the force at which F_des was reached, else the force at the end")
        res.add_scalar("reached_fraction", sum(i.reached for i in it) / max(1, len(it)), "1")
        res.add_scalar("settle_s", ctrl.cfg.settle_s, "s")
        res.add("controller/iterations/depth_command", np.array([i.depth_command for i in it], float), "m")
        for k in ("at_floor", "at_cap", "blocked_floor", "blocked_cap"):
            res.add(f"controller/iterations/{k}", np.array([getattr(i, k) for i in it], np.int8), "1")
        n = max(1, len(it))
        res.add_scalar("floor_fraction", sum(i.at_floor for i in it) / n, "1")
        res.add_scalar("cap_fraction", sum(i.at_cap for i in it) / n, "1")
        res.add_scalar("floor_hits", float(sum(i.blocked_floor for i in it)), "1")
        res.add_scalar("cap_hits", float(sum(i.blocked_cap for i in it)), "1")
        res.add_scalar("threshold_force", ctrl.threshold_force, "N")
        res.add_scalar("threshold_indentation", ctrl.threshold_indentation, "m")
        res.add_scalar("E_threshold", ctrl.threshold_E, "Pa")
        ok = np.isfinite(E)
        res.add_scalar("E_mean", float(E[ok].mean()) if ok.any() else math.nan, "Pa")
        res.add_scalar("E_var", float(E[ok].var()) if ok.sum() > 1 else math.nan, "Pa2")
        if sim is not None and ft is not None:
            d_res = resolved_depth(float(sim.phantom.mesh_spec.size_local), float(sim.scene.probe.radius))
            f_res = float(ft.calibration.force_resolution_N[2])
            ind = np.array([i.indentation for i in it], float)
            frc = np.array([i.force for i in it], float)
            resolved = (ind >= d_res) & (frc >= f_res)
            res.add("controller/iterations/resolved", resolved.astype(np.int8), "1",
                    description=f"eq. 2 sample in resolved contact: indentation >= {d_res * 1e3:.4g} mm "
                                f"(contact diameter >= 2 elements) and force >= {f_res:.4g} N (Fz resolution)")
            res.add_scalar("resolved_depth", d_res, "m")
            res.add_scalar("force_resolution", f_res, "N")
            res.add_scalar("n_unresolved", float(np.sum(~resolved)), "1")
            res.add_scalar("unresolved_fraction", float(np.mean(~resolved)) if len(it) else math.nan, "1")
            okr = ok & resolved
            res.add_scalar("E_var_resolved", float(E[okr].var()) if okr.sum() > 1 else math.nan, "Pa2")



# wall seconds per (simulated second + 5 s of initialisation) [s/s], measured: the full
# scenes/konstantinova2017.toml on the 2-core dev machine, 2 workers busy, nothing else running
# (session 11, commit f068d40, 130 trials in 19.3 min; the mean of each case's trials in
# `palpsim campaign summary`), 1.5 mm mesh, init "paper": combined literal 0.246, combined
# operating-force 0.494, normal-only literal 0.110, normal-only operating-force 0.378,
# lateral-only (fixed 5 mm, no AR) 0.509; static trials 2.0 s (0.6-0.8 s, 20 s for the first
# at a location: it builds the FE phantom). The "running" mean was not in the campaign: it
# takes "initial"'s rate.
_WALL_PER_SIM_S = {("combined", "zero"): 0.25, ("combined", "initial"): 0.49,
                   ("normal_only", "zero"): 0.11, ("normal_only", "initial"): 0.38,
                   ("lateral_only", "zero"): 0.51}
_STATIC_S = 2.0  # [s] per static trial (above)


def _wall_per_sim_s(strategy: str, ar_mean: str) -> float:
    """The measured rate [s/s] above for a non-static case: lateral-only runs no AR (one rate
    for every reading), "running" takes "initial"'s."""
    if strategy == "lateral_only":
        ar_mean = "zero"
    elif ar_mean == "running":
        ar_mean = "initial"
    return _WALL_PER_SIM_S[(strategy, ar_mean)]


def _estimate_s(p: KonstantinovaParams) -> float:
    scale = (1.5 / p.mesh_size_mm) ** 2
    if p.strategy == "static":
        return _STATIC_S * scale
    return _wall_per_sim_s(p.strategy, p.ar_mean) * (p.duration_s + 5.0) * scale

register_trial_kind(
    "konstantinova2017_palpation", KonstantinovaParams, run_konstantinova2017,
    estimate_s=_estimate_s,
    estimate_bytes=lambda p, record: 2e5 + (3e4 if p.strategy == "static" else 6e4 * p.duration_s),
    description="seed 001 robotic palpation (AR / ablations / static baseline) on the FE phantom",
)
