"""Step-level core of the seed 000 rig: the PI H-820 hexapod moving the OCT instrument
through the trocar into the gelatin cylinder on the ATI Nano43, under the OCT scanner.

Every physics step runs through :class:`palpsim.env.hexapod.HexapodCore`, the trial kinds'
step path. ``reset(seed, options)`` places the instrument at a random P0 on the undeformed surface
exactly as the ``otte2016_pose_set`` and ``closed_loop_indentation`` trial kinds do (the
tissue-free approach, then :meth:`HexapodRig.touch_lift`), tares the Nano43 there and takes
the reference OCT volume. ``step(delta)`` moves the platform by ``delta`` (3,) [m, robot
coordinates] in a ``move_s`` ramp, holds it for the rest of ``control_period_s``, then takes
one OCT volume and computes its surface features against the reference.

What the agent sees is what the rig's computer sees: the tared Nano43 (mean over the last
``ft_average_s`` of the period), the commanded platform offset from P0 and the OCT
features (the estimator's feature vector, see :data:`OCT_FEATURES`); the FE force and the
true tip go into ``info`` only.

Randomness: ``reset(seed)`` makes one ``numpy.random.Generator`` and spawns one child per
component (P0 draw, Nano43 noise, OCT speckle and noise); the components are created in
``reset``, so the same seed gives the same episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError, SimulationDiverged, check_range

__all__ = ["OCTIndentationConfig", "OCTIndentationCore", "OCTStepResult", "OCT_FEATURES", "OCT_TERMINATION_REASONS"]

OCT_TERMINATION_REASONS = ("force_limit", "max_depth", "workspace", "diverged")
"""Why an episode ends early (``terminated``); running out of time is ``truncated``."""

OCT_FEATURES = "A"
"""The OCT part of the observation: feature set A of :func:`palpsim.estimation.process_sequence`
(Otte 2016 Sec. II-B): the surface elevation change ΔS [m] of the reference (P0) and the
current volume, block-averaged on a 6 x 6 grid over the ROI ahead of the tracked tip
(36 values; an indentation gives ΔS < 0)."""


@dataclass(frozen=True)
class OCTIndentationConfig:
    """Settings of the OCT indentation environment (SI unless a name says ``_mm``/``_um``).

    Attributes:
        E_kpa: gelatin modulus [kPa], one of the seed 000 phantoms (18.1, 38.0, 82.7).
        duration_s: episode length in simulated time after P0 [s]; then ``truncated``.
        control_period_s: time between actions [s] (default 120 ms: the closed loop's period;
            one fast64 volume takes 54 ms of it).
        move_s: ramp of each platform move within the period [s].
        ft_average_s: Nano43 mean at the end of each period [s] (the observation).
        max_increment: largest platform move per action and axis [m] (0.1 mm: seed 000's
            pose spacing).
        workspace_radius: commanded lateral offset from P0 kept within this [m].
        max_height: commanded offset above P0 kept within this [m].
        max_depth: commanded depth below P0 that ends the episode [m] (seed 000 runs to 1 mm;
            beyond ~2 mm the rod's trocar and the OCT ROI leave their ranges, assumed).
        force_limit: FE force on the instrument that ends the episode [N] (the closed loop's
            40 mN safety limit: a stand-in for a hardware limit switch).
        target_force: normal force of the default reward [N] (an example: 10 mN, the closed
            loop's target; seed 000's forces reach ~25 mN).
        start_radius: disc of random P0 locations [m] (seed 000: 1 mm).
        oct_pattern: ``"fast64"`` (64 x 64 A-scans, 128 um) or ``"telesto"`` (128 x 128, 64 um).
        oct_n_xy: A-scans per lateral axis (None: the pattern's); the pitch is scaled so the
            field of view (8.2 mm) stays the same. Smaller volumes are cheaper (tests).
        oct_n_z: depth pixels (None: the pattern's 512).
        oct_offset_y: scan field centre ahead (+y) of the phantom centre [m] (seed 000: 1.5 mm).
        roi_mm: side of the feature ROI ahead of the tip [mm] (seed 000: 60 px x 64 um = 3.84 mm).
        mesh_size_mm: FE element size around the start disc [mm].
        refined_radius_mm: refined region and contact operator radius [mm].
        friction: instrument-gelatin Coulomb coefficient [-].
        noise_scale: Nano43 noise sigma / resolution [-].
        tare_s: Nano43 tare window at P0 [s].
    """

    E_kpa: float = 38.0
    duration_s: float = 2.4
    control_period_s: float = 0.12
    move_s: float = 0.02
    ft_average_s: float = 0.02
    max_increment: float = 0.1e-3
    workspace_radius: float = 1.0e-3
    max_height: float = 0.5e-3
    max_depth: float = 1.5e-3
    force_limit: float = 0.04
    target_force: float = 0.01
    start_radius: float = 1.0e-3
    oct_pattern: str = "fast64"
    oct_n_xy: int | None = None
    oct_n_z: int | None = None
    oct_offset_y: float = 1.5e-3
    roi_mm: float = 3.84
    mesh_size_mm: float = 1.5
    refined_radius_mm: float = 5.0
    friction: float = 0.0
    noise_scale: float = 1.5
    tare_s: float = 0.1

    def __post_init__(self) -> None:
        from ..scenes.oct_indentation import MODULI_KPA

        if float(self.E_kpa) not in MODULI_KPA:
            raise ConfigError("env.E_kpa", self.E_kpa, f"one of {list(MODULI_KPA)} (seed 000 phantoms)")
        check_range("env.duration_s", self.duration_s, 0.0, 600.0, lo_inclusive=False, unit="s")
        check_range("env.control_period_s", self.control_period_s, 0.06, 1.0, unit="s")
        check_range("env.move_s", self.move_s, 1e-3, self.control_period_s - 1e-3, unit="s")
        check_range("env.ft_average_s", self.ft_average_s, 1e-3, self.control_period_s - self.move_s, unit="s")
        check_range("env.max_increment", self.max_increment, 0.0, 0.5e-3, lo_inclusive=False, unit="m")
        check_range("env.workspace_radius", self.workspace_radius, 0.0, 3e-3, unit="m")
        check_range("env.max_height", self.max_height, 0.0, 2e-3, unit="m")
        check_range("env.max_depth", self.max_depth, 0.0, 3e-3, lo_inclusive=False, unit="m")
        check_range("env.force_limit", self.force_limit, 0.0, 0.5, lo_inclusive=False, unit="N")
        check_range("env.target_force", self.target_force, 0.0, self.force_limit, unit="N")
        check_range("env.start_radius", self.start_radius, 0.0, 5e-3, unit="m")
        if self.oct_pattern not in ("fast64", "telesto"):
            raise ConfigError("env.oct_pattern", self.oct_pattern, "'fast64' or 'telesto'")
        if self.oct_n_xy is not None and (not isinstance(self.oct_n_xy, int) or not 16 <= self.oct_n_xy <= 128):
            raise ConfigError("env.oct_n_xy", self.oct_n_xy, "None or an integer in [16, 128] [A-scans]")
        if self.oct_n_z is not None and (not isinstance(self.oct_n_z, int) or not 128 <= self.oct_n_z <= 1024):
            raise ConfigError("env.oct_n_z", self.oct_n_z, "None or an integer in [128, 1024] [pixels]")
        check_range("env.oct_offset_y", self.oct_offset_y, -4e-3, 4e-3, unit="m")
        check_range("env.roi_mm", self.roi_mm, 0.5, 8.0, unit="mm")
        check_range("env.mesh_size_mm", self.mesh_size_mm, 0.3, 3.0, unit="mm")
        check_range("env.refined_radius_mm", self.refined_radius_mm, 2.0, 15.0, unit="mm")
        check_range("env.friction", self.friction, 0.0, 2.0, unit="(dimensionless)")
        check_range("env.noise_scale", self.noise_scale, 0.0, 20.0, unit="(resolution counts)")
        check_range("env.tare_s", self.tare_s, 1e-3, 2.0, unit="s")

    def with_(self, **kw) -> "OCTIndentationConfig":
        return replace(self, **kw)

    def oct_config(self):
        """The scanner configuration (:func:`palpsim.scenes.oct_indentation.oct_config`)."""
        from ..scenes.oct_indentation import oct_config

        c = oct_config(self.oct_pattern, self.oct_offset_y)
        kw = {}
        if self.oct_n_xy is not None:
            fov_x, fov_y = c.n_x * c.pitch_x_um, c.n_y * c.pitch_y_um
            kw.update(n_x=self.oct_n_xy, n_y=self.oct_n_xy, pitch_x_um=fov_x / self.oct_n_xy,
                      pitch_y_um=fov_y / self.oct_n_xy)
        if self.oct_n_z is not None:
            kw["n_z"] = self.oct_n_z
        return c.with_(**kw) if kw else c


@dataclass
class OCTStepResult:
    """One environment step: observation parts (SI) and the two end flags."""

    force: np.ndarray  # (3,) Nano43 force, ATI sensing frame [N] (tared, mean over ft_average_s)
    torque: np.ndarray  # (3,) [N m]
    offset: np.ndarray  # (3,) commanded platform offset from P0, robot coordinates [m]
    oct_features: np.ndarray  # (36,) ΔS blocks [m] (OCT_FEATURES)
    terminated: bool
    truncated: bool
    reason: str
    info: dict = field(default_factory=dict)

    @property
    def normal_force(self) -> float:
        """Push on the phantom [N] (-Fz of the Nano43 under it; >= 0 when pressing)."""
        return float(-self.force[2])

    def observation(self) -> np.ndarray:
        """(45,) float32: force [N], torque [N m], platform offset [m], OCT ΔS features [m]."""
        return np.concatenate([self.force, self.torque, self.offset, self.oct_features]).astype(np.float32)


class OCTIndentationCore:
    """The seed 000 hexapod rig with the OCT instrument, stepped at ``control_period_s``."""

    def __init__(self, config: OCTIndentationConfig | None = None) -> None:
        from ..estimation.pipeline import FEATURE_GRID, n_features
        from ..scenes.oct_indentation import HexapodRig, indentation_simulation
        from ..sensors.ft import get_calibration

        self.config = c = config or OCTIndentationConfig()
        self.sim = indentation_simulation(c.E_kpa, None, c.mesh_size_mm, c.refined_radius_mm, c.friction)
        self.rig = HexapodRig(self.sim.scene)
        self.oct_cfg = c.oct_config()
        self.ft_range = get_calibration("nano43").range  # (6,) full scale [N, N m]
        self.n_features = n_features(OCT_FEATURES)
        # ROI side [px]: roi_mm at the pattern's pitch, to the nearest multiple of the feature grid
        # (fast64: 30 px, telesto: 60 px, as the trial kinds)
        g = FEATURE_GRID
        self.roi_px = g * max(1, int(math.floor(c.roi_mm * 1e3 / self.oct_cfg.pitch_x_um / g + 0.5)))
        dt = self.sim.dt
        self.n_move = max(1, int(round(c.move_s / dt)))
        self.n_period = max(self.n_move + 1, int(round(c.control_period_s / dt)))
        self.n_avg = min(self.n_period - self.n_move, max(1, int(round(c.ft_average_s / dt))))
        self.n_tare = max(1, int(round(c.tare_s / dt)))
        self.ft = None
        self.hexapod = None  # the episode's HexapodCore (the step path, made in reset)
        self.scanner = None
        self.oct_rng = None
        self.P0 = None
        self.offset = np.zeros(3)
        self.ref = None
        self.voxel = None
        self.axes = None
        self.t0 = 0.0
        self._samples: list = []
        self._features = np.zeros(self.n_features)
        self._oct_error = ""
        self._done = True

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None) -> OCTStepResult:
        """Start an episode at a random P0 (``options``: ``{"p0": (x, y) m}`` fixes it, robot
        coordinates), Nano43 tared, reference volume taken."""
        from ..control.trajectories import seed000_library
        from ..robots.hexapod import HexapodPose
        from ..scenes.oct_indentation import APPROACH_CLEARANCE
        from ..sensors.ft import FTSensor
        from ..sensors.oct import OCTScanner
        from .hexapod import HexapodCore

        c = self.config
        options = dict(options or {})
        unknown = set(options) - {"p0"}
        if unknown:
            raise ConfigError("options", sorted(unknown), "keys p0")
        rng = np.random.default_rng(seed)
        p0_rng, ft_rng, oct_rng = rng.spawn(3)
        # a fresh simulation of the cached scene and phantom: mjData at the model's rest state
        self.sim.close()
        self.sim = sim = self._new_sim()
        self.ft = FTSensor("nano43", 1000.0, c.noise_scale, rng=ft_rng)
        self.hexapod = hx = HexapodCore(sim, self.rig, self.ft)
        self.oct_rng = oct_rng
        self.scanner = OCTScanner(self.oct_cfg, rng=oct_rng)
        p0 = seed000_library(p0_rng, step=1e-4, n_poses=1, start_radius=c.start_radius,
                             table=(("downwards", 0.0, 1),))[0].poses[0]
        if "p0" in options:
            xy = np.asarray(options["p0"], float).reshape(2)
            if math.hypot(*xy) > 5e-3:
                raise ConfigError("options.p0", tuple(xy), "within 5 mm of the phantom centre [m]")
            p0 = HexapodPose(float(xy[0]), float(xy[1]), p0.z, p0.u, p0.v, p0.w)
        surface_z = float(sim.phantom_pose()[0][2])
        self._samples = []
        lift = hx.touch_lift(p0, surface_z, APPROACH_CLEARANCE)
        self.P0 = HexapodPose(p0.x, p0.y, p0.z + lift, p0.u, p0.v, p0.w)
        self.offset = np.zeros(3)
        try:
            hx.ramp(self.P0, self.n_move)
            hx.hold(self.n_period + self.n_tare)
            self.ft.tare(self.n_tare)
            self._samples = hx.hold(self.n_avg)
        except SimulationDiverged as exc:
            raise SimulationDiverged(f"OCT indentation env reset: {exc}") from exc
        vol = self._scan()
        self.ref = vol.data
        self.voxel, self.axes = vol.voxel_size, vol.axes  # (y, x, depth), passed on by name
        self._features = np.zeros(self.n_features)
        self._oct_error = ""
        self.t0 = sim.time
        self._done = False
        return self._result(False, False, "", {"lift": float(lift)})

    def step(self, delta) -> OCTStepResult:
        """Move the platform by ``delta`` (3,) [m] (clipped per axis to ``max_increment`` and
        to the workspace), hold, scan."""
        from ..robots.hexapod import HexapodPose, WorkspaceError

        if self._done:
            raise ConfigError("step", "after the episode ended", "reset() first")
        c = self.config
        dlt = np.asarray(delta, float).reshape(3)
        if not np.all(np.isfinite(dlt)):
            raise ConfigError("action", delta, "3 finite values [m]")
        off = self.offset + np.clip(dlt, -c.max_increment, c.max_increment)
        r = math.hypot(off[0], off[1])
        if r > c.workspace_radius:
            off[:2] *= c.workspace_radius / r
        off[2] = min(off[2], c.max_height)
        self.offset = off
        pose = HexapodPose(self.P0.x + off[0], self.P0.y + off[1], self.P0.z + off[2], self.P0.u, self.P0.v, self.P0.w)
        reason, extra = "", {}
        hx = self.hexapod
        try:
            s = hx.ramp(pose, self.n_move) + hx.hold(self.n_period - self.n_move)
            self._samples = s
            true_f = float(np.linalg.norm(self.sim.last.force_on_probe))
            if true_f > c.force_limit:
                reason = "force_limit"
            elif -off[2] > c.max_depth:
                reason = "max_depth"
            else:
                self._features = self._oct_features()
        except WorkspaceError as exc:
            reason, extra = "workspace", {"workspace": str(exc)}
        except SimulationDiverged as exc:
            reason, extra = "diverged", {"diverged": str(exc)}
        terminated = bool(reason)
        truncated = (not terminated) and self.sim.time - self.t0 >= c.duration_s - 1e-9
        self._done = terminated or truncated
        return self._result(terminated, truncated, reason or ("duration" if truncated else ""), extra)

    # ------------------------------------------------------------------ internals
    def _new_sim(self):
        from ..scenes.oct_indentation import indentation_simulation

        c = self.config
        return indentation_simulation(c.E_kpa, None, c.mesh_size_mm, c.refined_radius_mm, c.friction)

    def _scan(self):
        from ..sensors.oct.sim_adapter import scan_simulation

        return scan_simulation(self.sim, self.scanner, rng=self.oct_rng)

    def _oct_features(self) -> np.ndarray:
        """ΔS features of (reference, current volume); zeros where the pipeline finds no tip
        or surface (the reason goes to ``info["oct_error"]``)."""
        from ..estimation import process_sequence

        vol = self._scan()
        self._oct_error = ""
        try:
            sf = process_sequence(np.stack([self.ref, vol.data]), self.voxel, OCT_FEATURES, roi_size=self.roi_px,
                                  axes=self.axes)
        except ConfigError as exc:
            self._oct_error = str(exc)
            return np.zeros(self.n_features)
        x = np.asarray(sf.X[0], float)
        if not np.all(np.isfinite(x)):
            self._oct_error = "non-finite ΔS blocks (set to 0)"
        return np.where(np.isfinite(x), x, 0.0)

    def _ft_mean(self) -> tuple[np.ndarray, np.ndarray]:
        s = self._samples[-self.n_avg:]
        if not s:
            return np.zeros(3), np.zeros(3)
        w = np.array([np.concatenate([x.force, x.torque]) for x in s], float)
        return w[:, :3].mean(axis=0), w[:, 3:].mean(axis=0)

    def _result(self, terminated: bool, truncated: bool, reason: str, extra: dict | None = None) -> OCTStepResult:
        f, tq = self._ft_mean()
        last = self.sim.phantom.last
        sim, o_ph, R_ph = self.sim, *self.sim.phantom_pose()
        info = {
            "t": sim.time - self.t0,
            "depth": float(-self.offset[2]),
            "true_force": np.zeros(3) if last is None else np.asarray(last.force_on_probe, float).copy(),
            "true_indentation": 0.0 if last is None else float(last.max_indentation),
            "tip": R_ph.T @ (self.rig.tip_position(sim.data) - o_ph),
            "reason": reason,
            "oct_error": self._oct_error,
            **(extra or {}),
        }
        return OCTStepResult(f, tq, self.offset.copy(), self._features.copy(), terminated, truncated, reason, info)

    def close(self) -> None:
        self.sim.close()
