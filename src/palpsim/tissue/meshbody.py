"""A mesh phantom's checked geometry in the phantom frame (body, base, nodules, sites).

:func:`mesh_geometry` loads the body and nodule files of a ``PhantomSpec(shape="mesh")``
(:mod:`palpsim.tissue.surface`), moves them to the phantom frame, selects the bonded base
faces and checks the nodules (inside the body, not crossing its surface, not overlapping
each other). It runs from the spec's validation, so every error comes before any meshing.
Results are kept per process, keyed by the spec's files (path, size, modification time).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ConfigError
from .surface import UNITS, LoadedSurface, load_surface, ray_down, self_intersections, winding_number

__all__ = ["MeshGeometry", "mesh_geometry", "resolve_file", "SPHERE_SUBDIVISIONS"]

SPHERE_SUBDIVISIONS = 3  # icosphere level of a spherical nodule in a mesh body (642 vertices)
_BASE_TOL = 1e-7  # [m] a face is on the base plane when its vertices are this close to it
_CACHE: dict[str, "MeshGeometry"] = {}


def resolve_file(fieldname: str, file: str) -> pathlib.Path:
    """``file`` as given, else relative to the part models folder (``palpsim.assets``)."""
    p = pathlib.Path(file).expanduser()
    if p.is_file():
        return p.resolve()
    from ..assets import models_dir

    q = models_dir() / file
    if q.is_file():
        return q.resolve()
    raise ConfigError(f"{fieldname}.file", file, f"an existing file (looked in the working directory and {models_dir()})")


@dataclass
class MeshGeometry:
    """Attributes (phantom frame, metres):
        body: the body surface (vertices shifted to the phantom frame).
        offset: (3,) added to the file's coordinates (scaled to m) to reach the phantom frame.
        base_faces: (m,) bool, the bonded faces; thickness: top z (0) minus lowest z [m].
        nodule_surfaces: one closed surface per nodule (spheres as icospheres), placed.
        nodule_centres: (k, 3) centroid of each nodule's vertices.
    """

    body: LoadedSurface
    offset: np.ndarray
    base_faces: np.ndarray
    thickness: float
    nodule_surfaces: list
    nodule_centres: np.ndarray

    @property
    def top_faces(self) -> np.ndarray:
        return self.body.faces[~self.base_faces]

    def base_outline(self) -> np.ndarray:
        """(e, 2, 3) boundary edges of the base face set (its outline on the plate)."""
        F = self.body.faces[self.base_faces]
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        u, c = np.unique(e, axis=0, return_counts=True)
        return self.body.vertices[u[c == 1]]

    def surface_point(self, x: float, y: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(point (3,), outward unit normal (3,)) of the top surface above (x, y) [m], the
        normal interpolated from the vertex normals of the top faces; None if no top face
        lies above (x, y)."""
        V, F = self.body.vertices, self.top_faces
        hit = ray_down(V, F, x, y)
        if hit is None:
            return None
        pt, k = hit
        tri = V[F[k]]
        w = _barycentric(tri, pt)
        vn = _vertex_normals(V, F)
        n = w @ vn[F[k]]
        return pt, n / np.linalg.norm(n)

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        hit = ray_down(self.body.vertices, self.body.faces, x, y)
        if hit is None or self.base_faces[hit[1]]:
            return False
        E = self.base_outline()[:, :, :2]
        q = np.array([x, y])
        a, b = E[:, 0], E[:, 1]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        d = np.linalg.norm(a + t[:, None] * ab - q, axis=1).min()
        return bool(d >= margin)


def _barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    a, b, c = tri[:, :2]
    m = np.column_stack([b - a, c - a])
    w12 = np.linalg.solve(m, p[:2] - a)
    return np.array([1 - w12.sum(), w12[0], w12[1]])


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def _cache_key(spec) -> str:
    def stat(f):
        try:
            p = resolve_file("file", f)
            st = os.stat(p)
            return [str(p), st.st_size, st.st_mtime_ns]
        except (OSError, ConfigError):
            return [str(f)]

    d = {"body": asdict(spec.body), "nodules": [], "files": [stat(spec.body.file)]}
    for n in spec.nodules:
        nd = {k: v for k, v in asdict(n).items() if k != "material"}
        d["nodules"].append(nd)
        if "file" in nd:
            d["files"].append(stat(nd["file"]))
    return json.dumps(d, sort_keys=True, default=str)


