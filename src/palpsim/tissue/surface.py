"""Closed surface meshes for phantom bodies and nodules: load, check, repair, query.

A phantom body or nodule given as a file (STL, OBJ, PLY) is loaded with trimesh and
checked *before any meshing*; each defect raises :class:`~palpsim.errors.ConfigError`
naming the spec field, the file and what is wrong:

- not watertight (edges used by one face only: holes), or non-manifold edges;
- inconsistent face winding or normals pointing inwards (negative enclosed volume);
- self-intersecting (two faces that share no vertex cross each other);
- a nodule outside the body or crossing its surface, or overlapping another nodule.

``repair=True`` first lets :func:`repair_mesh` fix what it can (merge duplicate vertices,
drop degenerate and duplicate faces, make the winding consistent, flip an inside-out
mesh, close small holes by a fan around each hole's centroid) and records every action;
self-intersections and misplaced nodules are never "repaired".

Queries without spatial-index packages (trimesh's ``contains``/ray tests need rtree):
containment by the generalized winding number (solid angles, exact for closed meshes),
vertical ray casts by a vectorised ray-triangle test. Units: the file's units are stated
in the spec (``units = "mm"`` or ``"m"``); everything returned here is in metres.
"""

from __future__ import annotations

import hashlib
import pathlib
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError

__all__ = [
    "SURFACE_FORMATS", "UNITS", "LoadedSurface", "load_surface", "repair_mesh", "check_closed",
    "self_intersections", "winding_number", "ray_down", "file_sha256",
]

SURFACE_FORMATS = (".stl", ".obj", ".ply")
UNITS = {"mm": 1e-3, "m": 1.0}
_MAX_HOLE_EDGES = 64  # repair closes holes up to this many boundary edges (larger: a wrong file)


