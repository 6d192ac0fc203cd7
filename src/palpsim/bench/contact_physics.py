"""`palpsim bench contact-physics`: the contact checks of issue 13 (deformed-configuration
contact, deep indentation, lateral motion), each with its value, limit and pass/fail.

Every check runs the FE phantom directly (prescribed probe poses, quasi-static steps;
the MuJoCo coupling is covered by `bench hertz` / `bench contact`); the offline reference
solves are read from their stored results:

- ``deep_<d>mm``: upright R = 4 mm sphere with the seed 001 stem (radius 2 mm) on the
  50 mm x 20 mm bonded layer (E = 38 kPa, nu = 0.49), frictionless, to d = 2..6 mm:
  F_FE / F_ref with F_ref the axisymmetric linear-elastic, current-configuration solve
  (models/hyperelastic_reference/deep_results.json, case ``linear_current``); limit 3 %.
  The neo-Hookean rows (frictionless, no-slip) are reported beside it (``extra``).
- ``translation_lateral_ratio``: that sphere (elastic, frictionless) held at 3 mm and moved
  1 mm sideways: |F_lateral| / F_normal; limit 1 %.
- ``viscoelastic_energy_ratio``: RTV6166 with its Prony series, frictionless, held at
  3 mm and at 5 mm (after a 60 s hold, so that the slow tau = 10 s branch has relaxed and
  the cycle is periodic), x = A sin(2 pi f t) (A = 1 mm, f = 22.3 Hz, 15 cycles): the work of
  the lateral force on the tissue over the last cycle over the energy the Prony branches dissipate
  in it, D = sum_k g_k / tau_k int h_k^T C h_k dt (generalised Maxwell branch k: force
  g_k h_k, spring compliance C / g_k; phantom.py); the worse depth; limit 5 %.
- ``nodule_lateral_sign``: sphere at 3 mm, centre 5 mm beside a 9 mm RTV615 nodule (top 3
  mm deep) in RTV6166 (elastic, frictionless), on both sides: the smaller of the two
  lateral force components pointing away from the nodule over F_normal; must be > 0.
- ``capsule_force_err`` / ``capsule_angle_err_deg``: the 45 degree seed 000 instrument
  (capsule from models/instrument_oct) pushed 0.5 mm along its axis into the 38 kPa
  gelatin, frictionless, against the uncondensed scikit-fem solve with its own contact
  iteration (models/capsule_reference/results.json, script run_reference.py there).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ._table import emit, print_table



def _models() -> Path:
    from ..assets import models_dir  # installed package or source checkout

    return models_dir()


DEEP_DEPTHS_MM = (2.0, 3.0, 4.0, 5.0, 6.0)
R = 4e-3
SHAFT = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.03), 2e-3)  # stem on the axis above the sphere centre


def add_arguments(parser: argparse.ArgumentParser, command: str = "contact-physics") -> None:
    parser.add_argument("--json", action="store_true", help='print JSON {"checks": [{"name", "value", "limit", "unit", "pass"}, ...]}')
    parser.add_argument("--mesh-size-mm", type=float, default=0.8, help="local element size of the deep / translation mesh [mm]")
    parser.add_argument("--only", type=str, default="", help="comma-separated check groups: deep,translation,viscoelastic,nodule,capsule")
    parser.add_argument("--engine", choices=["numba", "numpy"], default="numba")


def _check(name, value, limit, unit, ok, **extra) -> dict:
    """One check; a value that could not be measured is null (strict JSON) and fails."""
    v = None if value is None or not np.isfinite(value) else float(value)
    return {"name": name, "value": v, "limit": float(limit), "unit": unit, "pass": bool(ok) and v is not None, **extra}


def _gel38():
    from ..materials import Material
    from ..tissue.spec import PhantomSpec

    mat = Material("bench_E38000_nu0.49", 38e3, 0.49, 1040.0, source="bench contact-physics")
    return PhantomSpec(shape="cylinder", diameter=0.05, thickness=0.02, material=mat)


def deep_phantom(h: float, engine: str = "numba", contact_radius: float = 7.5e-3):
    from ..tissue.phantom import ContactOptions, Phantom
    from ..tissue.spec import MeshSpec
    from ..tissue.types import SphereProbe

    mesh = MeshSpec(size_local=h, local_radius=contact_radius, contact_radius=contact_radius)
    t0 = time.perf_counter()
    ph = Phantom(_gel38(), SphereProbe(R, shaft=SHAFT), mesh, ContactOptions(engine=engine, geometry="current"))
    return ph, time.perf_counter() - t0


def run_deep(h: float, engine: str):
    ref = json.loads((_models() / "hyperelastic_reference" / "deep_results.json").read_text())
    ph, build_s = deep_phantom(h, engine)
    from ..errors import SimulationDiverged

    out, forces = [], {}
    step = 0.1e-3
    d = 0.0
    failure = None
    t0 = time.perf_counter()
    for target in DEEP_DEPTHS_MM:
        try:
            while d < target * 1e-3 - 1e-12:
                d = min(d + step, target * 1e-3)
                r = ph.step([0.0, 0.0, R - d])
        except SimulationDiverged as e:  # recorded with the depth it failed at
            failure = {"depth_m": d, "reason": str(e)}
            break
        forces[target] = (float(r.force_on_probe[2]), int(r.n_active))
    wall = time.perf_counter() - t0
    cases = ref["cases"]

    def ref_at(case, dmm):
        c = cases.get(case, {})
        for row in c.get("rows", []):
            if abs(row["depth_m"] * 1e3 - dmm) < 1e-9:
                return row["force_N"]
        return None

    for dmm in DEEP_DEPTHS_MM:
        Fl = ref_at("linear_current", dmm)
        extra = {"ref_linear_current_N": Fl}
        for case in ("linear_reference", "neo_hookean", "neo_hookean_noslip"):
            extra[f"ref_{case}_N"] = ref_at(case, dmm)
        if dmm not in forces or Fl is None:
            notes = []
            if dmm not in forces:
                notes.append(f"FE failed at {failure['depth_m'] * 1e3:.2f} mm: {failure['reason']}")
            if Fl is None:
                lc = cases.get("linear_current", {}).get("failed")
                notes.append("no linear current-configuration reference" + (
                    f" (axisymmetric solve failed at {lc['depth_m'] * 1e3:g} mm, last converged "
                    f"{lc['last_converged_depth_m'] * 1e3:.3f} mm: {lc['error']})" if lc else ""))
            out.append(_check(f"deep_{dmm:g}mm", None, 0.03, "-", False, note="; ".join(notes), **extra))
            continue
        F, na = forces[dmm]
        ratio = F / Fl
        extra.update({"force_N": F, "n_active": na})
        for case in ("linear_reference", "neo_hookean", "neo_hookean_noslip"):
            v = ref_at(case, dmm)
            if v is not None:
                extra[f"fe_over_{case}"] = F / v
        out.append(_check(f"deep_{dmm:g}mm", ratio, 0.03, "-", abs(ratio - 1.0) <= 0.03, **extra))
    meta = {"deep_mesh_size_m": h, "deep_candidates": int(ph.nc), "deep_n_dofs": int(ph.fe.n_dofs),
            "deep_condensation_s": float(ph.fe.build_s), "deep_phantom_build_s": build_s,
            "deep_C_MiB": ph.fe.C.nbytes / 2**20, "deep_G_MiB": ph.fe.G.nbytes / 2**20, "deep_wall_s": wall,
            "deep_fe_failure": failure}
    return out, ph, meta


def run_translation(ph):
    d = 3e-3
    ph.reset()
    for k in range(1, 31):
        ph.step([0.0, 0.0, R - d * k / 30])
    for k in range(1, 21):
        r = ph.step([1e-3 * k / 20, 0.0, R - d])
    F = r.force_on_probe
    ratio = float(np.hypot(F[0], F[1]) / F[2])
    ph.reset()
    for k in range(1, 31):
        rd = ph.step([1e-3, 0.0, R - d * k / 30])
    Fd = rd.force_on_probe
    return [_check("translation_lateral_ratio", ratio, 0.01, "-", ratio <= 0.01, force_N=F.tolist(),
                   direct_indentation_at_1mm_force_N=Fd.tolist(),
                   direct_indentation_lateral_ratio=float(np.hypot(Fd[0], Fd[1]) / Fd[2]))]


def run_viscoelastic(engine: str, h: float = 1.5e-3, dt: float = 1e-3, cycles: int = 15, hold_s: float = 60.0,
                     depths=(3e-3, 5e-3)):
    from ..tissue.phantom import ContactOptions, Phantom
    from ..tissue.spec import MeshSpec, PhantomSpec
    from ..tissue.types import SphereProbe

    ph_spec = PhantomSpec(shape="box", size_x=0.06, size_y=0.06, thickness=0.030, material="rtv6166")
    mesh = MeshSpec(size_local=h, local_radius=8e-3, contact_radius=8e-3)
    ph = Phantom(ph_spec, SphereProbe(R, shaft=SHAFT), mesh, ContactOptions(viscoelastic=True, engine=engine, geometry="current"))
    C = ph.fe.C
    g = np.array([gk for gk, _ in ph.prony])
    tau = np.array([tk for _, tk in ph.prony])
    A, fr = 1e-3, 22.3
    from ..errors import SimulationDiverged

    rows = []
    for d in depths:
        ph.reset()
        n_ramp = int(round(0.2 / dt))
        try:
            for k in range(n_ramp):
                ph.step([0.0, 0.0, R - d * (k + 1) / n_ramp], dt=dt)
        except SimulationDiverged as e:  # recorded: no ratio at this depth, the check fails
            rows.append({"depth_m": d, "ratio": None, "lateral_force_opposes_motion": False,
                         "failed": f"ramp to depth failed at {ph.time:.3f} s: {e}"})
            continue
        # hold until the slow branch (tau = 10 s) has relaxed: the cycle is then periodic and
        # the stored energy returns (the step size is free in a static hold: exact recursion)
        for _ in range(int(round(hold_s / 0.01))):
            ph.step([0.0, 0.0, R - d], dt=0.01)
        n_cyc = int(round(1.0 / (fr * dt)))
        T = n_cyc * dt  # the cycle on the step grid
        xs, fx, pw, es = [0.0], [], [], []

        def energies():
            """(Prony dissipation power [W], stored energy [J]: equilibrium spring
            1/2 f_el C f_el + branch springs 1/2 g_k h_k C h_k)."""
            touched = np.nonzero(ph._touched)[0]
            dd = (3 * touched[:, None] + np.arange(3)).ravel()
            hk = ph.h[:, dd]
            Cb = C[np.ix_(dd, dd)]
            q = [float(hk[k] @ Cb @ hk[k]) for k in range(len(g))]
            fe = ph.f_el[dd]
            return (float(sum(g[k] / tau[k] * q[k] for k in range(len(g)))),
                    0.5 * float(fe @ Cb @ fe) + 0.5 * float(sum(g[k] * q[k] for k in range(len(g)))))

        start = (cycles - 1) * n_cyc  # energies are needed on the last cycle only
        p0, e0 = energies() if start == 0 else (0.0, 0.0)
        fx.append(float(ph.f[:, 0].sum()))
        pw.append(p0)
        es.append(e0)
        for k in range(1, cycles * n_cyc + 1):
            x = A * np.sin(2 * np.pi * (k * dt) / T)
            ph.step([x, 0.0, R - d], dt=dt)
            xs.append(x)
            fx.append(float(ph.f[:, 0].sum()))  # force of the probe on the tissue, x
            pk, ek = energies() if k >= start else (0.0, 0.0)
            pw.append(pk)
            es.append(ek)
        xs, fx, pw = np.array(xs), np.array(fx), np.array(pw)
        last = slice((cycles - 1) * n_cyc, cycles * n_cyc + 1)
        xl, fl, pl = xs[last], fx[last], pw[last]
        W = float(np.sum(0.5 * (fl[1:] + fl[:-1]) * np.diff(xl)))  # work on the tissue [J]
        D = float(np.sum(0.5 * (pl[1:] + pl[:-1])) * dt)  # Prony dissipation [J]
        dE = float(es[cycles * n_cyc] - es[(cycles - 1) * n_cyc])  # stored-energy change over the cycle
        vx = np.gradient(xl, dt)
        opposes = float(np.mean(-fl * vx)) < 0.0  # force on the probe = -fl; opposes: (-fl) . v < 0
        rows.append({"depth_m": d, "work_J": W, "dissipated_J": D, "ratio": W / D if D > 0 else None,
                     "stored_energy_change_J": dE, "cycles": cycles, "hold_s": hold_s,
                     "lateral_force_opposes_motion": bool(W > 0 and opposes),
                     "lateral_force_range_N": [float(-fl.max()), float(-fl.min())], "steps_per_cycle": n_cyc})
    worst = max(rows, key=lambda r: abs(r["ratio"] - 1.0) if r["ratio"] is not None else np.inf)
    ok = all(r["ratio"] is not None and abs(r["ratio"] - 1) <= 0.05 and r["lateral_force_opposes_motion"] for r in rows)
    return [_check("viscoelastic_energy_ratio", worst["ratio"] if worst["ratio"] is not None else None, 0.05, "-", ok, depths=rows)]


def run_nodule(engine: str, h: float = 1.5e-3):
    from ..tissue.phantom import ContactOptions, Phantom
    from ..tissue.spec import MeshSpec, Nodule, PhantomSpec
    from ..tissue.types import SphereProbe

    off = 5e-3
    spec = PhantomSpec(shape="box", size_x=0.06, size_y=0.06, thickness=0.030, material="rtv6166",
                       nodules=(Nodule(0.009, 0.003, 0.0, 0.0, "rtv615"),))
    mesh = MeshSpec(size_local=h, size_far=8e-3, local_radius=7e-3, contact_radius=7e-3, sites=((-off, 0.0), (off, 0.0)))
    ph = Phantom(spec, SphereProbe(R, shaft=SHAFT), mesh, ContactOptions(engine=engine, geometry="current"))
    comps = {}
    for side in (-1.0, 1.0):
        ph.reset()
        for k in range(1, 31):
            r = ph.step([side * off, 0.0, R - 3e-3 * k / 30])
        comps[side] = (float(side * r.force_on_probe[0] / r.force_on_probe[2]), r.force_on_probe.tolist())
    v = min(comps[-1.0][0], comps[1.0][0])
    return [_check("nodule_lateral_sign", v, 0.0, "-", v > 0.0, away_component_minus_side=comps[-1.0][0],
                   away_component_plus_side=comps[1.0][0], force_minus_side_N=comps[-1.0][1],
                   force_plus_side_N=comps[1.0][1])]


def capsule_case():
    """The tilted-capsule problem shared with models/capsule_reference/run_reference.py."""
    from ..tissue.spec import MeshSpec, otte2016_phantom

    info = json.loads((_models() / "capsule_reference" / "inputs.json").read_text())
    th = np.deg2rad(info["tilt_deg"])
    Rm = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(th), -np.sin(th)], [0.0, np.sin(th), np.cos(th)]])
    axis = Rm[:, 2]  # probe +z, toward the proximal end
    r, hl = info["radius_m"], info["half_length_m"]
    p0 = np.array([0.0, 0.0, r]) - Rm @ np.array([0.0, 0.0, -hl])  # distal cap lowest point at the origin
    ms = info["mesh"]
    mesh = MeshSpec(size_local=ms["size_local_m"], size_far=ms["size_far_m"], local_radius=ms["local_radius_m"],
                    grade_distance=ms["grade_distance_m"], contact_radius=ms["contact_radius_m"])
    return otte2016_phantom(info["E_kpa"]), mesh, Rm, p0, -axis, info


def run_capsule(engine: str):
    from ..tissue.phantom import ContactOptions, Phantom
    from ..tissue.types import CapsuleProbe

    spec, mesh, Rm, p0, push, info = capsule_case()
    ref = json.loads((_models() / "capsule_reference" / "results.json").read_text())
    ph = Phantom(spec, CapsuleProbe(info["radius_m"], info["half_length_m"]), mesh, ContactOptions(engine=engine, geometry="current"))
    n = info["steps"]
    for k in range(1, n + 1):
        r = ph.step(p0 + push * info["push_m"] * k / n, Rm)
    F = r.force_on_probe
    Fr = np.array(ref["force_on_probe_N"])
    err = float(np.linalg.norm(F) / np.linalg.norm(Fr) - 1.0)
    ang = float(np.degrees(np.arccos(np.clip(F @ Fr / (np.linalg.norm(F) * np.linalg.norm(Fr)), -1, 1))))
    return [
        _check("capsule_force_err", abs(err), 0.03, "-", abs(err) <= 0.03, force_N=F.tolist(), ref_force_N=Fr.tolist(), signed_err=err),
        _check("capsule_angle_err_deg", ang, 2.0, "deg", ang <= 2.0),
    ]


def run(args) -> int:
    from ..errors import check_range

    h = check_range("--mesh-size-mm", args.mesh_size_mm, 0.3, 3.0, unit="mm") * 1e-3
    groups = [g.strip() for g in args.only.split(",") if g.strip()] or ["deep", "translation", "viscoelastic", "nodule", "capsule"]
    allowed = {"deep", "translation", "viscoelastic", "nodule", "capsule"}
    for gname in groups:
        if gname not in allowed:
            from ..errors import ConfigError

            raise ConfigError("--only", gname, f"one of {sorted(allowed)}")
    t0 = time.perf_counter()
    checks, meta = [], {}
    ph = None
    if "deep" in groups:
        c, ph, meta = run_deep(h, args.engine)
        checks += c
    if "translation" in groups:
        if ph is None:
            ph, _ = deep_phantom(h, args.engine)
        checks += run_translation(ph)
    if "viscoelastic" in groups:
        checks += run_viscoelastic(args.engine)
    if "nodule" in groups:
        checks += run_nodule(args.engine)
    if "capsule" in groups:
        checks += run_capsule(args.engine)
    from .contact import _loadavg

    out = {"checks": checks, "meta": {**meta, "wall_s": time.perf_counter() - t0, "load_avg_1min": _loadavg()}}

    def table(o):
        print_table(["check", "value", "limit", "unit", "pass"],
                    [[c["name"], c["value"], c["limit"], c["unit"], "PASS" if c["pass"] else "FAIL"] for c in o["checks"]])
        print("\n" + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in o["meta"].items()))

    emit(out, args.json, table)
    return 0
