"""Trial kind ``closed_loop_indentation``: force-regulated indentation on the OCT estimate only.

The seed 000 hexapod rig (instrument on the gelatin cylinder, Nano43 under it, OCT above)
places the instrument at a random P0 on the undeformed surface exactly like
``otte2016_pose_set`` (same approach, same lift rule), takes a reference OCT volume there,
then runs a loop at ``period_ms`` (default 120 ms, the seed 001 loop period):

1. take one OCT volume (fast64: 64 x 64 A-scans at 76 kA/s = 54 ms of acquisition, which
   fits the 120 ms period; the telesto 128 x 128 pattern would take 216 ms and does not);
2. features C of the pair (reference, current) by :func:`palpsim.estimation.process_sequence`
   (30 px ROI, the same 3.84 mm as seed 000's 60 px at 64 um);
3. force estimate ``F_oct`` from a GRNN (:func:`palpsim.estimation.fit_grnn`) trained on the
   features and Nano43 labels of a seed 000 campaign of the same rig (``training``);
4. a vertical step ``dz = gain (F_target - F_oct) / k`` (k: stiffness [N/m] fitted through the
   origin of the training labels vs pose depth), clipped to ``max_step_mm`` and to
   ``max_depth_mm`` below P0 (the training range: beyond it the GRNN saturates), executed as a
   ``move_ms`` ramp, then held for the rest of the period.

The controller never reads the Nano43 or the FE: both are recorded as ground truth
(``ft/nano43``, ``ground_truth/force_magnitude``). Safety: the true FE force (a stand-in
for a hardware force limit switch) above ``safety_force_mN`` ends the trial with
``stop_reason = "force_limit"``, then the instrument retracts to P0.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from ...campaign.spec import ExistingFile
from ...campaign.trials import TrialContext, TrialParams, TrialResult, register_trial_kind
from ...errors import ConfigError
from ..common import estimator_streams, hexapod_rig, spread_field, window_steps
from ...estimation.force import ESTIMATOR_FEATURES as FEATURES, OCTForceEstimator  # the estimator (re-exported)

__all__ = ["ClosedLoopParams", "run_closed_loop", "OCTForceEstimator", "load_training", "closed_loop_features", "FEATURES",
           "RNG_STREAMS"]

RNG_STREAMS = ("spread_search", "nano43", "oct", "start")
"""The trial's random streams, spawned in this order from its generator
(:func:`palpsim.rngs.spawn_streams`): the estimator's spread search (its CV splits), the
Nano43's noise, the OCT scanner (speckle fields, then each volume's noise), the P0 start
location. A new consumer is appended at the end."""

FAST64_ACQ_S = 64 * 64 / 76e3  # s, fast64 volume at the Telesto's 76 kA/s line rate (seed 000, C)


class ClosedLoopParams(TrialParams):
    """Parameters (mm / mN / ms at the edge, SI inside)."""

    training: ExistingFile = Field(description="manifest.json of an otte2016_pose_set campaign of the same rig (GRNN data)")
    training_trajectories: tuple[str, ...] = Field(("downwards",), min_length=1, description=(
        "seed 000 trajectories the GRNN trains on (the loop moves straight down; measured: training on all six "
        "biased the estimate by -20 mN at 0.5 mm)"))
    E_kpa: float = Field(38.0, description="gelatin modulus [kPa], one of the seed 000 phantoms")
    target_force_mN: float = Field(10.0, gt=0, le=50, description="force to reach and hold [mN]")
    duration_s: float = Field(2.4, gt=0, le=60, description="closed-loop time after P0 [s]")
    period_ms: float = Field(120.0, ge=60, le=1000, description="loop period [ms] (seed 001: 120 ms)")
    gain: float = Field(0.6, gt=0, le=1.5, description="fraction of the stiffness-predicted step taken [-]")
    max_step_mm: float = Field(0.1, gt=0, le=0.5, description="largest step per period [mm] (seed 000 pose spacing)")
    max_depth_mm: float = Field(1.0, gt=0, le=3, description="deepest commanded depth below P0 [mm] (training range)")
    safety_force_mN: float = Field(40.0, gt=0, le=500, description="true-force limit that ends the trial [mN]")
    spread: float = spread_field()
    features: Literal["C", "A_depth"] = Field("C", description=(
        "OCT features of the estimator: C (the paper's 108 block features) or A_depth (one scalar, the deepest "
        "ΔS block: the report's scalar-depth diagnostic)"))
    label: Literal["normal", "magnitude"] = Field("normal", description=(
        "what the GRNN regresses and the loop regulates: -Fz of the Nano43 (normal: the push, unbiased at zero "
        "force) or |F| (the paper's label: |F| of the sensor noise alone reads ~1.5 mN with 54 ms windows, measured)"))
    zero_samples: bool = Field(True, description=(
        "train the GRNN on the campaign's zero-force samples at P0 too (removes its boundary bias at zero force)"))
    oct: Literal["fast64"] = Field("fast64", description="OCT pattern (only fast64 fits a 120 ms period)")
    start_radius_mm: float = Field(1.0, ge=0, le=5, description="disc of random P0 locations [mm]")
    oct_offset_y_mm: float = Field(1.5, ge=-4, le=4, description="scan field centre ahead of the phantom centre [mm]")
    mesh_size_mm: float = Field(1.5, ge=0.3, le=3, description="FE element size [mm]")
    refined_radius_mm: float = Field(5.0, ge=2, le=15, description="refined region / contact operator radius [mm]")
    move_ms: float = Field(20.0, ge=1, le=500, description="ramp of each step [ms]")
    ft_average_ms: float = Field(20.0, ge=1, le=500, description="Nano43 average at the end of each period [ms]")
    tare_ms: float = Field(100.0, ge=1, le=2000, description="Nano43 tare window at P0 [ms]")
    noise_scale: float = Field(1.5, ge=0, le=20, description="Nano43 noise sigma / resolution [-]")


def load_training(campaign_dir, zero_samples: bool = True, label: str = "normal") -> dict:
    """Seed 000 design matrix (features C), Nano43 labels [N] and pose depth [m] of a campaign;
    with ``zero_samples`` the trials' zero-force samples at P0 (depth 0) are appended.
    ``label``: ``"normal"`` (-Fz of the tared Nano43: the push on the phantom, unbiased at zero
    force) or ``"magnitude"`` (|F|, the paper's label; |F| of the noise alone is > 0)."""
    from ..otte2016.trial import collect

    if label not in ("magnitude", "normal"):
        raise ConfigError("label", label, "'magnitude' or 'normal'")
    ds = collect(campaign_dir)  # each trial file read once; step_mm from the validated OtteParams
    if label == "normal":
        ds["y"] = -ds["force"][:, 2]
        ds["zero"]["y"] = -ds["zero"]["force"][:, 2]
    ds["depth"] = ds["pose"] * ds["step_mm"] * 1e-3  # pose i at i x step_mm below P0 [m]
    z = ds["zero"]
    use = zero_samples and len(z["y"]) > 0
    if use:
        ds["X"] = {fs: np.vstack([ds["X"][fs], z["X"][fs]]) for fs in ds["X"]}
        ds["y"] = np.concatenate([ds["y"], z["y"]])
        ds["depth"] = np.concatenate([ds["depth"], np.zeros(len(z["y"]))])
        ds["trajectory"] = np.concatenate([ds["trajectory"], z["trajectory"]])
        ds["modulus"] = np.concatenate([ds["modulus"], z["modulus"]])
    ds["n_zero"] = int(len(z["y"])) if use else 0
    return ds




def closed_loop_features(ds: dict, features: str) -> np.ndarray:
    """Design matrix of a training set (``load_training``) for the estimator's features:
    ``"C"`` (the paper's 108 block features) or ``"A_depth"`` (one scalar: the deepest ΔS block,
    -min over the 36 blocks of A [m], the report's scalar-depth diagnostic)."""
    if features not in FEATURES:
        raise ConfigError("features", features, f"one of {list(FEATURES)}")
    return ds["X"]["C"] if features == "C" else -ds["X"]["A"].min(axis=1, keepdims=True)


def run_closed_loop(p: ClosedLoopParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ...control.trajectories import seed000_library
    from ...sensors.oct.sim_adapter import scan_simulation
    from ..otte2016.trial import APPROACH_CLEARANCE, MODULI_KPA, OtteParams, _oct_config, get_simulation

    if float(p.E_kpa) not in MODULI_KPA:
        raise ConfigError("E_kpa", p.E_kpa, f"one of {list(MODULI_KPA)} (seed 000 phantoms)")
    # --- estimator from the training campaign (features + Nano43 labels only)
    tr = load_training(ctx.resolve_path(p.training).parent, zero_samples=p.zero_samples, label=p.label)
    keep = np.isin(tr["trajectory"], list(p.training_trajectories))
    X, y, d = closed_loop_features(tr, p.features)[keep], tr["y"][keep], tr["depth"][keep]
    # one stream per component (issue 15); spread 0: the RRSV search on the training data
    streams, spread = estimator_streams(rng, RNG_STREAMS, p.spread, X, y, p.training)
    k_est = float(np.dot(d, y) / np.dot(d, d))  # N/m, least squares through the origin

    op = OtteParams(E_kpa=p.E_kpa, trajectory="downwards", mesh_size_mm=p.mesh_size_mm,
                    refined_radius_mm=p.refined_radius_mm, friction=0.0, oct="fast64")
    sim = get_simulation(op)
    dt = sim.dt
    n_move = window_steps(p.move_ms * 1e-3, dt)
    n_period = max(n_move + 1, int(round(p.period_ms * 1e-3 / dt)))
    n_avg = min(n_period - n_move, window_steps(p.ft_average_ms * 1e-3, dt))
    n_tare = window_steps(p.tare_ms * 1e-3, dt)
    n_iter = max(1, int(math.floor(p.duration_s / (n_period * dt))))

    ft_t, ft_F, gt_t, gt_F = [], [], [], []

    def ground_truth(sim) -> None:
        gt_t.append(sim.time)
        gt_F.append(np.linalg.norm(sim.last.force_on_probe))

    def samples(s) -> None:
        for x in s:
            ft_t.append(float(x.t))
            ft_F.append(np.asarray(x.force, float))

    # the rig, the Nano43, the OCT (speckle fields here) and the step path (coupled /
    # tissue-free steps, each sampling the Nano43), recording both
    _, ft, scanner, hx = hexapod_rig(sim, streams, p.noise_scale, _oct_config("fast64", p.oct_offset_y_mm * 1e-3),
                                     on_coupled=ground_truth, on_samples=samples)
    ramp, hold = hx.ramp, hx.hold

    p0 = seed000_library(streams["start"], step=1e-4, n_poses=1, start_radius=p.start_radius_mm * 1e-3,
                         table=(("downwards", 0.0, 1),))[0].poses[0]
    surface_z = float(sim.phantom_pose()[0][2])
    lift = hx.touch_lift(p0, surface_z, APPROACH_CLEARANCE)
    ft_t.clear(), ft_F.clear()
    P0 = p0.shifted(lift)
    t_start = sim.time
    ramp(P0, n_move)
    hold(n_period)
    hold(n_tare)
    ft.tare(n_tare)
    vol0 = scan_simulation(sim, scanner, rng=streams["oct"])
    est = OCTForceEstimator(X, y, vol0.voxel_size, spread, features=p.features, axes=vol0.axes)
    est.set_reference(vol0.data)

    F_tgt = p.target_force_mN * 1e-3
    max_depth, max_step = p.max_depth_mm * 1e-3, p.max_step_mm * 1e-3
    depth = 0.0
    it_t, it_est, it_ft, it_true, it_depth, it_fn = [], [], [], [], [], []
    reason = "complete"
    for i in range(n_iter):
        s = ramp(P0.shifted(-depth), n_move) + hold(n_period - n_move)
        w = np.array([x.force for x in s[-n_avg:]], float)
        F_ft = float(np.linalg.norm(w.mean(axis=0)))
        it_fn.append(float(-w.mean(axis=0)[2]))
        F_true = float(np.linalg.norm(sim.last.force_on_probe))
        ctx.check_finite("ground_truth/force", F_true, step=i)
        vol = scan_simulation(sim, scanner, rng=streams["oct"])
        F_hat = est.estimate(vol.data)
        ctx.check_finite("estimator/force", F_hat, step=i)
        it_t.append(sim.time - t_start), it_est.append(F_hat), it_ft.append(F_ft)
        it_true.append(F_true), it_depth.append(depth)
        if F_true > p.safety_force_mN * 1e-3:
            reason = "force_limit"
            break
        dz = float(np.clip(p.gain * (F_tgt - F_hat) / k_est, -max_step, max_step))
        depth = float(np.clip(depth + dz, 0.0, max_depth))
    ramp(P0, 2 * n_move)  # retract to P0

    it_t, it_est, it_ft, it_true, it_depth, it_fn = map(np.asarray, (it_t, it_est, it_ft, it_true, it_depth, it_fn))
    half = len(it_t) // 2
    res = TrialResult()
    res.attrs.update(stop_reason=reason, spread=float(spread), k_est_N_per_m=k_est, lift=float(lift),
                     n_training=int(len(y)), n_zero_samples=int(tr["n_zero"]), label=p.label, features=p.features,
                     oct_pattern="fast64 64x64, 128 um, 54 ms per volume")
    res.set_group_attrs("ft/nano43", sensor="ATI Nano43 SI-18-0.25", frame="sensing (ATI convention)", rate_hz=1000.0,
                        role="ground truth only (not used by the controller)")
    res.add("ft/nano43/time", np.asarray(ft_t, float) - t_start, "s")
    res.add("ft/nano43/force", np.asarray(ft_F, float).reshape(-1, 3), "N", columns="x,y,z")
    res.add("ground_truth/time", np.asarray(gt_t, float) - t_start, "s")
    res.add("ground_truth/force_magnitude", np.asarray(gt_F, float), "N", description="|FE force on the instrument|")
    res.add("estimator/time", it_t, "s", description="end of each loop period (scan time)")
    res.add("estimator/force", it_est, "N", description="GRNN force from OCT features C (the controller's input)")
    res.add("estimator/nano43_force", it_ft, "N", description="|Nano43| mean over the last ft_average_ms of the period")
    res.add("estimator/true_force", it_true, "N", description="|FE force| at the scan")
    res.add("estimator/nano43_normal_force", it_fn, "N", description="-Fz of the Nano43 mean (the push on the phantom)")
    res.add("controller/time", it_t, "s")
    res.add("controller/depth", it_depth, "m", description="commanded depth below P0 during the period")
    res.add_scalar("target_force", F_tgt, "N")
    res.add_scalar("rmse_oct_vs_nano43", float(np.sqrt(np.mean((it_est - it_ft) ** 2))), "N")
    res.add_scalar("rmse_oct_vs_true", float(np.sqrt(np.mean((it_est - it_true) ** 2))), "N")
    res.add_scalar("hold_mean_true_force", float(it_true[half:].mean()), "N")
    res.add_scalar("hold_error_true", float(it_true[half:].mean() - F_tgt), "N")
    res.add_scalar("hold_mean_nano43_force", float(it_ft[half:].mean()), "N")
    res.add_scalar("estimate_at_p0", float(it_est[0]), "N")
    res.add_scalar("max_true_force", float(np.max(gt_F)), "N")
    if ctx.rerun is not None and getattr(ctx.rerun, "enabled", False):
        ctx.rerun.log_scalars("estimator/force_oct", it_t, it_est)
        ctx.rerun.log_scalars("estimator/force_nano43", it_t, it_ft)
        ctx.rerun.log_scalars("estimator/target", it_t, np.full(len(it_t), F_tgt))
        ctx.rerun.log_scalars("ground_truth/force_magnitude", res.arrays["ground_truth/time"].data,
                              res.arrays["ground_truth/force_magnitude"].data)
        ctx.rerun.log_scalars("sensors/ft/nano43/force", res.arrays["ft/nano43/time"].data,
                              res.arrays["ft/nano43/force"].data)
        ctx.rerun.log_scalars("controller/depth", it_t, it_depth)
    return res


def _estimate_s(p: ClosedLoopParams) -> float:
    # ~1 ms per coupled step at 1.5 mm frictionless, ~0.7 s per fast64 volume + features (dev box)
    n_iter = p.duration_s / (p.period_ms * 1e-3)
    return (p.duration_s + 0.5) * (1.5 / p.mesh_size_mm) ** 2 + 0.7 * (n_iter + 1) + 3.0


register_trial_kind(
    "closed_loop_indentation", ClosedLoopParams, run_closed_loop,
    estimate_s=_estimate_s, estimate_bytes=lambda p, record: 1e5 + 3e4 * p.duration_s,
    description="hexapod force-regulated indentation on the OCT/GRNN force estimate (Nano43 as ground truth)",
)