@dataclass
class LoadedSurface:
    """A checked closed surface in metres (file frame scaled by the unit).

    Attributes:
        vertices: (n, 3) [m]; faces: (m, 3) outward-wound triangles.
        path: the file; sha256: its content hash (cache keys use it, not the path).
        repairs: what :func:`repair_mesh` did (empty when nothing was needed or asked).
        groups: face group name -> face indices (OBJ ``g``/``o`` groups; empty otherwise).
    """

    vertices: np.ndarray
    faces: np.ndarray
    path: str
    sha256: str
    repairs: list[str] = field(default_factory=list)
    groups: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def volume(self) -> float:
        """Enclosed volume [m^3] (divergence theorem; > 0 for outward winding)."""
        v = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)

    def face_normals(self) -> np.ndarray:
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def vertex_normals(self) -> np.ndarray:
        """Area-weighted outward unit vertex normals."""
        v = self.vertices[self.faces]
        fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        vn = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(vn, self.faces[:, k], fn)
        return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def file_sha256(path: str | pathlib.Path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def load_surface(fieldname: str, path: str | pathlib.Path, units: str, repair: bool = False) -> LoadedSurface:
    """Load ``path`` (units ``"mm"`` or ``"m"``), optionally repair, check it is a closed,
    outward-wound, non-self-intersecting surface; errors name ``fieldname`` and the file."""
    import trimesh

    p = pathlib.Path(path)
    if units not in UNITS:
        raise ConfigError(f"{fieldname}.units", units, f"one of {sorted(UNITS)}")
    if p.suffix.lower() not in SURFACE_FORMATS:
        raise ConfigError(f"{fieldname}.file", str(p), f"a surface mesh file ending in one of {SURFACE_FORMATS}")
    if not p.is_file():
        raise ConfigError(f"{fieldname}.file", str(p), "an existing file")
    try:
        # process=False: keep the file's faces as they are, so the checks see its defects;
        # duplicate vertices (STL stores each triangle's own) are merged below, always
        loaded = trimesh.load(str(p), force="mesh", process=False, group_material=False)
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad file
        raise ConfigError(f"{fieldname}.file", str(p), f"a readable STL/OBJ/PLY mesh ({type(exc).__name__}: {exc})") from None
    V = np.asarray(loaded.vertices, dtype=float) * UNITS[units]
    F = np.asarray(loaded.faces, dtype=np.int64)
    if len(F) < 4:
        raise ConfigError(f"{fieldname}.file", str(p), f"a closed surface (it has {len(F)} faces)")
    V, F = _merge_vertices(V, F)
    groups = _obj_groups(p, len(F)) if p.suffix.lower() == ".obj" else {}
    surf = LoadedSurface(V, F, str(p), file_sha256(p), [], groups)
    if repair:
        repair_mesh(surf)
    check_closed(fieldname, surf)
    pairs = self_intersections(surf.vertices, surf.faces)
    if len(pairs):
        i, j = pairs[0]
        c = surf.vertices[surf.faces[[i, j]]].mean(axis=1) / UNITS[units]
        raise ConfigError(
            f"{fieldname}.file", str(p),
            f"a surface that does not intersect itself: {len(pairs)} crossing face pair(s), e.g. faces {i} and {j} "
            f"near ({c[0, 0]:.4g}, {c[0, 1]:.4g}, {c[0, 2]:.4g}) {units}")
    return surf


def _merge_vertices(V: np.ndarray, F: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tol`` [m] (rounded coordinates)."""
    key = np.round(V / tol).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return V[first], inv.reshape(-1)[F]


def _edges(F: np.ndarray):
    """(sorted edges (3m, 2), directed edges (3m, 2), face of each edge (3m,))."""
    d = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return np.sort(d, axis=1), d, np.tile(np.arange(len(F)), 3)


def _edge_use(F: np.ndarray):
    s, d, fi = _edges(F)
    uniq, inv, cnt = np.unique(s, axis=0, return_inverse=True, return_counts=True)
    return s, d, fi, uniq, inv.reshape(-1), cnt


def check_closed(fieldname: str, s: LoadedSurface) -> None:
    """Watertight, manifold, consistently and outward wound; else ConfigError."""
    _, d, _, uniq, inv, cnt = _edge_use(s.faces)
    if (cnt == 1).any():
        raise ConfigError(f"{fieldname}.file", s.path,
                          f"a watertight surface: {int((cnt == 1).sum())} boundary edge(s) (holes); "
                          "repair = true closes small holes")
    if (cnt > 2).any():
        raise ConfigError(f"{fieldname}.file", s.path,
                          f"a manifold surface: {int((cnt > 2).sum())} edge(s) shared by more than two faces")
    # consistent winding: each edge is traversed once in each direction
    fwd = d[:, 0] < d[:, 1]
    nf = np.bincount(inv[fwd], minlength=len(uniq))
    if (nf != 1).any():
        raise ConfigError(f"{fieldname}.file", s.path,
                          f"consistently wound faces: {int((nf != 1).sum())} edge(s) traversed twice in the same "
                          "direction (some normals inverted); repair = true re-orients them")
    if s.volume <= 0:
        raise ConfigError(f"{fieldname}.file", s.path,
                          f"outward normals: the faces are wound inside out (enclosed volume {s.volume:.3g} m^3); "
                          "repair = true flips them")


def repair_mesh(s: LoadedSurface) -> list[str]:
    """Fix what can be fixed in place; appends a sentence per action to ``s.repairs``."""
    V, F = s.vertices, s.faces
    a = V[F]
    area2 = np.linalg.norm(np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]), axis=1)
    degen = (area2 <= 1e-24) | (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if degen.any():
        s.repairs.append(f"removed {int(degen.sum())} degenerate face(s)")
    keep = ~degen
    _, first = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
    dup = np.ones(len(F), dtype=bool)
    dup[first] = False
    dup &= keep
    if dup.any():
        s.repairs.append(f"removed {int(dup.sum())} duplicate face(s)")
    keep &= ~dup
    if not keep.all():
        F = F[keep]
        s.groups = {k: np.nonzero(np.isin(np.nonzero(keep)[0], g))[0] for k, g in s.groups.items()}
    F, n_holes = _fill_holes(V, F)
    if n_holes:
        V = np.vstack([V, n_holes[1]])
        s.repairs.append(f"closed {len(n_holes[1])} hole(s) with a fan of {n_holes[0]} face(s) around each centroid")
    F, flipped = _orient(F)
    if flipped:
        s.repairs.append(f"re-oriented {flipped} face(s) to a consistent winding")
    s.vertices, s.faces = V, F
    if s.volume < 0:
        s.faces = s.faces[:, ::-1].copy()
        s.repairs.append("flipped all faces: the mesh was inside out (normals pointed inwards)")
    return s.repairs


def _fill_holes(V: np.ndarray, F: np.ndarray):
    """Close boundary loops (edges used once) of up to _MAX_HOLE_EDGES edges by a fan around
    a new centroid vertex, wound to match the faces around the hole. Returns (F, 0) or
    (F, (number of new faces, new vertices))."""
    s, d, fi, uniq, inv, cnt = _edge_use(F)
    bmask = cnt[inv] == 1
    if not bmask.any():
        return F, 0
    # boundary edges as the faces traverse them; the hole is traversed the other way
    nxt = {int(b): int(a) for a, b in d[bmask]}
    loops, seen = [], set()
    for start in list(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen and v in nxt:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        if v == start and 3 <= len(loop) <= _MAX_HOLE_EDGES:
            loops.append(loop)
    if not loops:
        return F, 0
    new_v, new_f = [], []
    for loop in loops:
        c = len(V) + len(new_v)
        new_v.append(V[loop].mean(axis=0))
        for k in range(len(loop)):
            new_f.append([loop[k], loop[(k + 1) % len(loop)], c])
    return np.vstack([F, np.array(new_f, dtype=np.int64)]), (len(new_f), np.array(new_v))


def _orient(F: np.ndarray) -> tuple[np.ndarray, int]:
    """Consistent winding by breadth-first propagation over shared edges (per connected
    component, the first face of each component keeps its winding)."""
    s, d, fi, uniq, inv, cnt = _edge_use(F)
    F = F.copy()
    nfaces = len(F)
    # neighbours across each manifold edge
    order = np.argsort(inv, kind="stable")
    inv_s, fi_s = inv[order], fi[order]
    nb: list[list[int]] = [[] for _ in range(nfaces)]
    for k in range(len(inv_s) - 1):
        if inv_s[k] == inv_s[k + 1] and cnt[inv_s[k]] == 2:
            a, b = int(fi_s[k]), int(fi_s[k + 1])
            nb[a].append(b)
            nb[b].append(a)
    done = np.zeros(nfaces, dtype=bool)
    flipped = 0
    for seed in range(nfaces):
        if done[seed]:
            continue
        done[seed] = True
        queue = [seed]
        while queue:
            a = queue.pop()
            ea = {(int(F[a, k]), int(F[a, (k + 1) % 3])) for k in range(3)}
            for b in nb[a]:
                if done[b]:
                    continue
                eb = {(int(F[b, k]), int(F[b, (k + 1) % 3])) for k in range(3)}
                if ea & eb:  # same direction on the shared edge: b is wound the other way
                    F[b] = F[b, ::-1]
                    flipped += 1
                done[b] = True
                queue.append(b)
    return F, flipped


def _obj_groups(p: pathlib.Path, nfaces: int) -> dict[str, np.ndarray]:
    """Face index ranges of an OBJ file's ``g``/``o`` groups, in file order (each ``f`` line
    one polygon; polygons with n > 3 vertices become n - 2 fan triangles, as trimesh does)."""
    groups: dict[str, list[int]] = {}
    cur, k = None, 0
    for line in p.read_text(errors="replace").splitlines():
        t = line.split()
        if not t:
            continue
        if t[0] in ("g", "o"):
            cur = " ".join(t[1:]) or None
        elif t[0] == "f":
            n = max(1, len(t) - 3)
            if cur is not None:
                groups.setdefault(cur, []).extend(range(k, k + n))
            k += n
    if k != nfaces:  # the file did not triangulate as assumed: no groups rather than wrong ones
        return {}
    return {g: np.array(v, dtype=np.int64) for g, v in groups.items()}


# --------------------------------------------------------------------------- queries
def winding_number(V: np.ndarray, F: np.ndarray, points: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Generalized winding number of the closed surface (V, F) at ``points`` (n, 3): ~1
    inside, ~0 outside (Van Oosterom-Strackee solid angles; exact for closed meshes)."""
    P = np.asarray(points, float).reshape(-1, 3)
    T = V[F]
    out = np.empty(len(P))
    for s in range(0, len(P), chunk):
        a = T[None, :, 0] - P[s:s + chunk, None]
        b = T[None, :, 1] - P[s:s + chunk, None]
        c = T[None, :, 2] - P[s:s + chunk, None]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("pti,pti->pt", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pti,pti->pt", a, b) * lc + np.einsum("pti,pti->pt", a, c) * lb
               + np.einsum("pti,pti->pt", b, c) * la)
        out[s:s + chunk] = 2.0 * np.arctan2(det, den).sum(axis=1) / (4.0 * np.pi)
    return out


def ray_down(V: np.ndarray, F: np.ndarray, x: float, y: float):
    """Highest intersection of the vertical line through (x, y) with the surface:
    (point (3,), face index) or None when the line misses it."""
    T = V[F]
    a, b, c = T[:, 0, :2], T[:, 1, :2], T[:, 2, :2]
    q = np.array([x, y])

    def cross2(u, v):
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    d = cross2(b - a, c - a)
    ok = np.abs(d) > 1e-30
    w1 = np.where(ok, cross2(q - a, c - a) / np.where(ok, d, 1.0), -1.0)
    w2 = np.where(ok, cross2(b - a, q - a) / np.where(ok, d, 1.0), -1.0)
    w0 = 1.0 - w1 - w2
    eps = -1e-12
    hit = ok & (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
    if not hit.any():
        return None
    z = w0 * T[:, 0, 2] + w1 * T[:, 1, 2] + w2 * T[:, 2, 2]
    z = np.where(hit, z, -np.inf)
    k = int(np.argmax(z))
    return np.array([x, y, z[k]]), k


def self_intersections(V: np.ndarray, F: np.ndarray, F2: np.ndarray | None = None,
                       V2: np.ndarray | None = None, limit: int = 10) -> np.ndarray:
    """Pairs (i, j) of faces that cross each other and share no vertex (up to ``limit``):
    within (V, F), or between (V, F) and a second surface (V2, F2) when given."""
    from scipy.spatial import cKDTree

    TA = V[F]
    TB = TA if F2 is None else V2[F2]
    cA, cB = TA.mean(axis=1), TB.mean(axis=1)
    rA = np.linalg.norm(TA - cA[:, None], axis=2).max(axis=1)
    rB = np.linalg.norm(TB - cB[:, None], axis=2).max(axis=1)
    r = float(rA.max() + rB.max())
    ta, tb = cKDTree(cA), cKDTree(cB)
    if F2 is None:
        pairs = ta.query_pairs(r, output_type="ndarray")
    else:
        lists = ta.query_ball_tree(tb, r)
        pairs = np.array([(i, j) for i, js in enumerate(lists) for j in js], dtype=np.int64).reshape(-1, 2)
    if not len(pairs):
        return np.zeros((0, 2), dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(cA[i] - cB[j], axis=1) <= rA[i] + rB[j]
    if F2 is None:
        fa, fb = F[i], F[j]
        share = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
        near &= ~share
    i, j = i[near], j[near]
    if not len(i):
        return np.zeros((0, 2), dtype=np.int64)
    A, B = TA[i], TB[j]
    hit = _edges_cross(A, B) | _edges_cross(B, A)
    return np.stack([i[hit], j[hit]], axis=1)[:limit]


def _edges_cross(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(n,) True where an edge of triangle A[k] passes through the interior of B[k]
    (Moller-Trumbore segment test; touching at a vertex or edge does not count)."""
    hit = np.zeros(len(A), dtype=bool)
    e1, e2 = B[:, 1] - B[:, 0], B[:, 2] - B[:, 0]
    for k in range(3):
        o, dvec = A[:, k], A[:, (k + 1) % 3] - A[:, k]
        h = np.cross(dvec, e2)
        det = np.einsum("ij,ij->i", e1, h)
        ok = np.abs(det) > 1e-30
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - B[:, 0]
        u = inv * np.einsum("ij,ij->i", s, h)
        qv = np.cross(s, e1)
        v = inv * np.einsum("ij,ij->i", dvec, qv)
        t = inv * np.einsum("ij,ij->i", e2, qv)
        eps = 1e-9
        hit |= ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)
    return hit
