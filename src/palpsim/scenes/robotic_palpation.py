"""Seed 001 rig (Konstantinova et al. 2017): Fanuc M-6iB with an ATI Nano17 and an 8 mm
spherical indenter over a silicone phantom with two nodules, on a table.

World frame: z up, origin at the arm's base (floor level); the arm base frame is the world
frame, so :class:`palpsim.robots.arm.ArmKinematics` poses are world poses here. Layout
constants are assumed (the paper gives none); see docs/rigs.md.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..robots.arm import ArmKinematics
from ..scene import ArmRigSpec, Scene, register_scene
from ..tissue.spec import PhantomSpec, konstantinova2017_phantom
from ..tissue.types import SphereProbe
from ._common import add_ati, add_phantom, add_world, attach_at_site, load_part, part_geom_size, part_site_position

__all__ = ["build_robotic_palpation", "TABLE_HEIGHT", "PHANTOM_XY", "TCP_IN_TOOL0", "PROBE_DOWN", "PROBE_RADIUS",
           "arm_kinematics",
           "LOCATIONS", "location_simulation"]

# Seed 001 palpation sites (Konstantinova 2017, human study layout; the layer below the trial
# kinds, the environments and the benches, so all of them take the sites from here):
# location -> (nodule diameters of its phantom [mm] at x = -25, +25 mm; site (x, y) [mm]; nodule under the site [mm] or 0)
LOCATIONS: dict[str, tuple[tuple[float, float], tuple[float, float], float]] = {
    "none": ((3.0, 6.0), (0.0, 0.0), 0.0),
    "d3": ((3.0, 6.0), (-25.0, 0.0), 3.0),
    "d6": ((3.0, 6.0), (25.0, 0.0), 6.0),
    "d9": ((9.0, 12.0), (-25.0, 0.0), 9.0),
    "d12": ((9.0, 12.0), (25.0, 0.0), 12.0),
    "d15": ((15.0, 18.0), (-25.0, 0.0), 15.0),
}

TABLE_HEIGHT = 0.300  # m, table top above the floor (assumed)
PHANTOM_XY = (0.700, 0.0)  # m, phantom centre in the arm base frame (assumed)
PLATE_THICKNESS = 0.005  # m, aluminium base plate (assumed)
# part dimensions from the compiled part models (one source: models/*/README.md)
MINI40_HEIGHT = float(part_site_position("ati_mini40", "tool_mount")[2])  # m, mounting face to tool face
NANO17_HEIGHT = float(part_site_position("ati_nano17", "tool_mount")[2])  # m, idem
PROBE_CENTRE = float(part_site_position("probe_sphere8mm", "tip_centre")[2])  # m, sphere centre from the probe mounting face
PROBE_RADIUS = float(part_geom_size("probe_sphere8mm", "sphere")[0])  # m, the 8 mm indenter's radius
TCP_IN_TOOL0 = np.array([0.0, 0.0, NANO17_HEIGHT + PROBE_CENTRE])  # m, sphere centre in tool0
PROBE_DOWN = np.diag([1.0, -1.0, -1.0])  # tool0 orientation with the probe pointing down (-z)
HOVER = 0.010  # m, sphere bottom above the surface at the home configuration
ARM_JOINTS = [f"joint_{i}" for i in range(1, 7)]


def arm_kinematics() -> ArmKinematics:
    """Kinematics of the scene's arm with the TCP at the indenter centre."""
    return ArmKinematics(tcp_position=TCP_IN_TOOL0)


def sphere_probe_from_model(model: mujoco.MjModel, sphere: str, stem: str, site: str) -> SphereProbe:
    """The contact shape of a spherical indenter from the compiled model: the sphere geom's
    radius and the stem (a cylinder geom in the same body) as a capsule segment in the
    site's frame (the sphere centre), so the tissue contact sees the stem the model has."""
    g, s_ = model.geom(sphere), model.site(site)
    if model.geom(stem).bodyid[0] != g.bodyid[0] or s_.bodyid[0] != g.bodyid[0]:
        raise ValueError(f"{sphere}, {stem} and {site} must share one body")
    st = model.geom(stem)
    Rg, Rs = np.zeros(9), np.zeros(9)
    mujoco.mju_quat2Mat(Rg, st.quat)
    mujoco.mju_quat2Mat(Rs, s_.quat)
    Rg, Rs = Rg.reshape(3, 3), Rs.reshape(3, 3)
    half = float(st.size[1])
    ends = [st.pos + Rg[:, 2] * sgn * half for sgn in (-1.0, 1.0)]  # body frame
    a, b = ((e - s_.pos) @ Rs for e in ends)  # site frame
    return SphereProbe(float(g.size[0]), shaft=(tuple(a), tuple(b), float(st.size[0])))


