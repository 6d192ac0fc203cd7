"""Rerun recordings of palpsim trials.

One recording per trial (``recording_id`` = trial id), on two timelines:

- ``sim_time``: simulated time [s] (a Rerun duration timeline);
- ``trial``: the trial's position in its campaign (a sequence timeline), so that
  several trials streamed to one viewer can be told apart and scrubbed.

Entity-path conventions (every producer uses these, so the default blueprint works).
Everything under ``world`` is in the phantom frame; a producer holding MuJoCo world
coordinates converts them with :meth:`palpsim.sim.Simulation.world_to_phantom` (the seed
000 and seed 001 trial kinds do; ``tests/test_rerun.py`` checks both):

==============================  ===================================================
``world``                       phantom frame: origin at the centre of the top
                                surface, z up, metres (``ViewCoordinates.RIGHT_HAND_Z_UP``)
``world/phantom/base``          static geometry of the phantom block
``world/phantom/surface``       deformed top surface (``Mesh3D``), per frame
``world/robot/<link>``          robot link transforms
``world/probe``                 probe / tool transform (its geometry as a child)
``sensors/ft/<name>/force/x``   force scalars [N] (also ``y``, ``z``)
``sensors/ft/<name>/torque/x``  torque scalars [N m]
``ground_truth/<name>``         true contact force, depth, ... scalars
``oct/bscan``                   OCT B-scans (``Image``)
``oct/volume``                  OCT volumes (``Tensor``)
``estimator/<name>``            estimator outputs (e.g. ``estimator/force``)
``controller/<name>``           controller state and commands
==============================  ===================================================

The sink is chosen with ``--rerun off|save:PATH|spawn|connect:ADDRESS``; see
:func:`parse_rerun_arg`. The blueprint (:func:`default_blueprint`) is kept apart from
logging and sent once per recording.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import ConfigError

__all__ = [
    "RerunSink",
    "RerunRecorder",
    "NullRecorder",
    "parse_rerun_arg",
    "add_rerun_argument",
    "default_blueprint",
    "APPLICATION_ID",
    "DEFAULT_VIEWER_PORT",
    "ft_force_path",
    "ft_torque_path",
]

APPLICATION_ID = "palpsim"
# Rerun's default gRPC port (rerun-sdk 0.41 `spawn` / `connect_grpc` default).
DEFAULT_VIEWER_PORT = 9876
_ALLOWED = "off, save:PATH (a .rrd file or a directory), spawn, or connect:ADDRESS (host:port or a rerun+http:// URL)"


def ft_force_path(name: str, axis: str) -> str:
    return f"sensors/ft/{name}/force/{axis}"


def ft_torque_path(name: str, axis: str) -> str:
    return f"sensors/ft/{name}/torque/{axis}"


@dataclass(frozen=True)
class RerunSink:
    """Where trial recordings go.

    Attributes:
        mode: ``off``, ``save`` (``.rrd`` files), ``spawn`` (start a viewer, then stream
            to it) or ``connect`` (stream to a running viewer).
        target: for ``save`` the path (a ``.rrd`` file, or a directory that receives
            ``<trial_id>.rrd`` per trial); for ``connect`` the gRPC URL; else ``""``.
    """

    mode: Literal["off", "save", "spawn", "connect"] = "off"
    target: str = ""

    @property
    def enabled(self) -> bool:
        return self.mode != "off"

    def prepare(self) -> "RerunSink":
        """Do the once-per-campaign work in the parent process and return the sink workers use.

        ``spawn`` starts one viewer and becomes ``connect`` to it; ``save`` creates the
        output directory.
        """
        if self.mode == "spawn":
            import rerun as rr

            rr.spawn(port=DEFAULT_VIEWER_PORT, connect=False)
            return RerunSink("connect", f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy")
        if self.mode == "save":
            p = Path(self.target)
            (p.parent if p.suffix == ".rrd" else p).mkdir(parents=True, exist_ok=True)
        return self

    def for_campaign(self, n_trials: int) -> "RerunSink":
        """For ``save`` with a single ``.rrd`` path and several trials, save next to it per trial."""
        if self.mode == "save" and n_trials > 1 and self.target.endswith(".rrd"):
            return replace(self, target=self.target[: -len(".rrd")])
        return self

    def trial_path(self, trial_id: str) -> Path | None:
        """The ``.rrd`` file of one trial for ``save`` mode, else ``None``."""
        if self.mode != "save":
            return None
        p = Path(self.target)
        return p if p.suffix == ".rrd" else p / f"{trial_id}.rrd"

    def open(self, trial_id: str, trial_index: int = 0, blueprint: Any = None) -> "RerunRecorder | NullRecorder":
        """Open the recording of one trial (``NullRecorder`` when off)."""
        if not self.enabled:
            return NullRecorder()
        import rerun as rr

        rec = rr.RecordingStream(APPLICATION_ID, recording_id=trial_id, make_default=False, make_thread_default=False)
        bp = default_blueprint() if blueprint is None else blueprint
        final = tmp = None
        if self.mode == "save":
            final = self.trial_path(trial_id)
            final.parent.mkdir(parents=True, exist_ok=True)
            # written under a temporary name, renamed on close: a crash never leaves a
            # truncated .rrd under the final name.
            tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}")
            rec.save(tmp, default_blueprint=bp)
        else:
            rec.connect_grpc(self.target, default_blueprint=bp)
        rec.send_recording_name(trial_id)
        return RerunRecorder(rec, trial_index, final, tmp)

    def __str__(self) -> str:
        return self.mode if not self.target else f"{self.mode}:{self.target}"


def parse_rerun_arg(value: str | None) -> RerunSink:
    """Parse ``off|save:PATH|spawn|connect:ADDRESS`` (``None``/empty = off)."""
    if value is None or value.strip() in ("", "off"):
        return RerunSink()
    v = value.strip()
    if v == "spawn":
        return RerunSink("spawn")
    mode, sep, target = v.partition(":")
    if sep and mode == "save" and target:
        return RerunSink("save", str(Path(target).expanduser()))
    if sep and mode == "connect" and target:
        if "://" not in target:
            host, _, port = target.rpartition(":")
            if not host or not port.isdigit():
                raise ConfigError("--rerun", value, _ALLOWED)
            target = f"rerun+http://{host}:{port}/proxy"
        return RerunSink("connect", target)
    raise ConfigError("--rerun", value, _ALLOWED)


def add_rerun_argument(parser: argparse.ArgumentParser) -> None:
    """Add the shared ``--rerun`` option (used by ``campaign run`` and ``demo``)."""
    parser.add_argument(
        "--rerun", default="off", metavar="off|save:PATH|spawn|connect:ADDRESS",
        help="Rerun output, one recording per trial (default off). save:DIR writes DIR/<trial_id>.rrd",
    )


def default_blueprint():
    """3D view of the world, force/torque plots, estimator and controller plots, OCT views."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="sensors/ft", name="force / torque"),
                rrb.TimeSeriesView(origin="ground_truth", name="ground truth"),
                rrb.TimeSeriesView(origin="estimator", name="estimator"),
                rrb.TimeSeriesView(origin="controller", name="controller"),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="oct/bscan", name="OCT B-scan"),
                rrb.TensorView(origin="oct/volume", name="OCT volume"),
            ),
            column_shares=[3, 2, 2],
        ),
        collapse_panels=False,
    )


