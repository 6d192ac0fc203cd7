"""`palpsim bench hertz`: FE sphere indentation through the MuJoCo coupling vs theory.

For each modulus a minimal scene (phantom on an ATI Nano43 body, sphere on a driven
carriage) is simulated: the carriage ramps to each depth and holds; the force is read
from the Nano43 MuJoCo force sensor (tared before contact) and the depth from the
probe's simulated pose. References: Hertz (paraboloid), Hertz x Dimitriadis bonded
layer (the acceptance reference, ``ratio`` = force / dimitriadis), and the exact
sphere (Sneddon) x Dimitriadis, which separates the sphere-vs-paraboloid geometry
from the FE's own error.

``--shape box`` indents a square box (side ``--diameter-mm``) and ``--shape mesh-box`` the
same box given as a closed surface mesh (an STL through the mesh-phantom path: trimesh
checks, gmsh surface remeshing, site-frame contact); the mesh-box rows carry the native
box's force beside them (``native_box_force_N``, ``mesh_over_native``): the two must agree
within 1 % (issue 17, tested).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..contact_theory import dimitriadis_factor, hertz_force, sneddon_sphere_force
from ..errors import ConfigError, check_range
from ._table import emit, print_table

DEFAULT_E_KPA = (18.1, 38.0, 82.7)  # seed 000 gelatin moduli (Otte et al. 2016)
DEFAULT_DEPTHS_MM = (0.1, 0.25, 0.5, 1.0, 2.0, 3.0)
SHAPES = ("cylinder", "box", "mesh-box")


def bench_phantom(shape: str, material, H: float, diameter: float):
    """The bench's phantom: a cylinder, a square box of side ``diameter`` [m], or that box
    as an STL surface mesh (written once into the cache folder, keyed by its size)."""
    from ..tissue.spec import BodyMesh, PhantomSpec

    if shape == "cylinder":
        return PhantomSpec(shape="cylinder", diameter=diameter, thickness=H, material=material)
    if shape == "box":
        return PhantomSpec(shape="box", size_x=diameter, size_y=diameter, thickness=H, material=material)
    if shape == "mesh-box":
        from ..tissue.cache import cache_dir
        from ..tissue.shapes import box_surface, write_stl

        path = cache_dir() / f"bench_box_{diameter * 1e3:g}x{diameter * 1e3:g}x{H * 1e3:g}mm.stl"
        if not path.exists():
            tmp = path.with_suffix(f".{__import__('os').getpid()}.tmp.stl")
            write_stl(tmp, *box_surface(diameter, diameter, H), units="mm")
            tmp.replace(path)
        return PhantomSpec(shape="mesh", body=BodyMesh(str(path), "mm"), material=material)
    raise ConfigError("--shape", shape, f"one of {SHAPES}")


def add_arguments(parser: argparse.ArgumentParser, command: str = "hertz") -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--E-kpa", type=float, action="append", help="Young's modulus [kPa] (repeatable); default the three gelatins")
    parser.add_argument("--nu", type=float, default=0.49, help="Poisson ratio [-] (default 0.49)")
    parser.add_argument("--radius-mm", type=float, default=4.0, help="sphere radius [mm] (default 4)")
    parser.add_argument("--thickness-mm", type=float, default=20.0, help="layer thickness [mm] (default 20)")
    parser.add_argument("--depths-mm", type=str, default=",".join(map(str, DEFAULT_DEPTHS_MM)), help="comma-separated depths [mm]")
    parser.add_argument("--mesh-size-mm", type=float, default=0.6, help="local FE element size under the probe [mm]")
    parser.add_argument("--diameter-mm", type=float, default=50.0, help="phantom cylinder diameter [mm] (default 50)")
    parser.add_argument("--indenter", choices=["sphere", "paraboloid"], default="sphere",
                        help="rigid sphere (default) or its paraboloid profile z = r^2/2R, the geometry Hertz assumes")
    parser.add_argument("--geometry", choices=["reference", "current"], default="reference",
                        help="contact geometry (ContactOptions.geometry; default reference)")
    parser.add_argument("--shape", choices=list(SHAPES), default="cylinder",
                        help="phantom: cylinder (default), box (side = --diameter-mm) or mesh-box (that box as an "
                             "STL surface mesh, compared with the native box)")


def _parse_depths(s: str) -> list[float]:
    try:
        vals = [float(v) for v in s.split(",") if v.strip()]
    except ValueError:
        raise ConfigError("--depths-mm", s, "comma-separated numbers in mm") from None
    if not vals:
        raise ConfigError("--depths-mm", s, "at least one depth")
    return vals


def run_hertz(E_pa, nu, R, H, depths, mesh_size, diameter=0.05, ramp_s=0.08, hold_s=0.04, indenter="sphere",
              geometry="reference", shape="cylinder"):
    """Run the benchmark for one modulus; returns a list of row dicts (SI units)."""
    from ..materials import Material
    from ..minimal_scene import build_minimal_indentation
    from ..sim import Simulation
    from ..tissue.spec import MeshSpec

    mat = Material(f"bench_E{E_pa:.0f}_nu{nu:g}", E_pa, nu, 1040.0, source="bench hertz")
    ph = bench_phantom(shape, mat, H, diameter)
    contact_r = min(1.25 * np.sqrt(R * max(depths)) + 4 * mesh_size, 0.5 * diameter - 1e-3, R)
    mesh = MeshSpec(size_local=mesh_size, contact_radius=contact_r, local_radius=contact_r)
    scene = build_minimal_indentation(ph, probe_radius=R, indenter=indenter)
    from ..tissue.phantom import ContactOptions

    if geometry == "current":  # nodes slide along the sphere: the region must reach past r = R
        # (to R + 2 h: contact points lie on the sphere, r <= R; the rim check reports a shortfall)
        contact_r = min(1.25 * np.sqrt(R * max(depths)) + 4 * mesh_size, R + 2 * mesh_size, 0.5 * diameter - 1e-3)
        mesh = MeshSpec(size_local=mesh_size, contact_radius=contact_r, local_radius=contact_r)
    sim = Simulation(scene, mesh=mesh, contact=ContactOptions(geometry=geometry))
    sim.step(10)
    tare = sim.sensor("nano43_force")[2]
    rows = []
    zi = scene.model.actuator("probe_z").id
    z_prev = 0.0
    for d in sorted(depths):
        n_ramp = max(1, int(round(ramp_s / sim.dt)))
        for k in range(1, n_ramp + 1):
            sim.data.ctrl[zi] = z_prev + (-d - z_prev) * k / n_ramp
            sim.step()
        sim.data.ctrl[zi] = -d
        sim.step(max(1, int(round(hold_s / sim.dt))))
        z_prev = -d
        p, _ = sim.probe_pose()
        depth = R - p[2]
        force = float(sim.sensor("nano43_force")[2] - tare)
        hz = float(hertz_force(E_pa, nu, R, depth))
        dim = hz * float(dimitriadis_factor(R, depth, H))
        sned = float(sneddon_sphere_force(E_pa, nu, R, depth)[0]) * float(dimitriadis_factor(R, depth, H))
        rows.append({
            "E_Pa": E_pa, "nu": nu, "R_m": R, "H_m": H, "depth_m": depth, "force_N": force,
            "hertz_N": hz, "dimitriadis_N": dim, "ratio": force / dim,
            "sneddon_dimitriadis_N": sned, "ratio_sphere": force / sned,
            "probe_force_N": float(sim.last.force_on_probe[2]), "n_active": sim.last.n_active,
            "indenter": indenter, "geometry": geometry, "shape": shape,
        })
    return rows, sim.phantom.fe


def run(args) -> int:
    E_list = args.E_kpa or list(DEFAULT_E_KPA)
    for i, E in enumerate(E_list):
        check_range(f"--E-kpa[{i}]", E, 0.0, 1e6, lo_inclusive=False, unit="kPa")
    nu = check_range("--nu", args.nu, 0.0, 0.5, hi_inclusive=False)
    R = check_range("--radius-mm", args.radius_mm, 0.0, 50.0, lo_inclusive=False, unit="mm") * 1e-3
    H = check_range("--thickness-mm", args.thickness_mm, 0.0, 500.0, lo_inclusive=False, unit="mm") * 1e-3
    h = check_range("--mesh-size-mm", args.mesh_size_mm, 0.1, 10.0, unit="mm") * 1e-3
    diam = check_range("--diameter-mm", args.diameter_mm, 0.0, 1000.0, lo_inclusive=False, unit="mm") * 1e-3
    depths = _parse_depths(args.depths_mm)
    for i, d in enumerate(depths):
        check_range(f"--depths-mm[{i}]", d, 0.0, min(args.radius_mm, args.thickness_mm) * 0.9, lo_inclusive=False, unit="mm")
    rows, meta = [], {}
    t0 = time.perf_counter()
    shape = getattr(args, "shape", "cylinder")
    for E in E_list:
        r, fe = run_hertz(E * 1e3, nu, R, H, [d * 1e-3 for d in depths], h, diam, indenter=args.indenter,
                          geometry=args.geometry, shape=shape)
        if shape == "mesh-box":
            native, _ = run_hertz(E * 1e3, nu, R, H, [d * 1e-3 for d in depths], h, diam, indenter=args.indenter,
                                  geometry=args.geometry, shape="box")
            for a, b in zip(r, native):
                a["native_box_force_N"] = b["force_N"]
                a["mesh_over_native"] = a["force_N"] / b["force_N"]
        rows += r
        meta = {"mesh_size_m": h, "n_dofs": fe.n_dofs, "n_tets": fe.n_tets, "n_contact_nodes": len(fe.cand)}
    out = {"rows": rows, "mesh": meta, "wall_s": time.perf_counter() - t0}

    def table(o):
        extra = shape == "mesh-box"
        print_table(
            ["E kPa", "depth mm", "F sim N", "Hertz N", "Hertz*Dim N", "ratio", "ratio vs sphere"]
            + (["F native box N", "mesh / native"] if extra else []),
            [[r["E_Pa"] / 1e3, r["depth_m"] * 1e3, r["force_N"], r["hertz_N"], r["dimitriadis_N"], r["ratio"], r["ratio_sphere"]]
             + ([r["native_box_force_N"], r["mesh_over_native"]] if extra else [])
             for r in o["rows"]],
        )
        m = o["mesh"]
        print(f"\nmesh: local size {m['mesh_size_m'] * 1e3:g} mm, {m['n_tets']} tets, {m['n_dofs']} DOFs (P2), "
              f"{m['n_contact_nodes']} contact nodes; wall {o['wall_s']:.1f} s")
        print("ratio = F sim / (Hertz x Dimitriadis bonded); ratio vs sphere uses the exact sphere (Sneddon) profile.")
        print(f"indenter: {args.indenter}" + (" (Hertz's paraboloid: 'ratio' compares like with like)"
                                              if args.indenter == "paraboloid" else ""))

    emit(out, args.json, table)
    return 0
