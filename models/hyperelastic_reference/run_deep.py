"""Deep indentation (2-6 mm) reference of issue 13: writes deep_results.json, read by
``palpsim bench contact-physics`` (check ``deep_<d>mm``).

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 .venv/bin/python models/hyperelastic_reference/run_deep.py

Cases (R = 4 mm sphere with the seed 001 stem, radius 2 mm, as a cylinder on the axis above
the sphere centre; H = 20 mm bonded layer, Ro = 25 mm free side, E = 38 kPa, nu = 0.49,
default mesh h_fine 40 um, grade 0.05, h_max 2 mm):
- ``linear_current``: small-strain material, contact in the CURRENT configuration (the
  model the 3-D phantom implements with ``ContactOptions(geometry="current")``): the
  acceptance reference;
- ``linear_reference``: small-strain, vertical gap at the reference radius (the old model);
- ``neo_hookean``: finite strain, current configuration, frictionless;
- ``neo_hookean_noslip``: finite strain, full stick (sphere only: the no-slip rule is not
  implemented for the stem; the stem carries no force in the frictionless cases, see
  ``shaft_nodes``).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path


from palpsim.contact_theory import dimitriadis_factor, hertz_force
from palpsim.tissue.hyperelastic import AxisymIndentation, build_axisym_mesh

R, H, NU, E, RO = 4e-3, 20e-3, 0.49, 38e3, 0.025
SHAFT_R = 2e-3  # models/probe_sphere8mm: stem diameter 4 mm (assumed there)
DEPTHS = [2e-3, 3e-3, 4e-3, 4.5e-3, 5e-3, 6e-3]
MESH = (4e-5, 0.05, 2e-3)  # h_fine [m], grade [-], h_max [m]
WALL_LIMIT_S = int(os.environ.get("PALPSIM_DEEP_WALL_S", "900"))  # per depth [s]


class _WallLimit(Exception):
    pass


def _on_alarm(signum, frame):
    raise _WallLimit(f"no converged state within {WALL_LIMIT_S} s (the increment kept shrinking)")


signal.signal(signal.SIGALRM, _on_alarm)


def run(label, **kw):
    m = build_axisym_mesh(H, RO, *MESH)
    t0 = time.perf_counter()
    s = AxisymIndentation(E, NU, R, H, Ro=RO, mesh=m, **kw)
    rows, failed = [], None
    for d in DEPTHS:
        signal.alarm(WALL_LIMIT_S)  # per depth: a solve crawling in tiny steps is stopped and recorded
        try:
            r = s.solve_depth(d)
        except (RuntimeError, _WallLimit) as e:  # the solution branch ends (recorded, never silent)
            failed = {"depth_m": d, "error": str(e) or type(e).__name__, "last_converged_depth_m": float(s.depth)}
            print(f"  {label} d = {d * 1e3:g} mm FAILED: {failed['error']} (last converged {s.depth * 1e3:.4f} mm)", flush=True)
            break
        finally:
            signal.alarm(0)
        g, n, _ = s._gap(s.u, d)
        lam = s.lam if s.lam.ndim == 1 else (s.lam * n).sum(axis=0)
        on_shaft = (lam > 0) & (n[0] == 1.0) & (n[1] == 0.0)
        dim = float(hertz_force(E, NU, R, d) * dimitriadis_factor(R, d, H))
        rows.append({"depth_m": d, "force_N": r.force, "contact_force_N": r.contact_force,
                     "ratio_hertz_dim": r.force / dim, "a_ref_m": r.contact_radius,
                     "a_cur_m": r.contact_radius_current, "max_penetration_m": r.max_penetration,
                     "shaft_nodes": int(on_shaft.sum()), "newton_iterations": int(r.newton_iterations),
                     "wall_s": r.wall_s})
        print(f"  {label} d = {d * 1e3:g} mm F = {r.force:.6f} N  F/(Hertz x Dim) = {r.force / dim:.4f} "
              f"a_ref = {r.contact_radius * 1e3:.3f} mm shaft nodes {int(on_shaft.sum())} ({r.wall_s:.1f} s)", flush=True)
    out = {"label": label, "E_Pa": E, "nu": NU, "h_fine_m": MESH[0], "grade": MESH[1], "h_max_m": MESH[2],
           "Ro_m": RO, "n_tris": int(s.n_tris), "n_dofs": int(s.n_dofs), "wall_s": time.perf_counter() - t0,
           "options": {k: str(v) for k, v in kw.items()}, "rows": rows, "failed": failed}
    return out


CASES = {
    "linear_current": dict(model="linear", contact="current", shaft_radius=SHAFT_R),
    "linear_reference": dict(model="linear", contact="reference"),
    "neo_hookean": dict(model="neo-hookean", contact="current", shaft_radius=SHAFT_R),
    "neo_hookean_noslip": dict(model="neo-hookean", contact="current", friction="no-slip"),
}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    names = argv or list(CASES)
    path = Path(__file__).with_name("deep_results.json")
    old = json.loads(path.read_text()) if path.exists() else {"cases": {}}
    for name in names:
        old["cases"][name] = run(name, **CASES[name])
        old.update({"R_m": R, "H_m": H, "nu": NU, "shaft_radius_m": SHAFT_R, "depths_m": DEPTHS})
        path.write_text(json.dumps(old, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
