"""Trial kinds ``arm_oct_training`` and ``oct_ar_palpation``: seed 001 AR palpation on the
seed 000 OCT force estimate (issue 8).

The rig is seed 001's (``robotic_palpation``: Fanuc arm, Nano17, 8 mm sphere, silicone
phantom; :func:`palpsim.experiments.konstantinova2017.trial.build_location`) with an OCT scan pattern
placed beside the probe.

Scan pattern and placement (see docs/oct_palpation.md):

* pattern ``oct32``: 32 x 32 A-scans at 256 um pitch (the same 8.2 mm field as seed 000's
  128 x 128 at 64 um and fast64's 64 x 64 at 128 um), 512 depth pixels: 1024 A-scans =
  13.5 ms at the Telesto's 76 kA/s, so one volume per 20 ms fits the AR controller's
  20 ms increment cycle (10 ms move + 10 ms check) and six volumes fit its 120 ms loop;
  fast64 (53.9 ms) gives one estimate per 60 ms at best and the telesto pattern (216 ms)
  does not fit the loop at all. ROI 12 px = 3.07 mm (6 x 6 blocks of 2 x 2 px).
* lateral placement: the field centre sits ``oct_offset_y_mm`` (6 mm) beside the probe axis
  along +y, across the x sinusoid, and follows the probe's x-y position (a galvo offset
  from the arm's kinematics). Its near edge (1.9 mm from the axis) cuts ~8 px of the
  sphere's 4 mm silhouette into the field: seed 000's tip segmentation and NCC tracking
  need the instrument in the field, and that edge is the fiducial; the rest of the field
  (r = 4 ... 11 mm from the axis) is the deformed surface beside the sphere, which the
  sphere does not occlude (telecentric vertical beams, rays beyond r = 4 mm miss it).
* depth window: the zero delay (image top plane) is fixed in the world ``oct_top_mm``
  (0.3 mm) above the undeformed phantom top, not carried down with the tool: a depth window
  riding on the tool sees the surface beside the sphere move 0-5 mm relative to the tool
  over the AR depths (measured 611 px > the 512 px = 3.53 mm range), while the tissue's own
  deformation in the ROI stays below ~3 mm. On hardware: an OCT fixed over the phantom whose
  pattern is steered to the probe's lateral position, or a tool-mounted one whose reference
  arm follows the arm's z.

Features C (:func:`palpsim.estimation.process_sequence`: MIP, tip segmentation, NCC tracking,
ROI ahead of the tip, surface, normals) of the pair (reference volume at touch, current
volume) and a GRNN (:class:`palpsim.estimation.force.OCTForceEstimator`) trained on an
``arm_oct_training`` campaign of the same rig, as in seed 000.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from ...campaign.spec import ExistingFile
from ...campaign.trials import TrialContext, TrialResult, merge_case, register_trial_kind
from ...control.limits import SEED001_LIMITS
from ...errors import ConfigError
from ...rngs import spawn_streams
from ..common import estimator_streams, spread_field
from ..konstantinova2017.trial import (LOCATIONS, KonstantinovaParams, PalpationRigParams, build_location, make_controller,
                                       rig_sensors)
from ..konstantinova2017.trial import _wall_per_sim_s as k17_wall_per_sim_s

__all__ = [
    "PATTERNS", "ProbeOCT", "ArmOCTTrainingParams", "OCTPalpationParams", "OCTForceSource",
    "run_arm_oct_training", "run_oct_ar_palpation", "load_arm_training", "pattern_config",
    "TRAINING_RNG_STREAMS", "PALPATION_RNG_STREAMS",
]

TRAINING_RNG_STREAMS = ("oct", "nano17", "controller")
"""``arm_oct_training``'s random streams, spawned in this order from the trial's generator
(:func:`palpsim.rngs.spawn_streams`): the probe's OCT scanner (speckle fields, then each
volume's noise), the Nano17's noise, the training controller (its scan times). A new
consumer is appended at the end."""

PALPATION_RNG_STREAMS = ("spread_search", "nano17", "oct", "controller")
"""``oct_ar_palpation``'s random streams, in this order: the estimator's spread search, the
Nano17's noise, the probe's OCT scanner (speckle fields, each volume's noise), the
controller's ``reset`` generator. A new consumer is appended at the end."""

LINE_RATE_HZ = 76e3  # Telesto fastest A-scan rate (seed 000)
# pattern -> (A-scans per side, pitch [um], ROI [px])
PATTERNS: dict[str, tuple[int, float, int]] = {
    "oct32": (32, 256.0, 12),
    "fast64": (64, 128.0, 24),
}


def acquisition_s(pattern: str) -> float:
    """Acquisition time of one volume at 76 kA/s [s]."""
    n = PATTERNS[pattern][0]
    return n * n / LINE_RATE_HZ


def pattern_config(pattern: str):
    """OCTConfig of a pattern (the scan pose is passed explicitly, see :class:`ProbeOCT`)."""
    from ...sensors.oct import OCTConfig

    if pattern not in PATTERNS:
        raise ConfigError("pattern", pattern, f"one of {sorted(PATTERNS)}")
    n, pitch, _ = PATTERNS[pattern]
    return OCTConfig(n_x=n, n_y=n, pitch_x_um=pitch, pitch_y_um=pitch)


class ProbeOCT:
    """The scan pattern beside the probe: field centre ``offset_y`` [m] from the probe axis
    along world +y, following the probe's x-y; image top plane ``top_above`` [m] above the
    undeformed phantom top, fixed in the world (module docstring)."""

    def __init__(self, sim, pattern: str, offset_y: float, top_above: float, rng: np.random.Generator):
        import mujoco

        from ...sensors.oct import OCTScanner

        self.sim = sim
        self.pattern = pattern
        self.roi = PATTERNS[pattern][2]
        self.scanner = OCTScanner(pattern_config(pattern), rng=rng)
        self.sid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, sim.scene.probe_site)
        if self.sid < 0:
            raise ConfigError("scene.probe_site", sim.scene.probe_site, "a site of the model")
        self.offset_y = float(offset_y)
        self.z_top = float(sim.scene.arm_rig.phantom_top[2]) + float(top_above)

    def pose(self) -> np.ndarray:
        from ...sensors.oct import pose_matrix

        p = self.sim.data.site_xpos[self.sid]
        return pose_matrix((float(p[0]), float(p[1]) + self.offset_y, self.z_top))

    def scan(self, rng: np.random.Generator):
        from ...sensors.oct.sim_adapter import scan_simulation

        return scan_simulation(self.sim, self.scanner, scan_pose=self.pose(), rng=rng)


