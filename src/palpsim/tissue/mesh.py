"""Tetrahedral meshing of a phantom with gmsh.

Conforming nodule subdomains (OpenCASCADE boolean fragment), element size
``size_local`` within ``local_radius`` of each site of interest on the top
surface, growing linearly to ``size_far`` over ``grade_distance``.
Linear (4-node) tets are generated; the P2 element adds edge nodes (straight
edges, so the top surface stays exactly flat).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from .cache import load_npz, save_npz
from .spec import MeshSpec, PhantomSpec

__all__ = ["TetMesh", "build_mesh", "gmsh_model", "mesh_sites"]

MESH_VERSION = 2  # bump when the meshing recipe changes (invalidates caches); 2: nodule volumes identified by volume too
SURFACE_MESH_VERSION = 1  # the same for mesh bodies (shape = "mesh"), part of their cache key
CLASSIFY_ANGLE_DEG = 30.0  # surface-mesh faces meeting at a sharper angle bound separate patches


@dataclass(frozen=True)
class TetMesh:
    """Attributes: points (N, 3) [m]; tets (M, 4) vertex indices; region (M,) 0 = matrix,
    k + 1 = nodule k."""

    points: np.ndarray
    tets: np.ndarray
    region: np.ndarray


def build_mesh(phantom: PhantomSpec, mesh: MeshSpec, use_cache: bool = True) -> TetMesh:
    """Mesh the phantom (cached on disk by the hash of phantom and mesh specs)."""
    import gmsh

    ver = MESH_VERSION if phantom.shape != "mesh" else f"{MESH_VERSION}s{SURFACE_MESH_VERSION}"
    key = f"mesh_v{ver}_{phantom.key()}_{mesh.key()}_gmsh{gmsh.__version__}"
    if use_cache and (hit := load_npz(key)) is not None:
        return TetMesh(hit["points"], hit["tets"], hit["region"])
    out = _mesh_with_gmsh(phantom, mesh)
    if use_cache:
        save_npz(key, points=out.points, tets=out.tets, region=out.region)
    return out


@contextmanager
def gmsh_model(name: str):
    """A quiet, single-threaded (deterministic) gmsh model ``name``; yields the gmsh module.
    Initialises gmsh if needed and finalises it again if it did; removes the model on exit."""
    import gmsh

    initialized_here = not gmsh.isInitialized()
    if initialized_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add(name)
        yield gmsh
    finally:
        gmsh.model.remove() if gmsh.isInitialized() else None
        if initialized_here:
            gmsh.finalize()


def _mesh_with_gmsh(ph: PhantomSpec, ms: MeshSpec) -> TetMesh:
    if ph.shape == "mesh":
        return _mesh_surfaces_with_gmsh(ph, ms)
    H = ph.thickness
    with gmsh_model("phantom") as gmsh:
        occ = gmsh.model.occ
        if ph.shape == "cylinder":
            block = occ.addCylinder(0, 0, -H, 0, 0, H, 0.5 * ph.diameter)
        else:
            block = occ.addBox(-0.5 * ph.size_x, -0.5 * ph.size_y, -H, ph.size_x, ph.size_y, H)
        spheres = [occ.addSphere(*n.centre, 0.5 * n.diameter) for n in ph.nodules]
        if spheres:
            occ.fragment([(3, block)], [(3, s) for s in spheres])
        occ.synchronize()
        # identify volumes: nodule k is the volume with the sphere's volume (within 2 %) whose
        # centre of mass lies within d/4 of its centre; everything else is matrix. (The centre
        # test alone took the matrix itself for a large nodule centred near the matrix's own
        # centre of mass: measured, an 11.9 mm nodule 9.45 mm deep in a 20 mm layer.)
        vols = [t for _, t in gmsh.model.getEntities(3)]
        region_of_vol = {}
        for v in vols:
            c = np.array(occ.getCenterOfMass(3, v))
            mass = occ.getMass(3, v)
            reg = 0
            for k, n in enumerate(ph.nodules):
                v_sphere = np.pi / 6.0 * n.diameter ** 3
                if np.linalg.norm(c - np.array(n.centre)) < 0.25 * n.diameter and abs(mass - v_sphere) < 0.02 * v_sphere:
                    reg = k + 1
            region_of_vol[v] = reg

        # size field: distance to the sites on the top surface
        pts = [occ.addPoint(x, y, 0.0) for (x, y) in ms.sites]
        occ.synchronize()
        fields = [_site_field(gmsh, pts, ms)]
        # nodules get at least a size resolving their curvature (10 elements per circumference)
        for n in ph.nodules:
            fields.append(_ball_field(gmsh, 0.5 * n.diameter * 1.05, 0.5 * n.diameter,
                                      min(ms.size_far, max(ms.size_local, np.pi * n.diameter / 10)), ms, n.centre))
        return _generate_tets(gmsh, fields, vols, region_of_vol, H)


def mesh_sites(phantom: PhantomSpec, mesh: MeshSpec) -> tuple[np.ndarray, np.ndarray]:
    """(points (k, 3), outward unit normals (k, 3)) of the sites of interest on the top
    surface [m]: (x, y, 0) and +z on the native shapes; the point of the surface above
    (x, y) and its normal on a mesh body."""
    from ..errors import ConfigError

    if phantom.shape != "mesh":
        pts = np.array([[x, y, 0.0] for x, y in mesh.sites])
        return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    g = phantom.geometry
    pts, nrm = [], []
    for k, (x, y) in enumerate(mesh.sites):
        hit = g.surface_point(x, y)
        if hit is None:
            raise ConfigError(f"mesh.sites[{k}]", (x, y), f"a point under the top surface of {g.body.path}")
        pts.append(hit[0])
        nrm.append(hit[1])
    return np.array(pts), np.array(nrm)


def _add_discrete_surface(gmsh, V: np.ndarray, F: np.ndarray, first_node: int, first_elem: int) -> int:
    tag = gmsh.model.addDiscreteEntity(2)
    gmsh.model.mesh.addNodes(2, tag, list(range(first_node, first_node + len(V))), V.ravel().tolist())
    gmsh.model.mesh.addElementsByType(tag, 2, list(range(first_elem, first_elem + len(F))),
                                      (F + first_node).ravel().tolist())
    return tag


def _mesh_surfaces_with_gmsh(ph: PhantomSpec, ms: MeshSpec) -> TetMesh:
    """Tet mesh of a mesh body: the body and nodule surfaces as discrete gmsh surfaces,
    split into patches at sharp edges (``CLASSIFY_ANGLE_DEG``) and reparametrised
    (``classifySurfaces`` + ``createGeometry``), so they are remeshed to the same size field
    as the native shapes (``size_local`` within ``local_radius`` of each site's surface
    point, graded to ``size_far``; nodules resolved to 10 elements per circumference)."""
    import math

    from scipy.spatial import cKDTree

    g = ph.geometry
    surfs = [(g.body.vertices, g.body.faces)] + [(s.vertices, s.faces) for s in g.nodule_surfaces]
    with gmsh_model("phantom_mesh") as gmsh:
        node0, elem0 = 1, 1
        owner_pts, owner_lab = [], []
        for k, (V, F) in enumerate(surfs):
            _add_discrete_surface(gmsh, V, F, node0, elem0)
            node0 += len(V)
            elem0 += len(F)
            owner_pts.append(V)
            owner_lab.append(np.full(len(V), k))
        gmsh.model.mesh.classifySurfaces(math.radians(CLASSIFY_ANGLE_DEG), True, True, math.pi)
        gmsh.model.mesh.createGeometry()
        tree = cKDTree(np.vstack(owner_pts))
        lab = np.concatenate(owner_lab)
        groups: dict[int, list[int]] = {k: [] for k in range(len(surfs))}
        for _, tag in gmsh.model.getEntities(2):
            _, coords, _ = gmsh.model.mesh.getNodes(2, tag, includeBoundary=True)
            _, i = tree.query(coords.reshape(-1, 3)[:1])
            groups[int(lab[i[0]])].append(tag)
        loops = [gmsh.model.geo.addSurfaceLoop(groups[k]) for k in range(len(surfs))]
        vols = [gmsh.model.geo.addVolume([loops[0]] + loops[1:])] + [gmsh.model.geo.addVolume([lp]) for lp in loops[1:]]
        region_of_vol = {v: k for k, v in enumerate(vols)}
        site_pts, _ = mesh_sites(ph, ms)
        pts = [gmsh.model.geo.addPoint(*p) for p in site_pts]
        gmsh.model.geo.synchronize()
        fields = [_site_field(gmsh, pts, ms)]
        for s, c in zip(g.nodule_surfaces, g.nodule_centres):
            r = float(np.linalg.norm(s.vertices - c, axis=1).max())
            fields.append(_ball_field(gmsh, r * 1.05, r, min(ms.size_far, max(ms.size_local, np.pi * 2 * r / 10)), ms, c))
        return _generate_tets(gmsh, fields, vols, region_of_vol, ph.thickness)


def _site_field(gmsh, pts: list, ms: MeshSpec) -> int:
    """gmsh size field: ``ms.size_local`` within ``ms.local_radius`` of the site points
    ``pts`` (gmsh point tags), graded to ``ms.size_far`` over ``ms.grade_distance`` [m]."""
    f_dist = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(f_dist, "PointsList", pts)
    f_thr = gmsh.model.mesh.field.add("Threshold")
    gmsh.model.mesh.field.setNumber(f_thr, "InField", f_dist)
    gmsh.model.mesh.field.setNumber(f_thr, "SizeMin", ms.size_local)
    gmsh.model.mesh.field.setNumber(f_thr, "SizeMax", ms.size_far)
    gmsh.model.mesh.field.setNumber(f_thr, "DistMin", ms.local_radius)
    gmsh.model.mesh.field.setNumber(f_thr, "DistMax", ms.local_radius + ms.grade_distance)
    return f_thr


def _ball_field(gmsh, radius: float, thickness: float, size_in: float, ms: MeshSpec, centre) -> int:
    """gmsh size field around a nodule: ``size_in`` [m] inside the ball (``radius``,
    ``thickness`` [m], ``centre`` (3,) [m]), ``ms.size_far`` outside."""
    fb = gmsh.model.mesh.field.add("Ball")
    gmsh.model.mesh.field.setNumber(fb, "Radius", radius)
    gmsh.model.mesh.field.setNumber(fb, "Thickness", thickness)
    gmsh.model.mesh.field.setNumber(fb, "VIn", size_in)
    gmsh.model.mesh.field.setNumber(fb, "VOut", ms.size_far)
    for ax, v in zip("XYZ", centre):
        gmsh.model.mesh.field.setNumber(fb, f"{ax}Center", float(v))
    return fb


def _generate_tets(gmsh, fields: list, vols: list, region_of_vol: dict, H: float) -> TetMesh:
    """Mesh the model with the minimum of the size ``fields`` (Delaunay, fixed seed, Netgen
    optimisation), then collect the 4-node tets of ``vols`` with their regions, drop unused
    nodes, snap the planes z = 0 and z = -H exactly (gmsh carries ~1e-17 noise) and orient
    every tet positively. One recipe for the native shapes and the mesh bodies."""
    f_min = gmsh.model.mesh.field.add("Min")
    gmsh.model.mesh.field.setNumbers(f_min, "FieldsList", fields)
    gmsh.model.mesh.field.setAsBackgroundMesh(f_min)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay: respects the size field, deterministic
    gmsh.option.setNumber("Mesh.RandomSeed", 1)
    gmsh.model.mesh.generate(3)
    gmsh.model.mesh.optimize("Netgen")
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    index = {int(t): i for i, t in enumerate(node_tags)}
    points = coords.reshape(-1, 3)
    tets, region = [], []
    for v in vols:
        types, _, enodes = gmsh.model.mesh.getElements(3, v)
        for ty, en in zip(types, enodes):
            if ty != 4:  # 4-node tetrahedron
                continue
            t = np.array([index[int(n)] for n in en], dtype=np.int64).reshape(-1, 4)
            tets.append(t)
            region.append(np.full(len(t), region_of_vol[v], dtype=np.int32))
    tets = np.concatenate(tets)
    region = np.concatenate(region)
    used = np.unique(tets)
    remap = -np.ones(len(points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    points = points[used].copy()
    tets = remap[tets]
    points[np.abs(points[:, 2]) < 1e-9, 2] = 0.0
    points[np.abs(points[:, 2] + H) < 1e-9, 2] = -H
    a, b, c, d = (points[tets[:, i]] for i in range(4))
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)
    flip = vol < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return TetMesh(points, tets, region)
