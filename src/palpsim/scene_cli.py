"""`palpsim scene list | check [NAME] [--json] | view NAME`."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import mujoco
import numpy as np

from .tables import emit, print_table
from .scene import SCENES, ArmRigSpec, HexapodRigSpec, Scene, _load_builtin_scenes, build_scene

__all__ = ["add_arguments", "run", "check_scene", "exercise_ctrl", "warning_count", "home_key"]

CHECK_DURATION_S = 1.0  # simulated seconds per scene in `scene check`


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    if command == "check":
        parser.add_argument("name", nargs="?", help="scene to check (default: all)")
        parser.add_argument("--json", action="store_true", help="print JSON")
    elif command == "view":
        parser.add_argument("name", help="scene to open")
        parser.add_argument("--simulate", action="store_true",
                            help="step the coupled simulation (FE phantom, `scene check` commands) and show "
                                 "the deformed phantom surface mesh, updated per frame")
    elif command == "list":
        parser.add_argument("--json", action="store_true", help="print JSON")


def warning_count(data: mujoco.MjData) -> int:
    """Total number of MuJoCo warnings raised so far in ``data``."""
    return int(sum(w.number for w in data.warning))


def home_key(scene: Scene) -> str | None:
    """The name of the scene rig's home keyframe (None: the rig has none)."""
    return scene.rig.home_key if isinstance(scene.rig, ArmRigSpec) else None


def exercise_ctrl(scene: Scene, t: float) -> np.ndarray:
    """Deterministic in-range commands at time ``t`` [s] for `scene check`.

    Hexapod rigs: a 1 Hz circle of 1 mm radius in X, Y with 0.5 deg in U, V (through the
    IK, so the legs agree with the closed chains); arm rigs: the home configuration plus
    0.02 rad sinusoids. Other rigs: actuator mid-range.
    """
    m = scene.model
    ctrl = np.zeros(m.nu)
    rig = scene.rig
    if isinstance(rig, HexapodRigSpec):
        from .robots.hexapod import HexapodPose
        from .scenes.oct_indentation import HexapodRig

        hr = HexapodRig(scene)
        s, c = math.sin(2 * math.pi * t), math.cos(2 * math.pi * t)
        pose = HexapodPose(1e-3 * s, 1e-3 * (c - 1), 0.0, math.radians(0.5) * s, math.radians(0.5) * s, 0.0)
        ctrl[hr.act_ids] = hr.ctrl_for(pose)
        return ctrl
    if isinstance(rig, ArmRigSpec):
        ids = [m.actuator(n).id for n in rig.actuators]
        ctrl[ids] = np.asarray(rig.home_q) + 0.02 * np.sin(2 * math.pi * 0.5 * t + np.arange(len(ids)))
        return ctrl
    return 0.5 * (m.actuator_ctrlrange[:, 0] + m.actuator_ctrlrange[:, 1])


def check_scene(name: str, duration: float = CHECK_DURATION_S) -> dict:
    """Compile ``name``, step it ``duration`` [s] with :func:`exercise_ctrl`; sizes and warnings."""
    t0 = time.perf_counter()
    scene = build_scene(name)
    m = scene.model
    d = mujoco.MjData(m)
    key = home_key(scene)
    if key is not None:
        mujoco.mj_resetDataKeyframe(m, d, m.key(key).id)
    n = int(round(duration / m.opt.timestep))
    for _ in range(n):
        d.ctrl[:] = exercise_ctrl(scene, d.time)
        mujoco.mj_step(m, d)
    finite = bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
    return {
        "name": name, "nbody": int(m.nbody), "njnt": int(m.njnt), "nu": int(m.nu),
        "nsensor": int(m.nsensor), "warnings": warning_count(d) + (0 if finite else 1),
        "wall_s": time.perf_counter() - t0,
    }


def _print_checks(data: dict) -> None:
    rows = [[s["name"], s["nbody"], s["njnt"], s["nu"], s["nsensor"], s["warnings"], s["wall_s"]]
            for s in data["scenes"]]
    print_table(["scene", "bodies", "joints", "actuators", "sensors", "warnings", "wall_s"], rows)


def run(args: argparse.Namespace) -> int:
    _load_builtin_scenes()
    cmd = args.command
    if cmd == "list":
        names = sorted(SCENES)
        emit({"scenes": names}, getattr(args, "json", False), lambda d: print("\n".join(d["scenes"])))
        return 0
    if cmd == "check":
        names = [args.name] if args.name else sorted(SCENES)
        data = {"scenes": [check_scene(n) for n in names]}
        emit(data, args.json, _print_checks)
        return 0 if all(s["warnings"] == 0 for s in data["scenes"]) else 1
    if cmd == "view":
        scene = build_scene(args.name)
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform in ("darwin", "win32")):
            print(f"palpsim scene view: no display found (DISPLAY / WAYLAND_DISPLAY unset); "
                  f"scene {args.name!r} compiled fine ({scene.model.nbody} bodies). Run it on a machine "
                  f"with a display, or use `palpsim scene check {args.name}`.", file=sys.stderr)
            return 1
        import mujoco.viewer

        if getattr(args, "simulate", False):
            return _view_simulated(scene)
        d = mujoco.MjData(scene.model)
        key = home_key(scene)
        if key is not None:
            mujoco.mj_resetDataKeyframe(scene.model, d, scene.model.key(key).id)
        mujoco.viewer.launch(scene.model, d)
        return 0
    print(f"palpsim scene: unknown command {cmd!r}", file=sys.stderr)
    return 2


def _view_simulated(scene: Scene, frame_s: float = 1 / 30) -> int:
    """Passive viewer over a :class:`palpsim.sim.Simulation`: physics in real time, the
    ``phantom_surface`` mesh re-synced and uploaded once per displayed frame."""
    import mujoco.viewer

    from .sim import Simulation

    sim = Simulation(scene)
    key = home_key(scene)
    if key is not None:
        mujoco.mj_resetDataKeyframe(sim.model, sim.data, sim.model.key(key).id)
        mujoco.mj_forward(sim.model, sim.data)
    with mujoco.viewer.launch_passive(sim.model, sim.data) as handle:
        t_wall, t_frame = time.perf_counter(), 0.0
        while handle.is_running():
            sim.data.ctrl[:] = exercise_ctrl(scene, sim.time)
            sim.step()
            if sim.time - t_frame >= frame_s:
                t_frame = sim.time
                mid = sim.sync_surface_mesh()
                if mid is not None:
                    handle.update_mesh(mid)
                handle.sync()
                lag = sim.time - (time.perf_counter() - t_wall)
                if lag > 0:
                    time.sleep(lag)
    sim.close()
    return 0