def _rotation_quat_xyzw(rot) -> np.ndarray | None:
    """Rotation given as a 3x3 matrix or a MuJoCo-order (w, x, y, z) quaternion -> Rerun (x, y, z, w)."""
    if rot is None:
        return None
    r = np.asarray(rot, dtype=float)
    if r.shape == (4,):
        return np.array([r[1], r[2], r[3], r[0]])
    if r.shape != (3, 3):
        raise ValueError(f"rotation must be a 3x3 matrix or a (w, x, y, z) quaternion, got shape {r.shape}")
    # Shepperd's method, robust for all rotations.
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


class NullRecorder:
    """Recorder that does nothing (``--rerun off``); same methods as :class:`RerunRecorder`."""

    enabled = False

    def __getattr__(self, name: str):
        if name.startswith("log_") or name in ("set_time", "close", "flush"):
            return lambda *a, **k: None
        raise AttributeError(name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None


class RerunRecorder:
    """The Rerun recording of one trial. Positions in metres, time in seconds.

    Use as a context manager or call :meth:`close` (which also renames a saved
    ``.rrd`` from its temporary name to its final one).
    """

    enabled = True

    def __init__(self, rec, trial_index: int = 0, final_path: Path | None = None, tmp_path: Path | None = None):
        import rerun as rr

        self._rr = rr
        self.rec = rec
        self.trial_index = int(trial_index)
        self.final_path = final_path
        self._tmp_path = tmp_path
        self._closed = False
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.set_time(0.0)

    # -- time -------------------------------------------------------------------------
    def set_time(self, sim_time: float) -> None:
        """Set the current ``sim_time`` [s] (and the ``trial`` sequence) for row-wise logs."""
        self.rec.set_time("sim_time", duration=float(sim_time))
        self.rec.set_time("trial", sequence=self.trial_index)

    def _indexes(self, t) -> list:
        t = np.asarray(t, dtype=float)
        rr = self._rr
        return [
            rr.TimeColumn("sim_time", duration=t),
            rr.TimeColumn("trial", sequence=np.full(t.shape, self.trial_index, dtype=np.int64)),
        ]

    # -- geometry ---------------------------------------------------------------------
    def log_mesh(self, path: str, vertices, triangles, normals=None, colors=None, static: bool = False) -> None:
        """Triangle mesh: vertices (N, 3) [m], triangles (M, 3) indices, normals (N, 3)."""
        rr = self._rr
        self.rec.log(
            path,
            rr.Mesh3D(
                vertex_positions=np.asarray(vertices, dtype=np.float32),
                triangle_indices=np.asarray(triangles, dtype=np.uint32),
                vertex_normals=None if normals is None else np.asarray(normals, dtype=np.float32),
                vertex_colors=colors,
            ),
            static=static,
        )

    def log_transform(self, path: str, pos, rot=None, static: bool = False) -> None:
        """Pose of ``path`` relative to its parent: position (3,) [m], rotation as 3x3 or (w, x, y, z)."""
        rr = self._rr
        q = _rotation_quat_xyzw(rot)
        self.rec.log(
            path,
            rr.Transform3D(
                translation=np.asarray(pos, dtype=float),
                quaternion=None if q is None else rr.Quaternion(xyzw=q),
            ),
            static=static,
        )

    def log_transforms(self, path: str, t, pos, quat_wxyz=None) -> None:
        """A time series of poses in one call: t (n,) [s], pos (n, 3) [m], quat (n, 4) (w, x, y, z)."""
        rr = self._rr
        kw: dict[str, Any] = {"translation": np.asarray(pos, dtype=float)}
        if quat_wxyz is not None:
            q = np.asarray(quat_wxyz, dtype=float)
            kw["quaternion"] = q[:, [1, 2, 3, 0]]
        self.rec.send_columns(path, indexes=self._indexes(t), columns=rr.Transform3D.columns(**kw))

    def log_sphere(self, path: str, radius: float, static: bool = True) -> None:
        rr = self._rr
        self.rec.log(path, rr.Ellipsoids3D(half_sizes=[[radius] * 3], fill_mode="solid"), static=static)

    def log_box(self, path: str, center, half_size, static: bool = True) -> None:
        rr = self._rr
        self.rec.log(path, rr.Boxes3D(centers=[center], half_sizes=[half_size]), static=static)

    def log_points(self, path: str, points, radii=None, static: bool = False) -> None:
        rr = self._rr
        self.rec.log(path, rr.Points3D(np.asarray(points, dtype=np.float32), radii=radii), static=static)

    # -- signals ----------------------------------------------------------------------
    def log_scalars(self, path: str, t, values, names: tuple[str, ...] | None = None) -> None:
        """Time series: t (n,) [s]; values (n,) to ``path``, or (n, k) to ``path/<names[i]>``."""
        rr = self._rr
        v = np.asarray(values, dtype=float)
        if v.ndim == 1:
            self.rec.send_columns(path, indexes=self._indexes(t), columns=rr.Scalars.columns(scalars=v))
            return
        names = names or (("x", "y", "z") if v.shape[1] == 3 else tuple(str(i) for i in range(v.shape[1])))
        for i, n in enumerate(names):
            self.rec.send_columns(f"{path}/{n}", indexes=self._indexes(t), columns=rr.Scalars.columns(scalars=v[:, i]))

    def log_scalar(self, path: str, value: float) -> None:
        """One scalar at the current ``sim_time``."""
        self.rec.log(path, self._rr.Scalars(float(value)))

    def log_image(self, path: str, image, static: bool = False) -> None:
        """2-D image (H, W) or (H, W, C), e.g. an OCT B-scan (depth x lateral)."""
        self.rec.log(path, self._rr.Image(np.asarray(image)), static=static)

    def log_tensor(self, path: str, tensor, dim_names: tuple[str, ...] | None = None, static: bool = False) -> None:
        """N-d tensor, e.g. an OCT volume (B-scans, A-scans, depth)."""
        self.rec.log(path, self._rr.Tensor(np.asarray(tensor), dim_names=dim_names), static=static)

    def log_text(self, path: str, text: str, level: str = "INFO") -> None:
        self.rec.log(path, self._rr.TextLog(text, level=level))

    # -- lifetime ---------------------------------------------------------------------
    def flush(self) -> None:
        self.rec.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()
        if self._tmp_path is not None and self._tmp_path.exists():
            os.replace(self._tmp_path, self.final_path)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
