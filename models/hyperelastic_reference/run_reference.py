"""Regenerate results.json / the tables of README.md (single-threaded, ~10 min on 1 core).

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 .venv/bin/python models/hyperelastic_reference/run_reference.py

``--only-noslip`` runs only the no-slip cases (``friction="no-slip"``) and merges them
into the existing results.json (cases with the same label are replaced).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from palpsim.contact_theory import dimitriadis_factor, hertz_force, sneddon_sphere_force
from palpsim.tissue.hyperelastic import AxisymIndentation, build_axisym_mesh

R, H, NU = 4e-3, 20e-3, 0.49
DEPTHS = [1e-4, 2.5e-4, 5e-4, 1e-3, 2e-3, 3e-3]
MESHES = {"default": (4e-5, 0.05), "fine": (2e-5, 0.025)}  # (h_fine [m], grade [-]); fine = halved


def run(label, E=38e3, mesh="default", Ro=0.025, nu=NU, depths=DEPTHS, **kw):
    hf, gr = MESHES[mesh]
    m = build_axisym_mesh(H, Ro, hf, gr, 2e-3)
    t0 = time.perf_counter()
    s = AxisymIndentation(E, nu, R, H, Ro=Ro, mesh=m, **kw)
    res = s.curve(depths)
    wall = time.perf_counter() - t0
    rows = []
    for r in res:
        dim = float(hertz_force(E, nu, R, r.depth) * dimitriadis_factor(R, r.depth, H))
        sned = float(sneddon_sphere_force(E, nu, R, r.depth)[0] * dimitriadis_factor(R, r.depth, H))
        inside = r.surface_r <= r.contact_radius + 1e-12
        ur_in = r.surface_ur[inside]
        ln, lt = r.surface_lambda, r.surface_lambda_t
        core = inside & (r.surface_r <= 0.9 * r.contact_radius) & (ln > 0)
        rows.append({
            "depth_m": r.depth, "force_N": r.force, "contact_force_N": r.contact_force,
            "reaction_vs_contact_rel": r.force / r.contact_force - 1.0,
            "ratio_hertz_dim": r.force / dim, "ratio_sneddon_dim": r.force / sned,
            "a_ref_m": r.contact_radius, "a_cur_m": r.contact_radius_current,
            "a_hertz_m": float(np.sqrt(R * r.depth)), "max_penetration_m": r.max_penetration,
            "ur_inside_min_m": float(ur_in.min()), "ur_inside_max_m": float(ur_in.max()),
            "ur_at_edge_m": float(ur_in[-1]),
            "ur_at_half_a_m": float(np.interp(0.5 * r.contact_radius, r.surface_r, r.surface_ur)),
            "newton_iterations": int(r.newton_iterations), "wall_s": r.wall_s,
            # no-slip: tangential / normal ring force (t = outward along the surface)
            "sum_abs_lt_over_sum_ln": float(np.abs(lt).sum() / ln.sum()),
            "max_abs_lt_over_ln_r_le_0.9a": float(np.abs(lt[core] / ln[core]).max(initial=0.0)),
            "sum_lt_N": float(lt.sum()),
        })
    out = {"label": label, "E_Pa": E, "nu": nu, "mesh": mesh, "h_fine_m": hf, "grade": gr, "Ro_m": Ro,
           "n_tris": int(s.n_tris), "n_dofs": int(s.n_dofs), "setup_s": s.setup_s, "wall_s": wall,
           "options": {k: str(v) for k, v in kw.items()}, "rows": rows}
    print(f"{label}: {s.n_tris} tris, {s.n_dofs} DOFs, {wall:.1f} s", flush=True)
    for row in rows:
        print("  d={depth_m:.2e} F={force_N:.6g} ratio={ratio_hertz_dim:.4f} sned={ratio_sneddon_dim:.4f} "
              "a={a_ref_m:.4g} a_cur={a_cur_m:.4g} ur_in=[{ur_inside_min_m:.3g},{ur_inside_max_m:.3g}] "
              "ur(a/2)={ur_at_half_a_m:.3g} ur(a)={ur_at_edge_m:.3g} pen={max_penetration_m:.1e} "
              "F/Fc-1={reaction_vs_contact_rel:.1e} it={newton_iterations} t={wall_s:.1f}".format(**row), flush=True)
    return out


def noslip_cases():
    return [
        run("linear_sphere_noslip", model="linear", gap="sphere", friction="no-slip"),
        run("neo_hookean_noslip", model="neo-hookean", friction="no-slip"),
        run("neo_hookean_noslip_step75um", model="neo-hookean", friction="no-slip", max_step=7.5e-5),
        run("linear_sphere_noslip_fine", mesh="fine", model="linear", gap="sphere", friction="no-slip"),
        run("neo_hookean_noslip_fine", mesh="fine", model="neo-hookean", friction="no-slip"),
    ]


def main():
    path = Path(__file__).with_name("results.json")
    if "--only-noslip" in sys.argv[1:]:
        new = noslip_cases()
        data = json.loads(path.read_text())
        labels = {c["label"] for c in new}
        data["cases"] = [c for c in data["cases"] if c["label"] not in labels] + new
        path.write_text(json.dumps(data, indent=1))
        print("merged into", path)
        return
    cases = [
        run("linear_sphere", model="linear", gap="sphere"),
        run("linear_paraboloid", model="linear", gap="paraboloid"),
        run("neo_hookean", model="neo-hookean"),
        run("neo_hookean_E18.1", E=18.1e3, model="neo-hookean"),
        run("neo_hookean_reference_contact", model="neo-hookean", contact="reference"),
        run("linear_sphere_fine", mesh="fine", model="linear", gap="sphere"),
        run("neo_hookean_fine", mesh="fine", model="neo-hookean"),
        run("linear_sphere_Ro50", Ro=0.05, model="linear", gap="sphere"),
        run("neo_hookean_Ro50", Ro=0.05, model="neo-hookean"),
    ]
    for nu in (0.45, 0.499):  # Poisson-ratio sensitivity (3 depths)
        for model in ("linear", "neo-hookean"):
            cases.append(run(f"{model}_nu{nu}", nu=nu, depths=[1e-4, 1e-3, 3e-3], model=model))
    cases += noslip_cases()
    path.write_text(json.dumps({"R_m": R, "H_m": H, "nu": NU, "cases": cases}, indent=1))
    print("wrote", path)


if __name__ == "__main__":
    main()
