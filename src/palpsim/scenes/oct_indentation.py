"""Seed 000 rig (Otte et al. 2016): PI H-820 hexapod moving a 3D-printed instrument through
a trocar pivot into a gelatin cylinder (50 x 20 mm) on an ATI Nano43, under an OCT scanner.

World frame: z up, origin on the table top below the phantom centre. Robot coordinates
(the hexapod base frame) are parallel to the world frame; "forward" (+y) points from the
hexapod toward the phantom, along the instrument's horizontal projection.

Layout constants are assumed (the paper shows only a photograph); see docs/rigs.md.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..robots.hexapod import HexapodGeometry, HexapodPose, ik, pose_from_transform
from ..robots.hexapod_mjcf import hexapod_spec
from ..scene import HexapodRigSpec, Scene, register_scene
from ..tissue.spec import otte2016_phantom
from ..tissue.types import CapsuleProbe
from ._common import (add_ati, add_phantom, add_world, attach_at_site, load_part, part_geom_size, part_site_position,
                      quat_from_matrix, set_gravcomp)

__all__ = ["build_oct_indentation", "HexapodRig", "MODULI_KPA", "APPROACH_CLEARANCE", "indentation_simulation",
           "clear_simulation_cache", "oct_config", "SURFACE_HEIGHT", "INSTRUMENT_TILT_DEG", "rod_bending_stiffness",
           "TROCAR_CLEARANCE", "TROCAR_WALL_STIFFNESS"]

SURFACE_HEIGHT = 0.200  # m, phantom top above the table (assumed)
PLATE_THICKNESS = 0.005  # m, aluminium base plate under the phantom (assumed)
HEXAPOD_BASE = (0.0, -0.300, 0.0)  # m, hexapod base frame in the world (assumed)
INSTRUMENT_TILT_DEG = 45.0  # deg, rod axis from vertical, tip toward +y (assumed)
INSTRUMENT_LENGTH = float(-part_site_position("instrument_oct", "tip")[2])  # m, from the compiled part model
INSTRUMENT_RADIUS = float(part_geom_size("instrument_oct", "rod_tip")[0])  # m, idem
TROCAR_DISTANCE = 0.060  # m, trocar pivot from the tip along the rod (assumed)
# Trocar: a sleeve in a compliant abdominal wall (models/instrument_oct/README.md, "Trocar").
TROCAR_CLEARANCE = 1.0e-3  # m, radial gap rod-sleeve (assumed: a standard 5 mm port for the 3 mm rod)
# N/m, lateral stiffness of the wall holding the sleeve (assumed: a soft training pad in which the
# port floats; with 200 N/m an engaged sleeve took ~80 % of a downward move from the tip, measured
# 3 mN at 0.6 mm against 10 mN free, so the protocol's 1 mm translations through the trocar
# would not have given consistent forces; models/instrument_oct/README.md)
TROCAR_WALL_STIFFNESS = 20.0
TROCAR_WALL_DAMPING = 0.6  # N s/m, ~critical for the sleeve mass (assumed, numerical)
TROCAR_MASS = 0.005  # kg, sleeve (assumed)
TROCAR_SLEEVE_HALF_LENGTH = 0.005  # m, 10 mm wall thickness (assumed)
TROCAR_RING_CAPSULES = 8  # capsules (radius 1 mm) around the rod standing for the sleeve bore
TROCAR_RING_RADIUS = 0.001  # m
# rod-sleeve contact: near-rigid (impedance 0.99 ... 0.999, time constant 2 steps), because
# MuJoCo's default soft contact scales with the tiny segment masses (0.13 g) and let the rod
# sink ~1 mm into the sleeve at 12 mN (measured); PLA on a steel/plastic sleeve is hard
TROCAR_SOLREF = [0.004, 1.0]
TROCAR_SOLIMP = [0.99, 0.999, 0.0005, 0.5, 2.0]
OCT_WORKING_DISTANCE = 0.025  # m, scanner frame above the surface (LSM03 ~25 mm: 2H, assumed)
NANO43_HEIGHT = float(part_site_position("ati_nano43", "tool_mount")[2])  # m, from the compiled part model
MODULI_KPA = (18.1, 38.0, 82.7)  # kPa, seed 000 gelatin phantoms (C)
APPROACH_CLEARANCE = 1e-3  # m above P0 for the tissue-free approach (assumed)


def _rod_axis() -> np.ndarray:
    """Unit vector from the tip toward the proximal end (world)."""
    t = math.radians(INSTRUMENT_TILT_DEG)
    return np.array([0.0, -math.sin(t), math.cos(t)])


@register_scene("oct_indentation")
def build_oct_indentation(E_kpa: float = 38.0, geometry: HexapodGeometry | None = None) -> Scene:
    """Build the seed 000 scene.

    Args:
        E_kpa: gelatin Young's modulus, one of 18.1, 38.0, 82.7 [kPa] (seed 000).
        geometry: hexapod geometry (its pivot is replaced by the trocar point).
    """
    phantom = otte2016_phantom(E_kpa)
    spec = mujoco.MjSpec()
    add_world(spec, "oct_indentation")
    w = spec.worldbody

    # table and phantom stand (static), Nano43 on the stand, plate + phantom on the Nano43
    w.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.30, 0.45, 0.01],
               pos=[0, -0.15, -0.01], rgba=[0.45, 0.4, 0.35, 1], contype=0, conaffinity=1)
    stand_top = SURFACE_HEIGHT - phantom.thickness - PLATE_THICKNESS - NANO43_HEIGHT
    stand = w.add_body(name="phantom_stand")
    stand.add_geom(name="stand", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.03, 0.5 * stand_top, 0],
                   pos=[0, 0, 0.5 * stand_top], rgba=[0.3, 0.3, 0.32, 1], contype=0, conaffinity=1)
    stand.add_site(name="nano43_mount", pos=[0, 0, stand_top], size=[0.002, 0, 0])
    nano43 = add_ati(spec, "nano43_mount", "nano43", "nano43/")
    add_phantom(spec, "nano43/tool_mount", phantom, PLATE_THICKNESS, plate_margin=0.005)

    # hexapod, pivot at the trocar
    tip_home = np.array([0.0, 0.0, SURFACE_HEIGHT])
    axis = _rod_axis()
    trocar = tip_home + TROCAR_DISTANCE * axis
    base = np.array(HEXAPOD_BASE)
    g0 = geometry or HexapodGeometry()
    top_home = base + np.array([0.0, 0.0, g0.home_height])
    g = g0.with_pivot(tuple(trocar - top_home))
    frame = w.add_frame(name="hexapod_base", pos=list(base))
    spec.attach(hexapod_spec(g), frame=frame, prefix="hexapod/")

    # instrument holder (rigid bracket on the platform, assumed shape) and instrument
    mount = tip_home + INSTRUMENT_LENGTH * axis - top_home  # platform coordinates
    holder = spec.body("hexapod/platform").add_body(name="instrument_holder")
    holder.add_geom(name="holder_bar", type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.008, 0.5 * mount[1], 0.006], pos=[0, 0.5 * mount[1], 0.006],
                    density=1240.0, rgba=[0.2, 0.45, 0.8, 1], contype=0, conaffinity=0, group=2)
    holder.add_geom(name="holder_drop", type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.008, 0.006, 0.5 * (0.012 - mount[2])],
                    pos=[0, mount[1], 0.5 * (0.012 + mount[2])],
                    density=1240.0, rgba=[0.2, 0.45, 0.8, 1], contype=0, conaffinity=0, group=2)
    # instrument frame: +z along the rod axis toward the holder
    z = axis
    x = np.array([1.0, 0.0, 0.0])
    r_inst = np.column_stack([x, np.cross(z, x), z])
    holder.add_site(name="instrument_mount", pos=list(mount), quat=list(quat_from_matrix(r_inst)),
                    size=[0.002, 0, 0])
    attach_at_site(spec, "instrument_mount", load_part("instrument_oct"), "instrument/")
    set_gravcomp(spec, ["instrument_holder", "instrument/instrument"])

    # fixed world sites: trocar (pivot at home) and the OCT scanner frame (+z down)
    w.add_site(name="trocar", pos=list(trocar), size=[0.003, 0, 0], rgba=[1, 0.5, 0, 1])
    _add_trocar(spec, trocar, r_inst)
    w.add_site(name="oct_frame", pos=[0, 0, SURFACE_HEIGHT + OCT_WORKING_DISTANCE],
               quat=[0, 1, 0, 0], size=[0.002, 0, 0])
    scanner = w.add_body(name="oct_scanner", pos=[0, 0, SURFACE_HEIGHT + OCT_WORKING_DISTANCE])
    scanner.add_geom(name="oct_objective", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.012, 0.02, 0],
                     pos=[0, 0, 0.02], rgba=[0.15, 0.15, 0.15, 1], contype=0, conaffinity=0, group=2)

    model = spec.compile()
    rod = model.geom("instrument/rod_tip").size  # the tissue contact uses the tip geom's own shape
    probe = CapsuleProbe(float(rod[0]), float(rod[1]))
    return Scene(
        name="oct_indentation", spec=spec, model=model, phantom=phantom,
        phantom_body="phantom", probe_body="instrument/tip", probe_site="instrument/probe",
        probe=probe, ft_sensors={"nano43": nano43}, sites_of_interest=[(0.0, 0.0)],
        rig=HexapodRigSpec(
            actuators=tuple(f"hexapod/leg{i}" for i in range(6)),
            geometry=g,
            base_body="hexapod/base",
            platform_body="hexapod/platform",
            pivot_site="hexapod/pivot",
            trocar_site="trocar",
            tip_site="instrument/tip",
            rod_geom="instrument/rod_tip",
            instrument_root_body="instrument/instrument",
            instrument_length=INSTRUMENT_LENGTH,
            trocar_body="trocar_sleeve",
            oct_frame="oct_frame",
            oct_frame_axes="+z along the optical axis (down), +x = world +x, +y = world -y",
        ),
    )


def _add_trocar(spec: mujoco.MjSpec, trocar: np.ndarray, r_inst: np.ndarray) -> None:
    """Trocar sleeve at the pivot: a body on two lateral slide joints (the compliant wall,
    ``TROCAR_WALL_STIFFNESS`` each way) whose bore is a ring of ``TROCAR_RING_CAPSULES``
    capsules parallel to the rod, leaving ``TROCAR_CLEARANCE`` (1.0 ... 1.12 mm with the
    ring's ripple) around it. The capsules collide only with the rod segments (conaffinity 2,
    contype 0), so the sleeve acts only when the rod's bending or the platform's translation
    closes the gap."""
    body = spec.worldbody.add_body(name="trocar_sleeve", pos=list(trocar), quat=list(quat_from_matrix(r_inst)))
    body.gravcomp = 1.0  # the wall carries the sleeve's weight at its rest position
    for k, ax in enumerate(([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])):
        body.add_joint(name=f"trocar_wall_{'xy'[k]}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax,
                       stiffness=TROCAR_WALL_STIFFNESS, damping=TROCAR_WALL_DAMPING)
    rc = INSTRUMENT_RADIUS + TROCAR_CLEARANCE + TROCAR_RING_RADIUS
    n = TROCAR_RING_CAPSULES
    m_each = TROCAR_MASS / (2 * n)
    for j, z in enumerate((-TROCAR_SLEEVE_HALF_LENGTH, TROCAR_SLEEVE_HALF_LENGTH)):
        for k in range(n):
            a = 2 * math.pi * (k + 0.5 * j) / n
            body.add_geom(name=f"trocar_bore{j}_{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[TROCAR_RING_RADIUS, 0, 0], pos=[rc * math.cos(a), rc * math.sin(a), z], mass=m_each,
                          rgba=[0.9, 0.5, 0.1, 0.8], contype=0, conaffinity=2, group=2, priority=1, condim=1,
                          solref=TROCAR_SOLREF, solimp=TROCAR_SOLIMP)


def rod_bending_stiffness(model: mujoco.MjModel, prefix: str = "instrument/") -> dict:
    """The compliant rod as compiled: hinge count, spacing l [m], hinge stiffness [N m/rad],
    bending stiffness E I = stiffness x l [N m^2], the cantilever tip stiffness
    3 E I / L^3 [N/m] (perpendicular to the rod) and the vertical tip stiffness at the
    scene's tilt, (3 E I / L^3) / sin^2(tilt) [N/m] (axial compliance neglected)."""
    j = [i for i in range(model.njnt) if model.joint(i).name.startswith(f"{prefix}bend") and
         model.joint(i).name.endswith("_x")]
    k = float(model.jnt_stiffness[j[0]])
    n = len(j)
    ell = INSTRUMENT_LENGTH / n
    ei = k * ell
    k_perp = 3 * ei / INSTRUMENT_LENGTH ** 3
    return {"n_hinges": n, "spacing_m": ell, "hinge_stiffness": k, "EI": ei, "k_tip_perp": k_perp,
            "k_tip_vertical": k_perp / math.sin(math.radians(INSTRUMENT_TILT_DEG)) ** 2}


