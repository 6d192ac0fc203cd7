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
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco

from .errors import ConfigError
from .tissue.types import ProbeShape

__all__ = ["FTMount", "Scene", "SCENES", "register_scene", "build_scene", "SURFACE_MESH"]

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


@dataclass
class Scene:
    """A compiled scene plus the names the Simulation needs.

    Attributes:
        name: scene name.
        spec: the composed MjSpec (kept so callers can recompile or inspect it).
        model: compiled MjModel.
        phantom: the tissue phantom spec placed at ``phantom_body`` (or None: no tissue).
        phantom_body, probe_body, probe_site: see module docstring.
        probe: rigid probe shape used by the tissue contact (must match the probe geom).
        ft_sensors: ATI sensors by name.
        sites_of_interest: (x, y) points in the phantom frame [m] where the FE mesh is
            refined and the contact operator is condensed.
        extras: rig-specific names (actuators, OCT scanner frame site, ...).
    """

    name: str
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    phantom: object | None
    phantom_body: str
    probe_body: str
    probe_site: str
    probe: ProbeShape
    ft_sensors: dict[str, FTMount] = field(default_factory=dict)
    sites_of_interest: list[tuple[float, float]] = field(default_factory=lambda: [(0.0, 0.0)])
    extras: dict[str, object] = field(default_factory=dict)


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