def _normal_true(sim) -> float:
    r = sim.phantom.last
    return 0.0 if r is None else float(abs(r.force_on_probe[2]))


def _oct_offset_y_field():
    """The OCT placement of both kinds (the palpation must match its training campaign's)."""
    return Field(6.0, ge=2, le=12, description="field centre beside the probe axis along +y [mm] (assumed: the surface "
                                               "beside the 4 mm sphere, not occluded, docs/oct_palpation.md)")


def _oct_top_field():
    return Field(0.3, ge=0, le=3, description="image top plane above the undeformed phantom top [mm] (assumed; fixed "
                                              "over the phantom: the surface beside the probe leaves the 3.5 mm depth "
                                              "range beyond ~4.5 mm of indentation)")


# ============================================================================ training
class ArmOCTTrainingParams(PalpationRigParams):
    """Parameters (mm / ms at the edge, SI inside); the rig fields are konstantinova2017's."""

    site_dx_mm: float = Field(0.0, ge=-2, le=2, description="probe site offset from the location along x [mm] (inside the refined FE region)")
    site_dy_mm: float = Field(0.0, ge=-2, le=2, description="probe site offset from the location along y [mm]")
    filter_span: int = Field(5, ge=1, le=201, description="Nano17 moving average [samples]: the label window (5 ms)")
    step_mm: float = Field(0.25, gt=0, le=1, description="depth increment [mm] (AR increment)")
    max_depth_mm: float = Field(SEED001_LIMITS.max_depth_mm, gt=0, le=5.9, description="deepest pose [mm] (AR max depth)")
    return_mm: float = Field(4.0, ge=0, le=5.9, description="after the deepest pose, step back up to this depth [mm]")
    cycles: int = Field(1, ge=1, le=10, description="down/up passes between return_mm and max_depth_mm")
    move_ms: float = Field(10.0, ge=2, le=500, description="move of one increment [ms] (AR: 10 ms)")
    hold_ms: float = Field(60.0, ge=5, le=2000, description="hold at each pose [ms]")
    scan_after_ms: float = Field(20.0, ge=0, le=2000, description="earliest scan after a move ends [ms]")
    scans_per_pose: int = Field(2, ge=1, le=20, description="OCT volumes per pose, at random times of the hold")
    lateral_range_mm: float = Field(2.0, ge=0, le=4, description="x sinusoid peak-to-peak [mm] (AR: 2 mm)")
    lateral_frequency_hz: float = Field(22.3, ge=0, le=100, description="x sinusoid [Hz] (AR: 22.3 Hz)")
    lateral_from_mm: float = Field(4.0, ge=0, le=10, description="the sinusoid runs at depths >= this [mm] (AR loop range)")
    pattern: Literal["oct32", "fast64"] = Field("oct32", description="OCT scan pattern (module docstring)")
    oct_offset_y_mm: float = _oct_offset_y_field()
    oct_top_mm: float = _oct_top_field()


