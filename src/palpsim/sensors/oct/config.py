"""Validated configuration of the OCT emulator: scanner, optical materials, placement.

Status tags of the defaults follow docs/hardware.md: **C** primary source,
**2H** second-hand, **U**/assumed: our choice, stated with the reason.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ...errors import ConfigError, check_positive, check_range
from . import optics

__all__ = [
    "OCTConfig",
    "OpticalMaterial",
    "SphereRegion",
    "GELATIN_TIO2",
    "CLEAR_GELATIN",
    "PLACEMENTS",
    "OUTPUTS",
]

PLACEMENTS = ("world", "tool", "tool_position")
OUTPUTS = ("db", "uint8")


@dataclass(frozen=True)
class OpticalMaterial:
    """Single-scattering optical properties of one tissue region.

    Attributes:
        name: identifier.
        mu_t_per_mm: attenuation coefficient μ_t [1/mm].
        mu_b_per_mm: effective backscattering coefficient μ_b [1/mm]: the fraction of power
            a layer of unit thickness returns into the detection mode (so a coherence
            length l_c returns μ_b·l_c).
        group_index: n_g, scales the optical path length [-].
        phase_index: n, used by Snell refraction, Fresnel reflection and focal shift [-].
        source: where the numbers come from.
    """

    name: str
    mu_t_per_mm: float
    mu_b_per_mm: float
    group_index: float = 1.40
    phase_index: float = 1.36
    source: str = "user-defined"

    def __post_init__(self) -> None:
        p = f"optical_material.{self.name}"
        check_range(f"{p}.mu_t_per_mm", self.mu_t_per_mm, 0.0, 1e3, unit="1/mm")
        check_range(f"{p}.mu_b_per_mm", self.mu_b_per_mm, 0.0, 1e3, unit="1/mm")
        check_range(f"{p}.group_index", self.group_index, 1.0, 3.0)
        check_range(f"{p}.phase_index", self.phase_index, 1.0, 3.0)

    @property
    def mu_t(self) -> float:
        """μ_t [1/m]."""
        return self.mu_t_per_mm * 1e3

    @property
    def mu_b(self) -> float:
        """μ_b [1/m]."""
        return self.mu_b_per_mm * 1e3


GELATIN_TIO2 = OpticalMaterial(
    "gelatin_tio2",
    mu_t_per_mm=6.0,
    mu_b_per_mm=2.0e-3,
    group_index=1.40,
    phase_index=1.36,
    source=(
        "mu_t 6.0/mm: assumed inside the 4.3-8.5/mm measured for gelatin+TiO2 (Galvez et al., C); "
        "n_g 1.40: assumed mid of 1.32-1.48 (Galvez, C); n 1.36 (Akarcay 2012, C); "
        "mu_b 2e-3/mm assumed: mu_s p(pi) dOmega ~ 5/mm x 0.05/sr x pi NA^2 (g~0.5 TiO2), "
        "giving ~46 dB above a 96 dB noise floor at the surface"
    ),
)

CLEAR_GELATIN = OpticalMaterial(
    "clear_gelatin",
    mu_t_per_mm=0.1,
    mu_b_per_mm=1.0e-5,
    group_index=1.40,
    phase_index=1.36,
    source="assumed: gelatin without TiO2 is nearly transparent at 1300 nm (water absorption ~0.1/mm)",
)


@dataclass(frozen=True)
class SphereRegion:
    """A spherical region (nodule) with its own optics, in the REFERENCE phantom frame.

    Attributes:
        centre: (x, y, z) [m], phantom frame, undeformed.
        radius: [m].
        material: its optical material.
    """

    centre: tuple[float, float, float]
    radius: float
    material: OpticalMaterial = CLEAR_GELATIN

    def __post_init__(self) -> None:
        check_positive("region.radius", self.radius, "m")
        if len(tuple(self.centre)) != 3:
            raise ConfigError("region.centre", self.centre, "three coordinates [m]")


@dataclass(frozen=True)
class OCTConfig:
    """Spectral-domain OCT scanner (Thorlabs Telesto class).

    Scan frame: origin at the centre of the scan field on the image's top plane
    (zero delay, pixel 0), z axis towards the objective (the beam travels along −z),
    x the fast axis (A-scan index i), y the slow axis (B-scan index j). Volumes are
    arrays ``[j, i, k]`` = ``[y, x, depth]``. Depth pixel k is the optical path
    k·``axial_pixel_um``·``axial_scale_index`` below the top plane.

    Attributes (units in the names; SI where no suffix):
        center_wavelength_nm: λ0 [nm]. 1300 nm (Telesto, 2H).
        bandwidth_nm: spectral FWHM Δλ [nm]. 100 nm (2H) -> Δz ≈ 7.5 µm in air.
        n_x, n_y: A-scans along x and y [-]. 128 × 128 (seed 000, C).
        n_z: depth pixels [-]. 512 (seed 000, C).
        pitch_x_um, pitch_y_um: lateral sampling [µm]. 64 µm (seed 000, C).
        axial_pixel_um: displayed depth per pixel [µm]. 5.19 µm (seed 000, C).
        axial_scale_index: refractive index the device software divides the optical path
            by to display depth [-]. 1.33, assumed: 512 × 5.19 µm × 1.33 = 3.53 mm matches
            the Telesto's ~3.5 mm depth range in air (U); set 1.0 if the 5.19 µm were in air.
        numerical_aperture: objective NA (far-field 1/e² half-angle) [-]. 0.055 (LSM03, 2H)
            -> lateral FWHM ≈ 8.9 µm, Rayleigh range ≈ 137 µm.
        focus_depth_um: displayed depth of the focus below the top plane [µm]. 1000 µm,
            assumed (focus just below a surface placed ~100-200 px deep).
        working_distance_mm: objective to focus distance [mm]. 25.1 mm (LSM03, U); only
            used to ignore rigid geoms behind the objective.
        a_scan_rate_hz: A-scan rate [Hz]. 76 kHz, the fastest Telesto mode (5.5-76 kHz, U).
        sensitivity_db: SNR of a perfect reflector at zero delay in focus [dB]. 96 dB,
            assumed: the low end of 96-111 dB (U) since sensitivity falls with A-scan
            rate (10 log10(76/5.5) = 11 dB).
        rolloff_db_per_mm: sensitivity loss per mm of optical path from zero delay
            [dB/mm]. 3 dB/mm, assumed (U: typical spectrometer SD-OCT, ~10 dB over 3.5 mm).
        dynamic_range_db: signal range above the noise floor before saturation [dB];
            also the window of the 8-bit output. 80 dB, assumed.
        output: "db" (float32, dB re a perfect reflector) or "uint8" (noise floor -> 0,
            floor + dynamic range -> 255).
        placement: "world" (scan frame fixed in the world at the offset), "tool" (offset
            in the instrument tip frame, the scan follows the tool pose), "tool_position"
            (follows the tip position, keeps the offset's world orientation).
        frame_position_mm: scan-frame origin in the parent frame [mm].
        frame_rpy_deg: scan-frame roll, pitch, yaw (x-y-z, extrinsic) in the parent [deg].
        tool_site: MuJoCo site giving the tool pose for the "tool" placements.
        refraction: bend rays at the tissue surface (Snell) and shift the focus.
        speckle: multiply the tissue signal by the material-attached scatterer field.
        noise: add the complex Gaussian noise floor.
        rigid_reflectance: diffuse reflectance of rigid geoms (the 3D-printed instrument)
            [-]. 0.01, assumed (rough polymer, Fresnel of n 1.5 is 0.04).
        rigid_mu_t_per_mm, rigid_mu_b_per_mm, rigid_group_index: subsurface scattering of
            rigid geoms; 10/mm, 0.05/mm, 1.5 assumed (bright, opaque resin).
        displacement_samples: material-coordinate samples of the displacement field per
            A-scan (linear in between) [-]. 17, assumed (≈ 0.16 mm apart in tissue).
        displacement_iterations: fixed-point iterations of X = x − u(X) [-].
        geom_groups: MuJoCo geom groups the rays see.
        exclude_body: MuJoCo body whose geoms the rays ignore (the phantom's own visual
            surface); "" for none.
        max_memory_mb: memory limit of one volume's working arrays [MiB].
    """

    center_wavelength_nm: float = 1300.0
    bandwidth_nm: float = 100.0
    n_x: int = 128
    n_y: int = 128
    n_z: int = 512
    pitch_x_um: float = 64.0
    pitch_y_um: float = 64.0
    axial_pixel_um: float = 5.19
    axial_scale_index: float = 1.33
    numerical_aperture: float = 0.055
    focus_depth_um: float = 1000.0
    working_distance_mm: float = 25.1
    a_scan_rate_hz: float = 76e3
    sensitivity_db: float = 96.0
    rolloff_db_per_mm: float = 3.0
    dynamic_range_db: float = 80.0
    output: str = "db"
    placement: str = "world"
    frame_position_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tool_site: str = "probe_site"
    refraction: bool = True
    speckle: bool = True
    noise: bool = True
    rigid_reflectance: float = 0.01
    rigid_mu_t_per_mm: float = 10.0
    rigid_mu_b_per_mm: float = 0.05
    rigid_group_index: float = 1.5
    displacement_samples: int = 17
    displacement_iterations: int = 2
    geom_groups: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    exclude_body: str = "phantom_body"
    max_memory_mb: float = 2048.0

    def __post_init__(self) -> None:
        validate_config(self)

    # ---- presets -----------------------------------------------------------------
    @classmethod
    def telesto(cls, **kw) -> "OCTConfig":
        """The seed 000 volume: 128 × 128 × 512, 64 µm × 64 µm × 5.19 µm."""
        return cls(**kw)

    @classmethod
    def fast64(cls, **kw) -> "OCTConfig":
        """64 × 64 A-scans at 128 µm pitch (same field of view) for closed-loop use."""
        return cls(**{"n_x": 64, "n_y": 64, "pitch_x_um": 128.0, "pitch_y_um": 128.0, **kw})

    @classmethod
    def bscan(cls, **kw) -> "OCTConfig":
        """One B-scan of 128 A-scans along x."""
        return cls(**{"n_y": 1, **kw})

    def with_(self, **kw) -> "OCTConfig":
        """Copy with fields replaced (validated again)."""
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    # ---- derived quantities (SI) -------------------------------------------------
    @property
    def wavelength(self) -> float:
        return self.center_wavelength_nm * 1e-9

    @property
    def bandwidth(self) -> float:
        return self.bandwidth_nm * 1e-9

    @property
    def pitch(self) -> tuple[float, float]:
        """(x, y) A-scan spacing [m]."""
        return self.pitch_x_um * 1e-6, self.pitch_y_um * 1e-6

    @property
    def axial_pixel(self) -> float:
        """Displayed depth per pixel [m]."""
        return self.axial_pixel_um * 1e-6

    @property
    def axial_opl_per_px(self) -> float:
        """Optical path (air-equivalent) per depth pixel [m]."""
        return self.axial_pixel_um * 1e-6 * self.axial_scale_index

    @property
    def imaging_depth_opl(self) -> float:
        """Optical path covered by the depth axis [m]."""
        return self.n_z * self.axial_opl_per_px

    @property
    def focus_opl(self) -> float:
        """Optical path of the focus below the top plane [m]."""
        return self.focus_depth_um * 1e-6 * self.axial_scale_index

    @property
    def axial_resolution_air(self) -> float:
        """Coherence-gate FWHM in air [m]."""
        return optics.axial_resolution(self.wavelength, self.bandwidth)

    @property
    def lateral_resolution(self) -> float:
        return optics.lateral_resolution(self.wavelength, self.numerical_aperture)

    @property
    def rayleigh_range_air(self) -> float:
        return optics.rayleigh_range(self.wavelength, self.numerical_aperture)

    @property
    def noise_floor(self) -> float:
        """Mean noise intensity re a perfect reflector [-]."""
        return 10.0 ** (-self.sensitivity_db / 10.0)

    @property
    def n_ascans(self) -> int:
        return self.n_x * self.n_y

    @property
    def acquisition_time(self) -> float:
        """Time the real device needs for the pattern [s] (fly-back ignored)."""
        return self.n_ascans / self.a_scan_rate_hz

    def frame_offset_matrix(self) -> np.ndarray:
        """4×4 pose of the scan frame in its parent (world or tool) [m]."""
        r, p, y = (math.radians(a) for a in self.frame_rpy_deg)
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        T = np.eye(4)
        T[:3, :3] = rz @ ry @ rx
        T[:3, 3] = np.asarray(self.frame_position_mm, dtype=float) * 1e-3
        return T

    def working_bytes(self) -> int:
        """Bytes of the working arrays of one volume (float32 intensity + output)."""
        per_voxel = 4 + (4 if self.output == "db" else 1)
        return self.n_x * self.n_y * self.n_z * per_voxel


def _check_int(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ConfigError(name, value, f"an integer in [{lo}, {hi}]")
    return int(value)


def validate_config(c: OCTConfig) -> None:
    """Raise :class:`ConfigError` naming the first invalid field of ``c``."""
    p = "oct"
    check_range(f"{p}.center_wavelength_nm", c.center_wavelength_nm, 400.0, 2000.0, unit="nm")
    check_range(f"{p}.bandwidth_nm", c.bandwidth_nm, 1.0, 0.8 * c.center_wavelength_nm, unit="nm")
    _check_int(f"{p}.n_x", c.n_x, 1, 4096)
    _check_int(f"{p}.n_y", c.n_y, 1, 4096)
    _check_int(f"{p}.n_z", c.n_z, 8, 8192)
    check_positive(f"{p}.pitch_x_um", c.pitch_x_um, "um")
    check_positive(f"{p}.pitch_y_um", c.pitch_y_um, "um")
    check_positive(f"{p}.axial_pixel_um", c.axial_pixel_um, "um")
    check_range(f"{p}.axial_scale_index", c.axial_scale_index, 1.0, 2.0)
    check_range(f"{p}.numerical_aperture", c.numerical_aperture, 0.0, 0.5, lo_inclusive=False)
    depth_um = c.n_z * c.axial_pixel_um
    check_range(f"{p}.focus_depth_um", c.focus_depth_um, 0.0, depth_um, unit="um (the depth range, n_z x axial_pixel_um)")
    check_positive(f"{p}.working_distance_mm", c.working_distance_mm, "mm")
    check_positive(f"{p}.a_scan_rate_hz", c.a_scan_rate_hz, "Hz")
    check_range(f"{p}.sensitivity_db", c.sensitivity_db, 20.0, 160.0, unit="dB")
    check_range(f"{p}.rolloff_db_per_mm", c.rolloff_db_per_mm, 0.0, 100.0, unit="dB/mm")
    check_range(f"{p}.dynamic_range_db", c.dynamic_range_db, 10.0, 160.0, unit="dB")
    if c.output not in OUTPUTS:
        raise ConfigError(f"{p}.output", c.output, f"one of {OUTPUTS}")
    if c.placement not in PLACEMENTS:
        raise ConfigError(f"{p}.placement", c.placement, f"one of {PLACEMENTS}")
    for name in ("frame_position_mm", "frame_rpy_deg"):
        v = getattr(c, name)
        if len(tuple(v)) != 3 or not all(np.isfinite(np.asarray(v, dtype=float))):
            raise ConfigError(f"{p}.{name}", v, "three finite numbers")
    check_range(f"{p}.rigid_reflectance", c.rigid_reflectance, 0.0, 1.0)
    check_range(f"{p}.rigid_mu_t_per_mm", c.rigid_mu_t_per_mm, 0.0, 1e4, lo_inclusive=False, unit="1/mm")
    check_range(f"{p}.rigid_mu_b_per_mm", c.rigid_mu_b_per_mm, 0.0, 1e4, unit="1/mm")
    check_range(f"{p}.rigid_group_index", c.rigid_group_index, 1.0, 3.0)
    _check_int(f"{p}.displacement_samples", c.displacement_samples, 2, 1024)
    _check_int(f"{p}.displacement_iterations", c.displacement_iterations, 1, 20)
    groups = tuple(c.geom_groups)
    if not all(isinstance(g, (int, np.integer)) and 0 <= g <= 5 for g in groups):
        raise ConfigError(f"{p}.geom_groups", c.geom_groups, "MuJoCo geom groups in 0..5")
    check_positive(f"{p}.max_memory_mb", c.max_memory_mb, "MiB")
    need_mb = c.working_bytes() / 2**20
    if need_mb > c.max_memory_mb:
        raise ConfigError(
            f"{p}.n_x*n_y*n_z",
            (c.n_x, c.n_y, c.n_z),
            f"at most {c.max_memory_mb:g} MiB of working arrays (this pattern needs {need_mb:.0f} MiB; "
            "reduce the pattern or raise oct.max_memory_mb)",
        )
