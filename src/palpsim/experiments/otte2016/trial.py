"""Trial kind ``otte2016_pose_set``: one seed 000 pose set (Otte et al. 2016) in simulation.

One trial = one set of Table I: the PI H-820 hexapod places the 3D-printed instrument at a
random start P0 on the gelatin cylinder (on the ATI Nano43), then drives it through
``n_poses`` poses ``step_mm`` apart along the trajectory; at every pose (P0 included) the
rig settles quasi-statically, the Nano43 force (tared at P0; the regression label) is
averaged over the last ``ft_average_ms`` of the settle, the FE contact force and the true
tip pose are recorded as ground truth, and an OCT volume is taken. ``process_sequence``
turns the volumes into the feature sets A (ΔS), B (Δn), C (both); the estimator side sees
only the volumes and the Nano43 label (see docs/otte2016.md).

Choices that are ours, not the paper's (all parameters or documented constants):
- P0 "on the surface": the lowest point of the instrument's capsule touches the undeformed
  surface (the scene's home pose puts the rod's axis end there, which for the 45 deg tilt
  and 1.5 mm radius would already indent r (1 - cos 45 deg) = 0.44 mm).
- The approach to P0 runs 1 mm above it without the tissue (nothing touches), then the
  coupled simulation moves down to P0.
- Quasi-static settle: ``move_ms`` linear ramp + ``settle_ms`` hold per pose (assumed; the
  phantom model is quasi-static, the settle lets the hexapod's servo and the Nano43 mount
  come to rest).
- The OCT field (8.2 mm) is centred ``oct_offset_y_mm`` ahead (+y) of the phantom centre
  and P0 drawn in a 1 mm disc, so the tip and the ROI ahead of it stay in the field.
- Nano43: tared on ``tare_ms`` of samples at P0; each pose's label is the mean over the time
  the OCT volume takes (``label_window = "acquisition"``: A-scans / A-scan rate, 216 ms for
  the telesto 128 x 128 at 76 kHz), held after the settle; ``"fixed"`` keeps the older mean
  over the last ``ft_average_ms`` of the settle (the paper does not say how it sampled).
- Zero-force sample (``zero_sample``): a second volume at P0, its features against the first
  and its Nano43 label (``features/{A,B,C}_zero``, ``ft/nano43/zero_force``): the protocol
  records P0 anyway; the estimator may train on it (the GRNN's boundary at zero force).
- Rig scatter (campaign parameters): ``E_scatter_pct`` (two phantoms per modulus),
  ``p0_error_mm`` (P0 placement error, uniform, + above the surface), ``friction``.
- fast64 volumes (128 µm pitch) use a 30 px ROI so the ROI covers the same 3.84 mm as the
  paper's 60 px at 64 µm.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from ...campaign.trials import merge_case, TrialContext, TrialParams, TrialResult, register_trial_kind
from ...rngs import spawn_streams
from ..common import hexapod_rig, window_steps
from ...scenes.oct_indentation import APPROACH_CLEARANCE, MODULI_KPA  # the rig's numbers (one source)

__all__ = ["OtteParams", "run_otte2016", "TRAJECTORIES", "MODULI_KPA", "SETS_PER_TRAJECTORY", "get_simulation", "clear_cache",
           "collect", "load_design", "KIND", "RNG_STREAMS"]

RNG_STREAMS = ("trajectory", "nano43", "oct", "p0_offset")
"""The trial's random streams, spawned in this order from its generator
(:func:`palpsim.rngs.spawn_streams`): the trajectory library's start location, the Nano43's
noise, the OCT scanner (its speckle fields at construction, then each volume's noise), the P0
placement error. A new consumer is appended at the end."""

# trajectory name -> (kind, angle_deg) of palpsim.control.trajectories (Table I, seed 000: C;
# left/right angle: the library's assumed lateral angle, NaN here = its default)
TRAJECTORIES: dict[str, tuple[str, float]] = {
    "downwards": ("downwards", 0.0),
    "forward5": ("forward", 5.0),
    "forward10": ("forward", 10.0),
    "forward15": ("forward", 15.0),
    "left": ("left", math.nan),
    "right": ("right", math.nan),
}
SETS_PER_TRAJECTORY = {"downwards": 10, "forward5": 5, "forward10": 5, "forward15": 5, "left": 10, "right": 10}  # Table I (C)
NANO43_LABEL = "ATI Nano43 SI-18-0.25"
KIND = "otte2016_pose_set"


class OtteParams(TrialParams):
    """Parameters (mm / kPa / ms at the edge, SI inside)."""

    E_kpa: float = Field(description="gelatin Young's modulus [kPa], one of MODULI_KPA (seed 000)")
    trajectory: Literal["downwards", "forward5", "forward10", "forward15", "left", "right"] = Field(
        description="Table I trajectory")
    set_index: int = Field(0, ge=0, le=9, description="set number within the trajectory (Table I counts)")
    n_poses: int = Field(10, ge=1, le=50, description="poses after P0 (paper: 10)")
    step_mm: float = Field(0.1, gt=0, le=1.0, description="pose spacing in robot coordinates [mm] (paper: 0.1)")
    start_radius_mm: float = Field(1.0, ge=0, le=5, description="disc of random P0 locations [mm] (assumed)")
    oct_offset_y_mm: float = Field(1.5, ge=-4, le=4, description="scan field centre ahead of the phantom centre, world +y [mm] (assumed)")
    lateral_angle_deg: float = Field(10.0, ge=0, lt=90, description="alpha of left/right [deg] (assumed)")
    oct: Literal["telesto", "fast64"] = Field("telesto", description="OCT preset: 128x128x512 @ 64 um or 64x64 @ 128 um")
    store_volumes: bool = Field(False, description="store the OCT volumes (also needs [record] oct_volumes)")
    mesh_size_mm: float = Field(1.0, ge=0.3, le=3, description="FE element size around the start disc [mm]")
    refined_radius_mm: float = Field(5.0, ge=2, le=15, description="radius of the refined region and contact operator [mm]")
    friction: float = Field(0.0, ge=0, le=2, description="Coulomb mu gelatin/resin [-] (assumed; 0 = frictionless)")
    E_scatter_pct: float = Field(0.0, ge=0, le=20, description=(
        "two phantoms per modulus at E (1 -/+ E_scatter_pct / 100); sets alternate between them by "
        "set_index parity [%] (assumed; the report and estimator see only the nominal E)"))
    p0_error_mm: float = Field(0.0, ge=0, le=0.5, description=(
        "P0 placement error: the tip starts uniformly in [-e, +e] above (+) / into (-) the surface [mm] "
        "(assumed: tracking-camera calibration)"))
    label_window: Literal["acquisition", "fixed"] = Field("acquisition", description=(
        "Nano43 label: mean over the OCT volume's acquisition time (A-scans / A-scan rate) after the settle, "
        "or over the last ft_average_ms of the settle (fixed)"))
    zero_sample: bool = Field(True, description=(
        "record a zero-force sample at P0: a second volume at P0 (features against the first) and its Nano43 label"))
    move_ms: float = Field(20.0, ge=1, le=1000, description="linear ramp between poses [ms] (assumed)")
    settle_ms: float = Field(30.0, ge=5, le=2000, description="hold before recording each pose [ms] (assumed)")
    ft_average_ms: float = Field(20.0, ge=1, le=2000, description="Nano43 average at the end of the hold [ms] (assumed)")
    tare_ms: float = Field(100.0, ge=1, le=2000, description="Nano43 tare (bias) window at P0 [ms] (assumed)")
    noise_scale: float = Field(1.5, ge=0, le=20, description="Nano43 noise sigma / resolution [-]")

    @model_validator(mode="before")
    @classmethod
    def _case(cls, data):
        """``case = {trajectory = ..., set_index = ...}``: sweep both together (Table I counts differ)."""
        return merge_case(data, {"trajectory", "set_index"})

    @model_validator(mode="after")
    def _check(self):
        if float(self.E_kpa) not in MODULI_KPA:
            raise ValueError(f"E_kpa = {self.E_kpa}: allowed one of {list(MODULI_KPA)} (seed 000 phantoms)")
        n = SETS_PER_TRAJECTORY[self.trajectory]
        if self.set_index >= n:
            raise ValueError(f"set_index = {self.set_index}: allowed 0..{n - 1} for trajectory {self.trajectory} (Table I)")
        if self.label_window == "fixed" and self.ft_average_ms > self.settle_ms:
            raise ValueError(f"ft_average_ms = {self.ft_average_ms}: allowed <= settle_ms ({self.settle_ms})")
        return self


def phantom_E(p: OtteParams) -> float:
    """Young's modulus of the physical phantom a set uses [Pa]: nominal x (1 -/+ scatter),
    phantom 0 (even set_index) soft side, phantom 1 (odd) stiff side."""
    sign = -1.0 if getattr(p, "set_index", 0) % 2 == 0 else 1.0
    return float(p.E_kpa) * 1e3 * (1.0 + sign * float(getattr(p, "E_scatter_pct", 0.0)) / 100.0)


def get_simulation(p: OtteParams):
    """A fresh :class:`palpsim.sim.Simulation` on the worker's cached scene and phantom
    (:func:`palpsim.scenes.oct_indentation.indentation_simulation` for the trial's phantom)."""
    from ...scenes.oct_indentation import indentation_simulation

    return indentation_simulation(float(p.E_kpa), phantom_E(p), float(p.mesh_size_mm), float(p.refined_radius_mm),
                                  float(p.friction))


def clear_cache() -> None:
    from ...scenes.oct_indentation import clear_simulation_cache

    clear_simulation_cache()


def _oct_config(name: str, offset_y: float):
    from ...scenes.oct_indentation import oct_config

    return oct_config(name, offset_y)


def run_otte2016(p: OtteParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    from ...control.trajectories import seed000_library
    from ...estimation import process_sequences
    from ...sensors.oct.sim_adapter import scan_simulation

    kind, angle = TRAJECTORIES[p.trajectory]
    streams = spawn_streams(rng, RNG_STREAMS)  # one stream per component (issue 15)
    tset = seed000_library(streams["trajectory"], step=p.step_mm * 1e-3, n_poses=p.n_poses, start_radius=p.start_radius_mm * 1e-3,
                           lateral_angle_deg=p.lateral_angle_deg, table=((kind, angle, 1),))[0]
    sim = get_simulation(p)
    scene, m, d = sim.scene, sim.model, sim.data
    cfg = _oct_config(p.oct, p.oct_offset_y_mm * 1e-3)
    # the rig, the Nano43, the OCT (speckle fields here, each volume's noise from the same
    # stream) and the step path: coupled / tissue-free steps, each sampling the Nano43
    rig, ft, scanner, hx = hexapod_rig(sim, streams, p.noise_scale, cfg)
    ramp, hold = hx.ramp, hx.hold
    dt = sim.dt
    n_move = window_steps(p.move_ms * 1e-3, dt)
    n_settle = window_steps(p.settle_ms * 1e-3, dt)
    n_avg = window_steps(p.ft_average_ms * 1e-3, dt)
    n_tare = window_steps(p.tare_ms * 1e-3, dt)
    # label window: the OCT volume's acquisition (telesto 128 x 128 / 76 kHz = 216 ms) after the settle
    n_acq = window_steps(cfg.acquisition_time, dt)
    n_label = n_acq if p.label_window == "acquisition" else n_avg

    # tissue-free approach, then the lift that puts the capsule's lowest point on the
    # undeformed surface (the phantom origin is on its top)
    surface_z = float(sim.phantom_pose()[0][2])
    lift = hx.touch_lift(tset.poses[0], surface_z, APPROACH_CLEARANCE)
    # P0 placement error (tracking camera): + above the surface, - into it
    p0_offset = float(streams["p0_offset"].uniform(-1.0, 1.0)) * p.p0_error_mm * 1e-3 if p.p0_error_mm > 0 else 0.0
    poses = [q.shifted(lift + p0_offset) for q in tset.poses]

    n_rec = len(poses)
    F_ft = np.zeros((n_rec, 3))
    T_ft = np.zeros((n_rec, 3))
    F_true = np.zeros((n_rec, 3))
    depth = np.zeros(n_rec)
    n_active = np.zeros(n_rec, np.int64)
    tip = np.zeros((n_rec, 3))
    tip_depth = np.zeros(n_rec)
    deflection = np.zeros((n_rec, 3))
    trocar_F = np.zeros(n_rec)
    axis = np.zeros((n_rec, 3))
    t_rec = np.zeros(n_rec)
    vols = []
    rec = ctx.rerun if ctx.rerun is not None and getattr(ctx.rerun, "enabled", False) else None
    R_ph = sim.phantom_pose()[1]
    o_ph = sim.phantom_pose()[0]
    inst = m.body(scene.probe_body).id  # the rod's tip segment (the FE contact acts on it)

    def label(s: list) -> tuple[np.ndarray, np.ndarray]:
        w = np.array([np.concatenate([x.force, x.torque]) for x in s[-n_label:]])
        return w[:, :3].mean(axis=0), w[:, 3:].mean(axis=0)

    zero = None
    for i, pose in enumerate(poses):
        s = ramp(pose, n_move) + hold(n_settle)
        if i == 0:
            s = hold(n_tare)
            ft.tare(n_tare)  # Net F/T bias at P0 (instrument touching, no load)
            s = hold(n_label)
        elif p.label_window == "acquisition":
            s = hold(n_label)  # the volume is acquired over this window; the rig is at rest
        F_ft[i], T_ft[i] = label(s)
        res = sim.last
        F_true[i] = res.force_on_probe
        depth[i] = res.max_indentation
        n_active[i] = res.n_active
        tip[i] = R_ph.T @ (rig.tip_position(d) - o_ph)
        tip_depth[i] = surface_z - rig.instrument_lowest_z(d)
        deflection[i] = R_ph.T @ rig.rod_deflection(d)
        trocar_F[i] = rig.trocar_force(d)
        axis[i] = R_ph.T @ d.xmat[inst].reshape(3, 3)[:, 2]
        t_rec[i] = sim.time
        ctx.check_finite("ground_truth/force", F_true[i], step=i)
        ctx.check_finite("ft/nano43/force", F_ft[i], step=i)
        vols.append(scan_simulation(sim, scanner, rng=streams["oct"]))
        if i == 0 and p.zero_sample:  # a second volume at P0 and its label: a zero-force sample
            zF, _ = label(hold(n_label))
            zero = (zF, scan_simulation(sim, scanner, rng=streams["oct"]).data)
        if rec is not None:
            _log_pose(rec, sim, vols[-1], F_ft[i], F_true[i], tip[i], inst, last=i == len(poses) - 1)

    voxel, axes = vols[0].voxel_size, vols[0].axes  # (y, x, depth): the pipeline takes them by name
    data = np.stack([v.data for v in vols])
    roi = 60 if p.oct == "telesto" else 30
    feats = process_sequences(data, voxel, ("A", "B", "C"), roi_size=roi, axes=axes)  # one segmentation, three sets
    if zero is not None:
        pair = np.stack([data[0], zero[1]])
        zfeats = process_sequences(pair, voxel, ("A", "B", "C"), roi_size=roi, axes=axes)

    res = TrialResult()
    res.attrs.update(trajectory=p.trajectory, trajectory_kind=kind, angle_deg=float(tset.angle_deg),
                     E=float(p.E_kpa) * 1e3, E_true=phantom_E(p), phantom=int(p.set_index % 2),
                     start_x=float(tset.start_xy[0]), start_y=float(tset.start_xy[1]),
                     lift=float(lift), p0_offset=p0_offset)
    res.set_group_attrs("ft/nano43", sensor=NANO43_LABEL, frame="sensing (ATI convention)", rate_hz=1000.0,
                        noise_scale=p.noise_scale, average_s=n_label * dt, label_window=p.label_window, tare="P0")
    res.add("ft/nano43/time", t_rec, "s", description="end of each pose's averaging window")
    res.add("ft/nano43/force", F_ft, "N", columns="x,y,z", description="per pose P0..PN: mean of the tared samples")
    res.add("ft/nano43/torque", T_ft, "N m", columns="x,y,z")
    res.add("ft/nano43/force_magnitude", np.linalg.norm(F_ft, axis=1), "N",
            description="|F| per pose P0..PN: the regression label (P1..PN)")
    res.add("poses/tip/time", t_rec, "s")
    res.add("poses/tip/position", tip, "m", columns="x,y,z", description="true tip site, phantom frame")
    res.add("poses/tip/axis", axis, "1", columns="x,y,z", description="axis of the tip segment (tip to proximal end), phantom frame")
    res.add("poses/tip/depth", tip_depth, "m",
            description="true depth of the tip capsule's lowest point below the undeformed surface (P0: ~0)")
    res.add("poses/rod/deflection", deflection, "m", columns="x,y,z",
            description="tip minus the rigid-rod tip (bending: gravity sag + tissue + trocar), phantom frame")
    res.add("poses/trocar/force", trocar_F, "N", description="|contact force of the trocar sleeve on the rod| (0: free in the clearance)")
    res.add("poses/hexapod/command", np.array([[q.x, q.y, q.z] for q in poses]), "m", columns="x,y,z",
            description="commanded platform translation (robot coordinates), P0 lift included")
    res.add("ground_truth/time", t_rec, "s")
    res.add("ground_truth/force", F_true, "N", columns="x,y,z", description="FE force on the instrument, phantom frame")
    res.add("ground_truth/force_magnitude", np.linalg.norm(F_true, axis=1), "N")
    res.add("ground_truth/depth", depth, "m", description="deepest penetration below the undeformed surface")
    res.add("ground_truth/n_active", n_active, "1", description="surface nodes in contact")
    units = {"A": "m", "B": "1", "C": "m (first 36: dS), 1 (then dn_u, dn_v)"}
    for fs, sf in feats.items():
        res.add(f"features/{fs}", sf.X, units[fs], description=f"feature set {fs}, poses P1..PN (docs/estimation.md)")
    res.add("features/tip_px", feats["C"].tip_px, "1", columns=",".join(feats["C"].lateral_axes),
            description="tracked tip [px] along the volume's y (slow) and x (fast) axes, P0..PN")
    res.add("features/roi_shift_px", feats["C"].roi_shift_px, "1", description="ROI border shifts [px]")
    res.add("features/voxel_size", np.array(voxel), "m", columns=",".join(axes),
            description="voxel size along the volume's axes (y, x, depth)")
    if zero is not None:
        for fs, sf in zfeats.items():
            res.add(f"features/{fs}_zero", sf.X, units[fs],
                    description=f"feature set {fs} of a second P0 volume against the first (zero-force sample)")
        res.add("ft/nano43/zero_force", zero[0][None, :], "N", columns="x,y,z",
                description="Nano43 mean over the second P0 volume's window (tared): the zero-force label")
    res.add_scalar("max_force_nano43", float(np.linalg.norm(F_ft, axis=1).max()), "N")
    res.add_scalar("max_force_true", float(np.linalg.norm(F_true, axis=1).max()), "N")
    res.add_scalar("max_depth", float(depth.max()), "m")
    res.add_scalar("max_tip_depth", float(tip_depth.max()), "m")
    res.add_scalar("max_rod_deflection_change", float(np.linalg.norm(deflection - deflection[0], axis=1).max()), "m")
    if p.store_volumes and (ctx.record is None or ctx.record.oct_volumes):
        res.add("oct/volumes", data, "dB", chunks=(1, *data.shape[1:]), description="[pose, y, x, depth], P0..PN")
    return res


def collect(campaign_dir) -> dict:
    """Design matrices and labels from the ok trials: ``{"X": {A,B,C}, "y" [N], "modulus" [Pa],
    "trajectory", "pose", "set_id", "n_trials"}`` for poses P1..PN (the paper's samples), and
    ``"zero"``: the zero-force samples at P0 where the trials recorded them (``{"X": {A,B,C},
    "y" [N], "modulus", "trajectory", "set_id"}``, empty arrays otherwise).

    ``campaign_dir``: a campaign directory, or a :class:`palpsim.campaign.Dataset` already
    read (:meth:`~palpsim.campaign.Dataset.from_campaign`, parameters validated by
    :class:`OtteParams`); each trial file is read once. Also ``"step_mm"``: the trials' pose
    spacing per sample [mm] (the validated ``step_mm``)."""
    from ...campaign.dataset import Dataset

    X = {"A": [], "B": [], "C": []}
    y, mod, traj, pose, sid = [], [], [], [], []
    Z = {"X": {"A": [], "B": [], "C": []}, "y": [], "modulus": [], "trajectory": [], "set_id": [], "force": []}
    setno, disp, tipd, ftrue, fvec, step = [], [], [], [], [], []
    n = 0
    ds = campaign_dir if isinstance(campaign_dir, Dataset) else Dataset.from_campaign(campaign_dir, KIND)
    for k, td in enumerate(ds):
        if td.status != "ok" or "features/C" not in td.arrays:
            continue
        n += 1
        Fm = np.asarray(td.arrays["ft/nano43/force_magnitude"], float)[1:]  # P1..PN
        for fs in X:
            X[fs].append(np.asarray(td.arrays[f"features/{fs}"], float))
        m = len(Fm)
        y.append(Fm)
        mod.append(np.full(m, float(td.model.E_kpa) * 1e3))
        traj.append(np.full(m, str(td.model.trajectory), dtype=object))
        pose.append(np.arange(1, m + 1))
        sid.append(np.full(m, k))
        setno.append(np.full(m, int(td.model.set_index)))
        step.append(np.full(m, float(td.model.step_mm)))
        fvec.append(np.asarray(td.arrays["ft/nano43/force"], float)[1:])
        a = td.arrays
        cmd = np.asarray(a["poses/hexapod/command"], float) if "poses/hexapod/command" in a else np.zeros((m + 1, 3))
        disp.append(cmd[1:] - cmd[0])
        tipd.append(np.asarray(a["poses/tip/depth"], float)[1:] - float(a["poses/tip/depth"][0])
                    if "poses/tip/depth" in a else np.full(m, np.nan))
        ftrue.append(np.asarray(a["ground_truth/force_magnitude"], float)[1:]
                     if "ground_truth/force_magnitude" in a else np.full(m, np.nan))
        if "features/C_zero" in td.arrays:
            for fs in X:
                Z["X"][fs].append(np.asarray(td.arrays[f"features/{fs}_zero"], float))
            Z["y"].append(np.linalg.norm(np.asarray(td.arrays["ft/nano43/zero_force"], float), axis=1))
            Z["force"].append(np.asarray(td.arrays["ft/nano43/zero_force"], float).reshape(-1, 3))
            Z["modulus"].append(float(td.model.E_kpa) * 1e3)
            Z["trajectory"].append(str(td.model.trajectory))
            Z["set_id"].append(k)
    if not n:
        raise ValueError(f"{ds.path}: no ok otte2016_pose_set trials with features")
    nf = {fs: X[fs][0].shape[1] for fs in X}
    zero = {"X": {fs: np.vstack(v) if v else np.zeros((0, nf[fs])) for fs, v in Z["X"].items()},
            "y": np.concatenate(Z["y"]) if Z["y"] else np.zeros(0), "modulus": np.asarray(Z["modulus"], float),
            "trajectory": np.asarray(Z["trajectory"], dtype=str), "set_id": np.asarray(Z["set_id"], int),
            "force": np.vstack(Z["force"]) if Z["force"] else np.zeros((0, 3))}
    return {"X": {fs: np.vstack(v) for fs, v in X.items()}, "y": np.concatenate(y), "modulus": np.concatenate(mod),
            "trajectory": np.concatenate(traj).astype(str), "pose": np.concatenate(pose),
            "set_id": np.concatenate(sid), "set_index": np.concatenate(setno), "n_trials": n, "zero": zero,
            "force": np.vstack(fvec), "step_mm": np.concatenate(step),
            "displacement": np.vstack(disp), "tip_depth": np.concatenate(tipd), "force_true": np.concatenate(ftrue)}


def load_design(path, feature_set: str = "C"):
    """The GRNN design matrix (:class:`palpsim.estimation.Dataset`) of a seed 000 campaign
    directory: features ``feature_set`` and Nano43 |F| labels of its ok trials."""
    from ...errors import ConfigError
    from ...estimation.data import Dataset as Design

    try:
        ds = collect(path)
    except ValueError as exc:
        raise ConfigError("data", str(path), f"a campaign with ok otte2016_pose_set trials ({exc})") from None
    if feature_set not in ds["X"]:
        raise ConfigError("feature_set", feature_set, f"one of {sorted(ds['X'])}")
    return Design(X=ds["X"][feature_set], y=ds["y"], modulus=ds["modulus"], trajectory=ds["trajectory"],
                  pose=ds["pose"], set_id=ds["set_id"], source=str(path))


def _estimate_s(p: OtteParams) -> float:
    # measured (session 4, the full scenes/otte2016.toml on 2 workers, dev box under load):
    # median 9.8 s per telesto trial at mesh 1.0 mm, mu 0.2: ~0.45 ms per coupled step (the
    # capsule touches a few nodes; weakly mesh-dependent) and ~0.6 s per volume for the scan
    # plus its share of the feature extraction (one segmentation for A, B and C); fast64
    # volumes have a quarter of the A-scans
    acq_ms = (64 * 64 if p.oct == "fast64" else 128 * 128) / 76.0  # A-scans at 76 kHz [ms]
    label_ms = acq_ms if p.label_window == "acquisition" else 0.0
    steps = (0.4 / 1e-3 + (p.n_poses + 1) * (p.move_ms + p.settle_ms + label_ms) + p.ft_average_ms + p.tare_ms
             + (label_ms if p.zero_sample else 0.0))
    per_step = 0.45e-3 * (1.0 / p.mesh_size_mm) * (1.1 if p.friction > 0 else 1.0)
    scan = 0.15 if p.oct == "fast64" else 0.6
    return 1.0 + steps * per_step + (p.n_poses + 1 + int(p.zero_sample)) * scan


def _estimate_bytes(p: OtteParams, record) -> float:
    nvox = (64 * 64 if p.oct == "fast64" else 128 * 128) * 512
    vol = 4 * nvox * (p.n_poses + 1) * 0.5 if (p.store_volumes and getattr(record, "oct_volumes", False)) else 0
    return 6e4 + 1e3 * p.n_poses + vol


register_trial_kind(
    KIND, OtteParams, run_otte2016,
    estimate_s=_estimate_s, estimate_bytes=_estimate_bytes,
    description="seed 000 pose set: hexapod instrument into gelatin on the Nano43, OCT volumes, features A/B/C",
)


def _log_pose(rec, sim, vol, F_ft, F_true, tip, inst_body: int, last: bool) -> None:
    """Rerun: deformed phantom surface, instrument pose and tip (all in the phantom frame,
    Rerun's ``world``: :mod:`palpsim.viz.rerun`), forces, the central OCT B-scan, and the
    whole volume as a tensor at the last pose only (a 128 x 128 x 512 float32 volume is
    32 MB). ``tip`` is already in the phantom frame."""
    rec.set_time(sim.time)
    d = sim.data
    rec.log_transform("world/instrument", *sim.world_to_phantom(d.xpos[inst_body], d.xmat[inst_body]))
    surf = sim.surface()
    rec.log_mesh("world/phantom/surface", surf.vertices, surf.triangles, surf.normals)
    rec.log_points("world/tip", np.asarray(tip, float)[None, :])
    rec.log_scalar("sensors/ft/nano43/force_magnitude", float(np.linalg.norm(F_ft)))
    rec.log_scalar("ground_truth/force_magnitude", float(np.linalg.norm(F_true)))
    data = np.asarray(vol.data)
    rec.log_image("oct/bscan", data[data.shape[0] // 2].T)
    if last:
        rec.log_tensor("oct/volume", data, dim_names=("y", "x", "depth"))
