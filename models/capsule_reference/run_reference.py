"""Tilted-capsule reference of issue 13: a direct, uncondensed scikit-fem solve with its own
contact iteration (writes results.json here; read by ``palpsim bench contact-physics``).

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 .venv/bin/python models/capsule_reference/run_reference.py

The problem (inputs.json) is the one ``bench contact-physics`` gives the condensed phantom:
same gmsh mesh recipe (``palpsim.tissue.mesh.build_mesh``), same P2 linear-elastic stiffness
(``assemble_stiffness``), same capsule. What is independent is everything the check is
about: no condensation, no working set, no compiled kernel. Each push increment solves the
full saddle-point system

    [K_ff  B_A^T] [u_f ]   [0  ]
    [B_A   0    ] [-lam] = [r_A],   B_A rows n_a^T on node a's DOFs, r_a = n_a . (cp_a - X_a),

(frictionless, contact in the current configuration: n_a, cp_a the capsule's outward normal
and closest point at x_a = X_a + u_a), with a primal-dual active set over every top-surface
node (enter: g < -tol; leave: lam < 0) and the normals re-linearised after every solve,
until the active set is unchanged and every active gap is below gap_tol_m. The force on the
probe is -sum lam_a n_a; the base reaction (from K u at the bonded DOFs) is stored as a check.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from palpsim.tissue.fe import _p2_nodes, assemble_stiffness
from palpsim.tissue.mesh import build_mesh
from palpsim.tissue.probes import probe_signed_distance
from palpsim.tissue.spec import MeshSpec, otte2016_phantom
from palpsim.tissue.types import CapsuleProbe

HERE = Path(__file__).resolve().parent


def _solve(A, b):
    try:
        import pypardiso

        x = pypardiso.spsolve(A.tocsr(), b)
        pypardiso.ps.free_memory()
        return x
    except ImportError:  # pragma: no cover
        from scipy.sparse.linalg import spsolve

        return spsolve(A.tocsc(), b)


def main() -> int:
    info = json.loads((HERE / "inputs.json").read_text())
    th = np.deg2rad(info["tilt_deg"])
    Rm = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(th), -np.sin(th)], [0.0, np.sin(th), np.cos(th)]])
    r, hl = info["radius_m"], info["half_length_m"]
    probe = CapsuleProbe(r, hl)
    p0 = np.array([0.0, 0.0, r]) - Rm @ np.array([0.0, 0.0, -hl])
    push = -Rm[:, 2]
    ms = info["mesh"]
    spec = otte2016_phantom(info["E_kpa"])
    mesh = MeshSpec(size_local=ms["size_local_m"], size_far=ms["size_far_m"], local_radius=ms["local_radius_m"],
                    grade_distance=ms["grade_distance_m"], contact_radius=ms["contact_radius_m"])
    t0 = time.perf_counter()
    tm = build_mesh(spec, mesh)
    K, skmesh, basis = assemble_stiffness(tm, spec)
    nodes = _p2_nodes(skmesh)
    H = spec.thickness
    top = np.nonzero(np.abs(nodes[:, 2]) < 1e-9)[0]
    bottom = np.nonzero(np.abs(nodes[:, 2] + H) < 1e-9)[0]
    n_dofs = K.shape[0]
    fixed = np.zeros(n_dofs, dtype=bool)
    fixed[(3 * bottom[:, None] + np.arange(3)).ravel()] = True
    free = np.nonzero(~fixed)[0]
    pos = -np.ones(n_dofs, dtype=np.int64)
    pos[free] = np.arange(len(free))
    Kff = K[free][:, free].tocsr()
    Kdf = K[np.nonzero(fixed)[0]][:, free].tocsr()
    fixed_comp = np.nonzero(fixed)[0] % 3
    X = nodes[top]
    tdofs = pos[(3 * top[:, None] + np.arange(3))]  # (nt, 3) free-DOF index of each top node
    nf = len(free)
    tol = info["gap_tol_m"]
    u = np.zeros(nf)
    active = np.zeros(len(top), dtype=bool)
    lam = np.zeros(len(top))
    log = []
    for k in range(1, info["steps"] + 1):
        p = p0 + push * info["push_m"] * k / info["steps"]
        x = X + u[tdofs]
        g, n, cp = probe_signed_distance(probe, p, Rm, x)
        for it in range(1, 101):
            active |= g < -tol
            A = np.nonzero(active)[0]
            na = len(A)
            rows = np.repeat(np.arange(na), 3)
            B = sp.csr_matrix((n[A].ravel(), (rows, tdofs[A].ravel())), shape=(na, nf))
            rhs_c = np.einsum("ij,ij->i", n[A], cp[A] - X[A])
            scale = float(Kff.diagonal().mean())
            M = sp.bmat([[Kff, B.T * scale], [B * scale, None]], format="csr")
            sol = _solve(M, np.concatenate([np.zeros(nf), rhs_c * scale]))
            u = sol[:nf]
            lamA = -sol[nf:] * scale  # force on node a along n_a: K u = lam n  ->  K u - B^T(-lam) ...
            x = X + u[tdofs]
            g, n_new, cp = probe_signed_distance(probe, p, Rm, x)
            lam[:] = 0.0
            lam[A] = lamA
            neg = lamA < 0
            if neg.any():
                active[A[neg]] = False
                n = n_new
                continue
            done = not (g[~active] < -tol).any() and np.abs(g[A]).max() <= tol
            n = n_new
            if done:
                break
        else:
            raise RuntimeError(f"contact iteration did not converge at step {k}")
        A = np.nonzero(active)[0]
        F_probe = -(lam[A, None] * n[A]).sum(axis=0)
        log.append({"step": k, "iterations": it, "n_active": int(na), "force_on_probe_N": F_probe.tolist(),
                    "max_abs_gap_m": float(np.abs(g[A]).max())})
        print(f"step {k}: {it} iterations, {na} active, F on probe {F_probe} N", flush=True)
    reac = Kdf @ u  # force on the tissue from the base... (K u)_fixed = reaction on the tissue
    base = np.array([-reac[fixed_comp == c].sum() for c in range(3)])  # force of the tissue on the base
    out = {"inputs": info, "force_on_probe_N": F_probe.tolist(), "base_force_N": base.tolist(),
           "n_dofs": int(n_dofs), "n_tets": int(len(tm.tets)), "n_top_nodes": int(len(top)),
           "n_active": int(len(A)), "wall_s": time.perf_counter() - t0, "steps": log}
    (HERE / "results.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "steps"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
