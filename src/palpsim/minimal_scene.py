"""Minimal indentation scene: phantom on a base plate on an ATI Nano43 body, and a
rigid sphere probe on a three-axis driven carriage above it.

Used by ``palpsim bench hertz`` / ``bench contact`` and the coupling tests. Built with
``mujoco.MjSpec`` (no XML). Dimensions of the sensor body: ATI Nano43 Ø 43 x 11.5 mm
(ATI catalogue, 2H) and the sensing-frame offset Dz above the mounting face (.cal
BasicTransform, C, docs/hardware.md) are read from the compiled part model models/ati_nano43
(the body here is built in code, its dimensions are not copied).
"""

from __future__ import annotations

import mujoco
import numpy as np

from .errors import ConfigError
from .scene import FTMount, ProbeRigSpec, Scene, register_scene
from .scenes._common import add_mesh_body_geoms, add_surface_mesh, part_geom_size, part_site_position, phantom_footprint
from .tissue.spec import PhantomSpec, otte2016_phantom
from .tissue.types import ParaboloidProbe, SphereProbe

__all__ = ["build_minimal_indentation"]

NANO43_DIAMETER = 2 * float(part_geom_size("ati_nano43", "housing")[0])  # [m] outer diameter (models/ati_nano43)
NANO43_HEIGHT = float(part_site_position("ati_nano43", "tool_mount")[2])  # [m] height (models/ati_nano43)
NANO43_DZ = float(part_site_position("ati_nano43", "sensing")[2])  # [m] sensing origin above the mounting face
PLATE_THICKNESS = 0.005  # [m] aluminium base plate (assumed)
PLATE_DENSITY = 2700.0  # [kg/m^3] aluminium
PROBE_MASS = 0.5  # [kg] carriage + probe (assumed: keeps the 1 ms servo loop well damped)
SERVO_KP = 2.0e4  # [N/m] carriage position servo (assumed, stiff vs tissue ~1e2 N/m)
SERVO_KV = 400.0  # [N s/m] carriage damping (assumed, ~critical for PROBE_MASS)


@register_scene("minimal_indentation")
def build_minimal_indentation(phantom: PhantomSpec | None = None, probe_radius: float = 0.004,
                              indenter: str = "sphere") -> Scene:
    """Compose the scene. ``ctrl`` = carriage x, y, z targets [m] of the sphere centre
    relative to the sphere resting on the surface (z = -d indents by d).

    ``indenter``: "sphere" (the rigid sphere, default) or "paraboloid" (its second-order
    profile, Hertz's geometry: a verification shape; the MuJoCo visual stays a sphere)."""
    if indenter not in ("sphere", "paraboloid"):
        raise ConfigError("indenter", indenter, "'sphere' or 'paraboloid'")
    ph = phantom or otte2016_phantom(38.0)
    H = ph.thickness
    spec = mujoco.MjSpec()
    spec.modelname = "minimal_indentation"
    spec.option.timestep = 1e-3
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    world = spec.worldbody
    world.add_light(pos=[0, 0, 1.0], dir=[0, 0, -1])
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.2, 0.2, 0.01], rgba=[0.8, 0.8, 0.8, 1])
    # ATI Nano43 fixed to the table; its tool side carries plate + phantom.
    sensor = world.add_body(name="nano43", pos=[0, 0, 0])
    sensor.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[NANO43_DIAMETER / 2, NANO43_HEIGHT / 2, 0],
        pos=[0, 0, NANO43_HEIGHT / 2], rgba=[0.6, 0.6, 0.65, 1], contype=0, conaffinity=0,
    )
    if ph.shape == "mesh":
        lo, hi = phantom_footprint(ph)
        plate_r = float(np.hypot(*np.maximum(np.abs(lo[:2]), np.abs(hi[:2])))) + 0.005
    else:
        plate_r = 0.5 * (ph.diameter if ph.shape == "cylinder" else max(ph.size_x, ph.size_y)) + 0.005
    plate = sensor.add_body(name="plate", pos=[0, 0, NANO43_HEIGHT])
    plate.add_site(name="nano43_sensing", pos=[0, 0, NANO43_DZ - NANO43_HEIGHT])
    plate.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[plate_r, PLATE_THICKNESS / 2, 0],
        pos=[0, 0, PLATE_THICKNESS / 2], density=PLATE_DENSITY, rgba=[0.7, 0.7, 0.7, 1],
        contype=0, conaffinity=0,
    )
    phantom_body = plate.add_body(name="phantom", pos=[0, 0, PLATE_THICKNESS + H])
    rho = ph.matrix_material.density
    if ph.shape == "mesh":
        add_mesh_body_geoms(spec, phantom_body, ph)
    elif ph.shape == "cylinder":
        phantom_body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[ph.diameter / 2, H / 2, 0], pos=[0, 0, -H / 2],
            density=rho, rgba=[0.95, 0.85, 0.6, 0.5], contype=0, conaffinity=0, group=1,
        )
    else:
        phantom_body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX, size=[ph.size_x / 2, ph.size_y / 2, H / 2], pos=[0, 0, -H / 2],
            density=rho, rgba=[0.95, 0.85, 0.6, 0.5], contype=0, conaffinity=0, group=1,
        )
    add_surface_mesh(spec, phantom_body, ph)
    top_z = NANO43_HEIGHT + PLATE_THICKNESS + H
    carriage = world.add_body(name="probe", pos=[0, 0, top_z + probe_radius], gravcomp=1.0)
    for axis, name in ((0, "x"), (1, "y"), (2, "z")):
        ax = [0, 0, 0]
        ax[axis] = 1
        carriage.add_joint(name=f"probe_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax, range=[-0.05, 0.05], damping=0.0)
        spec.add_actuator(
            name=f"probe_{name}", target=f"probe_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[SERVO_KP] + [0] * 9, biasprm=[0, -SERVO_KP, -SERVO_KV] + [0] * 7,
            ctrlrange=[-0.05, 0.05], ctrllimited=1,
        )
    carriage.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[probe_radius, 0, 0], mass=PROBE_MASS,
        rgba=[0.2, 0.3, 0.9, 1], contype=0, conaffinity=0,
    )
    carriage.add_site(name="probe_centre", pos=[0, 0, 0])
    spec.add_sensor(name="nano43_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="nano43_sensing")
    spec.add_sensor(name="nano43_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="nano43_sensing")
    model = spec.compile()
    return Scene(
        name="minimal_indentation", spec=spec, model=model, phantom=ph, phantom_body="phantom",
        probe_body="probe", probe_site="probe_centre", probe=SphereProbe(probe_radius) if indenter == "sphere" else ParaboloidProbe(probe_radius),
        ft_sensors={"nano43": FTMount("nano43", "nano43_force", "nano43_torque", "nano43_sensing")},
        sites_of_interest=[(0.0, 0.0)],
        rig=ProbeRigSpec(actuators=("probe_x", "probe_y", "probe_z"), top_z=top_z),
    )


@register_scene("kidney_indentation")
def build_kidney_indentation(nodule: str = "lobulated", probe_radius: float = 0.004) -> Scene:
    """The minimal indentation scene on the shipped kidney-like mesh phantom."""
    from .tissue.spec import kidney_phantom

    return build_minimal_indentation(kidney_phantom(nodule), probe_radius=probe_radius)
