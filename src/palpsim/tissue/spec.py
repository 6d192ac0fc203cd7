"""Typed, validated phantom specification (validated before any meshing)."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Literal

from ..errors import ConfigError, check_positive, check_range
from ..materials import Material, get_material

__all__ = ["Nodule", "MeshNodule", "BodyMesh", "PhantomSpec", "MeshSpec", "otte2016_phantom",
           "konstantinova2017_phantom", "kidney_phantom", "KIDNEY_NODULES"]

SHAPES = ("cylinder", "box", "mesh")


@dataclass(frozen=True)
class Nodule:
    """A spherical inclusion (tumour model).

    Attributes:
        diameter: [m].
        depth: depth of the nodule's top below the undeformed surface [m] (> 0).
        x, y: lateral centre in the phantom frame [m].
        material: material name or :class:`Material`.
    """

    diameter: float
    depth: float
    x: float = 0.0
    y: float = 0.0
    material: str | Material = "rtv615"

    @property
    def centre(self) -> tuple[float, float, float]:
        return (self.x, self.y, -(self.depth + 0.5 * self.diameter))


@dataclass(frozen=True)
class MeshNodule:
    """An inclusion given as a closed surface mesh (ellipsoid, lobulated, any shape).

    The file's own origin is placed at (x, y) of the phantom frame, at the height that puts
    the nodule's highest point ``depth`` below the body surface above (x, y).

    Attributes:
        file: STL, OBJ or PLY path (absolute, relative to the working directory, or
            relative to the part models folder, e.g. ``"phantom_kidney/lobulated_nodule.stl"``).
        units: the file's length unit, ``"mm"`` or ``"m"``.
        depth: depth of the nodule's top below the surface above (x, y) [m] (> 0).
        x, y: placement in the phantom frame [m].
        material: material name or :class:`Material`.
        repair: let :func:`palpsim.tissue.surface.repair_mesh` fix the file (reported).
    """

    file: str
    units: str = "mm"
    depth: float = 0.005
    x: float = 0.0
    y: float = 0.0
    material: str | Material = "rtv615"
    repair: bool = False


@dataclass(frozen=True)
class BodyMesh:
    """The tissue body as a closed surface mesh (``PhantomSpec(shape="mesh", body=...)``).

    Phantom frame: the file is scaled to metres and shifted so that its highest point is at
    z = 0 and its footprint's bounding box is centred on x = y = 0.

    Attributes:
        file: STL, OBJ or PLY path (see :class:`MeshNodule`).
        units: the file's length unit, ``"mm"`` or ``"m"``.
        base_height: the bonded base is the set of faces lying entirely within this height
            above the body's lowest point [m] (0: the flat bottom).
        base_group: instead, the faces of this OBJ group (``g``/``o`` name) are the base.
        repair: let :func:`palpsim.tissue.surface.repair_mesh` fix the file (reported).
    """

    file: str
    units: str = "mm"
    base_height: float = 0.0
    base_group: str | None = None
    repair: bool = False


@dataclass(frozen=True)
class PhantomSpec:
    """A soft phantom with its base bonded to a rigid plate.

    Phantom frame: origin at the centre of the top surface, z up, tissue in z in [-H, 0].

    Attributes:
        shape: "cylinder" (``diameter``), "box" (``size_x`` x ``size_y``) or "mesh"
            (``body``: a closed surface mesh, see :class:`BodyMesh`; docs/mesh_phantoms.md).
        thickness: H [m] (a mesh body's own height, set from the file).
        material: matrix material.
        diameter: cylinder diameter [m].
        size_x, size_y: box footprint [m].
        nodules: spherical inclusions (and, in a mesh body, :class:`MeshNodule`).
        body: the surface mesh of a ``shape="mesh"`` phantom.
    """

    shape: Literal["cylinder", "box", "mesh"] = "cylinder"
    thickness: float = 0.020
    material: str | Material = "gelatin_38kPa"
    diameter: float = 0.050
    size_x: float = 0.100
    size_y: float = 0.060
    nodules: tuple[Nodule | MeshNodule, ...] = field(default=())
    body: BodyMesh | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "nodules", tuple(self.nodules))
        validate_phantom(self)

    @property
    def geometry(self):
        """The checked surfaces of a mesh phantom (:class:`palpsim.tissue.meshbody.MeshGeometry`)."""
        from .meshbody import mesh_geometry

        return mesh_geometry(self)

    @property
    def matrix_material(self) -> Material:
        return get_material(self.material)

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True if (x, y) lies inside the footprint shrunk by ``margin`` [m] (a mesh body: the
        vertical line through (x, y) meets its top surface ``margin`` or more from the base
        outline)."""
        if self.shape == "mesh":
            return self.geometry.contains_xy(x, y, margin)
        if self.shape == "cylinder":
            return math.hypot(x, y) <= 0.5 * self.diameter - margin
        return abs(x) <= 0.5 * self.size_x - margin and abs(y) <= 0.5 * self.size_y - margin

    def to_dict(self) -> dict:
        d = asdict(self)
        d["material"] = _mat_dict(self.material)
        d["nodules"] = [dict(asdict(n), material=_mat_dict(n.material)) for n in self.nodules]
        if self.body is None:
            d.pop("body")  # the keys of the native shapes stay what they were
        return d

    def key(self) -> str:
        """Stable hash of everything the mesh and FE operators depend on (a mesh file by its
        content hash, not its path)."""
        d = self.to_dict()
        if self.shape == "mesh":
            g = self.geometry
            d["body"] = dict(d["body"], file=g.body.sha256, repairs=g.body.repairs)
            for k, n in enumerate(self.nodules):
                if isinstance(n, MeshNodule):
                    d["nodules"][k]["file"] = g.nodule_surfaces[k].sha256
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _mat_dict(m: str | Material):
    mat = get_material(m)
    return {"name": mat.name, "E": mat.E, "nu": mat.nu, "density": mat.density, "prony": mat.prony}


def validate_phantom(s: PhantomSpec) -> None:
    if s.shape not in SHAPES:
        raise ConfigError("phantom.shape", s.shape, f"one of {SHAPES}")
    get_material(s.material)
    if s.shape == "mesh":
        if not isinstance(s.body, BodyMesh):
            raise ConfigError("phantom.body", s.body, "a BodyMesh (file, units, ...) for shape = 'mesh'")
        for k, n in enumerate(s.nodules):
            get_material(n.material)
            if isinstance(n, Nodule):
                check_positive(f"phantom.nodules[{k}].diameter", n.diameter, "m")
            check_positive(f"phantom.nodules[{k}].depth", n.depth, "m")
        from .meshbody import mesh_geometry

        g = mesh_geometry(s)  # loads and checks every file: errors before any meshing
        object.__setattr__(s, "thickness", g.thickness)
        return
    if s.body is not None:
        raise ConfigError("phantom.body", s.body, f"None for shape = {s.shape!r} (a body mesh needs shape = 'mesh')")
    check_positive("phantom.thickness", s.thickness, "m")
    if s.shape == "cylinder":
        check_positive("phantom.diameter", s.diameter, "m")
    else:
        check_positive("phantom.size_x", s.size_x, "m")
        check_positive("phantom.size_y", s.size_y, "m")
    for k, n in enumerate(s.nodules):
        p = f"phantom.nodules[{k}]"
        if not isinstance(n, Nodule):
            raise ConfigError(p, n, f"a spherical Nodule (mesh nodules need shape = 'mesh'; shape is {s.shape!r})")
        check_positive(f"{p}.diameter", n.diameter, "m")
        get_material(n.material)
        # the top must be strictly below the surface (a nodule touching the surface
        # would make the contact operator singular) and the bottom above the base.
        max_depth = s.thickness - n.diameter
        if max_depth <= 0:
            raise ConfigError(f"{p}.diameter", n.diameter, f"< phantom.thickness = {s.thickness:g} m")
        check_range(f"{p}.depth", n.depth, 0.0, max_depth, lo_inclusive=False, hi_inclusive=False, unit="m")
        if not s.contains_xy(n.x, n.y, margin=0.5 * n.diameter):
            raise ConfigError(
                f"{p}.(x, y)", (n.x, n.y),
                f"a centre at least diameter/2 = {0.5 * n.diameter:g} m inside the {s.shape} footprint",
            )
        for j in range(k):
            m = s.nodules[j]
            dist = math.dist(n.centre, m.centre)
            if dist <= 0.5 * (n.diameter + m.diameter):
                raise ConfigError(f"{p}", (n.x, n.y, n.depth), f"no overlap with phantom.nodules[{j}]")


@dataclass(frozen=True)
class MeshSpec:
    """Mesh resolution.

    Attributes:
        size_local: element size at the sites of interest [m].
        size_far: element size far from them [m].
        local_radius: radius around each site (x, y) kept at ``size_local`` [m].
        grade_distance: distance over which the size grows to ``size_far`` [m].
        contact_radius: radius around each site whose top-surface nodes enter the
            condensed contact operator [m].
        sites: (x, y) sites of interest in the phantom frame [m].
    """

    size_local: float = 0.6e-3
    size_far: float = 5e-3
    local_radius: float = 4e-3
    grade_distance: float = 12e-3
    contact_radius: float = 5e-3
    sites: tuple[tuple[float, float], ...] = ((0.0, 0.0),)

    def __post_init__(self) -> None:
        check_range("mesh.size_local", self.size_local, 0.1e-3, 10e-3, unit="m")
        check_range("mesh.size_far", self.size_far, self.size_local, 50e-3, unit="m")
        check_positive("mesh.local_radius", self.local_radius, "m")
        check_positive("mesh.grade_distance", self.grade_distance, "m")
        check_positive("mesh.contact_radius", self.contact_radius, "m")
        if not self.sites:
            raise ConfigError("mesh.sites", self.sites, "at least one (x, y) site")

    def key(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


def otte2016_phantom(E_kpa: float = 38.0) -> PhantomSpec:
    """Seed 000 gelatin cylinder, 50 mm diameter x 20 mm (Otte et al. 2016)."""
    names = {18.1: "gelatin_18kPa", 38.0: "gelatin_38kPa", 82.7: "gelatin_83kPa"}
    if E_kpa not in names:
        raise ConfigError("E_kpa", E_kpa, f"one of {sorted(names)}")
    return PhantomSpec(shape="cylinder", diameter=0.050, thickness=0.020, material=names[E_kpa])


def konstantinova2017_phantom(d1: float = 0.009, d2: float = 0.003) -> PhantomSpec:
    """Seed 001 silicone block holding two RTV615 nodules 50 mm apart, tops at 5 mm depth.

    Block 100 x 60 x 30 mm (assumed: the paper gives no block size; 30 mm leaves 7 mm of
    matrix below an 18 mm nodule at 5 mm depth).
    """
    return PhantomSpec(
        shape="box", size_x=0.100, size_y=0.060, thickness=0.030, material="rtv6166",
        nodules=(Nodule(d1, 0.005, -0.025, 0.0), Nodule(d2, 0.005, 0.025, 0.0)),
    )


KIDNEY_NODULES = ("lobulated", "sphere", "none")


def kidney_phantom(nodule: str = "lobulated", material: str | Material = "rtv6166") -> PhantomSpec:
    """The shipped mesh phantom (models/phantom_kidney): a kidney-like silicone body,
    72 x 42 x 20 mm on a flat bonded base, with an RTV615 nodule whose top lies 4 mm below
    the surface above x = +15 mm, y = 0: the lobulated mesh (~ 8 mm across), an 8 mm sphere
    or none. Matrix RTV6166 and nodule RTV615 as the seed 001 phantoms (assumed)."""
    if nodule not in KIDNEY_NODULES:
        raise ConfigError("nodule", nodule, f"one of {KIDNEY_NODULES}")
    nods: tuple = ()
    if nodule == "lobulated":
        nods = (MeshNodule("phantom_kidney/lobulated_nodule.stl", "mm", depth=0.004, x=0.015, y=0.0),)
    elif nodule == "sphere":
        nods = (Nodule(0.008, 0.004, 0.015, 0.0),)
    return PhantomSpec(shape="mesh", body=BodyMesh("phantom_kidney/kidney_body.stl", "mm"), material=material,
                       nodules=nods)
