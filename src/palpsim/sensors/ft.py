"""ATI six-axis force/torque sensor models (Nano17, Nano43, Mini40).

The model turns the true wrench at the sensing frame (from MuJoCo ``force`` and
``torque`` sensors at the sensing-frame site, see :class:`palpsim.scene.FTMount`) into
what an ATI Net F/T box would stream:

    true wrench (held between physics steps, sampled at k / rate_hz)
      -> + bias -> + Gaussian noise -> saturation flag + rail -> quantisation
      -> - tare -> tool transform -> optional causal moving average

Conventions (all SI inside: N, N·m, m, s):

- **ATI convention**: the reported wrench is the load applied to the sensor's *tool
  side* by whatever is attached to it, expressed in the sensing frame, torque about the
  sensing-frame origin. Pressing down on the tool plate along -z reads Fz < 0.
- **MuJoCo convention** (checked on MuJoCo 4.0.1, see ``tests/test_ft.py``): a
  ``force`` / ``torque`` sensor on a site reports the wrench that the *parent* body
  exerts on the *child subtree* that carries the site, expressed in the site frame,
  torque about the site. A 2 kg body resting on its parent reads Fz = +19.62 N.
  :func:`mujoco_to_ati` converts: when the site's body is the tool side (the usual
  case: phantom on the sensor, tool on the robot flange) ATI = -MuJoCo.
- **Saturation**: a reading whose magnitude exceeds the calibrated range on an axis is
  reported *at the range limit* (the rail, as a saturated transducer channel does) and
  flagged in :attr:`FTSample.saturated`; it is never clipped without the flag.
  Saturation is judged on the raw sensing-frame reading (bias and noise included,
  before tare and tool transform) because that is what the strain gauges see.
- **Timing**: samples are emitted on the grid t_k = k / rate_hz (k integer), from the
  first grid point at or after the first call, independently of the physics step.
  The physics wrench is zero-order held: a sample at t_k uses the wrench of the last
  physics call at time <= t_k.

Calibration data: ``docs/hardware.md`` (ATI table, Dz row, Mini40 noise row);
statuses C / 2H / U as defined there. Where a resolution is not in the specs it is
*assumed* as range / counts with the counts of the Mini40 SI-40-2 row (see
:data:`ASSUMED_COUNTS`), and marked ``resolution_status="assumed"``.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass, field

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigError, check_range
from ._ft_kernel import emit as _emit_kernel
from ._ft_kernel import smooth as _smooth_kernel

__all__ = [
    "ATICalibration",
    "CALIBRATIONS",
    "MODEL_ALIASES",
    "ASSUMED_COUNTS",
    "MAX_RATE_HZ",
    "DEFAULT_NOISE_SCALE",
    "FTSample",
    "ToolTransform",
    "FTSensor",
    "get_calibration",
    "sensing_offset",
    "quantise",
    "moving_average",
    "transform_wrench",
    "mujoco_to_ati",
    "mujoco_to_ati_wrench",
    "sensing_to_mounting_face",
    "measure",
]

MAX_RATE_HZ = 7000.0
"""Highest Net F/T output rate [Hz] (docs/hardware.md: "Net F/T streams up to 7000 Hz", C)."""

DEFAULT_NOISE_SCALE = 1.5
"""Noise σ / resolution [-]. Specs: Mini40 SI-40-2 static noise at 1 kHz is 1.2–2.2 ×
resolution (2H); 1.5 gives σ Fx,Fy = 0.015 N, Fz = 0.030 N, inside the measured
0.013–0.017 N and 0.026–0.030 N."""

ASSUMED_COUNTS: dict[str, float] = {"fxy": 4000.0, "fz": 6000.0, "torque": 8000.0}
"""Assumed full-range / resolution [counts] where the specs give no resolution.