@register_scene("robotic_palpation")
def build_robotic_palpation(phantom: PhantomSpec | None = None, mini40: bool = True,
                            sites: list[tuple[float, float]] | None = None) -> Scene:
    """Build the seed 001 scene.

    Args:
        phantom: silicone phantom (default :func:`konstantinova2017_phantom`); a mesh body
            (``shape="mesh"``) shows its own surface.
        mini40: put an ATI Mini40 under the phantom's base plate (as in the human study).
        sites: sites of interest (x, y) [m] (default: above each nodule, else the centre).
    """
    phantom = phantom or konstantinova2017_phantom()
    spec = mujoco.MjSpec()
    add_world(spec, "robotic_palpation")
    w = spec.worldbody

    table = w.add_body(name="table", pos=[PHANTOM_XY[0], PHANTOM_XY[1], 0])
    table.add_geom(name="table_top", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.25, 0.35, 0.015],
                   pos=[0, 0, TABLE_HEIGHT - 0.015], rgba=[0.45, 0.4, 0.35, 1], contype=0, conaffinity=1)
    for k, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
        table.add_geom(name=f"table_leg{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.5 * (TABLE_HEIGHT - 0.03)],
                       pos=[0.22 * sx, 0.32 * sy, 0.5 * (TABLE_HEIGHT - 0.03)], rgba=[0.3, 0.3, 0.3, 1],
                       contype=0, conaffinity=1)
    table.add_site(name="phantom_mount", pos=[0, 0, TABLE_HEIGHT], size=[0.002, 0, 0])
    ft = {}
    if mini40:
        ft["mini40"] = add_ati(spec, "phantom_mount", "mini40", "mini40/")
        add_phantom(spec, "mini40/tool_mount", phantom, PLATE_THICKNESS, plate_margin=0.005)
    else:
        add_phantom(spec, "phantom_mount", phantom, PLATE_THICKNESS, plate_margin=0.005)

    arm_frame = w.add_frame(name="arm_base", pos=[0, 0, 0])
    spec.attach(load_part("arm_m6ib"), frame=arm_frame, prefix="arm/")
    ft["nano17"] = add_ati(spec, "arm/tool0", "nano17", "nano17/")
    attach_at_site(spec, "nano17/tool_mount", load_part("probe_sphere8mm"), "probe/")
    for n in ("nano17/sensor", "probe/probe"):
        spec.body(n).gravcomp = 1.0  # the arm's servo holds its payload

    # home: indenter 10 mm above the phantom centre, pointing down
    kin = arm_kinematics()
    top = TABLE_HEIGHT + (MINI40_HEIGHT if mini40 else 0.0) + PLATE_THICKNESS + phantom.thickness
    target = np.array([PHANTOM_XY[0], PHANTOM_XY[1], top + PROBE_RADIUS + HOVER])
    q_home = kin.ik(target, PROBE_DOWN, np.array([0.0, 0.3, -0.5, 0.0, -1.3, 0.0])).q
    spec.add_key(name="home", qpos=list(q_home), ctrl=list(q_home))

    model = spec.compile()
    return Scene(
        name="robotic_palpation", spec=spec, model=model, phantom=phantom,
        phantom_body="phantom", probe_body="probe/probe", probe_site="probe/tip_centre",
        probe=sphere_probe_from_model(model, "probe/sphere", "probe/stem", "probe/tip_centre"), ft_sensors=ft,
        sites_of_interest=list(sites) if sites else ([(n.x, n.y) for n in phantom.nodules] or [(0.0, 0.0)]),
        rig=ArmRigSpec(
            joints=tuple(f"arm/{j}" for j in ARM_JOINTS),
            actuators=tuple(f"arm/{j}" for j in ARM_JOINTS),
            home_key="home",
            home_q=tuple(float(q) for q in q_home),
            tool0_site="arm/tool0",
            tcp_in_tool0=tuple(float(v) for v in TCP_IN_TOOL0),
            base_position=(0.0, 0.0, 0.0),
            phantom_top=(PHANTOM_XY[0], PHANTOM_XY[1], top),
        ),
    )


def location_simulation(location: str, mesh_size_mm: float = 1.5, contact_radius_mm: float = 6.0,
                        friction: float = 0.5, viscoelastic: bool = True):
    """(Simulation, site (x, y) [m]) of the seed 001 rig at ``location`` (a :data:`LOCATIONS`
    key): the phantom with that location's nodule pair, no Mini40, the FE mesh refined to
    ``mesh_size_mm`` [mm] within ``contact_radius_mm`` [mm] of the site."""
    from ..errors import ConfigError
    from ..sim import Simulation
    from ..tissue import MeshSpec
    from ..tissue.phantom import ContactOptions

    if location not in LOCATIONS:
        raise ConfigError("location", location, f"one of {sorted(LOCATIONS)}")
    (d1, d2), (sx, sy), _ = LOCATIONS[location]
    phantom = konstantinova2017_phantom(d1 * 1e-3, d2 * 1e-3)
    scene = build_robotic_palpation(phantom, mini40=False)
    site = (sx * 1e-3, sy * 1e-3)
    rc = contact_radius_mm * 1e-3
    mesh = MeshSpec(size_local=mesh_size_mm * 1e-3, size_far=6e-3, local_radius=rc, grade_distance=12e-3,
                    contact_radius=rc, sites=(site,))
    sim = Simulation(scene, mesh=mesh, contact=ContactOptions(friction=friction, viscoelastic=viscoelastic))
    return sim, site

KIDNEY_SITES = ((-0.015, 0.0), (0.0, 0.0), (0.015, 0.0))
"""Sites (x, y) [m] of the kidney scene: away from the nodule, the middle, over it."""


@register_scene("kidney_palpation")
def build_kidney_palpation(nodule: str = "lobulated") -> Scene:
    """The seed 001 rig over the shipped kidney-like mesh phantom (models/phantom_kidney)."""
    from ..tissue.spec import kidney_phantom

    return build_robotic_palpation(kidney_phantom(nodule), mini40=False, sites=list(KIDNEY_SITES))
