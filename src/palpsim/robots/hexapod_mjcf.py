"""Build the H-820 hexapod MuJoCo model from a :class:`HexapodGeometry`.

The model file ``models/hexapod_h820/hexapod_h820.xml`` is this builder's output for the
default geometry (``python -m palpsim.robots.hexapod_mjcf`` rewrites it; a test checks
it is up to date), so the Python kinematics and the MuJoCo model share one geometry.

Structure (names without the scene prefix):
- ``base`` (no joint): base plate; sites ``base_anchor{i}`` at the cardan centres.
- ``leg{i}`` (at base anchor i, z along the home leg direction): hinges
  ``leg{i}_cardan_x`` and ``leg{i}_cardan_y`` (the cardan joint); child ``leg{i}_rod``
  with slide ``leg{i}_strut`` along z (qpos = leg length - home length) and site
  ``leg{i}_top`` at the spherical joint centre.
- ``platform`` (free joint, top-level body): frame = platform frame (centre of the top
  face); sites ``platform_anchor{i}``, ``platform_top`` (tool mount), ``pivot``.
- equality ``leg{i}_ball``: ``connect`` between ``leg{i}_top`` and ``platform_anchor{i}``
  (a ball-and-socket constraint, i.e. the spherical joint), closing each loop.
- position actuators ``leg{i}`` on the struts, ctrl = leg length - home length [m].
"""

from __future__ import annotations

import pathlib

import mujoco
import numpy as np

from .hexapod import HexapodGeometry

__all__ = ["hexapod_spec", "MODEL_NAME", "STRUT_KP", "STRUT_KV", "EQ_SOLREF", "EQ_SOLIMP"]

MODEL_NAME = "hexapod_h820"
# Servo and constraint constants (assumed: chosen so that the platform settles within
# 1 um of a quasi-static command at a 1 ms step; measured in tests/test_hexapod.py).
STRUT_KP = 1.0e5  # N/m, position gain per strut
STRUT_KV = 600.0  # N s/m, strut damping (integrated implicitly)
STRUT_ARMATURE = 0.2  # kg, reflected motor/spindle mass per strut (assumed)
STRUT_FORCE = 200.0  # N, strut force limit (assumed; 20 kg payload / 6 struts x ~6 margin)
EQ_SOLREF = (0.002, 1.0)  # s, -: twice the 1 ms timestep, critically damped
EQ_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
# Masses (assumed: plausible for an aluminium platform and struts).
PLATFORM_MASS = 1.5  # kg
LEG_MASS = 0.30  # kg, lower strut housing
ROD_MASS = 0.10  # kg, moving spindle


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the shortest rotation taking +z to ``d``."""
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s = np.linalg.norm(axis)
    if s < 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0])
    angle = np.arctan2(s, float(z @ d))
    axis /= s
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def hexapod_spec(geometry: HexapodGeometry | None = None) -> mujoco.MjSpec:
    """MjSpec of the hexapod (no world, floor or lights) for ``geometry``."""
    g = geometry or HexapodGeometry()
    spec = mujoco.MjSpec()
    spec.modelname = MODEL_NAME
    spec.compiler.autolimits = True
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    world = spec.worldbody
    base = world.add_body(name="base")
    base.add_geom(name="base_plate", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                  size=[g.base_radius + 0.025, 0.5 * g.base_joint_height, 0],
                  pos=[0, 0, 0.5 * g.base_joint_height], rgba=[0.25, 0.25, 0.28, 1],
                  contype=0, conaffinity=0, mass=5.0)
    b, a = g.base_anchors, g.platform_anchors
    l0 = g.home_leg_length
    dirs = g.home_leg_vectors()
    for i in range(6):
        base.add_site(name=f"base_anchor{i}", pos=b[i], size=[0.004, 0, 0])
    platform = world.add_body(name="platform", pos=[0, 0, g.home_height], gravcomp=1.0)
    platform.add_freejoint(name="platform_free")
    platform.add_geom(name="platform_plate", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[g.platform_radius + 0.02, 0.5 * (g.platform_joint_depth + 0.005), 0],
                      pos=[0, 0, -0.5 * (g.platform_joint_depth + 0.005)],
                      rgba=[0.7, 0.7, 0.72, 1], contype=0, conaffinity=0, mass=PLATFORM_MASS)
    for i in range(6):
        platform.add_site(name=f"platform_anchor{i}", pos=a[i], size=[0.004, 0, 0])
    platform.add_site(name="platform_top", pos=[0, 0, 0], size=[0.003, 0, 0])
    platform.add_site(name="pivot", pos=list(g.pivot), size=[0.003, 0, 0], rgba=[1, 0.5, 0, 1])

    for i in range(6):
        leg = world.add_body(name=f"leg{i}", pos=b[i], quat=_quat_z_to(dirs[i]), gravcomp=1.0)
        leg.add_joint(name=f"leg{i}_cardan_x", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0], damping=0.05)
        leg.add_joint(name=f"leg{i}_cardan_y", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], damping=0.05)
        housing = 0.55 * g.stroke_min
        leg.add_geom(name=f"leg{i}_housing", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                     fromto=[0, 0, 0.01, 0, 0, housing], size=[0.014, 0, 0],
                     rgba=[0.2, 0.2, 0.22, 1], contype=0, conaffinity=0, mass=LEG_MASS)
        rod = leg.add_body(name=f"leg{i}_rod", gravcomp=1.0)
        rod.add_joint(name=f"leg{i}_strut", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                      range=[g.stroke_min - l0, g.stroke_max - l0], armature=STRUT_ARMATURE)
        rod.add_geom(name=f"leg{i}_spindle", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                     fromto=[0, 0, l0 - 0.45 * g.stroke_min, 0, 0, l0 - 0.01], size=[0.008, 0, 0],
                     rgba=[0.8, 0.8, 0.82, 1], contype=0, conaffinity=0, mass=ROD_MASS)
        rod.add_site(name=f"leg{i}_top", pos=[0, 0, l0], size=[0.004, 0, 0])

    for i in range(6):
        eq = spec.add_equality(name=f"leg{i}_ball", type=mujoco.mjtEq.mjEQ_CONNECT,
                               objtype=mujoco.mjtObj.mjOBJ_SITE,
                               name1=f"leg{i}_top", name2=f"platform_anchor{i}")
        eq.solref = list(EQ_SOLREF)
        eq.solimp = list(EQ_SOLIMP)
    for i in range(6):
        act = spec.add_actuator(name=f"leg{i}", target=f"leg{i}_strut",
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=STRUT_KP, kv=STRUT_KV)
        act.ctrlrange = [g.stroke_min - l0, g.stroke_max - l0]
        act.forcerange = [-STRUT_FORCE, STRUT_FORCE]
    for i in range(6):
        spec.add_sensor(name=f"leg{i}_length", type=mujoco.mjtSensor.mjSENS_JOINTPOS,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=f"leg{i}_strut")
    return spec


def write_default_xml(path: pathlib.Path) -> None:
    """Write the default-geometry model to ``path``."""
    path.write_text(hexapod_spec().to_xml())


if __name__ == "__main__":
    from ..assets import models_dir

    out = models_dir() / MODEL_NAME / f"{MODEL_NAME}.xml"
    write_default_xml(out)
    print(f"wrote {out}")
