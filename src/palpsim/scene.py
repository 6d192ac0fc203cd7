"""Scene contract: what a composed MuJoCo world tells the Simulation.

Scenes are built in Python with ``mujoco.MjSpec`` from the parts under
``models/`` (``spec.attach(child, site=..., prefix=...)``), never by splicing XML.
A builder returns a :class:`Scene`; :data:`SCENES` maps scene names to builders.

Naming contract inside a scene (so :class:`palpsim.sim.Simulation` can couple the
tissue model without knowing the rig):
- ``phantom_body``: body whose frame is the phantom frame (origin at the centre of
  the undeformed top surface, z up). It is rigidly attached (no joint) below to the
  base plate / ATI sensor, so the sensor reads every force applied to it.
- ``probe_body`` / ``probe_site``: the rigid body carrying the probe and a site at
  the probe frame (sphere centre; capsule centre with z along the rod axis).
- ``ft_sensors``: name -> :class:`FTMount` (MuJoCo force and torque sensors on a site
  at the ATI sensing frame, i.e. Dz above the mounting face).
- ``rig``: what drives the probe, as a typed description of the compiled model's names
  (:class:`ArmRigSpec`, :class:`HexapodRigSpec`, :class:`ProbeRigSpec`, or None). The
  runtime rigs (:class:`palpsim.scenes.ArmRig`, :class:`palpsim.scenes.HexapodRig`) are
  built from it; :attr:`Scene.arm_rig` / :attr:`Scene.hexapod_rig` return it checked.
- ``extras``: free-form names for user-defined scenes (an escape hatch; nothing in palpsim
  reads it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import mujoco

from .errors import ConfigError
from .robots.hexapod import HexapodGeometry
from .tissue.spec import PhantomSpec
from .tissue.types import ProbeShape

__all__ = ["FTMount", "ArmRigSpec", "HexapodRigSpec", "ProbeRigSpec", "RigSpec", "Scene", "SCENES",
           "register_scene", "build_scene", "SURFACE_MESH"]

SURFACE_MESH = "phantom_surface"
"""Name of the mesh asset and geom that show the deformed top surface (the scene contract:
scene builders add it, :meth:`palpsim.sim.Simulation.sync_surface_mesh` moves it)."""


@dataclass(frozen=True)
class FTMount:
    """An ATI sensor in a scene.

    Attributes:
        model: ATI model key understood by :mod:`palpsim.sensors.ft` (e.g. "nano43").
        force_sensor: name of the MuJoCo ``force`` sensor at the sensing-frame site.
        torque_sensor: name of the MuJoCo ``torque`` sensor at the same site.
        site: name of the sensing-frame site.
    """

    model: str
    force_sensor: str
    torque_sensor: str
    site: str


@dataclass(frozen=True)
class ArmRigSpec:
    """A serial arm carrying the probe (the seed 001 Fanuc M-6iB), as the scene builder
    compiled it. Read by :class:`palpsim.scenes.ArmRig`.

    Attributes:
        joints: the arm's joint names, base to flange (6).
        actuators: the position-servo actuator of each joint, same order.
        home_key: name of the home keyframe (qpos and ctrl of the home configuration).
        home_q: the home joint angles (the keyframe's, same order) [rad].
        tool0_site: site at the flange (tool0) frame.
        tcp_in_tool0: TCP (probe centre) in the tool0 frame [m].
        base_position: the arm's base frame origin in the world [m] (base axes = world axes).
        phantom_top: world position of the phantom frame's origin, the centre of the
            undeformed top surface [m].
    """

    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    home_key: str
    home_q: tuple[float, ...]
    tool0_site: str
    tcp_in_tool0: tuple[float, float, float]
    base_position: tuple[float, float, float]
    phantom_top: tuple[float, float, float]


@dataclass(frozen=True)
class HexapodRigSpec:
    """A hexapod moving an instrument through a trocar under an OCT scanner (the seed 000
    PI H-820), as the scene builder compiled it. Read by :class:`palpsim.scenes.HexapodRig`.

    Attributes:
        actuators: the six strut actuators (leg 0 ... 5).
        geometry: the hexapod geometry (:class:`palpsim.robots.hexapod.HexapodGeometry`,
            pivot at the trocar point) the struts' IK uses.
        base_body, platform_body: the hexapod's base and moving platform bodies.
        pivot_site: the platform's pivot (moves with the platform).
        trocar_site: world site at the trocar point (the pivot at home).
        tip_site: site at the instrument's tip.
        rod_geom: the rod's lowest segment (its tip capsule: the tissue contact's shape).
        instrument_root_body: the instrument's root piece (on the holder).
        instrument_length: root to tip along the rod [m].
        trocar_body: the trocar sleeve body (its geoms are the bore).
        oct_frame: world site of the OCT scanner's objective (+z along the beam, down).
        oct_frame_axes: the scanner frame's axes in words.
    """

    actuators: tuple[str, ...]
    geometry: HexapodGeometry
    base_body: str
    platform_body: str
    pivot_site: str
    trocar_site: str
    tip_site: str
    rod_geom: str
    instrument_root_body: str
    instrument_length: float
    trocar_body: str
    oct_frame: str
    oct_frame_axes: str


@dataclass(frozen=True)
class ProbeRigSpec:
    """A probe on three Cartesian slide joints with position servos (the minimal scenes).

    Attributes:
        actuators: the x, y, z servo actuators (targets: slide offsets from the start [m]).
        top_z: world z of the undeformed phantom top [m].
    """

    actuators: tuple[str, ...]
    top_z: float


RigSpec = ArmRigSpec | HexapodRigSpec | ProbeRigSpec
"""The rigs a built-in scene can carry."""

_R = TypeVar("_R")


@dataclass
class Scene:
    """A compiled scene plus the names the Simulation needs.

    Attributes:
        name: scene name.
        spec: the composed MjSpec (kept so callers can recompile or inspect it).
        model: compiled MjModel.
        phantom: the tissue phantom placed at ``phantom_body`` (or None: no tissue).
        phantom_body, probe_body, probe_site: see module docstring.
        probe: rigid probe shape used by the tissue contact (must match the probe geom).
        ft_sensors: ATI sensors by name.
        sites_of_interest: (x, y) points in the phantom frame [m] where the FE mesh is
            refined and the contact operator is condensed.
        rig: the typed rig description (:data:`RigSpec`) or None (a scene without a driven
            probe).
        extras: free-form names for user-defined scenes (an escape hatch: nothing in
            palpsim reads it; built-in scenes leave it empty).
    """

    name: str
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    phantom: PhantomSpec | None
    phantom_body: str
    probe_body: str
    probe_site: str
    probe: ProbeShape
    ft_sensors: dict[str, FTMount] = field(default_factory=dict)
    sites_of_interest: list[tuple[float, float]] = field(default_factory=lambda: [(0.0, 0.0)])
    rig: RigSpec | None = None
    extras: dict[str, object] = field(default_factory=dict)

    def _rig_as(self, cls: type[_R], what: str) -> _R:
        if not isinstance(self.rig, cls):
            raise ConfigError("scene", self.name, f"a scene with {what} (its rig is {type(self.rig).__name__})")
        return self.rig

    @property
    def arm_rig(self) -> ArmRigSpec:
        """The scene's :class:`ArmRigSpec` (ConfigError if its rig is not an arm)."""
        return self._rig_as(ArmRigSpec, "the arm rig (robotic_palpation)")

    @property
    def hexapod_rig(self) -> HexapodRigSpec:
        """The scene's :class:`HexapodRigSpec` (ConfigError if its rig is not a hexapod)."""
        return self._rig_as(HexapodRigSpec, "the hexapod rig (oct_indentation)")


SCENES: dict[str, Callable[..., Scene]] = {}


def register_scene(name: str):
    """Decorator: register a scene builder under ``name``."""

    def deco(fn: Callable[..., Scene]) -> Callable[..., Scene]:
        SCENES[name] = fn
        return fn

    return deco


def build_scene(name: str, **kwargs) -> Scene:
    """Build a registered scene by name; unknown names list the valid ones."""
    _load_builtin_scenes()
    try:
        builder = SCENES[name]
    except KeyError:
        raise ConfigError("scene", name, f"one of {sorted(SCENES)}") from None
    return builder(**kwargs)


def _load_builtin_scenes() -> None:
    import importlib

    for mod in ("palpsim.minimal_scene", "palpsim.scenes"):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
