"""`palpsim bench oct`: OCT emulator speed and physics checks.

Speed: A-scans per second for full 128 × 128 × 512 volumes (median of several) on
one core (numba single-threaded; the kernel has no parallel loops). Until the
``oct_indentation`` scene and the FE phantom are available this images a flat
gelatin+TiO2 surface with the instrument (a 1 mm capsule rod at 45°, tip on the
surface) built in a small MjSpec; the table says what was imaged.

Checks, all from the volume alone against the geometric ground truth:
surface (largest dB rise per A-scan) RMS error [px]; normal of a 10° tilted plane
[deg]; speckle contrast σ/μ of the homogeneous tissue; μ_t from the mean A-scan [rel].
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

__all__ = ["add_arguments", "run", "bench_scene", "measure"]

SURFACE_BELOW_TOP_M = 0.7e-3  # [m] scan top plane above the surface (surface at ~101 px)
TILT_DEG = 10.0
# [m] top plane above the tilted plane's centre: its depth spans 145 ± 104 px over the field
TILTED_BELOW_TOP_M = 1.0e-3


def add_arguments(parser, command: str = "oct") -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (stable field names)")
    parser.add_argument("--volumes", type=int, default=5, help="volumes timed (median) [default 5]")
    parser.add_argument("--seed", type=int, default=0, help="scanner seed")


def bench_scene(tilt_deg: float = 0.0, instrument: bool = True, top_m: float = SURFACE_BELOW_TOP_M):
    """Flat (optionally tilted about y) phantom surface + instrument capsule.

    Returns (model, data, TissueInput, scan_pose 4×4). Phantom frame = world; the scan
    frame sits ``top_m`` above the surface centre, beam along −z.
    """
    import mujoco

    from ..sensors.oct import TissueInput, plane_mesh, pose_matrix

    t = math.radians(tilt_deg)
    v, tri = plane_mesh(0.006, 96, height=0.0, normal=(math.sin(t), 0.0, math.cos(t)))
    tissue = TissueInput(v, tri)
    spec = mujoco.MjSpec()
    if instrument:
        r, half = 0.5e-3, 5e-3
        body = spec.worldbody.add_body(name="instrument")
        # rod axis at 45° in the x-z plane, rounded tip resting on the surface at x = -1.5 mm
        ax = np.array([math.sin(math.radians(45)), 0.0, math.cos(math.radians(45))])
        tip = np.array([-1.5e-3, 0.0, 0.0])
        centre = tip + ax * (half + r)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, half, 0.0],
                      fromto=np.concatenate([centre - half * ax, centre + half * ax]))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, tissue, pose_matrix((0.0, 0.0, top_m))


def _config(**kw):
    from ..sensors.oct import OCTConfig

    c = OCTConfig()
    # focus 0.2 mm below the surface (displayed depth units)
    focus_um = (SURFACE_BELOW_TOP_M + 0.2e-3) / c.axial_scale_index * 1e6
    return OCTConfig(focus_depth_um=focus_um, **kw)


def measure(n_volumes: int = 5, seed: int = 0) -> dict:
    """Run the timing and the checks; returns the JSON fields (plus a description)."""
    from ..sensors.oct import OCTScanner, analysis, optics

    cfg = _config()
    sc = OCTScanner(cfg, seed)
    model, data, tissue, pose = bench_scene()
    vol = sc.scan(tissue, model, data, scan_pose=pose)  # warm-up (numba cache load)
    wall, cpu = [], []
    for _ in range(max(1, n_volumes)):
        t0, c0 = time.perf_counter(), time.process_time()
        vol = sc.scan(tissue, model, data, scan_pose=pose)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    volume_s = float(np.median(wall))
    tr = vol.truth
    keep = ~tr.instrument_mask & np.isfinite(tr.surface_depth_px)

    # surface from the volume alone
    det = analysis.surface_from_gradient(vol.data)
    surface_rms = float(np.sqrt(np.mean((det[keep] - tr.surface_depth_px[keep]) ** 2)))

    # speckle contrast and attenuation below the (flat) surface
    I = vol.intensity()[keep]
    k_s = int(math.ceil(np.nanmax(tr.surface_depth_px[keep])))
    contrast = analysis.speckle_contrast(I[:, k_s + 10:k_s + 40])
    mat = tissue.matrix
    dz = cfg.axial_opl_per_px
    s_surf = float(np.mean(tr.surface_depth_px[keep])) * dz
    k = np.arange(k_s + 3, k_s + 150)
    z = (k * dz - s_surf) / mat.group_index
    d_f = mat.phase_index * (cfg.focus_opl - s_surf)
    system = optics.confocal_function(z, d_f, cfg.rayleigh_range_air * mat.phase_index) * \
        optics.rolloff_factor(k * dz, cfg.rolloff_db_per_mm * 1e3)
    mu_fit = analysis.fit_attenuation(I[:, k].mean(axis=0), z, cfg.noise_floor, system)
    att_err = abs(mu_fit - mat.mu_t) / mat.mu_t

    # tilted plane normal
    _, _, tilted, pose_t = bench_scene(TILT_DEG, instrument=False, top_m=TILTED_BELOW_TOP_M)
    vt = sc.scan(tilted, scan_pose=pose_t)
    det_t = analysis.surface_from_gradient(vt.data)
    n_fit = analysis.fit_plane_normal(det_t, cfg.pitch[0], cfg.pitch[1], dz)
    tt = math.radians(TILT_DEG)
    n_true = np.array([math.sin(tt), 0.0, math.cos(tt)])
    normal_err = math.degrees(math.acos(min(1.0, abs(float(n_fit @ n_true)))))

    return {
        "ascans_per_s": cfg.n_ascans / volume_s,
        "volume_s": volume_s,
        "volume_cpu_s": float(np.median(cpu)),
        "surface_rms_px": surface_rms,
        "normal_err_deg": normal_err,
        "speckle_contrast": contrast,
        "attenuation_rel_err": att_err,
        "imaged": "flat gelatin+TiO2 surface + 1 mm capsule instrument at 45 deg (MjSpec); "
                  "oct_indentation scene not available yet",
        "numba_threads": os.environ.get("NUMBA_NUM_THREADS", "default (kernel is serial)"),
    }


def run(args) -> int:
    from ._table import emit, print_table

    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    res = measure(args.volumes, args.seed)

    def table(d):
        print(f"imaged: {d['imaged']}")
        print_table(
            ["check", "value", "target"],
            [
                ["A-scans/s (1 core, 128x128x512)", d["ascans_per_s"], ">= 76000"],
                ["volume time [s] (median wall)", d["volume_s"], "< 0.216"],
                ["volume CPU time [s] (median)", d["volume_cpu_s"], ""],
                ["surface RMS error [px]", d["surface_rms_px"], "<= 1"],
                [f"normal error, {TILT_DEG:g} deg plane [deg]", d["normal_err_deg"], "<= 0.5"],
                ["speckle contrast sigma/mu", d["speckle_contrast"], "0.9 - 1.1"],
                ["mu_t fit relative error", d["attenuation_rel_err"], "<= 0.05"],
            ],
        )

    keys = ("ascans_per_s", "volume_s", "surface_rms_px", "normal_err_deg", "speckle_contrast", "attenuation_rel_err")
    emit({k: res[k] for k in keys} if args.json else res, args.json, table)
    return 0