class _TrainingController:
    """Step down in increments (min-jerk moves), hold, and call ``on_scan(obs, depth, lateral)``
    at random times of each hold; the x sinusoid runs at depths >= ``lateral_from``."""

    rate_hz = 1000.0

    def __init__(self, depths, move_s, hold_s, scan_after_s, scans, lat_range, lat_hz, lat_from, on_scan):
        self.depths = [float(d) for d in depths]
        self.move_s, self.hold_s, self.scan_after_s = move_s, hold_s, scan_after_s
        self.scans, self.lat_range, self.lat_hz, self.lat_from = scans, lat_range, lat_hz, lat_from
        self.on_scan = on_scan
        self.total_s = len(self.depths) * (move_s + hold_s)

    def reset(self, rng):
        self.rng = rng
        self.t0 = None
        self._done = False
        self.t_lat0 = None

    @property
    def done(self):
        return self._done

    @property
    def reason(self):
        return "complete"

    def tick(self, obs):
        from ...control.ar_palpation import min_jerk
        from ...control.base import Command

        if self.t0 is None:
            self.t0, self.z0, self.xy = obs.t, obs.contact_height, np.array(obs.setpoint[:2])
            seg = self.move_s + self.hold_s
            lo = min(self.move_s + self.scan_after_s, seg - 1e-3)
            self.scan_t = sorted(self.t0 + i * seg + t for i in range(len(self.depths))
                                 for t in self.rng.uniform(lo, seg - 1e-3, self.scans))
            self.k_scan = 0
        t = obs.t - self.t0
        seg = self.move_s + self.hold_s
        i = min(int(t // seg), len(self.depths) - 1)
        d_prev = self.depths[i - 1] if i > 0 else 0.0
        d = d_prev + (self.depths[i] - d_prev) * min_jerk((t - i * seg) / self.move_s)
        x = 0.0
        if self.lat_range > 0 and self.depths[i] >= self.lat_from - 1e-9 and d_prev >= self.lat_from - 1e-9:
            if self.t_lat0 is None:
                self.t_lat0 = obs.t
            x = 0.5 * self.lat_range * math.sin(2 * math.pi * self.lat_hz * (obs.t - self.t_lat0))
        elif self.t_lat0 is not None:
            self.t_lat0 = None  # sinusoid stops (at its zero: restarted from phase 0 next time)
        while self.k_scan < len(self.scan_t) and obs.t >= self.scan_t[self.k_scan] - 1e-9:
            self.on_scan(obs, self.depths[i], obs.tcp_position[0] - self.xy[0])
            self.k_scan += 1
        if t >= self.total_s:
            self._done = True
        return Command(position=np.array([self.xy[0] + x, self.xy[1], self.z0 - d]), state={"depth_command": d})


def _depth_schedule(p: ArmOCTTrainingParams) -> list[float]:
    s = p.step_mm
    down = list(np.arange(s, p.max_depth_mm + 1e-9, s))
    up = [d for d in down[::-1][1:] if d >= p.return_mm - 1e-9]
    seq = down + up
    low = [d for d in down if d > p.return_mm + 1e-9]
    for _ in range(p.cycles - 1):
        seq += low + [d for d in low[::-1][1:]] + ([p.return_mm] if up else [])
    return [d * 1e-3 for d in seq]


def _k_params(p, **kw) -> KonstantinovaParams:
    return KonstantinovaParams(**p.model_dump(include=set(PalpationRigParams.model_fields)), **kw)


def run_arm_oct_training(p: ArmOCTTrainingParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ...control.base import RunnerConfig
    from ...env.runner import run_controller
    from ...estimation import process_sequence
    from ...scenes.robotic_palpation import arm_kinematics
    from ...sensors.ft import FTSensor

    if p.return_mm > p.max_depth_mm:
        raise ConfigError("return_mm", p.return_mm, f"<= max_depth_mm ({p.max_depth_mm})")
    sim, site = build_location(_k_params(p))
    site = (site[0] + p.site_dx_mm * 1e-3, site[1] + p.site_dy_mm * 1e-3)
    streams = spawn_streams(rng, TRAINING_RNG_STREAMS)  # one stream per component (issue 15)
    oct_ = ProbeOCT(sim, p.pattern, p.oct_offset_y_mm * 1e-3, p.oct_top_mm * 1e-3, streams["oct"])
    ft = {"nano17": FTSensor("nano17", 1000.0, p.noise_scale, rng=streams["nano17"], filter_span=p.filter_span)}
    rows: list[dict] = []
    state = {"ref": None, "voxel": None}

    def on_scan(obs, depth, lateral):
        vol = oct_.scan(streams["oct"])
        if state["ref"] is None:
            state["ref"], state["voxel"], state["axes"] = vol.data, vol.voxel_size, vol.axes
            return
        sf = process_sequence(np.stack([state["ref"], vol.data]), state["voxel"], "C", roi_size=oct_.roi,
                              axes=state["axes"])
        rows.append({"t": obs.t, "X": sf.X[0], "ft": obs.normal_force, "true": _normal_true(sim), "depth": depth,
                     "ind": obs.indentation, "lat": lateral, "tip": sf.tip_px[1] - sf.tip_px[0]})

    depths = _depth_schedule(p)
    ctrl = _TrainingController(depths, p.move_ms * 1e-3, p.hold_ms * 1e-3, p.scan_after_ms * 1e-3, p.scans_per_pose,
                               p.lateral_range_mm * 1e-3, p.lateral_frequency_hz, p.lateral_from_mm * 1e-3, on_scan)

    ref_taken = [False]
    orig_tick = ctrl.tick

    def tick(obs):
        if not ref_taken[0]:
            ref_taken[0] = True
            on_scan(obs, 0.0, 0.0)
        return orig_tick(obs)

    ctrl.tick = tick  # reference volume on the first tick (at touch)
    cfg = RunnerConfig()
    log = run_controller(sim, ctrl, ctrl.total_s + 0.05, ft, arm_kinematics(), site_xy=site,
                         rng=streams["controller"], config=cfg)
    if not rows:
        raise ConfigError("arm_oct_training", log.reason, "a trial that reaches the step-down (no OCT samples)")
    X = np.array([r["X"] for r in rows])
    ctx.check_finite("features/C", X)
    res = TrialResult()
    res.attrs.update(stop_reason=log.reason, location=p.location, pattern=p.pattern, roi_px=oct_.roi,
                     voxel_size_m=list(state["voxel"]), acquisition_s=acquisition_s(p.pattern))
    f = log.ft["nano17"]
    res.set_group_attrs("ft/nano17", sensor="ATI Nano17 SI-12-0.12", frame="sensing (ATI convention)", rate_hz=1000.0,
                        filter_span=p.filter_span, noise_scale=p.noise_scale)
    res.add("ft/nano17/time", f["time"], "s")
    res.add("ft/nano17/force", f["force"], "N", columns="x,y,z")
    res.add("ground_truth/time", log.ground_truth["time"], "s")
    res.add("ground_truth/force", log.ground_truth["force"], "N", columns="x,y,z", description="FE force on the probe, phantom frame")
    res.add("features/C", X, "mixed", description="seed 000 features C (reference at touch, this volume)")
    res.add("features/ft_force", np.array([r["ft"] for r in rows]), "N",
            description=f"Nano17 -Fz at the scan, {p.filter_span}-sample moving average (the GRNN label)")
    res.add("features/true_force", np.array([r["true"] for r in rows]), "N", description="|FE Fz| at the scan (not a label)")
    res.add("features/depth", np.array([r["depth"] for r in rows]), "m", description="commanded depth of the pose")
    res.add("features/indentation", np.array([r["ind"] for r in rows]), "m", description="kinematic indentation at the scan")
    res.add("features/lateral", np.array([r["lat"] for r in rows]), "m", description="TCP x offset from the site at the scan")
    res.add("features/time", np.array([r["t"] for r in rows]), "s")
    res.add("features/tip_shift", np.array([r["tip"] for r in rows]), "px", columns="a0,a1",
            description="NCC-tracked tip shift from the reference")
    res.add_scalar("n_samples", len(rows), "1")
    res.add_scalar("contact_height", log.contact_height, "m")
    res.add_scalar("max_ft_force", float(max(r["ft"] for r in rows)), "N")
    return res


# Campaign-plan estimates of the two trial kinds, measured on the 2-core dev machine, 2 workers,
# nothing else running, FE cached (session 11): examples/campaigns/oct_palpation.toml (6 trials,
# 1.5 mm, 20 ms period): combined 6 s trials 8.9-10.2 s with 299 OCT estimates, static trials
# 4.3-4.4 s with 106; examples/campaigns/oct_palpation_training.toml (4 trials, 30 poses, 60
# volumes each): 2.7-3.7 s. With the arm's 1 kHz physics at the seed 001 combined literal rate
# (konstantinova2017.trial, same mesh) both fit ~0.022 s per OCT
# volume (scan, features, GRNN) and ~1.2 s per trial (set-up).
_ARM_WALL_PER_SIM_S = k17_wall_per_sim_s("combined", "zero")  # [s/s] the arm's physics, one source
_OCT_VOLUME_S = 0.022  # [s] per volume (above)
_TRIAL_SETUP_S = 1.2  # [s] per trial (above)


def _training_estimate_s(p: ArmOCTTrainingParams) -> float:
    n = len(_depth_schedule(p))
    sim_s = n * (p.move_ms + p.hold_ms) * 1e-3 + 1.0
    return _ARM_WALL_PER_SIM_S * sim_s + _OCT_VOLUME_S * n * p.scans_per_pose + _TRIAL_SETUP_S


register_trial_kind(
    "arm_oct_training", ArmOCTTrainingParams, run_arm_oct_training,
    estimate_s=_training_estimate_s, estimate_bytes=lambda p, record: 3e5,
    description="arm rig step-down with an OCT beside the probe: features C + Nano17 labels (GRNN training data)",
)


# ============================================================================ training data
def load_arm_training(manifest_or_dir, locations: tuple[str, ...] | None = None) -> dict:
    """Features C, Nano17 labels [N], FE force [N], depth [m], location and the validated
    :class:`ArmOCTTrainingParams` of the ok trials of an ``arm_oct_training`` campaign (path
    to its manifest.json or folder), read through :meth:`palpsim.campaign.Dataset.from_campaign`."""
    from ...campaign.dataset import Dataset

    d = Path(manifest_or_dir)
    d = d.parent if d.suffix == ".json" else d
    X, y, tr, dep, loc, params = [], [], [], [], [], []
    for td in Dataset.from_campaign(d, "arm_oct_training"):
        if td.status != "ok" or "features/C" not in td.arrays:
            continue
        if locations and td.model.location not in locations:
            continue
        a = td.arrays
        n = len(a["features/ft_force"])
        X.append(np.asarray(a["features/C"], float)), y.append(np.asarray(a["features/ft_force"], float))
        tr.append(np.asarray(a["features/true_force"], float)), dep.append(np.asarray(a["features/depth"], float))
        loc += [td.model.location] * n
        params.append(td.model)
    if not X:
        raise ConfigError("training", str(d), "an arm_oct_training campaign with ok trials")
    return {"X": np.concatenate(X), "y": np.concatenate(y), "true": np.concatenate(tr), "depth": np.concatenate(dep),
            "location": np.array(loc), "params": params}


# ============================================================================ palpation
class OCTPalpationParams(KonstantinovaParams):
    """konstantinova2017_palpation's parameters plus the OCT force source (mm / ms at the edge)."""

    training: ExistingFile = Field(description="manifest.json of an arm_oct_training campaign of the same rig (GRNN data)")
    force_source: Literal["oct", "ft"] = Field("oct", description=(
        "what the controller's normal force is: the OCT/GRNN estimate, or the Nano17 (the seed 001 trial, with the "
        "OCT estimate recorded open loop)"))
    training_locations: tuple[str, ...] = Field((), description="train on these locations only (empty: all)")
    pattern: Literal["oct32", "fast64"] = Field("oct32", description="OCT scan pattern; must match the training")
    period_ms: float = Field(20.0, ge=5, le=1000, description="one volume every period [ms] (>= the acquisition time)")
    compute_ms: float = Field(15.0, ge=0, le=1000, description=(
        "modelled processing latency of one estimate [ms] (features C + GRNN; measured ~10-15 ms on the 2-core dev box)"))
    check_delay_ms: float = Field(0.0, ge=0, le=120, description=(
        "AR wait after an increment before the force is compared [ms]; 0 = the OCT's worst-case age "
        "(period + acquisition / 2 + compute) for force_source = 'oct', the seed 001 settle through the moving "
        "average (filter_span / 1 kHz, 21 ms) for 'ft'"))
    spread: float = spread_field()
    oct_offset_y_mm: float = _oct_offset_y_field()
    oct_top_mm: float = _oct_top_field()

    @model_validator(mode="before")
    @classmethod
    def _case(cls, data):
        return merge_case(data, {"location", "strategy", "force_source"})


class OCTForceSource:
    """The ``force_source`` hook of :func:`palpsim.control.base.run_controller`.

    First call (touch): reference volume. Then one volume every ``period`` [s]; the
    simulator's snapshot stands for the middle of the acquisition, so the estimate is
    released ``acq / 2 + compute`` [s] later and held until the next release (0 N before
    the first). ``use`` False: estimates are recorded but None is returned (the controller
    keeps the F/T)."""

    def __init__(self, sim, probe_oct: ProbeOCT, estimator, period: float, acq: float, compute: float, ft_sensor,
                 rng: np.random.Generator, ctx: TrialContext | None = None, use: bool = True):
        if acq > period + 1e-12:
            raise ConfigError("period_ms", period * 1e3, f">= the acquisition time {acq * 1e3:.1f} ms of the pattern")
        self.sim, self.oct, self.est, self.period, self.acq, self.compute = sim, probe_oct, estimator, period, acq, compute
        self.ft, self.rng, self.ctx, self.use = ft_sensor, rng, ctx, use
        self.next_t = None
        self.pending: deque = deque()
        self.value = 0.0
        self.log = {k: [] for k in ("time", "release", "force", "ft_force", "true_force", "compute_s", "emulate_s")}

    def __call__(self, t: float) -> float | None:
        if self.next_t is None:
            vol = self.oct.scan(self.rng)
            self.est.set_reference(vol.data)
            self.next_t = t + self.period
        while t >= self.next_t - 1e-9:
            self.next_t += self.period
            t0 = time.perf_counter()
            vol = self.oct.scan(self.rng)
            t1 = time.perf_counter()
            F = self.est.estimate(vol.data)
            t2 = time.perf_counter()
            if self.ctx is not None:
                self.ctx.check_finite("estimator/force", F, step=len(self.log["time"]))
            lg = self.log
            lg["time"].append(t), lg["release"].append(t + 0.5 * self.acq + self.compute), lg["force"].append(F)
            s = self.ft.latest
            lg["ft_force"].append(0.0 if s is None else float(-s.force[2]))
            lg["true_force"].append(_normal_true(self.sim))
            lg["compute_s"].append(t2 - t1), lg["emulate_s"].append(t1 - t0)
            self.pending.append((t + 0.5 * self.acq + self.compute, F))
        while self.pending and self.pending[0][0] <= t + 1e-9:
            self.value = self.pending.popleft()[1]
        return self.value if self.use else None

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, float) for k, v in self.log.items()}


def _check_training_match(p: OCTPalpationParams, params: list) -> None:
    for tp in params:  # validated ArmOCTTrainingParams (their defaults filled in)
        for k, v in (("pattern", p.pattern), ("oct_offset_y_mm", p.oct_offset_y_mm), ("oct_top_mm", p.oct_top_mm)):
            got = getattr(tp, k)
            if (got != v) if isinstance(v, str) else not math.isclose(float(got), float(v)):
                raise ConfigError(k, v, f"the training campaign's value {got!r} (same OCT placement)")


def _add_k2017_outputs(res: TrialResult, p, log, ctrl, sim=None, ft=None) -> None:
    """The arrays and scalars konstantinova2017_palpation stores (the seed 001 report reads them)."""
    from ..konstantinova2017.trial import add_palpation_outputs

    add_palpation_outputs(res, p, log, ctrl, ft_attrs={
        "role": "ground truth and safety" if p.force_source == "oct" else "controller input and safety"}, sim=sim, ft=ft)


def run_oct_ar_palpation(p: OCTPalpationParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ...control.ar_palpation import ARPalpationController
    from ...env.runner import run_controller
    from ...scenes.robotic_palpation import arm_kinematics
    from ...estimation.force import OCTForceEstimator

    tr = load_arm_training(ctx.resolve_path(p.training), tuple(p.training_locations) or None)
    _check_training_match(p, tr["params"])
    X, y = tr["X"], tr["y"]
    # one stream per component (issue 15); spread 0: the RRSV search on the training data
    streams, spread = estimator_streams(rng, PALPATION_RNG_STREAMS, p.spread, X, y, p.training)

    sim, site = build_location(p)
    acq = acquisition_s(p.pattern)
    period, compute = p.period_ms * 1e-3, p.compute_ms * 1e-3
    check = p.check_delay_ms * 1e-3
    ctrl = make_controller(p)
    if check == 0.0:
        # the OCT estimate's worst-case age; the F/T: the seed 001 settle through its moving average
        check = math.ceil((period + 0.5 * acq + compute) * 1e3) * 1e-3 if p.force_source == "oct" else (
            ctrl.cfg.settle_s if isinstance(ctrl, ARPalpationController) else 0.0)
    if isinstance(ctrl, ARPalpationController):
        ctrl = ARPalpationController(replace(ctrl.cfg, check_delay_s=check))
    ft, cfg = rig_sensors(p, streams["nano17"])  # the seed 001 trial's Nano17 and runner limits
    nano = ft["nano17"]
    probe_oct = ProbeOCT(sim, p.pattern, p.oct_offset_y_mm * 1e-3, p.oct_top_mm * 1e-3, streams["oct"])
    voxel = (PATTERNS[p.pattern][1] * 1e-6,) * 2 + (probe_oct.scanner.config.axial_pixel,)
    est = OCTForceEstimator(X, y, voxel, spread, roi_size=probe_oct.roi)
    src = OCTForceSource(sim, probe_oct, est, period, acq, compute, nano, streams["oct"], ctx,
                         use=p.force_source == "oct")
    duration = 60.0 if p.strategy == "static" else p.duration_s
    w0 = time.perf_counter()
    from ..konstantinova2017.trial import rerun_observer

    log = run_controller(sim, ctrl, duration, ft, arm_kinematics(), site_xy=site,
                         rng=streams["controller"], config=cfg,
                         force_source=src, on_step=rerun_observer(ctx, nano))
    wall = time.perf_counter() - w0

    res = TrialResult()
    res.attrs.update(stop_reason=log.reason, location=p.location, strategy=p.strategy, nodule_mm=LOCATIONS[p.location][2],
                     force_source=p.force_source, pattern=p.pattern, spread=float(spread), n_training=int(len(y)),
                     check_delay_s=float(check),
                     oct_pattern=f"{p.pattern}: {PATTERNS[p.pattern][0]}^2 A-scans, {PATTERNS[p.pattern][1]:g} um, "
                                 f"{acq * 1e3:.1f} ms per volume at 76 kA/s, one per {p.period_ms:g} ms")
    from ..konstantinova2017.trial import contact_model_name

    res.attrs["contact_model"] = contact_model_name(sim)
    _add_k2017_outputs(res, p, log, ctrl, sim=sim, ft=nano)
    a = src.arrays()
    res.set_group_attrs("estimator", role="controller input" if p.force_source == "oct" else "open loop (recorded only)",
                        period_s=period, acquisition_s=acq, modelled_compute_s=compute)
    res.add("estimator/time", a["time"], "s", description="volume snapshot (mid-acquisition) time")
    res.add("estimator/release_time", a["release"], "s", description="when the estimate reaches the controller")
    res.add("estimator/force", a["force"], "N", description="GRNN force from OCT features C")
    res.add("estimator/ft_force", a["ft_force"], "N", description="Nano17 -Fz (filtered, as the F/T controller sees it) at the snapshot")
    res.add("estimator/true_force", a["true_force"], "N", description="|FE Fz| at the snapshot")
    res.add("estimator/compute_s", a["compute_s"], "s", description="measured wall time of features C + GRNN per estimate")
    res.add("estimator/emulate_s", a["emulate_s"], "s", description="measured wall time of the OCT emulation per volume")
    n = len(a["force"])
    if n:
        e = a["force"]
        res.add_scalar("rmse_oct_vs_ft", float(np.sqrt(np.mean((e - a["ft_force"]) ** 2))), "N")
        res.add_scalar("rmse_oct_vs_true", float(np.sqrt(np.mean((e - a["true_force"]) ** 2))), "N")
        res.add_scalar("rmse_ft_vs_true", float(np.sqrt(np.mean((a["ft_force"] - a["true_force"]) ** 2))), "N")
        if n > 2 and np.std(e) > 0 and np.std(a["ft_force"]) > 0:
            res.add_scalar("corr_oct_vs_ft", float(np.corrcoef(e, a["ft_force"])[0, 1]), "1")
        res.add_scalar("estimate_rate_hz", float((n - 1) / (a["time"][-1] - a["time"][0])) if n > 1 else math.nan, "Hz")
        res.add_scalar("compute_ms_median", float(np.median(a["compute_s"]) * 1e3), "ms")
        res.add_scalar("emulate_ms_median", float(np.median(a["emulate_s"]) * 1e3), "ms")
    res.add_scalar("n_estimates", n, "1")
    res.add_scalar("acquisition_ms", acq * 1e3, "ms")
    res.add_scalar("run_wall_s", wall, "s")
    if ctx.rerun is not None and getattr(ctx.rerun, "enabled", False) and n:
        ctx.rerun.log_scalars("estimator/force_oct", a["time"], a["force"])
        ctx.rerun.log_scalars("estimator/force_nano17", a["time"], a["ft_force"])
        ctx.rerun.log_scalars("estimator/force_true", a["time"], a["true_force"])
    return res


def _palpation_estimate_s(p: OCTPalpationParams) -> float:
    sim_s = 3.0 if p.strategy == "static" else p.duration_s + 2.0
    return (_ARM_WALL_PER_SIM_S * sim_s * (1.5 / p.mesh_size_mm) ** 2 + _OCT_VOLUME_S * sim_s / (p.period_ms * 1e-3)
            + _TRIAL_SETUP_S)


register_trial_kind(
    "oct_ar_palpation", OCTPalpationParams, run_oct_ar_palpation,
    estimate_s=_palpation_estimate_s,
    estimate_bytes=lambda p, record: 3e5 + (3e4 if p.strategy == "static" else 7e4 * p.duration_s),
    description="seed 001 AR palpation on the OCT/GRNN force estimate (seed 000), Nano17 as ground truth and safety",
)
