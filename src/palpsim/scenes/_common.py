"""Helpers shared by the scene builders: load parts, attach them, add world and phantom."""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from ..scene import SURFACE_MESH, FTMount
from ..tissue.spec import PhantomSpec
from ..assets import model_path

__all__ = ["load_part", "part_site_position", "part_geom_size", "attach_at_site", "add_world", "add_phantom", "add_ati", "set_gravcomp", "quat_from_matrix",
           "add_surface_mesh", "SURFACE_MESH", "top_surface_mesh", "phantom_footprint", "add_mesh_body_geoms"]


ALUMINIUM_DENSITY = 2700.0  # kg/m^3, handbook value for base plates and stands


def load_part(name: str) -> mujoco.MjSpec:
    """MjSpec of ``models/<name>/<name>.xml``."""
    return mujoco.MjSpec.from_file(str(model_path(name)))


@functools.lru_cache(maxsize=None)
def _compiled_part(name: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = load_part(name).compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    return m, d


def part_site_position(name: str, site: str) -> np.ndarray:
    """(3,) position [m] of ``site`` in the frame of part model ``name`` (its origin), from the
    compiled part: the one source of a part's dimensions (heights, sensing offsets, TCPs)."""
    m, d = _compiled_part(name)
    return d.site_xpos[m.site(site).id].copy()


def part_geom_size(name: str, geom: str) -> np.ndarray:
    """MuJoCo ``size`` of ``geom`` of part model ``name`` (compiled) [m]."""
    m, _ = _compiled_part(name)
    return m.geom(geom).size.copy()


def attach_at_site(parent: mujoco.MjSpec, site_name: str, child: mujoco.MjSpec, prefix: str) -> None:
    """Attach ``child``'s world contents at ``site_name`` of ``parent`` with ``prefix``."""
    parent.attach(child, site=parent.site(site_name), prefix=prefix)


def add_world(spec: mujoco.MjSpec, name: str) -> None:
    """Options (1 ms, implicitfast: the tissue coupling runs at 1 kHz), floor, lights."""
    spec.modelname = name
    spec.compiler.autolimits = True
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    w = spec.worldbody
    w.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.05],
               rgba=[0.82, 0.82, 0.8, 1], contype=0, conaffinity=1, group=0)
    w.add_light(name="key", pos=[0.5, -1.0, 2.0], dir=[-0.2, 0.4, -1.0], diffuse=[0.7, 0.7, 0.7])
    w.add_light(name="fill", pos=[-1.0, 1.0, 2.0], dir=[0.4, -0.4, -1.0], diffuse=[0.3, 0.3, 0.3])


def add_ati(spec: mujoco.MjSpec, site_name: str, model: str, prefix: str) -> FTMount:
    """Attach ``models/ati_<model>`` at ``site_name``; return its :class:`FTMount`."""
    attach_at_site(spec, site_name, load_part(f"ati_{model}"), prefix)
    return FTMount(model=model, force_sensor=f"{prefix}force", torque_sensor=f"{prefix}torque",
                   site=f"{prefix}sensing")


def add_phantom(spec: mujoco.MjSpec, mount_site: str, phantom: PhantomSpec,
                plate_thickness: float, plate_margin: float) -> mujoco.MjsBody:
    """Base plate on ``mount_site`` and the rigid ``phantom`` body on the plate.

    The plate (aluminium, ``plate_thickness`` [m], ``plate_margin`` [m] wider than the
    phantom on each side: assumed) is body ``phantom_plate``; body ``phantom`` has its
    frame at the centre of the undeformed top surface (z up) and a visual-only geom of
    the undeformed phantom (group 1, no contacts) whose mass is the tissue's
    (density x volume), so the ATI sensor below reads its weight.
    """
    site = spec.site(mount_site)
    parent = site.parent
    plate = parent.add_body(name="phantom_plate", pos=list(site.pos), quat=list(site.quat))
    h = phantom.thickness
    rho = phantom.matrix_material.density
    if phantom.shape == "mesh":
        lo, hi = phantom_footprint(phantom)
        sx, sy = 0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1])
        plate.add_geom(name="phantom_plate", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[sx + plate_margin, sy + plate_margin, 0.5 * plate_thickness],
                       pos=[0, 0, 0.5 * plate_thickness], density=ALUMINIUM_DENSITY,
                       rgba=[0.6, 0.6, 0.62, 1], contype=0, conaffinity=1, group=3)
        body = plate.add_body(name="phantom", pos=[0, 0, plate_thickness + h])
        add_mesh_body_geoms(spec, body, phantom)
    elif phantom.shape == "cylinder":
        r = 0.5 * phantom.diameter
        plate.add_geom(name="phantom_plate", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       size=[r + plate_margin, 0.5 * plate_thickness, 0], pos=[0, 0, 0.5 * plate_thickness],
                       density=ALUMINIUM_DENSITY, rgba=[0.6, 0.6, 0.62, 1], contype=0, conaffinity=1, group=3)
        body = plate.add_body(name="phantom", pos=[0, 0, plate_thickness + h])
        body.add_geom(name="phantom_undeformed", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[r, 0.5 * h, 0], pos=[0, 0, -0.5 * h], mass=rho * math.pi * r * r * h,
                      rgba=[0.95, 0.85, 0.7, 0.6], contype=0, conaffinity=0, group=1)
    else:
        sx, sy = 0.5 * phantom.size_x, 0.5 * phantom.size_y
        plate.add_geom(name="phantom_plate", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[sx + plate_margin, sy + plate_margin, 0.5 * plate_thickness],
                       pos=[0, 0, 0.5 * plate_thickness], density=ALUMINIUM_DENSITY,
                       rgba=[0.6, 0.6, 0.62, 1], contype=0, conaffinity=1, group=3)
        body = plate.add_body(name="phantom", pos=[0, 0, plate_thickness + h])
        body.add_geom(name="phantom_undeformed", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[sx, sy, 0.5 * h], pos=[0, 0, -0.5 * h], mass=rho * 4 * sx * sy * h,
                      rgba=[0.95, 0.8, 0.75, 0.6], contype=0, conaffinity=0, group=1)
        for k, n in enumerate(phantom.nodules):
            body.add_geom(name=f"nodule{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[0.5 * n.diameter, 0, 0], pos=list(n.centre), mass=0.0,
                          rgba=[0.8, 0.2, 0.2, 0.8], contype=0, conaffinity=0, group=1)
    body.add_site(name="phantom_frame", size=[0.002, 0, 0])
    add_surface_mesh(spec, body, phantom)
    return body