def mesh_geometry(spec) -> MeshGeometry:
    """Load, check and place a mesh phantom's surfaces (see module docstring)."""
    key = _cache_key(spec)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    b = spec.body
    if b.units not in UNITS:
        raise ConfigError("phantom.body.units", b.units, f"one of {sorted(UNITS)}")
    if b.base_height < 0 or not math.isfinite(b.base_height):
        raise ConfigError("phantom.body.base_height", b.base_height, "a height >= 0 m above the lowest point")
    body = load_surface("phantom.body", resolve_file("phantom.body", b.file), b.units, repair=b.repair)
    V = body.vertices
    lo, hi = V.min(axis=0), V.max(axis=0)
    offset = -np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]])
    body.vertices = V + offset
    V = body.vertices
    H = float(hi[2] - lo[2])
    if b.base_group is not None:
        if b.base_group not in body.groups:
            raise ConfigError("phantom.body.base_group", b.base_group,
                              f"a face group of {body.path}: one of {sorted(body.groups) or '(the file has none)'}")
        base = np.zeros(len(body.faces), dtype=bool)
        base[body.groups[b.base_group]] = True
    else:
        zf = V[body.faces][:, :, 2]
        base = (zf <= -H + b.base_height + _BASE_TOL).all(axis=1)
    if not base.any():
        raise ConfigError("phantom.body.base_height", b.base_height,
                          f"a height that selects base faces of {body.path} (no face lies entirely within "
                          f"{b.base_height:g} m of its lowest point)")
    if base.all():
        raise ConfigError("phantom.body.base_height", b.base_height, f"a base that leaves a top surface on {body.path}")
    geom = MeshGeometry(body, offset, base, H, [], np.zeros((0, 3)))
    surfs, centres = [], []
    for k, n in enumerate(spec.nodules):
        f = f"phantom.nodules[{k}]"
        above = geom.surface_point(n.x, n.y)
        if above is None:
            raise ConfigError(f"{f}.(x, y)", (n.x, n.y), f"a point under the top surface of {body.path}")
        if hasattr(n, "file"):  # a spec.MeshNodule (spec imports this module: no import back)
            s = load_surface(f, resolve_file(f, n.file), n.units, repair=n.repair)
        else:
            from .shapes import ellipsoid_surface

            r = 0.5 * n.diameter
            Vs, Fs = ellipsoid_surface(r, r, r, SPHERE_SUBDIVISIONS)
            s = LoadedSurface(Vs, Fs, f"sphere of diameter {n.diameter:g} m", "sphere")
        dz = above[0][2] - n.depth - s.vertices[:, 2].max()
        s.vertices = s.vertices + np.array([n.x, n.y, dz])
        where = s.path
        inside = winding_number(V, body.faces, s.vertices)
        if (inside < 0.5).any() or len(self_intersections(s.vertices, s.faces, F2=body.faces, V2=V, limit=1)):
            raise ConfigError(f, where, f"a nodule inside the body {body.path}: {int((inside < 0.5).sum())} of its "
                                        f"{len(inside)} vertices lie outside it or it crosses the body surface")
        for j, o in enumerate(surfs):
            a = winding_number(o.vertices, o.faces, s.vertices)
            c = winding_number(s.vertices, s.faces, o.vertices)
            if (a > 0.5).any() or (c > 0.5).any() or len(self_intersections(s.vertices, s.faces, F2=o.faces,
                                                                            V2=o.vertices, limit=1)):
                raise ConfigError(f, where, f"a nodule that does not overlap phantom.nodules[{j}] ({o.path})")
        surfs.append(s)
        centres.append(s.vertices.mean(axis=0))
    geom.nodule_surfaces = surfs
    geom.nodule_centres = np.array(centres).reshape(-1, 3)
    _CACHE[key] = geom
    return geom