Assumed: the two calibrations with a (2H) resolution give Fx,Fy / Fz / T counts of
3840 / 5440 / 7680 (Nano17 SI-12-0.12) and 4000 / 6000 / 8000 (Mini40 SI-40-2); ATI
resolutions scale with the range, so we take the Mini40 counts."""


@dataclass(frozen=True)
class ATICalibration:
    """One ATI calibration (a sensor model with one range set).

    Attributes:
        key: calibration key, e.g. ``"nano17_si_12_0.12"``.
        model: sensor model, ``"nano17"`` | ``"nano43"`` | ``"mini40"``.
        force_range_N: (3,) full-scale |Fx|, |Fy|, |Fz| [N].
        torque_range_Nm: (3,) full-scale |Tx|, |Ty|, |Tz| [N·m].
        force_resolution_N: (3,) one count on Fx, Fy, Fz [N].
        torque_resolution_Nm: (3,) one count on Tx, Ty, Tz [N·m].
        part: the part model under ``models/`` (``ati_nano17`` ...) whose site ``sensing``
            holds the sensing-frame origin (the .cal BasicTransform Dz): the one source of
            :attr:`dz_m`.
        mass_kg: sensor mass [kg], None where no source gives it.
        range_status: specs status of the ranges (C / 2H / U).
        resolution_status: specs status of the resolution, or ``"assumed"``.
        sources: where each number comes from.
    """

    key: str
    model: str
    force_range_N: tuple[float, float, float]
    torque_range_Nm: tuple[float, float, float]
    force_resolution_N: tuple[float, float, float]
    torque_resolution_Nm: tuple[float, float, float]
    part: str
    mass_kg: float | None
    range_status: str
    resolution_status: str
    sources: str

    @property
    def dz_m(self) -> float:
        """Sensing-frame origin above the mounting face [m] (.cal BasicTransform Dz): the z of
        site ``sensing`` of the compiled part model :attr:`part` (read once per part)."""
        return sensing_offset(self.part)

    @property
    def range(self) -> NDArray[np.float64]:
        """(6,) full-scale magnitude per axis [N, N, N, N·m, N·m, N·m]."""
        return np.array(self.force_range_N + self.torque_range_Nm, dtype=float)

    @property
    def resolution(self) -> NDArray[np.float64]:
        """(6,) one count per axis [N, N, N, N·m, N·m, N·m]."""
        return np.array(self.force_resolution_N + self.torque_resolution_Nm, dtype=float)


_SPECS = "docs/hardware.md, ATI table"
_DZ_SRC = "Dz: site 'sensing' of the part model (models/<part>/README.md: .cal BasicTransform, C)"


@functools.lru_cache(maxsize=None)
def sensing_offset(part: str) -> float:
    """z [m] of site ``sensing`` in part model ``part`` (``models/<part>/<part>.xml``, compiled):
    the sensing-frame origin above the mounting face. The one source of the sensing offset."""
    import mujoco

    from ..assets import model_path

    m = mujoco.MjSpec.from_file(str(model_path(part))).compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    return float(d.site_xpos[m.site("sensing").id][2])


def _assumed_resolution(fxy: float, fz: float, t: float) -> tuple[tuple, tuple]:
    return (
        (fxy / ASSUMED_COUNTS["fxy"],) * 2 + (fz / ASSUMED_COUNTS["fz"],),
        (t / ASSUMED_COUNTS["torque"],) * 3,
    )


def _cal(
    key: str,
    model: str,
    fxy: float,
    fz: float,
    t_Nm: float,
    res: tuple[tuple, tuple] | None,
    part: str,
    mass_kg: float | None,
    range_status: str,
    resolution_status: str,
    note: str,
) -> ATICalibration:
    fres, tres = res if res is not None else _assumed_resolution(fxy, fz, t_Nm)
    return ATICalibration(
        key=key,
        model=model,
        force_range_N=(fxy, fxy, fz),
        torque_range_Nm=(t_Nm,) * 3,
        force_resolution_N=tuple(float(v) for v in fres),
        torque_resolution_Nm=tuple(float(v) for v in tres),
        part=part,
        mass_kg=mass_kg,
        range_status=range_status,
        resolution_status=resolution_status,
        sources=f"{_SPECS} ({note}); {_DZ_SRC}",
    )


CALIBRATIONS: dict[str, ATICalibration] = {
    c.key: c
    for c in (
        _cal("nano17_si_12_0.12", "nano17", 12.0, 17.0, 0.120,
             ((1 / 320,) * 3, (1 / 64e3,) * 3), "ati_nano17", 9.07e-3, "2H", "2H",
             "ranges and resolution 1/320 N, 1/64 N·mm 2H; mass 9.07 g 2H"),
        _cal("nano17_si_25_0.25", "nano17", 25.0, 35.0, 0.250,
             ((1 / 160,) * 3, (0.250 / ASSUMED_COUNTS["torque"],) * 3), "ati_nano17", 9.07e-3,
             "C", "2H",
             "ranges C; force resolution 1/160 N 2H; torque resolution assumed "
             "range/ASSUMED_COUNTS = 1/32 N·mm; mass 9.07 g 2H"),
        _cal("nano43_si_18_0.25", "nano43", 18.0, 18.0, 0.250, None, "ati_nano43", None,
             "C", "assumed", "ranges C; resolution not in docs/hardware.md: assumed range/ASSUMED_COUNTS"),
        _cal("nano43_si_36_0.5", "nano43", 36.0, 36.0, 0.500, None, "ati_nano43", None,
             "C", "assumed", "ranges C; resolution not in docs/hardware.md: assumed range/ASSUMED_COUNTS"),
        _cal("mini40_si_40_2", "mini40", 40.0, 120.0, 2.0,
             ((1 / 100, 1 / 100, 1 / 50), (1 / 4000,) * 3), "ati_mini40", None, "2H", "2H",
             "ranges and resolution Fxy 1/100 N, Fz 1/50 N, T 1/4000 N·m 2H"),
        _cal("mini40_si_80_4", "mini40", 80.0, 240.0, 4.0, None, "ati_mini40", None,
             "C", "assumed", "ranges C; resolution not in docs/hardware.md: assumed range/ASSUMED_COUNTS"),
    )
}
"""All calibrations by key. Masses of Nano43 and Mini40 are not in the specs (None)."""

MODEL_ALIASES: dict[str, str] = {
    "nano17": "nano17_si_12_0.12",  # seed 001 robot: Nano17 with 1/320 N resolution
    "nano43": "nano43_si_18_0.25",  # assumed: the smaller range suits the seed 000 mN forces
    "mini40": "mini40_si_40_2",  # seed 001 human study; the calibration with a noise row
}
"""Model name -> default calibration key."""


def get_calibration(model: str) -> ATICalibration:
    """Calibration for a key of :data:`CALIBRATIONS` or an alias of :data:`MODEL_ALIASES`.

    Raises:
        ConfigError: unknown name; the message lists every valid name.
    """
    key = MODEL_ALIASES.get(str(model).lower(), str(model).lower())
    try:
        return CALIBRATIONS[key]
    except KeyError:
        raise ConfigError(
            "ft.model", model, f"one of {sorted(MODEL_ALIASES) + sorted(CALIBRATIONS)}"
        ) from None


# ---------------------------------------------------------------- pure functions


def quantise(x: ArrayLike, resolution: ArrayLike) -> NDArray[np.float64]:
    """Round to the nearest multiple of ``resolution`` (ADC counts), per axis.

    Args:
        x: (..., n) values [unit of resolution].
        resolution: (n,) or scalar count size, > 0.
    Returns:
        (..., n) ``resolution * round(x / resolution)`` (ties to even).
    """
    res = np.asarray(resolution, dtype=float)
    if np.any(~(res > 0)):
        raise ConfigError("resolution", resolution, "> 0 on every axis")
    return res * np.round(np.asarray(x, dtype=float) / res)


def moving_average(x: ArrayLike, span: int, mode: str = "causal") -> NDArray[np.float64]:
    """Moving average along axis 0.

    Args:
        x: (N, ...) samples.
        span: window length [samples], >= 1 (``"centred"``: odd).
        mode: ``"causal"``: y[n] = mean(x[max(0, n-span+1) : n+1]) — what a real-time
            filter can do; group delay (span-1)/2 samples once the window is full.
            ``"centred"``: zero-phase, MATLAB ``smooth(x, span)`` semantics (the
            seed 001 "span" wording): y[n] = mean(x[n-h : n+h+1]), h = (span-1)/2,
            with the window shrunk symmetrically near the ends (y[0] = x[0]).
    Returns:
        (N, ...) filtered samples.
    """
    if isinstance(span, bool) or not isinstance(span, (int, np.integer)) or span < 1:
        raise ConfigError("span", span, "an integer >= 1 [samples]")
    if mode not in ("causal", "centred"):
        raise ConfigError("mode", mode, "one of ['causal', 'centred']")
    a = np.asarray(x, dtype=float)
    n = a.shape[0]
    if n == 0:
        return a.copy()
    c = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)], axis=0)
    idx = np.arange(n)
    if mode == "causal":
        lo = np.maximum(0, idx - span + 1)
        hi = idx + 1
    else:
        if span % 2 == 0:
            raise ConfigError("span", span, "an odd integer >= 1 for mode='centred'")
        h = np.minimum.reduce([np.full(n, (span - 1) // 2), idx, n - 1 - idx])
        lo, hi = idx - h, idx + h + 1
    cnt = (hi - lo).reshape((n,) + (1,) * (a.ndim - 1))
    return (c[hi] - c[lo]) / cnt


def transform_wrench(
    force: ArrayLike, torque: ArrayLike, rotation: ArrayLike, translation: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Express a wrench given at frame A's origin, in A, at a point/frame B.

    Args:
        force: (..., 3) force in A [N].
        torque: (..., 3) torque about A's origin, in A [N·m].
        rotation: (3, 3) orientation of B in A (columns = B's axes in A's coordinates).
        translation: (3,) position of B's origin in A [m].
    Returns:
        (force_B, torque_B): F_B = Rᵀ F, T_B = Rᵀ (T - r × F) [N], [N·m].
    """
    R = np.asarray(rotation, dtype=float)
    r = np.asarray(translation, dtype=float)
    F = np.asarray(force, dtype=float)
    T = np.asarray(torque, dtype=float)
    if R.shape != (3, 3) or r.shape != (3,):
        raise ConfigError("tool_transform", (R.shape, r.shape), "rotation (3, 3), translation (3,)")
    return F @ R, (T - np.cross(r, F)) @ R


