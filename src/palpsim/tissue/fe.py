"""Quadratic-tetrahedron (P2) linear-elastic FE model condensed to the contact nodes.

Assembly with scikit-fem (``ElementVector(ElementTetP2())``), one material per region
(matrix, nodules), base z = -H bonded (all displacement components zero). The contact
problem only ever loads top-surface nodes near the sites of interest ("candidate"
nodes), so the FE model is condensed once to dense operators on them:

- ``C``  (3nc x 3nc): compliance of the candidate DOFs, u_c = C f_c [m/N];
- ``G``  (3nt x 3nc): displacement of every top-surface node per candidate load [m/N];
- ``R``  (6 x 3nc): total reaction wrench on the base plate (force [N], torque about the
  phantom origin [N m]) computed from the FE reaction forces at the fixed DOFs.

P2 tetrahedra at nu = 0.49 do not lock (measured 5-17 % stiff for P1 at 0.45, within
2 % for P2: docs/architecture.md). The sparse factorisation (PARDISO via pypardiso,
else SuperLU) is done once per phantom; operators are cached on disk.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..materials import get_material
from .cache import load_npz, save_npz
from .mesh import MESH_VERSION, TetMesh, build_mesh
from .spec import MeshSpec, PhantomSpec

__all__ = ["CondensedFE", "build_condensed_fe", "assemble_stiffness", "base_wrench", "dof_layout"]

FE_VERSION = 1
FE_SURFACE_VERSION = 1  # condensation of a mesh body (shape = "mesh"), part of its cache key
_TOL = 1e-9  # [m] coordinate tolerance for plane membership
_BASE_TOL = 1e-7  # [m] a mesh body's FE node is on its base faces within this distance


@dataclass
class CondensedFE:
    """Dense operators of the FE phantom on its top surface (see module docstring).

    Attributes:
        top_nodes: (nt, 3) reference positions of all top-surface P2 nodes [m].
        top_tris: (mt, 3) triangles over top_nodes (each P2 facet split in 4), ccw from +z.
        top_area: (nt,) tributary area per top node [m^2].
        cand: (nc,) indices into top_nodes of the candidate (contact) nodes.
        C, G, R: condensed operators.
        n_dofs: FE system size; build_s: wall time of the condensation [s].
        loads: "xyz" (every candidate DOF loaded, the default) or "z": only the vertical
            load columns were formed (``SiteCondenser.operators(loads="z")``, for
            frictionless contact on the reference geometry); the rest of C, G, R is zero.
            "zz": as "z" with only the vertical rows of those columns (``C[z, z]``; for the
            vertical force of a static frictionless indentation, see ``SiteCondenser``).
    """

    top_nodes: np.ndarray
    top_tris: np.ndarray
    top_area: np.ndarray
    cand: np.ndarray
    C: np.ndarray
    G: np.ndarray
    R: np.ndarray
    n_dofs: int
    n_tets: int
    build_s: float
    loads: str = "xyz"


def _p2_nodes(mesh):
    """Node positions of a P2 skfem MeshTet: vertices, then edge midpoints."""
    p = mesh.p.T
    e = mesh.edges.T
    return np.vstack([p, 0.5 * (p[e[:, 0]] + p[e[:, 1]])])


def assemble_stiffness(tm: TetMesh, phantom: PhantomSpec):
    """Assemble the P2 stiffness matrix [N/m]; returns (K csr, skfem mesh).

    One skfem ``Basis`` per material region (its element subset) does the assembly; no basis
    over the whole mesh is built: at the 60 mm global-palpation mesh (22 927 P2 tets) it held
    ~0.9 GB of basis values that nothing read, and made the assembling process peak at 2.24 GB."""
    from skfem import Basis, ElementTetP2, ElementVector, MeshTet, asm
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mesh = MeshTet(tm.points.T.copy(), tm.tets.T.copy())
    elem = ElementVector(ElementTetP2())
    mats = [get_material(phantom.material)] + [get_material(n.material) for n in phantom.nodules]
    K = None
    for reg, mat in enumerate(mats):
        idx = np.nonzero(tm.region == reg)[0]
        if len(idx) == 0:
            continue
        lam, mu = lame_parameters(mat.E, mat.nu)
        b = Basis(mesh, elem, elements=idx)
        Kr = asm(linear_elasticity(lam, mu), b)
        K = Kr if K is None else K + Kr
    return K.tocsr(), mesh


def _factor_solve(A, B):
    try:
        import pypardiso

        X = pypardiso.spsolve(A, B)
        pypardiso.ps.free_memory()  # release the factor held by the module-level solver
        return X
    except ImportError:  # pragma: no cover - fallback path
        from scipy.sparse.linalg import splu

        return splu(A.tocsc()).solve(B)


def build_condensed_fe(phantom: PhantomSpec, mesh_spec: MeshSpec, use_cache: bool = True) -> CondensedFE:
    """Mesh, assemble and condense (cached by the hash of everything it depends on)."""
    if phantom.shape == "mesh":
        key = f"fe_v{FE_VERSION}s{FE_SURFACE_VERSION}_m{MESH_VERSION}_{phantom.key()}_{mesh_spec.key()}"
    else:
        key = f"fe_v{FE_VERSION}_m{MESH_VERSION}_{phantom.key()}_{mesh_spec.key()}"
    if use_cache and (hit := load_npz(key)) is not None:
        return CondensedFE(
            hit["top_nodes"], hit["top_tris"], hit["top_area"], hit["cand"], hit["C"], hit["G"],
            hit["R"], int(hit["n_dofs"]), int(hit["n_tets"]), float(hit["build_s"]),
        )
    t0 = time.perf_counter()
    tm = build_mesh(phantom, mesh_spec, use_cache=use_cache)
    K, mesh = assemble_stiffness(tm, phantom)
    nodes = _p2_nodes(mesh)
    if phantom.shape == "mesh":
        top, bottom, fixed, free, pos_in_free, surf_tris, surf_area = surface_dof_layout(mesh, nodes, phantom)
        cand = surface_candidates(nodes[top], fixed[3 * top], phantom, mesh_spec)
    else:
        top, bottom, fixed, free, pos_in_free = dof_layout(nodes, phantom.thickness)
        # candidate nodes: top nodes within contact_radius of a site
        sites = np.asarray(mesh_spec.sites, dtype=float)
        dxy = np.linalg.norm(nodes[top][:, None, :2] - sites[None, :, :], axis=2)
        cand = np.nonzero((dxy <= mesh_spec.contact_radius).any(axis=1))[0]
    top_nodes = nodes[top]
    n_dofs = K.shape[0]
    cand_dofs = (3 * top[cand][:, None] + np.arange(3)).ravel()
    top_dofs = (3 * top[:, None] + np.arange(3)).ravel()
    Kff = K[free][:, free].tocsr()
    B = np.zeros((len(free), len(cand_dofs)))
    B[pos_in_free[cand_dofs], np.arange(len(cand_dofs))] = 1.0
    X = _factor_solve(Kff, B)  # (nfree, 3nc): displacement fields per unit candidate load
    C = X[pos_in_free[cand_dofs]]
    C = 0.5 * (C + C.T)  # symmetric up to round-off
    rows = pos_in_free[top_dofs]
    G = X[np.maximum(rows, 0)].astype(np.float32)
    G[rows < 0] = 0.0  # a mesh body's fixed rim nodes (none on the native shapes' top)
    fixed_idx = np.nonzero(fixed)[0]
    R = base_wrench(K[fixed_idx][:, free], X, fixed_idx, bottom, nodes)
    del X
    if phantom.shape == "mesh":
        tris, area = surf_tris, surf_area
    else:
        tris, area = _top_surface(mesh, nodes, top)
    build_s = time.perf_counter() - t0
    out = CondensedFE(top_nodes, tris, area, cand, C, G, R, n_dofs, len(tm.tets), build_s)
    if use_cache:
        save_npz(
            key, top_nodes=top_nodes, top_tris=tris, top_area=area, cand=cand, C=C, G=G, R=R,
            n_dofs=np.array(n_dofs), n_tets=np.array(len(tm.tets)), build_s=np.array(build_s),
        )
    return out


def dof_layout(nodes: np.ndarray, thickness: float):
    """(top, bottom, fixed, free, pos_in_free) of a P2 node set: node indices on the top
    (z = 0) and the bonded base (z = -H), the fixed-DOF mask (all base DOFs), the free DOF
    indices and each DOF's position among the free ones (-1 for fixed)."""
    top = np.nonzero(np.abs(nodes[:, 2]) < _TOL)[0]
    bottom = np.nonzero(np.abs(nodes[:, 2] + thickness) < _TOL)[0]
    n_dofs = 3 * len(nodes)
    fixed = np.zeros(n_dofs, dtype=bool)
    fixed[(3 * bottom[:, None] + np.arange(3)).ravel()] = True
    free = np.nonzero(~fixed)[0]
    pos_in_free = -np.ones(n_dofs, dtype=np.int64)
    pos_in_free[free] = np.arange(len(free))
    return top, bottom, fixed, free, pos_in_free


