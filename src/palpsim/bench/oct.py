"""`palpsim bench oct`: OCT emulator speed and physics checks.

Speed: A-scans per second for full 128 × 128 × 512 volumes (median of several) on
one core (numba single-threaded; the kernel has no parallel loops) of the
``oct_indentation`` scene: the FE gelatin phantom with the instrument pressed
:data:`INDENT_DEPTH_M` into it by the hexapod, imaged through
:func:`palpsim.sensors.oct.scan_simulation` (the whole scan: surface mesh, FE
displacement field, ray casts, synthesis). The flat bench scene (a flat
gelatin+TiO2 surface with a 1 mm capsule rod at 45°, tip on the surface, in a small
MjSpec) is timed as well; the table says which scene each row used.

Checks, all from the volume alone against the geometric ground truth, on the flat
bench phantoms: surface (largest dB rise per A-scan) RMS error [px]; normal of a 10°
tilted plane [deg]; speckle contrast σ/μ of the homogeneous tissue; μ_t from the
mean A-scan [rel].
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from ._timing import repeat

__all__ = ["add_arguments", "run", "bench_scene", "measure"]

SURFACE_BELOW_TOP_M = 0.7e-3  # [m] scan top plane above the surface (surface at ~101 px)
TILT_DEG = 10.0
# [m] top plane above the tilted plane's centre: its depth spans 145 ± 104 px over the field
TILTED_BELOW_TOP_M = 1.0e-3


def add_arguments(parser, command: str = "oct") -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (stable field names)")
    parser.add_argument("--volumes", type=int, default=5, help="volumes timed (median) [default 5]")
    parser.add_argument("--seed", type=int, default=0, help="scanner seed")
    parser.add_argument("--flat-only", action="store_true",
                        help="time the flat bench scene only (skip the oct_indentation FE scene)")
    parser.add_argument("--profile", action="store_true",
                        help="print the CPU time per scan stage of the indentation scene (cProfile) instead")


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


INDENT_DEPTH_M = 0.3e-3  # [m] instrument pressed into the gelatin (lowest capsule point below the surface)
# FE mesh of the bench's oct_indentation phantom (coarse, cached on disk after the first build)
INDENT_MESH = dict(size_local=1.5e-3, local_radius=5e-3, contact_radius=5e-3)


def indentation_scene(depth_m: float = INDENT_DEPTH_M, E_kpa: float = 38.0):
    """The ``oct_indentation`` scene with the instrument pressed ``depth_m`` into the gelatin.

    Hexapod (PI) pose: approach tissue-free to 1 mm above the surface, measure the lift
    that puts the capsule's lowest point on the undeformed surface (two passes, as in
    the otte2016 trial), then ramp coupled (FE contact, frictionless) to ``depth_m``
    below it over 0.15 s and hold 0.1 s. Returns (Simulation, info dict).
    """

    from ..env.hexapod import HexapodCore
    from ..robots.hexapod import HexapodPose
    from ..scene import build_scene
    from ..scenes.oct_indentation import HexapodRig
    from ..sim import Simulation
    from ..tissue.phantom import ContactOptions
    from ..tissue.spec import MeshSpec

    scene = build_scene("oct_indentation", E_kpa=E_kpa)
    sim = Simulation(scene, mesh=MeshSpec(**INDENT_MESH), contact=ContactOptions(friction=0.0))
    d = sim.data
    rig = HexapodRig(scene)
    hx = HexapodCore(sim, rig, None)  # the rig's step path (no F/T in this bench)
    surf = float(sim.phantom_pose()[0][2])
    lift = hx.touch_lift(HexapodPose(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), surf, clearance=1e-3)
    hx.ramp(HexapodPose(0.0, 0.0, lift - depth_m, 0.0, 0.0, 0.0), max(1, int(round(0.15 / sim.dt))))
    hx.hold(int(round(0.1 / sim.dt)))
    F = sim.last.force_on_probe if sim.last is not None else np.zeros(3)
    info = {"indentation_mm": (surf - rig.instrument_lowest_z(d)) * 1e3, "contact_force_mN": float(np.linalg.norm(F)) * 1e3}
    return sim, info


def _config(**kw):
    from ..sensors.oct import OCTConfig

    c = OCTConfig()
    # focus 0.2 mm below the surface (displayed depth units)
    focus_um = (SURFACE_BELOW_TOP_M + 0.2e-3) / c.axial_scale_index * 1e6
    return OCTConfig(focus_depth_um=focus_um, **kw)


STAGES = ("surface", "rigid", "material", "synthesis", "truth")


def _time_volumes(scan, n_volumes: int, scanner=None):
    """``n_volumes`` timed calls of ``scan()`` after one warm-up (numba cache load,
    per-scanner constants): (last volume, median wall, median CPU, Timing, stages).

    stages: median wall time [s] of each scanner stage (``scanner.last_stage_s``) over
    the timed calls, plus ``other`` (the call's time outside ``OCTScanner.scan``'s
    stages: the simulation adapter, the scan pose)."""
    per_call = []

    def timed():
        t0 = time.perf_counter()
        v = scan()
        dt = time.perf_counter() - t0
        if scanner is not None:
            st = dict(scanner.last_stage_s)
            st["other"] = max(0.0, dt - sum(st.values()))
            per_call.append(st)
        return v

    vol, tm = repeat(timed, max(1, n_volumes), warmup=1)
    runs = per_call[1:]  # the warm-up call first
    stages = {k: float(np.median([r.get(k, 0.0) for r in runs])) for k in (*STAGES, "other")} if runs else {}
    return vol, tm.median_s, tm.cpu_median_s, tm, stages


def single_thread_blas() -> list[str]:
    """Limit the OpenBLAS libraries loaded in this process to one thread (the FE surface
    and the displacement field use BLAS; the bench times one core). Returns the
    libraries limited (the ``threadpoolctl`` approach without the dependency)."""
    import ctypes
    import re

    import scipy.linalg  # noqa: F401  (load scipy's BLAS too, so both are limited)

    done = []
    try:
        with open("/proc/self/maps") as f:
            libs = sorted(set(re.findall(r"(/\S*openblas\S*\.so\S*)", f.read())))
    except OSError:
        libs = []
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                    "openblas_set_num_threads64_", "openblas_set_num_threads"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn(1)
                done.append(path.rsplit("/", 1)[-1])
                break
    return done


def _loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "n/a"


def measure(n_volumes: int = 5, seed: int = 0, indentation: bool = True) -> dict:
    """Run the timing and the checks; returns the JSON fields (plus a description).

    Timing (``ascans_per_s``, ``volume_s``): volumes of the ``oct_indentation`` scene,
    instrument pressed :data:`INDENT_DEPTH_M` into the gelatin, through
    :func:`~palpsim.sensors.oct.scan_simulation` (``indentation=False``: the flat
    bench scene instead). The flat bench scene is timed too (``flat_*``). Physics
    checks: flat / tilted phantoms (:func:`bench_scene`).
    """
    from ..sensors.oct import OCTConfig, OCTScanner, analysis, optics, scan_simulation

    cfg = _config()
    sc = OCTScanner(cfg, seed)
    model, data, tissue, pose = bench_scene()
    load_flat = _loadavg()
    vol, flat_s, flat_cpu, flat_t, flat_st = _time_volumes(lambda: sc.scan(tissue, model, data, scan_pose=pose),
                                                           n_volumes, sc)
    ind = {}
    if indentation:
        t0 = time.perf_counter()
        sim, info = indentation_scene()
        setup_s = time.perf_counter() - t0
        sc_i = OCTScanner(OCTConfig(), seed)
        load_ind = _loadavg()
        vol_i, ind_s, ind_cpu, ind_t, ind_st = _time_volumes(lambda: scan_simulation(sim, sc_i), n_volumes, sc_i)
        ti = vol_i.truth
        ind = {
            "indentation_volume_s": ind_s, "indentation_volume_cpu_s": ind_cpu,
            "indentation_mm": info["indentation_mm"], "contact_force_mN": info["contact_force_mN"],
            "indentation_setup_s": setup_s, "indentation_instrument_ascans": int(ti.instrument_mask.sum()),
            "indentation_surface_px": [float(np.nanmin(ti.surface_depth_px)), float(np.nanmax(ti.surface_depth_px))],
            "loadavg_indentation": load_ind,
            "indentation_timing": ind_t.fields(),
            "indentation_stages_s": ind_st,
        }
    volume_s = ind.get("indentation_volume_s", flat_s)
    timing = ind_t if indentation else flat_t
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

    timed = "oct_indentation" if indentation else "flat"
    return {
        "ascans_per_s": cfg.n_ascans / volume_s,  # median of the repeats
        "ascans_per_s_best": cfg.n_ascans / timing.best_s,
        # A-scans per CPU second of the median CPU time: what the code costs when the
        # shared machine stretches the wall time (the load fields say how much)
        "ascans_per_cpu_s": cfg.n_ascans / timing.cpu_median_s if timing.cpu_median_s > 0 else 0.0,
        "runs": timing.runs,
        "warmup": timing.warmup,
        "spread": timing.spread,
        "load_before": timing.load_before,
        "load_after": timing.load_after,
        "volume_s": volume_s,
        "volume_cpu_s": ind.get("indentation_volume_cpu_s", flat_cpu),
        "timed_scene": timed,
        "surface_rms_px": surface_rms,
        "normal_err_deg": normal_err,
        "speckle_contrast": contrast,
        "attenuation_rel_err": att_err,
        "flat_ascans_per_s": cfg.n_ascans / flat_s,
        "flat_volume_s": flat_s,
        "flat_volume_cpu_s": flat_cpu,
        "flat_timing": flat_t.fields(),
        "flat_stages_s": flat_st,
        "stages_s": ind.get("indentation_stages_s", flat_st),
        "loadavg_flat": load_flat,
        **ind,
        "imaged": {
            "timing": (f"oct_indentation scene (FE phantom {INDENT_MESH}, frictionless), instrument pressed "
                       f"{ind['indentation_mm']:.3f} mm into the gelatin, scan_simulation, OCTConfig() defaults"
                       if indentation else "flat bench scene"),
            "flat": "flat gelatin+TiO2 plane + 1 mm capsule instrument at 45 deg (MjSpec), focus 0.2 mm below",
            "tilted": f"{TILT_DEG:g} deg plane, no instrument",
        },
        "numba_threads": os.environ.get("NUMBA_NUM_THREADS", "default (kernel is serial)"),
    }


def run(args) -> int:
    from ._table import emit, print_table

    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    if getattr(args, "profile", False):
        # a fresh process running the stand-alone profiler module (it imports this one for
        # the scene, so importing it here would be a cycle; it also profiles older trees)
        import subprocess
        import sys

        return subprocess.call([sys.executable, "-m", "palpsim.bench.oct_profile"])
    blas = single_thread_blas()
    res = measure(args.volumes, args.seed, indentation=not getattr(args, "flat_only", False))

    def table(d):
        for k, v in d["imaged"].items():
            print(f"{k}: {v}")
        ts = d["timed_scene"]
        rows = [
            [f"A-scans/s (1 core, 128x128x512), median of {d['runs']} after {d['warmup']} warm-up",
             ts, d["ascans_per_s"], ">= 150000"],
            ["A-scans/s, best run", ts, d["ascans_per_s_best"], ""],
            ["A-scans per CPU second (median CPU time)", ts, d["ascans_per_cpu_s"], ""],
            ["spread (max - min) / median", ts, d["spread"], ""],
            ["load average before / after", ts, f"{d['load_before']} / {d['load_after']}", ""],
            ["volume time [s] (median wall)", ts, d["volume_s"], "< 0.216"],
            ["volume CPU time [s] (median)", ts, d["volume_cpu_s"], ""],
        ]
        if ts != "flat":
            rows += [
                ["indentation depth [mm] / force [mN]", ts, f"{d['indentation_mm']:.3f} / {d['contact_force_mN']:.1f}", "~0.3"],
                ["A-scans on the instrument/shadow", ts, d["indentation_instrument_ascans"], ""],
                ["load average (1, 5, 15 min)", ts, d["loadavg_indentation"], ""],
            ]
        rows += [
            ["A-scans/s (1 core, 128x128x512)", "flat", d["flat_ascans_per_s"], ">= 76000"],
            ["volume time [s] (median wall)", "flat", d["flat_volume_s"], "< 0.216"],
            ["volume CPU time [s] (median)", "flat", d["flat_volume_cpu_s"], ""],
            ["load average (1, 5, 15 min)", "flat", d["loadavg_flat"], ""],
            ["surface RMS error [px]", "flat", d["surface_rms_px"], "<= 1"],
            [f"normal error, {TILT_DEG:g} deg plane [deg]", "tilted", d["normal_err_deg"], "<= 0.5"],
            ["speckle contrast sigma/mu", "flat", d["speckle_contrast"], "0.9 - 1.1"],
            ["mu_t fit relative error", "flat", d["attenuation_rel_err"], "<= 0.05"],
        ]
        print_table(["check", "scene", "value", "target"], rows)
        st = d.get("stages_s") or {}
        if st:
            tot = sum(st.values())
            print(f"where the time goes ({ts} scene, median wall per stage of the timed volumes):")
            print_table(["stage", "ms", "share"], [[k, 1e3 * v, f"{100 * v / tot:.0f} %"] for k, v in st.items()])

    res["blas_single_thread"] = blas
    keys = ("ascans_per_s", "volume_s", "surface_rms_px", "normal_err_deg", "speckle_contrast", "attenuation_rel_err",
            "timed_scene", "flat_ascans_per_s", "ascans_per_s_best", "runs", "spread", "load_before", "load_after",
            "stages_s", "volume_cpu_s", "ascans_per_cpu_s", "warmup")
    emit({k: res[k] for k in keys} if args.json else res, args.json, table)
    return 0