def surface_grid(phantom: PhantomSpec, max_vertices: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) [m] (z = 0: the undeformed top surface, phantom frame) and
    triangles (m, 3) of a display grid over the phantom's top face: polar rings on a
    cylinder, a square grid on a box, spacing >= 1 mm chosen so n <= ``max_vertices``."""
    from scipy.spatial import Delaunay

    if phantom.shape == "cylinder":
        r = 0.5 * phantom.diameter
        h = max(1e-3, math.sqrt(math.pi * r * r / max_vertices))
        pts = [(0.0, 0.0)]
        for k in range(1, int(math.ceil(r / h)) + 1):
            rk = min(k * h, r)
            nk = max(6, int(round(2 * math.pi * rk / h)))
            a = 2 * math.pi * (np.arange(nk) + 0.5 * (k % 2)) / nk
            pts += list(zip(rk * np.cos(a), rk * np.sin(a)))
        xy = np.array(pts)
    else:
        sx, sy = phantom.size_x, phantom.size_y
        h = max(1e-3, math.sqrt(sx * sy / max_vertices))
        gx = np.linspace(-0.5 * sx, 0.5 * sx, int(math.ceil(sx / h)) + 1)
        gy = np.linspace(-0.5 * sy, 0.5 * sy, int(math.ceil(sy / h)) + 1)
        xy = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    tri = Delaunay(xy).simplices
    # counter-clockwise seen from +z: normals point up, out of the tissue
    a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    return np.column_stack([xy, np.zeros(len(xy))]), tri.astype(np.int32)


def phantom_footprint(phantom: PhantomSpec) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners (3,) of the phantom's bounding box, phantom frame [m]."""
    if phantom.shape == "mesh":
        V = phantom.geometry.body.vertices
        return V.min(axis=0), V.max(axis=0)
    if phantom.shape == "cylinder":
        r = 0.5 * phantom.diameter
        return np.array([-r, -r, -phantom.thickness]), np.array([r, r, 0.0])
    sx, sy = 0.5 * phantom.size_x, 0.5 * phantom.size_y
    return np.array([-sx, -sy, -phantom.thickness]), np.array([sx, sy, 0.0])


def top_surface_mesh(phantom: PhantomSpec) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) [m] and outward triangles (m, 3) of the undeformed top surface for
    display: a mesh body's own faces minus its bonded base (the real top surface), else
    :func:`surface_grid`."""
    if phantom.shape != "mesh":
        return surface_grid(phantom)
    g = phantom.geometry
    F = g.top_faces
    used, inv = np.unique(F, return_inverse=True)
    return g.body.vertices[used], inv.reshape(F.shape).astype(np.int32)


def add_mesh_body_geoms(spec: mujoco.MjSpec, body: mujoco.MjsBody, phantom: PhantomSpec) -> None:
    """Visual-only geoms of a mesh body (group 1, no contacts): the closed body (its mass
    is the tissue's, density x the mesh's volume, so the sensor below reads its weight)
    and each nodule's surface (massless)."""
    g = phantom.geometry
    m = spec.add_mesh(name="phantom_body", uservert=g.body.vertices.ravel().tolist(),
                      userface=g.body.faces.ravel().tolist())
    m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT
    body.add_geom(name="phantom_undeformed", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="phantom_body",
                  density=phantom.matrix_material.density, rgba=[0.95, 0.8, 0.75, 0.6], contype=0, conaffinity=0,
                  group=1)
    for k, s in enumerate(g.nodule_surfaces):
        spec.add_mesh(name=f"nodule{k}", uservert=s.vertices.ravel().tolist(), userface=s.faces.ravel().tolist())
        body.add_geom(name=f"nodule{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"nodule{k}", mass=0.0,
                      rgba=[0.8, 0.2, 0.2, 0.8], contype=0, conaffinity=0, group=1)


def add_surface_mesh(spec: mujoco.MjSpec, body: mujoco.MjsBody, phantom: PhantomSpec) -> None:
    """A visual-only mesh of the phantom's top surface on ``body`` (its frame at the top
    centre), group 1, no contacts, no mass; :meth:`palpsim.sim.Simulation.sync_surface_mesh`
    moves its vertices to the deformed surface for display. A mesh body shows its real top
    surface (:func:`top_surface_mesh`)."""
    verts, tris = top_surface_mesh(phantom)
    mesh = spec.add_mesh(name=SURFACE_MESH, uservert=verts.ravel().tolist(), userface=tris.ravel().tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # a flat sheet has no volume
    body.add_geom(name=SURFACE_MESH, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=SURFACE_MESH, mass=0.0,
                  rgba=[0.98, 0.78, 0.62, 1.0], contype=0, conaffinity=0, group=1)


def set_gravcomp(spec: mujoco.MjSpec, body_names: list[str]) -> None:
    """Gravity compensation on the named bodies (servo-held payloads)."""
    for n in body_names:
        spec.body(n).gravcomp = 1.0


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(r, float).reshape(9))
    return q