def mujoco_to_ati(
    force: ArrayLike, torque: ArrayLike, site_on: str = "tool_side"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Convert MuJoCo force/torque sensor readings to the ATI convention.

    MuJoCo reports the wrench the parent body applies to the child subtree carrying the
    site (site frame, about the site). ATI reports the load applied to the tool side.

    Args:
        force: (..., 3) MuJoCo ``force`` sensor reading [N].
        torque: (..., 3) MuJoCo ``torque`` sensor reading at the same site [N·m].
        site_on: ``"tool_side"`` if the site's body is the sensor's tool side (the child
            of the mounting side: phantom on the sensor, or tool on a flange-mounted
            sensor) -> ATI = -MuJoCo; ``"mounting_side"`` if the site's body is the
            mounting side and its parent the tool side -> ATI = +MuJoCo.
    Returns:
        (force, torque) in the ATI convention, same frame and reference point.
    """
    s = _ati_sign(site_on)
    return s * np.asarray(force, dtype=float), s * np.asarray(torque, dtype=float)


def mujoco_to_ati_wrench(wrench: ArrayLike, site_on: str = "tool_side") -> NDArray[np.float64]:
    """:func:`mujoco_to_ati` of a (..., 6) wrench (force then torque, e.g. a MuJoCo force
    and a torque sensor at the same site, adjacent in ``sensordata``): one array, the same
    numbers."""
    return _ati_sign(site_on) * np.asarray(wrench, dtype=float)


def _ati_sign(site_on: str) -> float:
    """ATI = sign * MuJoCo for the site's side (see :func:`mujoco_to_ati`)."""
    if site_on not in ("tool_side", "mounting_side"):
        raise ConfigError("site_on", site_on, "one of ['tool_side', 'mounting_side']")
    return -1.0 if site_on == "tool_side" else 1.0


def sensing_to_mounting_face(
    force: ArrayLike, torque: ArrayLike, dz_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Move a sensing-frame wrench to the mounting face, ``dz_m`` [m] below along -z."""
    return transform_wrench(force, torque, np.eye(3), np.array([0.0, 0.0, -float(dz_m)]))


def measure(
    calibration: ATICalibration,
    wrench: ArrayLike,
    rng: np.random.Generator,
    noise_sigma: ArrayLike | None = None,
    bias: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Raw transducer readings for true wrenches (vectorised core of :class:`FTSensor`).

    reading = quantise(clip(w + bias + noise, ±range)); ``saturated`` flags the axes
    whose unclipped value exceeded the range (the reading is then the rail value).

    Args:
        calibration: the sensor calibration.
        wrench: (..., 6) true sensing-frame wrench, ATI convention [N, N·m].
        rng: the randomness (one standard normal draw per axis and sample, in order).
        noise_sigma: (6,) σ [N, N·m]; default 1.5 × resolution.
        bias: (6,) zero offset [N, N·m]; default 0.
    Returns:
        (readings (..., 6), saturated (..., 6) bool).
    """
    w = np.asarray(wrench, dtype=float)
    if w.shape[-1:] != (6,):
        raise ConfigError("wrench", f"array of shape {w.shape}", "shape (..., 6) [N, N·m]")
    sig = DEFAULT_NOISE_SCALE * calibration.resolution if noise_sigma is None else np.asarray(noise_sigma, dtype=float)
    return _measure(calibration, w, rng, sig, 0.0 if bias is None else np.asarray(bias, dtype=float))


def _measure(calibration: ATICalibration, w, rng, sigma, bias):
    """Core of :func:`measure` on validated inputs (also the sensor's per-sample path):
    one standard normal draw per axis and sample, clip to the range, quantise."""
    return _measure_arrays(calibration.range, calibration.resolution, w, rng, sigma, bias)


def _measure_arrays(lim, res, w, rng, sigma, bias):
    """:func:`_measure` with the calibration's range and resolution as (6,) arrays
    (a sensor keeps them: the properties build new arrays on every access)."""
    raw = w + bias + sigma * rng.standard_normal(w.shape)
    sat = np.abs(raw) > lim
    return res * np.rint(np.minimum(np.maximum(raw, -lim), lim) / res), sat  # rint = np.round(., 0)


# ---------------------------------------------------------------- stateful sensor


@dataclass(frozen=True)
class ToolTransform:
    """Rigid transform from the sensing frame to the reporting (tool) frame.

    Attributes:
        rotation: (3, 3) tool-frame axes expressed in the sensing frame [-].
        translation: (3,) tool-frame origin in the sensing frame [m].
    """

    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=float)
        r = np.asarray(self.translation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ConfigError("tool_transform.rotation", self.rotation, "a proper rotation matrix (3, 3)")
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ConfigError("tool_transform.translation", self.translation, "3 finite values [m]")
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", r)

    @property
    def is_identity(self) -> bool:
        return bool(np.array_equal(self.rotation, np.eye(3)) and not self.translation.any())

    def apply(self, force: ArrayLike, torque: ArrayLike) -> tuple[NDArray, NDArray]:
        """See :func:`transform_wrench`."""
        return transform_wrench(force, torque, self.rotation, self.translation)


@dataclass(frozen=True)
class FTSample:
    """One emitted sensor sample.

    Attributes:
        t: sample time, exactly k / rate_hz [s].
        k: sample index on the sensor's grid [-].
        force: (3,) reported force [N] (tool frame, tared, filtered if configured).
        torque: (3,) reported torque [N·m].
        saturated: (6,) True where the raw reading exceeded the range on that axis
            (Fx, Fy, Fz, Tx, Ty, Tz) and was reported at the rail.
    """

    t: float
    k: int
    force: NDArray[np.float64]
    torque: NDArray[np.float64]
    saturated: NDArray[np.bool_]

    @property
    def wrench(self) -> NDArray[np.float64]:
        """(6,) [Fx, Fy, Fz, Tx, Ty, Tz] [N, N·m]."""
        return np.concatenate([self.force, self.torque])

    @property
    def any_saturated(self) -> bool:
        return bool(self.saturated.any())


class FTSensor:
    """A stateful ATI sensor fed with the true sensing-frame wrench every physics step.

    Args:
        model: calibration key or model alias (see :func:`get_calibration`).
        rate_hz: output rate [Hz], (0, 7000].
        noise_scale: Gaussian noise σ per axis as a multiple of its resolution [-], >= 0.
        noise_sigma: optional (6,) absolute σ [N, N·m] overriding ``noise_scale``.
        filter_span: causal moving-average span [samples] or None (seed 001: 21 at 1 kHz).
        tool_transform: reporting frame relative to the sensing frame.
        bias: (6,) constant zero offset of the unloaded sensor [N, N·m].
        rng: the only source of randomness.
        time_tol_s: a physics time within this of a grid point counts as that point [s];
            absorbs the round-off of accumulated physics time.
    """

    def __init__(
        self,
        model: str,
        rate_hz: float = 1000.0,
        noise_scale: float = DEFAULT_NOISE_SCALE,
        *,
        rng: np.random.Generator,
        noise_sigma: ArrayLike | None = None,
        filter_span: int | None = None,
        tool_transform: ToolTransform | None = None,
        bias: ArrayLike | None = None,
        time_tol_s: float = 1e-9,
    ) -> None:
        self.calibration = get_calibration(model)
        self._lim_res = (self.calibration.range, self.calibration.resolution)  # (6,) arrays, built once
        self.rate_hz = check_range("ft.rate_hz", rate_hz, 0.0, MAX_RATE_HZ, lo_inclusive=False, unit="Hz")
        if not isinstance(rng, np.random.Generator):
            raise ConfigError("ft.rng", rng, "a numpy.random.Generator")
        self.rng = rng
        res = self.calibration.resolution
        if noise_sigma is None:
            self.noise_sigma = check_range("ft.noise_scale", noise_scale, 0.0) * res
        else:
            s = np.asarray(noise_sigma, dtype=float)
            if s.shape != (6,) or np.any(~(s >= 0)) or not np.all(np.isfinite(s)):
                raise ConfigError("ft.noise_sigma", noise_sigma, "6 finite values >= 0 [N, N·m]")
            self.noise_sigma = s
        if filter_span is not None and (
            isinstance(filter_span, bool) or not isinstance(filter_span, (int, np.integer)) or filter_span < 1
        ):
            raise ConfigError("ft.filter_span", filter_span, "None or an integer >= 1 [samples]")
        self.filter_span = None if filter_span is None else int(filter_span)
        if tool_transform is not None and not isinstance(tool_transform, ToolTransform):
            raise ConfigError("ft.tool_transform", tool_transform, "a ToolTransform or None")
        self.tool_transform = tool_transform or ToolTransform()
        self._tool_identity = self.tool_transform.is_identity
        b = np.zeros(6) if bias is None else np.asarray(bias, dtype=float)
        if b.shape != (6,) or not np.all(np.isfinite(b)):
            raise ConfigError("ft.bias", bias, "6 finite values [N, N·m]")
        self.bias = b
        self.time_tol_s = check_range("ft.time_tol_s", time_tol_s, 0.0, 0.5 / self.rate_hz, unit="s")
        self.reset()

    @property
    def period_s(self) -> float:
        """Sample period 1 / rate_hz [s]."""
        return 1.0 / self.rate_hz

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Forget time, held wrench, tare, filter history and saturation count (the
        :class:`palpsim.sensors.Sensor` reset); with ``rng``, draw the noise from that
        stream from now on (the sensor's own, spawned by the trial or environment core)."""
        if rng is not None:
            if not isinstance(rng, np.random.Generator):
                raise ConfigError("ft.rng", rng, "a numpy.random.Generator")
            self.rng = rng
        self._next_k: int | None = None
        self._held: NDArray[np.float64] | None = None
        self._t_last: float = -np.inf
        self.tare_offset = np.zeros(6)
        self._raw_hist: deque[NDArray[np.float64]] = deque(maxlen=1024)
        # moving-average window: a ring of the last filter_span outputs
        self._ring = np.zeros((self.filter_span or 1, 6))
        self._ring_n = 0
        self._ring_sum = np.zeros(6)
        self.n_saturated = 0
        self.latest: FTSample | None = None
        self._z = np.empty(6)  # each sample's six standard normal draws

    def __setstate__(self, state: dict) -> None:
        """Unpickling: a sensor pickled before the noise scratch array existed gets one."""
        self.__dict__.update(state)
        if "_z" not in state:
            self._z = np.empty(6)

    def sample(self, t: float, wrench_sensing_frame: ArrayLike) -> list[FTSample]:
        """Advance to physics time ``t`` [s] with the true wrench at that time.

        Args:
            t: physics time [s], non-decreasing between calls.
            wrench_sensing_frame: (6,) true [F (N), T (N·m)] at the sensing frame in the
                ATI convention (use :func:`mujoco_to_ati` on MuJoCo readings).
        Returns:
            The samples whose grid time falls in (previous call, t]: empty, one or
            several (when rate_hz exceeds the physics rate). :attr:`latest` holds the
            most recent one for a controller reading at its own pace.
        """
        w = wrench_sensing_frame
        if type(w) is not np.ndarray or w.dtype != np.float64:
            w = np.asarray(w, dtype=float)
        # finite: the sum of the six as Python floats (one tolist, not a numpy reduction)
        if w.shape != (6,) or not math.isfinite(sum(w.tolist())):
            raise ConfigError("ft.wrench_sensing_frame", wrench_sensing_frame, "6 finite values [N, N·m]")
        return self._sample_checked(t, w)

    def _sample_checked(self, t: float, w: NDArray[np.float64]) -> list[FTSample]:
        """:meth:`sample` of a wrench already checked: a (6,) float64 array of finite values
        the sensor may keep (``ArmRig.sample_ft`` checks and converts in one compiled call)."""
        t = float(t)
        if not t >= self._t_last:
            raise ConfigError("ft.t", t, f">= previous call time {self._t_last:g} s")
        if self._next_k is None:
            self._next_k = int(np.ceil(t * self.rate_hz - self.time_tol_s * self.rate_hz))
        out: list[FTSample] = []
        rate, t_hi, t_lo = self.rate_hz, t + self.time_tol_s, t - self.time_tol_s
        while True:
            k = self._next_k
            tk = k / rate
            if tk > t_hi:
                break
            value = w if (tk >= t_lo or self._held is None) else self._held
            out.append(self._emit(k, tk, value))
            self._next_k = k + 1
        self._held = w
        self._t_last = t
        return out

    @property
    def samples_held(self) -> int:
        """Raw samples kept for :meth:`tare` (the most recent, up to 1024)."""
        return len(self._raw_hist)

    def tare(self, n_samples: int = 1) -> NDArray[np.float64]:
        """Zero the output on the mean of the last ``n_samples`` raw samples.

        Like the Net F/T "bias" command (seed 001: "forces and torques were biased to
        zero" after placing the phantom). Returns the (6,) tare offset [N, N·m].
        """
        avail = len(self._raw_hist)
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or not 1 <= n_samples <= avail:
            raise ConfigError("ft.tare.n_samples", n_samples, f"an integer in [1, {avail}] (samples so far)")
        self.tare_offset = np.mean(list(self._raw_hist)[-n_samples:], axis=0)
        self._ring_n = 0
        return self.tare_offset.copy()

    def _emit(self, k: int, tk: float, w_true: NDArray[np.float64]) -> FTSample:
        z = self._z  # scratch: read by the kernel only
        self.rng.standard_normal(out=z)  # one draw per axis, in order (= standard_normal(6), as _measure_arrays draws)
        raw, y, sat = np.empty(6), np.empty(6), np.empty(6, dtype=np.bool_)
        span = self.filter_span or 0
        lim, res = self._lim_res
        if self._tool_identity:
            # noise, rail, quantisation, tare and the moving average in one compiled call
            # (sensors/_ft_kernel.py: the numpy arithmetic, bit for bit)
            self.n_saturated += _emit_kernel(w_true, z, lim, res, self.noise_sigma, self.bias, self.tare_offset,
                                             self._ring, self._ring_sum, self._ring_n, span, raw, y, sat)
            if span:
                self._ring_n += 1
        else:
            _emit_kernel(w_true, z, lim, res, self.noise_sigma, self.bias, self.tare_offset,
                         self._ring, self._ring_sum, self._ring_n, 0, raw, y, sat)
            f, tq = self.tool_transform.apply(y[:3], y[3:])
            y = np.concatenate([f, tq])
            if span:  # the same moving average, in the tool frame
                _smooth_kernel(y, self._ring, self._ring_sum, self._ring_n, span)
                self._ring_n += 1
            self.n_saturated += int(sat.any())
        self._raw_hist.append(raw)
        # y is this sample's own array: its halves need no copies
        s = _new_sample(tk, k, y[:3], y[3:], sat)
        self.latest = s
        return s


def _new_sample(t: float, k: int, force, torque, saturated, _new=object.__new__, _cls=FTSample) -> FTSample:
    """``FTSample(t, k, force, torque, saturated)``, the same object (fields in the instance
    dict), without the frozen dataclass's five ``object.__setattr__`` calls (the sensor
    makes one per sample)."""
    s = _new(_cls)
    d = s.__dict__
    d["t"], d["k"], d["force"], d["torque"], d["saturated"] = t, k, force, torque, saturated
    return s
