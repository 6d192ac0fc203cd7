"""Trial kind ``mesh_palpation``: seed 001 palpation of a phantom given as surface meshes.

One trial = one site x one strategy on the shipped kidney-like body
(:func:`palpsim.tissue.spec.kidney_phantom`, models/phantom_kidney): the Fanuc M-6iB with
the Nano17 and the 8 mm sphere approaches the surface point above (site_x, site_y) along
the local outward normal and runs the seed 001 AR controller (or the static 5 mm
indentation) in that site's frame (``run_controller(surface=...)``, docs/mesh_phantoms.md).
Controller and output layout are those of ``konstantinova2017_palpation``; positions in
``poses`` and ``controller/target`` are site-frame coordinates (z along the normal).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from ...control.limits import with_limits
from ...campaign.trials import TrialContext, TrialParams, TrialResult, merge_case, register_trial_kind
from ...errors import SimulationDiverged
from ...rngs import spawn_streams
from ..konstantinova2017.trial import (RNG_STREAMS, add_palpation_outputs, contact_model_name, make_controller,
                                       rerun_observer, rig_sensors)

__all__ = ["MeshPalpationParams", "run_mesh_palpation", "build_mesh_site"]


_LimitParams = with_limits(TrialParams, "_LimitParams", __name__)
"""The seed 001 depths and limits (one source: palpsim.control.limits, as konstantinova2017_palpation's)."""


class MeshPalpationParams(_LimitParams):
    """Parameters (mm / N at the edge, SI inside); controller fields as konstantinova2017_palpation,
    the depths and limits (``first_indentation_mm`` ... ``force_limit_N``) :class:`palpsim.control.limits.PalpationLimits`'."""

    nodule: Literal["lobulated", "sphere", "none"] = Field(
        "lobulated", description="the kidney's nodule (x = +15 mm): the lobulated mesh, an 8 mm sphere, or none")
    site_x_mm: float = Field(0.0, ge=-30, le=30, description="site x in the phantom frame [mm]")
    site_y_mm: float = Field(0.0, ge=-15, le=15, description="site y in the phantom frame [mm]")
    strategy: Literal["combined", "lateral_only", "normal_only", "static"] = Field("static", description="see konstantinova2017")
    duration_s: float = Field(10.0, gt=0, le=600, description="palpation time after touch [s]")
    mesh_size_mm: float = Field(1.5, ge=0.3, le=5, description="FE element size under the site [mm]")
    contact_radius_mm: float = Field(6.0, ge=3, le=15, description="radius of the condensed contact region [mm]")
    friction: float = Field(0.5, ge=0, le=2, description="Coulomb mu silicone/steel [-] (assumed 0.5)")
    viscoelastic: bool = Field(True, description="RTV6166 Prony relaxation on")
    noise_scale: float = Field(1.5, ge=0, le=20, description="Nano17 noise sigma / resolution [-]")
    filter_span: int = Field(21, ge=1, le=201, description="moving-average span [samples]")
    ar_mean: Literal["zero", "initial", "running"] = Field("zero", description="see konstantinova2017")
    init: Literal["project", "paper"] = Field("project", description="see konstantinova2017")
    ar_mean_window: int = Field(50, ge=2, le=100_000, description="iterations of the 'running' AR mean [-]")

    @model_validator(mode="before")
    @classmethod
    def _case(cls, data):
        """``case = {site_x_mm = ..., strategy = ..., duration_s = ...}``: sweep chosen combinations."""
        return merge_case(data, {"site_x_mm", "site_y_mm", "strategy", "nodule", "duration_s"})


def build_mesh_site(p: MeshPalpationParams):
    """(Simulation, site (x, y) [m]) on the kidney phantom, the mesh refined at the site."""
    from ...scenes.robotic_palpation import build_robotic_palpation
    from ...sim import Simulation
    from ...tissue import MeshSpec
    from ...tissue.phantom import ContactOptions
    from ...tissue.spec import kidney_phantom

    phantom = kidney_phantom(p.nodule)
    site = (p.site_x_mm * 1e-3, p.site_y_mm * 1e-3)
    scene = build_robotic_palpation(phantom, mini40=False, sites=[site])
    rc = p.contact_radius_mm * 1e-3
    mesh = MeshSpec(size_local=p.mesh_size_mm * 1e-3, size_far=6e-3, local_radius=rc, grade_distance=12e-3,
                    contact_radius=rc, sites=(site,))
    sim = Simulation(scene, mesh=mesh, contact=ContactOptions(friction=p.friction, viscoelastic=p.viscoelastic))
    return sim, site


def run_mesh_palpation(p: MeshPalpationParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ...env.runner import run_controller
    from ...scenes.robotic_palpation import arm_kinematics

    sim, site = build_mesh_site(p)
    ctrl = make_controller(p)
    streams = spawn_streams(rng, RNG_STREAMS)  # the seed 001 trial's streams: Nano17, controller
    ft, cfg = rig_sensors(p, streams["nano17"])
    duration = 60.0 if p.strategy == "static" else p.duration_s
    point, normal = sim.phantom.site_points[0], sim.phantom.site_normals[0]
    try:
        log = run_controller(sim, ctrl, duration, ft, arm_kinematics(), site_xy=site, rng=streams["controller"],
                             config=cfg,
                             on_step=rerun_observer(ctx, ft["nano17"]), surface=(point, normal))
    except SimulationDiverged as exc:
        depth = getattr(ctrl, "_depth", getattr(ctrl, "indentation", math.nan))
        raise SimulationDiverged(f"{exc} (commanded depth {1e3 * float(depth):.3g} mm, site {site} m, "
                                 f"normal {np.round(normal, 4).tolist()})") from exc
    res = TrialResult()
    res.attrs.update(stop_reason=log.reason, strategy=p.strategy, nodule=p.nodule, site_x_mm=p.site_x_mm,
                     site_y_mm=p.site_y_mm, contact_model=contact_model_name(sim),
                     frame="site frame: origin at the surface point, z along the outward normal")
    for ax, pv, nv in zip("xyz", point, normal):  # the site's surface point and outward normal, phantom frame
        res.add_scalar(f"site_point_{ax}", float(pv), "m")
        res.add_scalar(f"site_normal_{ax}", float(nv), "1")
    res.add_scalar("normal_tilt_deg", float(np.degrees(np.arccos(np.clip(normal[2], -1, 1)))), "deg")
    add_palpation_outputs(res, p, log, ctrl, sim=sim, ft=ft["nano17"])
    for name in ("poses/tcp/position", "poses/tcp/setpoint", "controller/target"):
        res.arrays[name].attrs["frame"] = "site frame (origin at the site's surface point, z along the outward normal)"
    return res


# measured: examples/campaigns/mesh_palpation.toml on the 2-core dev machine, 2 workers, nothing
# else running (session 11): combined 20 s trials 15.2-15.4 s with the site's FE cached (0.70 s
# per simulated second), static trials 6.1-10.1 s with the site's FE built in them (~6 s for
# the build); the build is charged to every trial (a trial cannot know what is cached); both
# scale as (1.5 mm / mesh size)^2 (mesh_palpation_small.toml, 2 mm: 7.0 s planned, 7.0 s measured
# from a cold FE cache, 2.7 s warm)
_FE_BUILD_S = 6.0  # [s] per site at 1.5 mm
_WALL_PER_SIM_S = 0.70  # [s/s] at 1.5 mm


def _estimate_s(p: MeshPalpationParams) -> float:
    sim_s = 3.0 if p.strategy == "static" else p.duration_s + 2.0
    return (_FE_BUILD_S + _WALL_PER_SIM_S * sim_s) * (1.5 / p.mesh_size_mm) ** 2


register_trial_kind(
    "mesh_palpation", MeshPalpationParams, run_mesh_palpation, estimate_s=_estimate_s,
    estimate_bytes=lambda p, record: 2e5 + (3e4 if p.strategy == "static" else 6e4 * p.duration_s),
    description="seed 001 palpation along the surface normal of the kidney-like mesh phantom",
)