class HexapodRig:
    """Drives the hexapod of a built ``oct_indentation`` scene (stateless about MjData).

    Args:
        scene: the scene returned by :func:`build_oct_indentation`; its
            :class:`palpsim.scene.HexapodRigSpec` (``scene.hexapod_rig``: ConfigError for a
            scene without the hexapod) names the struts, bodies and sites read here
            (``rig_spec``).
    """

    def __init__(self, scene: Scene) -> None:
        m = scene.model
        self.scene = scene
        self.rig_spec = rig = scene.hexapod_rig
        self.geometry: HexapodGeometry = rig.geometry
        self.act_ids = np.array([m.actuator(n).id for n in rig.actuators])
        self.platform_id = m.body(rig.platform_body).id
        self.base_id = m.body(rig.base_body).id
        self.tip_id = m.site(rig.tip_site).id
        self.rod_id = m.geom(rig.rod_geom).id  # the lowest part of the rod (45 deg tilt)
        self.root_id = m.body(rig.instrument_root_body).id
        self.length = float(rig.instrument_length)
        tb = m.body(rig.trocar_body).id
        self.trocar_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == tb])
        self.l0 = self.geometry.home_leg_length

    def ctrl_for(self, pose: HexapodPose) -> np.ndarray:
        """Strut commands (6,) [m] for ``pose`` (raises WorkspaceError outside the workspace)."""
        return ik(pose, self.geometry) - self.l0

    def set_pose(self, data: mujoco.MjData, pose: HexapodPose) -> None:
        """Write the strut commands of ``pose`` into ``data.ctrl``."""
        data.ctrl[self.act_ids] = self.ctrl_for(pose)

    def move(self, data: mujoco.MjData, pose: HexapodPose, duration: float = 0.2,
             settle: float = 0.1) -> None:
        """Ramp the commands linearly to ``pose`` over ``duration`` [s], then hold ``settle`` [s]."""
        m = self.scene.model
        c0 = data.ctrl[self.act_ids].copy()
        c1 = self.ctrl_for(pose)
        n = max(1, int(round(duration / m.opt.timestep)))
        for k in range(1, n + 1):
            data.ctrl[self.act_ids] = c0 + (c1 - c0) * (k / n)
            mujoco.mj_step(m, data)
        for _ in range(int(round(settle / m.opt.timestep))):
            mujoco.mj_step(m, data)

    def ramp(self, data: mujoco.MjData, pose: HexapodPose, n: int, step) -> list:
        """Ramp the strut commands linearly to ``pose`` over ``n`` physics steps.

        ``step()`` advances one physics step (``mujoco.mj_step`` for a tissue-free move,
        ``Simulation.step`` when coupled) and may return a list (e.g. sensor samples);
        the concatenation is returned.
        """
        c0 = data.ctrl[self.act_ids].copy()
        c1 = self.ctrl_for(pose)
        out: list = []
        for k in range(1, n + 1):
            data.ctrl[self.act_ids] = c0 + (c1 - c0) * (k / n)
            out += step() or []
        return out

    def instrument_lowest_z(self, data: mujoco.MjData) -> float:
        """World z of the lowest point of the instrument's tip capsule [m]."""
        m = self.scene.model
        r, h = m.geom_size[self.rod_id, 0], m.geom_size[self.rod_id, 1]
        c = data.geom_xpos[self.rod_id]
        a = data.geom_xmat[self.rod_id].reshape(3, 3)[:, 2]
        return float(min(c[2] + h * a[2], c[2] - h * a[2]) - r)

    def touch_lift(self, data: mujoco.MjData, pose: HexapodPose, surface_z: float,
                   clearance: float = 1e-3, free=None, tol: float = 2e-6, max_passes: int = 4) -> float:
        """Platform z offset [m] that puts the tip capsule's lowest point on the plane
        ``surface_z`` at ``pose``, found by tissue-free moves (no coupled steps): approach
        to ``clearance`` above the commanded pose, measure, then correct at the candidate
        pose itself until the lowest point is within ``tol`` [m] of the plane (at most
        ``max_passes`` passes). The passes at the pose itself matter for the compliant rod:
        a vertical platform move slides the rod across the trocar, whose sleeve may then bend
        it (measured: up to 0.23 mm of gap at P0 with the one-pass estimate). ``free()`` is
        the tissue-free step (default ``mujoco.mj_step``; pass one that also samples the
        sensors to keep their clocks running)."""
        m = self.scene.model
        n = lambda s: max(1, int(round(s / m.opt.timestep)))  # noqa: E731
        if free is None:
            free = lambda: mujoco.mj_step(m, data)  # noqa: E731
        up = pose.shifted(clearance)
        self.ramp(data, up, n(0.2), free)
        self.ramp(data, up, n(0.1), free)
        lift = clearance + surface_z - self.instrument_lowest_z(data)
        for _ in range(max_passes):
            self.ramp(data, pose.shifted(lift), n(0.1), free)
            self.ramp(data, pose.shifted(lift), n(0.1), free)  # hold: rod and sleeve at rest
            err = surface_z - self.instrument_lowest_z(data)
            lift += err
            if abs(err) < tol:
                break
        return lift

    def measured_pose(self, data: mujoco.MjData) -> HexapodPose:
        """Platform pose measured in the simulation (PI convention)."""
        rb = data.xmat[self.base_id].reshape(3, 3)
        p = rb.T @ (data.xpos[self.platform_id] - data.xpos[self.base_id])
        r = rb.T @ data.xmat[self.platform_id].reshape(3, 3)
        return pose_from_transform(p, r, self.geometry)

    def tip_position(self, data: mujoco.MjData) -> np.ndarray:
        """True instrument tip position in the world [m]."""
        return data.site_xpos[self.tip_id].copy()

    def rigid_tip_position(self, data: mujoco.MjData) -> np.ndarray:
        """Where the tip would be if the rod were rigid: the root piece's frame carried
        ``length`` along its -z [m, world]."""
        r = data.xmat[self.root_id].reshape(3, 3)
        return data.xpos[self.root_id] - self.length * r[:, 2]

    def rod_deflection(self, data: mujoco.MjData) -> np.ndarray:
        """Tip position minus the rigid-rod tip (bending of the rod, gravity sag included) [m, world]."""
        return self.tip_position(data) - self.rigid_tip_position(data)

    def trocar_force(self, data: mujoco.MjData) -> float:
        """Magnitude of the net contact force of the trocar sleeve on the rod [N] (0 while the
        rod runs free inside the clearance)."""
        f = np.zeros(3)
        c6 = np.zeros(6)
        for i in range(data.ncon):
            c = data.contact[i]
            if c.geom[0] in self.trocar_geoms or c.geom[1] in self.trocar_geoms:
                mujoco.mj_contactForce(self.scene.model, data, i, c6)
                f += c.frame.reshape(3, 3).T @ c6[:3] * (1.0 if c.geom[1] in self.trocar_geoms else -1.0)
        return float(np.linalg.norm(f))