def base_wrench(Kdf, X: np.ndarray, fixed_idx: np.ndarray, bottom: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(6, m) wrench on the base plate from the tissue (force [N], torque about the phantom
    origin [N m]) per unit load, from the displacement fields ``X`` (nfree, m).

    The reaction at the fixed DOFs is r = K_df u_f (the force the tissue needs from the
    base); the plate feels -r, summed over the bottom nodes with their moment arms.
    """
    Rd = -(Kdf @ X)  # (nfixed, m): force ON the base plate FROM the tissue per unit load
    comp = fixed_idx % 3
    node_of = fixed_idx // 3
    m = X.shape[1]
    R = np.zeros((6, m))
    for c in range(3):
        R[c] = Rd[comp == c].sum(axis=0)
    rx = np.zeros((len(bottom), m))
    ry = np.zeros_like(rx)
    rz = np.zeros_like(rx)
    bpos = {int(n): i for i, n in enumerate(bottom)}
    rows = np.array([bpos[int(n)] for n in node_of])
    for arr, c in ((rx, 0), (ry, 1), (rz, 2)):
        sel = comp == c
        np.add.at(arr, rows[sel], Rd[sel])
    P = nodes[bottom]
    R[3] = P[:, 1:2].T @ rz - P[:, 2:3].T @ ry
    R[4] = P[:, 2:3].T @ rx - P[:, 0:1].T @ rz
    R[5] = P[:, 0:1].T @ ry - P[:, 1:2].T @ rx
    return R


def _top_surface(mesh, nodes, top):
    """Triangulate the top surface: each 6-node facet -> 4 triangles over top nodes."""
    f = mesh.facets.T  # (nf, 3) vertex indices
    p = mesh.p.T
    on_top = np.all(np.abs(p[f][:, :, 2]) < _TOL, axis=1)
    f = f[on_top]
    nv = mesh.p.shape[1]
    edges = mesh.edges.T
    ekey = {(int(a), int(b)): i for i, (a, b) in enumerate(np.sort(edges, axis=1))}

    def edge_node(a, b):
        return np.array([nv + ekey[(min(x, y), max(x, y))] for x, y in zip(a, b)])

    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    ab, bc, ca = edge_node(a, b), edge_node(b, c), edge_node(c, a)
    tris = np.concatenate([
        np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
        np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1),
    ])
    glob_to_top = -np.ones(len(nodes), dtype=np.int64)
    glob_to_top[top] = np.arange(len(top))
    tris = glob_to_top[tris]
    pts = nodes[top]
    n = np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])
    flip = n[:, 2] < 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    area_t = 0.5 * np.abs(n[:, 2])
    area = np.zeros(len(top))
    for k in range(3):
        np.add.at(area, tris[:, k], area_t / 3.0)
    return tris.astype(np.int64), area


def surface_dof_layout(mesh, nodes: np.ndarray, phantom: PhantomSpec):
    """DOF layout of a mesh body (``shape = "mesh"``): (top, bottom, fixed, free, pos_in_free,
    top_tris, top_area) like :func:`dof_layout`, with the *top surface* every boundary facet
    not on the bonded base (its P2 nodes, the base's rim included: their rows of G are 0)
    and the base the P2 nodes on the base faces (below the base plane, or on the faces of
    the base group). ``top_tris`` are outward wound; ``top_area`` the 3-D tributary area."""
    g = phantom.geometry
    bf = mesh.boundary_facets()
    fac = mesh.facets[:, bf].T  # (nb, 3) vertex indices
    nv = mesh.p.shape[1]
    edges = mesh.edges.T
    ekey = {(int(a), int(b)): i for i, (a, b) in enumerate(np.sort(edges, axis=1))}

    def edge_node(a, b):
        return np.array([nv + ekey[(min(x, y), max(x, y))] for x, y in zip(a, b)], dtype=np.int64)

    a, b, c = fac[:, 0], fac[:, 1], fac[:, 2]
    ab, bc, ca = edge_node(a, b), edge_node(b, c), edge_node(c, a)
    six = np.column_stack([a, b, c, ab, bc, ca])  # P2 nodes of each boundary facet
    bnodes = np.unique(six)
    on_base = np.zeros(len(nodes), dtype=bool)
    if phantom.body.base_group is not None:
        T = g.body.vertices[g.body.faces[g.base_faces]]
        on_base[bnodes] = _on_triangles(nodes[bnodes], T, _BASE_TOL)
    else:
        on_base[bnodes] = nodes[bnodes, 2] <= -phantom.thickness + phantom.body.base_height + _BASE_TOL
    base_facet = on_base[six].all(axis=1)
    bottom = np.nonzero(on_base)[0]
    top = np.unique(six[~base_facet])
    n_dofs = 3 * len(nodes)
    fixed = np.zeros(n_dofs, dtype=bool)
    fixed[(3 * bottom[:, None] + np.arange(3)).ravel()] = True
    free = np.nonzero(~fixed)[0]
    pos_in_free = -np.ones(n_dofs, dtype=np.int64)
    pos_in_free[free] = np.arange(len(free))
    # outward winding: away from the centroid of the facet's tet
    f2t = mesh.f2t[0, bf[~base_facet]]
    tet_c = mesh.p[:, mesh.t[:, f2t]].mean(axis=1).T
    s6 = six[~base_facet]
    tris = np.concatenate([s6[:, [0, 3, 5]], s6[:, [3, 1, 4]], s6[:, [5, 4, 2]], s6[:, [3, 4, 5]]])
    tc = np.tile(tet_c, (4, 1))
    n = np.cross(nodes[tris[:, 1]] - nodes[tris[:, 0]], nodes[tris[:, 2]] - nodes[tris[:, 0]])
    flip = np.einsum("ij,ij->i", n, nodes[tris].mean(axis=1) - tc) < 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    area_t = 0.5 * np.linalg.norm(n, axis=1)
    g2t = -np.ones(len(nodes), dtype=np.int64)
    g2t[top] = np.arange(len(top))
    tris = g2t[tris]
    area = np.zeros(len(top))
    for k in range(3):
        np.add.at(area, tris[:, k], area_t / 3.0)
    return top, bottom, fixed, free, pos_in_free, tris.astype(np.int64), area


def surface_candidates(top_nodes: np.ndarray, top_fixed: np.ndarray, phantom: PhantomSpec,
                       mesh_spec: MeshSpec) -> np.ndarray:
    """Indices into ``top_nodes`` of the contact candidates of a mesh body: free top nodes
    within ``contact_radius`` of a site's surface point, measured in its tangent plane, on
    the side of the surface the probe comes from (less than contact_radius below it)."""
    from .mesh import mesh_sites

    pts, nrm = mesh_sites(phantom, mesh_spec)
    r = mesh_spec.contact_radius
    keep = np.zeros(len(top_nodes), dtype=bool)
    for s, n in zip(pts, nrm):
        d = top_nodes - s
        dn = d @ n
        dt = np.linalg.norm(d - dn[:, None] * n, axis=1)
        keep |= (dt <= r) & (dn >= -r) & ~top_fixed
    return np.nonzero(keep)[0]


def _on_triangles(P: np.ndarray, T: np.ndarray, tol: float) -> np.ndarray:
    """(n,) True where point P[i] lies within ``tol`` [m] of one of the triangles T (m, 3, 3)."""
    out = np.zeros(len(P), dtype=bool)
    a, e1, e2 = T[:, 0], T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    nrm = np.cross(e1, e2)
    nn = np.linalg.norm(nrm, axis=1)
    nrm = nrm / np.maximum(nn, 1e-300)[:, None]
    d11, d12, d22 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    den = np.maximum(d11 * d22 - d12 * d12, 1e-300)
    for s in range(0, len(P), 256):
        q = P[s:s + 256, None] - a[None]
        dist = np.abs(np.einsum("ptj,tj->pt", q, nrm))
        q1, q2 = np.einsum("ptj,tj->pt", q, e1), np.einsum("ptj,tj->pt", q, e2)
        u = (d22 * q1 - d12 * q2) / den
        v = (d11 * q2 - d12 * q1) / den
        e = 1e-6
        out[s:s + 256] = ((dist <= tol) & (u >= -e) & (v >= -e) & (u + v <= 1 + e)).any(axis=1)
    return out
