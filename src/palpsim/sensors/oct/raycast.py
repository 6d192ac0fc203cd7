"""Ray casting for the OCT beam: the deformed tissue surface mesh and MuJoCo rigid geoms.

Tissue surface: triangles are binned into a uniform 2D grid over the mesh's x-y
extent (the phantom's top surface is close to a height field, but any mesh works);
each ray visits the cells its x-y projection crosses inside the mesh's z slab and
runs Möller–Trumbore on their triangles (numba, one pass per ray, no Python loop).

Rigid geoms: ``mujoco.mj_multiRay`` casts rays from one point, while a telecentric
scan has parallel rays; we cast from a virtual point ``VIRTUAL_DISTANCE`` behind the
scan plane, so ray angles are below (field / distance) = 1e-4 rad, i.e. < 0.3 µm of
lateral error over the 3.5 mm depth. Hits behind the objective (unphysical for the
virtual origin) are re-cast one by one with ``mj_ray`` from the objective plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..._buckets import bucket_lists

__all__ = ["SurfaceMesh", "SurfaceHits", "RigidHits", "cast_surface", "cast_rigid", "vertex_normals", "plane_mesh"]

# [m] distance of the virtual ray origin behind the scan plane (assumed: far enough for
# parallel rays to within 1e-4 rad over a 10 mm field, small enough for double precision).
VIRTUAL_DISTANCE = 100.0
# [m] slack of the per-triangle x-y box cut in the tissue ray cast (assumed: far above the
# rounding of the hit (~1e-17 m at 10 mm) and the test's 1e-12 barycentric tolerance, far
# below a triangle (>= ~0.1 mm on the FE phantoms))
BOX_MARGIN = 1e-7


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (counter-clockwise triangles -> outward) [-]."""
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n = np.zeros_like(v)
    for c in range(3):
        np.add.at(n, t[:, c], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


def plane_mesh(half_size: float, n: int, height=0.0, normal=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated square plane through (0, 0, height) with the given normal.

    Returns (vertices (N,3) [m], triangles (M,3)), counter-clockwise seen from the
    normal side. The grid is (n+1)² vertices over [-half_size, half_size]² in x-y.
    """
    nz = np.asarray(normal, dtype=float)
    nz = nz / np.linalg.norm(nz)
    g = np.linspace(-half_size, half_size, n + 1)
    x, y = np.meshgrid(g, g, indexing="xy")
    z = height - (nz[0] * x + nz[1] * y) / nz[2]
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, tris


def _triangle_boxes(v, t) -> np.ndarray:
    """(M, 4) x-y boxes of the triangles: xmin, ymin, xmax, ymax [m]."""
    c = v[t][:, :, :2]
    return np.ascontiguousarray(np.concatenate([c.min(axis=1), c.max(axis=1)], axis=1))


@njit(cache=True)
def _triangle_ranges(box, x0, y0, cell, ncx, ncy):
    # bucket columns i0..i1 and rows j0..j1 of each triangle's x-y box, clipped to the grid
    m = box.shape[0]
    lo = np.empty((m, 4), dtype=np.int64)
    for f in range(m):
        lo[f, 0] = max(0, min(ncx - 1, int((box[f, 0] - x0) / cell)))
        lo[f, 1] = max(0, min(ncx - 1, int((box[f, 2] - x0) / cell)))
        lo[f, 2] = max(0, min(ncy - 1, int((box[f, 1] - y0) / cell)))
        lo[f, 3] = max(0, min(ncy - 1, int((box[f, 3] - y0) / cell)))
    return lo


def _bin_triangles(box, x0, y0, cell, ncx, ncy):
    """CSR lists (start, items) of the triangles whose x-y box (:func:`_triangle_boxes`)
    touches each grid cell."""
    return bucket_lists(_triangle_ranges(box, x0, y0, cell, ncx, ncy), ncx, ncy)


@dataclass
class SurfaceMesh:
    """A triangle mesh prepared for ray casting (all in one frame, e.g. the phantom frame).

    Attributes:
        vertices: (N,3) [m]. triangles: (M,3). normals: (N,3) unit vertex normals.
        reference: (N,3) undeformed vertex positions [m] (material coordinates) or None.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    reference: np.ndarray | None
    x0: float
    y0: float
    cell: float
    ncx: int
    ncy: int
    zmin: float
    zmax: float
    cell_start: np.ndarray
    cell_items: np.ndarray
    tri_box: np.ndarray | None = None  # (M, 4) x-y boxes of the triangles (xmin, ymin, xmax, ymax) [m]

    def boxes(self) -> np.ndarray:
        """The triangles' x-y boxes (M, 4): xmin, ymin, xmax, ymax [m] (built on first use)."""
        if self.tri_box is None:
            self.tri_box = _triangle_boxes(self.vertices, self.triangles)
        return self.tri_box

    @classmethod
    def build(cls, vertices, triangles, normals=None, reference=None, cell=None) -> "SurfaceMesh":
        """Bin the triangles; ``cell`` [m] defaults to twice the x-y size of the smaller
        triangles (10 % quantile of the areas, at most twice the mean size, at least
        1/1024 of the extent)."""
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        t = np.ascontiguousarray(triangles, dtype=np.int64)
        n = vertex_normals(v, t) if normals is None else np.ascontiguousarray(normals, dtype=np.float64)
        lo, hi = v.min(axis=0), v.max(axis=0)
        if cell is None:
            # twice the size of the small triangles (10 % quantile of the x-y areas): a mesh
            # graded towards a contact site (FE phantom) keeps few triangles per cell there
            area = max((hi[0] - lo[0]) * (hi[1] - lo[1]), 1e-18)
            cell = 2.0 * np.sqrt(2.0 * area / max(len(t), 1))
            if len(t):
                e1, e2 = v[t[:, 1], :2] - v[t[:, 0], :2], v[t[:, 2], :2] - v[t[:, 0], :2]
                a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
                a = a[a > 0]
                if a.size:
                    cell = min(cell, 2.0 * np.sqrt(2.0 * float(np.quantile(a, 0.1))))
            cell = max(cell, max(hi[0] - lo[0], hi[1] - lo[1]) / 1024.0)
        ncx = max(1, min(4096, int(np.ceil((hi[0] - lo[0]) / cell)) + 1))
        ncy = max(1, min(4096, int(np.ceil((hi[1] - lo[1]) / cell)) + 1))
        cell = max(cell, (hi[0] - lo[0]) / max(ncx - 1, 1), (hi[1] - lo[1]) / max(ncy - 1, 1), 1e-12)
        box = _triangle_boxes(v, t)  # the bins' ranges and the ray cast's per-triangle cut
        start, items = _bin_triangles(box, lo[0], lo[1], cell, ncx, ncy)
        ref = None if reference is None else np.ascontiguousarray(reference, dtype=np.float64)
        return cls(v, t, n, ref, float(lo[0]), float(lo[1]), float(cell), ncx, ncy, float(lo[2]), float(hi[2]), start,
                   items, box)


@dataclass
class SurfaceHits:
    """First intersections of rays with a mesh.

    Attributes:
        t: (R,) ray parameter of the hit [m] (unit directions), inf where missed.
        triangle: (R,) triangle index, -1 where missed.
        bary: (R,2) barycentric (u, v) of the hit in its triangle.
        normal: (R,3) interpolated unit vertex normal, oriented against the ray.
        point: (R,3) hit position [m].
    """

    t: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    normal: np.ndarray
    point: np.ndarray


@njit(cache=True)
def _cast(o, d, v, t, vn, x0, y0, cell, ncx, ncy, zmin, zmax, start, items, t_out, f_out, b_out, tbox):
    """First hits (Moller-Trumbore) of the rays with the candidates of the cells their x-y
    projection crosses inside the mesh's z slab. A candidate whose x-y box (tbox: xmin,
    ymin, xmax, ymax) misses the segment's x-y box by more than :data:`BOX_MARGIN` is
    skipped before the test: a hit lies on its triangle (to the test's 1e-12 barycentric
    tolerance) and inside the slab, so inside both boxes; the cells already make the same
    cut, coarser (issue 19: the per-triangle cut leaves ~1-3 of a cell's candidates)."""
    eps = 1e-12
    for r in range(o.shape[0]):
        ox, oy, oz = o[r, 0], o[r, 1], o[r, 2]
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        if abs(dz) > eps:
            ta = (zmax + 1e-9 - oz) / dz
            tb = (zmin - 1e-9 - oz) / dz
            t0, t1 = min(ta, tb), max(ta, tb)
        else:
            if oz < zmin - 1e-9 or oz > zmax + 1e-9:
                t_out[r] = np.inf
                f_out[r] = -1
                continue
            t0, t1 = 0.0, 1e3
        t0 = max(t0, 0.0)
        if t1 < t0:
            t_out[r] = np.inf
            f_out[r] = -1
            continue
        xa, xb = ox + t0 * dx, ox + t1 * dx
        ya, yb = oy + t0 * dy, oy + t1 * dy
        i0 = int(np.floor((min(xa, xb) - x0) / cell))
        i1 = int(np.floor((max(xa, xb) - x0) / cell))
        j0 = int(np.floor((min(ya, yb) - y0) / cell))
        j1 = int(np.floor((max(ya, yb) - y0) / cell))
        i0, j0 = max(i0, 0), max(j0, 0)
        i1, j1 = min(i1, ncx - 1), min(j1, ncy - 1)
        sx0 = min(xa, xb) - BOX_MARGIN
        sx1 = max(xa, xb) + BOX_MARGIN
        sy0 = min(ya, yb) - BOX_MARGIN
        sy1 = max(ya, yb) + BOX_MARGIN
        best = np.inf
        bf = -1
        bu = 0.0
        bv = 0.0
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                c = j * ncx + i
                for q in range(start[c], start[c + 1]):
                    f = items[q]
                    if tbox[f, 0] > sx1 or tbox[f, 2] < sx0 or tbox[f, 1] > sy1 or tbox[f, 3] < sy0:
                        continue
                    a0, a1, a2 = t[f, 0], t[f, 1], t[f, 2]
                    e1x = v[a1, 0] - v[a0, 0]
                    e1y = v[a1, 1] - v[a0, 1]
                    e1z = v[a1, 2] - v[a0, 2]
                    e2x = v[a2, 0] - v[a0, 0]
                    e2y = v[a2, 1] - v[a0, 1]
                    e2z = v[a2, 2] - v[a0, 2]
                    px = dy * e2z - dz * e2y
                    py = dz * e2x - dx * e2z
                    pz = dx * e2y - dy * e2x
                    det = e1x * px + e1y * py + e1z * pz
                    if abs(det) < 1e-30:
                        continue
                    inv = 1.0 / det
                    sx, sy, sz = ox - v[a0, 0], oy - v[a0, 1], oz - v[a0, 2]
                    u = (sx * px + sy * py + sz * pz) * inv
                    if u < -1e-12 or u > 1.0 + 1e-12:
                        continue
                    qx = sy * e1z - sz * e1y
                    qy = sz * e1x - sx * e1z
                    qz = sx * e1y - sy * e1x
                    w = (dx * qx + dy * qy + dz * qz) * inv
                    if w < -1e-12 or u + w > 1.0 + 1e-12:
                        continue
                    tt = (e2x * qx + e2y * qy + e2z * qz) * inv
                    if tt >= 0.0 and tt < best:
                        best, bf, bu, bv = tt, f, u, w
        t_out[r] = best
        f_out[r] = bf
        b_out[r, 0] = bu
        b_out[r, 1] = bv


def cast_surface(mesh: SurfaceMesh, origins: np.ndarray, directions: np.ndarray) -> SurfaceHits:
    """First hit of each ray ``origins[r] + t·directions[r]`` (unit) with ``mesh``."""
    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.ascontiguousarray(np.broadcast_to(directions, o.shape), dtype=np.float64)
    R = o.shape[0]
    t_out = np.empty(R)
    f_out = np.empty(R, dtype=np.int64)
    b_out = np.zeros((R, 2))
    _cast(o, d, mesh.vertices, mesh.triangles, mesh.normals, mesh.x0, mesh.y0, mesh.cell, mesh.ncx, mesh.ncy,
          mesh.zmin, mesh.zmax, mesh.cell_start, mesh.cell_items, t_out, f_out, b_out, mesh.boxes())
    normal = np.empty((R, 3))
    point = np.empty((R, 3))
    _hit_frames(o, d, t_out, f_out, b_out, mesh.triangles, mesh.normals, normal, point)
    return SurfaceHits(t_out, f_out, b_out, normal, point)


@njit(cache=True)
def _hit_frames(o, d, t_out, f_out, b_out, tris, vn, normal, point):
    """normal[r]: the unit vertex normal interpolated at the hit of ray r (barycentric),
    turned against the ray; point[r] = o + t d; 0 and NaN where the ray missed. The
    same operations in the same order as the numpy expressions they replace
    ((1 - u - w) n0 + u n1 + w n2, divided by sqrt((x^2 + y^2) + z^2), the sign from
    (n.d) > 0): bit-identical, one pass without temporaries (issue 19)."""
    for r in range(o.shape[0]):
        f = f_out[r]
        if f < 0:
            for q in range(3):
                normal[r, q] = 0.0
                point[r, q] = np.nan
            continue
        u = b_out[r, 0]
        w = b_out[r, 1]
        c = 1.0 - u - w
        a0, a1, a2 = tris[f, 0], tris[f, 1], tris[f, 2]
        n0 = c * vn[a0, 0] + u * vn[a1, 0] + w * vn[a2, 0]
        n1 = c * vn[a0, 1] + u * vn[a1, 1] + w * vn[a2, 1]
        n2 = c * vn[a0, 2] + u * vn[a1, 2] + w * vn[a2, 2]
        ln = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        n0 /= ln
        n1 /= ln
        n2 /= ln
        if n0 * d[r, 0] + n1 * d[r, 1] + n2 * d[r, 2] > 0:
            n0 *= -1.0
            n1 *= -1.0
            n2 *= -1.0
        normal[r, 0], normal[r, 1], normal[r, 2] = n0, n1, n2
        t = t_out[r]
        for q in range(3):
            point[r, q] = o[r, q] + t * d[r, q]


@dataclass
class RigidHits:
    """First hits of rays with MuJoCo geoms.

    Attributes:
        dist: (R,) distance from the ray origin (the objective plane) [m], inf where none.
        geom: (R,) geom id, -1 where none.
        normal: (R,3) surface normal at the hit (world frame).
    """

    dist: np.ndarray
    geom: np.ndarray
    normal: np.ndarray


def cast_rigid(model, data, origins: np.ndarray, direction: np.ndarray, max_dist: float,
               geom_groups=(0, 1, 2, 3, 4, 5), exclude_body: int = -1) -> RigidHits:
    """Cast parallel rays (common unit ``direction``, world frame) against MuJoCo geoms.

    Args:
        origins: (R,3) ray starts on the objective plane [m], world frame.
        max_dist: ignore hits farther than this from the origins [m].
        geom_groups: geom groups the rays see.
        exclude_body: body id whose geoms are ignored (-1: none).
    """
    import mujoco

    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    R = o.shape[0]
    group = np.zeros(6, dtype=np.uint8)
    group[list(geom_groups)] = 1
    virtual = _mean_rows(o) - VIRTUAL_DISTANCE * d
    vec = np.empty_like(o)
    lead = np.empty(R)  # distance virtual point -> objective plane
    _unit_rays(o, virtual, vec, lead)
    geomid = np.full(R, -1, dtype=np.int32)
    dist = np.full(R, -1.0)
    normal = np.zeros((R, 3))
    # only the rays whose segment from the objective plane to max_dist beyond it meets a
    # geom's bounding box can hit it there (exact culling: the others have no hit)
    cand = _ray_candidates(model, data, virtual, vec, group, exclude_body, lead - 1e-6, lead + max_dist + 1e-6)
    if len(cand):
        gid_c = np.full(len(cand), -1, dtype=np.int32)
        dist_c = np.full(len(cand), -1.0)
        nrm_c = np.zeros((len(cand), 3))
        mujoco.mj_multiRay(model, data, virtual, np.ascontiguousarray(vec[cand]).ravel(), group, 1, int(exclude_body),
                           gid_c, dist_c, nrm_c.ravel(), len(cand), float(VIRTUAL_DISTANCE * 2 + max_dist))
        geomid[cand] = gid_c
        dist[cand] = dist_c
        normal[cand] = nrm_c
    dist_obj = np.where(geomid >= 0, dist - lead, np.inf)
    behind = (geomid >= 0) & (dist_obj < 0.0)
    if behind.any():
        gid = np.zeros(1, dtype=np.int32)
        nrm = np.zeros(3)
        for r in np.flatnonzero(behind):
            x = mujoco.mj_ray(model, data, o[r], d, group, 1, int(exclude_body), gid, nrm)
            geomid[r] = gid[0] if x >= 0 else -1
            dist_obj[r] = x if x >= 0 else np.inf
            normal[r] = nrm
    far = dist_obj > max_dist
    geomid[far] = -1
    dist_obj[far] = np.inf
    return RigidHits(dist_obj, geomid.astype(np.int64), normal)


def _ray_candidates(model, data, origin, vec, group, exclude_body, t0, t1):
    """Indices of the rays ``origin + t·vec[r]`` (unit vec), t in [t0[r], t1[r]], that meet
    the bounding box (``geom_aabb`` in the geom frame, 1 um slack) of a geom that ray
    casts can see (group on, not in ``exclude_body``, not transparent). A ray whose segment misses every
    box cannot hit a geom on it (exact culling; planes have unbounded boxes)."""
    gg = model.geom_group
    ok = (gg >= 0) & (gg < 6)
    ok[ok] = group[gg[ok]] > 0
    if exclude_body >= 0:
        ok &= model.geom_bodyid != exclude_body
    # MuJoCo's ray casts skip transparent geoms (alpha 0 of the geom, or of its material)
    mat = model.geom_matid
    alpha = np.where(mat >= 0, model.mat_rgba[np.maximum(mat, 0), 3] if model.nmat else 1.0, model.geom_rgba[:, 3])
    ok &= alpha != 0.0
    idx = np.flatnonzero(ok)
    hit = np.zeros(vec.shape[0], dtype=np.bool_)
    if not len(idx):
        return np.zeros(0, dtype=np.int64)
    # geoms whose bounding sphere misses the sphere around all segments are out (planes,
    # rbound 0, stay for the box test)
    cen, rad = _segments_sphere(np.asarray(origin, dtype=np.float64), vec, t0, t1)
    rb = model.geom_rbound[idx]
    near = (rb <= 0.0) | (np.linalg.norm(data.geom_xpos[idx] - cen, axis=1) <= rb + rad + 1e-6)
    idx = idx[near]
    if len(idx):
        R = np.ascontiguousarray(data.geom_xmat[idx].reshape(-1, 3, 3))
        _box_rays(vec, np.ascontiguousarray(origin - data.geom_xpos[idx]), R,
                  np.ascontiguousarray(model.geom_aabb[idx]), t0, t1, 1e-6, hit)
    return np.flatnonzero(hit)


@njit(cache=True)
def _mean_rows(o):
    """o.mean(axis=0) of an (n, 3) array as numpy sums it (row by row, then / n)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for r in range(o.shape[0]):
        s0 += o[r, 0]
        s1 += o[r, 1]
        s2 += o[r, 2]
    n = o.shape[0]
    return np.array([s0 / n, s1 / n, s2 / n])


@njit(cache=True)
def _unit_rays(o, p, vec, length):
    """vec[r] = (o[r] - p) / |o[r] - p|, length[r] = |o[r] - p| (the numpy expressions'
    operations in their order: the norm sqrt((x^2 + y^2) + z^2), then a division)."""
    for r in range(o.shape[0]):
        x = o[r, 0] - p[0]
        y = o[r, 1] - p[1]
        z = o[r, 2] - p[2]
        n = math.sqrt(x * x + y * y + z * z)
        length[r] = n
        vec[r, 0] = x / n
        vec[r, 1] = y / n
        vec[r, 2] = z / n


@njit(cache=True)
def _segments_sphere(p, vec, t0, t1):
    """Centre and radius of a sphere around every segment p + t vec[r], t in [t0[r], t1[r]]:
    the centre of the ends' bounding box and the largest distance of an end from it."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for r in range(vec.shape[0]):
        for q in range(3):
            a = p[q] + t0[r] * vec[r, q]
            b = p[q] + t1[r] * vec[r, q]
            lo[q] = min(lo[q], a, b)
            hi[q] = max(hi[q], a, b)
    cen = 0.5 * (lo + hi)
    rad = 0.0
    for r in range(vec.shape[0]):
        for tt in (t0[r], t1[r]):
            x = p[0] + tt * vec[r, 0] - cen[0]
            y = p[1] + tt * vec[r, 1] - cen[1]
            z = p[2] + tt * vec[r, 2] - cen[2]
            rad = max(rad, math.sqrt(x * x + y * y + z * z))
    return cen, rad


@njit(cache=True)
def _box_rays(vec, o, R, aabb, t0, t1, slack, hit):
    # hit[r]: the segment t in [t0, t1] of the line o[g] + t vec[r] (geom g's frame origin
    # subtracted, R[g] its rotation) meets the box aabb[g] (centre, half sizes; local)
    for g in range(o.shape[0]):
        ol = np.empty(3)
        for q in range(3):
            ol[q] = o[g, 0] * R[g, 0, q] + o[g, 1] * R[g, 1, q] + o[g, 2] * R[g, 2, q] - aabb[g, q]
        for r in range(vec.shape[0]):
            if hit[r]:
                continue
            lo = t0[r]
            hi = t1[r]
            for q in range(3):
                v = vec[r, 0] * R[g, 0, q] + vec[r, 1] * R[g, 1, q] + vec[r, 2] * R[g, 2, q]
                h = aabb[g, 3 + q] + slack
                if abs(v) < 1e-300:
                    if abs(ol[q]) > h:
                        lo = 1.0
                        hi = 0.0
                    continue
                ta = (-h - ol[q]) / v
                tb = (h - ol[q]) / v
                lo = max(lo, min(ta, tb))
                hi = min(hi, max(ta, tb))
            if lo <= hi:
                hit[r] = True