# (E_kpa, E_true, mesh_size_mm, refined_radius_mm, friction) -> (scene, phantom): one FE
# phantom per physical phantom per worker process, shared by the trials that worker runs
_CACHE: dict[tuple, tuple] = {}


def indentation_simulation(E_kpa: float, E_true: float | None = None, mesh_size_mm: float = 1.0,
                           refined_radius_mm: float = 5.0, friction: float = 0.0):
    """A fresh :class:`palpsim.sim.Simulation` of the seed 000 rig on the process's cached
    scene and FE phantom.

    Args:
        E_kpa: nominal gelatin modulus, one of :data:`MODULI_KPA` [kPa] (the scene's phantom).
        E_true: the physical phantom's modulus [Pa] (None: nominal; a scattered phantom is the
            same gelatin with its own modulus, and its own FE cache key).
        mesh_size_mm: FE element size within ``refined_radius_mm`` of the centre [mm].
        refined_radius_mm: refined region and contact-operator radius [mm].
        friction: probe-tissue Coulomb coefficient [-].
    """
    from dataclasses import replace

    from ..materials import get_material
    from ..scene import build_scene
    from ..sim import Simulation
    from ..tissue import MeshSpec
    from ..tissue.phantom import ContactOptions, Phantom

    E_true = float(E_kpa) * 1e3 if E_true is None else float(E_true)
    key = (float(E_kpa), E_true, float(mesh_size_mm), float(refined_radius_mm), float(friction))
    if key not in _CACHE:
        scene = build_scene("oct_indentation", E_kpa=float(E_kpa))
        r = refined_radius_mm * 1e-3
        mesh = MeshSpec(size_local=mesh_size_mm * 1e-3, local_radius=r, contact_radius=r, sites=((0.0, 0.0),))
        spec = scene.phantom
        mat = get_material(spec.material)
        if E_true != mat.E:  # a scattered phantom: same gelatin, its own modulus (the FE cache key has E)
            spec = replace(spec, material=replace(mat, name=f"{mat.name}_E{E_true:.0f}Pa", E=E_true,
                                                  source=f"{mat.source}; E scattered (E_scatter_pct, assumed)"))
        phantom = Phantom(spec, scene.probe, mesh, ContactOptions(friction=friction))
        _CACHE[key] = (scene, phantom)
    scene, phantom = _CACHE[key]
    phantom.reset()
    return Simulation(scene, phantom=phantom)


def clear_simulation_cache() -> None:
    """Drop the process's cached seed 000 scenes and FE phantoms."""
    _CACHE.clear()


def oct_config(name: str, offset_y: float, **overrides):
    """The seed 000 OCT pattern ``name`` (``"telesto"`` 128 x 128 or ``"fast64"`` 64 x 64) with
    the scan field centred ``offset_y`` [m] ahead (+y) of the phantom centre; ``overrides``
    are further :class:`palpsim.sensors.oct.OCTConfig` fields."""
    from ..sensors.oct import OCTConfig

    kw = {"frame_position_mm": (0.0, offset_y * 1e3, 0.0), **overrides}
    return OCTConfig.telesto(**kw) if name == "telesto" else OCTConfig.fast64(**kw)
