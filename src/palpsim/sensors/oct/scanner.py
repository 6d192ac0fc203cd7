"""OCT scanner: takes a volume of the current simulation state on demand.

Inputs are plain (mesh arrays, a displacement callable, an optional MjModel/MjData),
so the scanner works with any tissue model; :func:`tissue_from_surface_state` adapts
the phantom's :class:`~palpsim.tissue.types.SurfaceState`.

Per A-scan (telecentric, parallel rays along −z of the scan frame):
1. rays from the objective plane hit the tissue surface mesh (phantom frame) and the
   MuJoCo rigid geoms (world frame); the first hit decides what is seen;
2. at the tissue surface: Fresnel reflection R(θ) coupled back by the Gaussian-mode
   overlap (specular peak), two-way transmission (1 − R)², Snell refraction of the
   ray, focal shift n·(s_f − s_surf);
3. along the refracted ray, material coordinates X (X = x − u(X), fixed point on
   ``displacement_samples`` points per A-scan, linear in between) select the region
   (matrix or nodule) and the speckle value;
4. the kernel (:mod:`.synth`) sums the complex field and writes intensity, then dB.
"""

from __future__ import annotations

import math
import os
import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ...errors import ConfigError
from . import optics
from .config import GELATIN_TIO2, OCTConfig, OpticalMaterial, SphereRegion
from .raycast import SurfaceMesh, cast_rigid, cast_surface
from .speckle import ScattererField, gaussian_table, packed_table
from .synth import LOG2_COEFFS, NEGLIGIBLE_DB, synthesize, to_uint8

__all__ = ["TissueInput", "GroundTruth", "OCTVolume", "VOLUME_AXES", "OCTScanner", "tissue_from_surface_state", "pose_matrix"]

Displacement = Callable[[np.ndarray], np.ndarray]


def pose_matrix(position=(0.0, 0.0, 0.0), rotation=None) -> np.ndarray:
    """4×4 homogeneous pose from a position [m] and a 3×3 rotation (identity if None)."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(position, dtype=float)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, dtype=float).reshape(3, 3)
    return T


@dataclass
class TissueInput:
    """The tissue as the scanner sees it.

    Attributes:
        vertices: (N,3) deformed surface vertices [m], phantom frame.
        triangles: (M,3) vertex indices (counter-clockwise seen from outside).
        pose: 4×4 phantom frame -> world.
        displacement: u(X) (n,3) -> (n,3) [m], reference (material) point -> displacement,
            phantom frame; None: undeformed below the surface.
        normals: (N,3) outward vertex normals or None (computed).
        reference: (N,3) undeformed vertex positions [m] or None (= vertices).
        matrix: optical material of the bulk.
        regions: spherical regions (nodules) in the reference phantom frame.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    displacement: Displacement | None = None
    normals: np.ndarray | None = None
    reference: np.ndarray | None = None
    matrix: OpticalMaterial = GELATIN_TIO2
    regions: tuple[SphereRegion, ...] = ()

    def mesh(self) -> SurfaceMesh:
        return SurfaceMesh.build(self.vertices, self.triangles, self.normals, self.reference)


def tissue_from_surface_state(state, pose=None, displacement: Displacement | None = None,
                              matrix: OpticalMaterial = GELATIN_TIO2, regions=()) -> TissueInput:
    """Adapt a :class:`palpsim.tissue.types.SurfaceState` (phantom frame)."""
    return TissueInput(state.vertices, state.triangles, np.eye(4) if pose is None else np.asarray(pose, float),
                       displacement, state.normals, state.reference, matrix, tuple(regions))


@dataclass
class GroundTruth:
    """What the volume shows, from the geometry (arrays ``[y, x]`` like the volume).

    Attributes:
        surface_depth_px: (ny,nx) tissue surface along each beam, in depth pixels
            (optical path / ``axial_opl_per_px``; = geometric depth, the beam is in air
            above the surface); NaN where the beam misses the tissue.
        surface_depth_m: (ny,nx) geometric distance of the surface below the top plane [m].
        surface_point: (ny,nx,3) surface point, scan frame [m].
        surface_normal: (ny,nx,3) unit surface normal, scan frame, towards the objective.
        instrument_mask: (ny,nx) True where a rigid geom is the first thing the beam hits
            (above the tissue): the instrument and its shadow.
        rigid_depth_px: (ny,nx) optical depth of the first rigid hit [px], NaN where none.
        rigid_geom: (ny,nx) MuJoCo geom id of that hit, -1 where none.
    """

    surface_depth_px: np.ndarray
    surface_depth_m: np.ndarray
    surface_point: np.ndarray
    surface_normal: np.ndarray
    instrument_mask: np.ndarray
    rigid_depth_px: np.ndarray
    rigid_geom: np.ndarray


VOLUME_AXES = ("y", "x", "depth")
"""Axis names of every :class:`OCTVolume`'s ``data``: slow (B-scan index j), fast (A-scan
index i), depth (pixel k); the voxel sizes come in the same order."""


@dataclass
class OCTVolume:
    """One volume: data ``[y, x, depth]`` (:data:`VOLUME_AXES`), metadata (JSON-able) and
    ground truth. Pass it on with its names: ``axes`` and ``voxel_size`` are in the same
    order, ``voxel_size_of(name)`` picks one by name."""

    data: np.ndarray
    metadata: dict
    truth: GroundTruth

    @property
    def axes(self) -> tuple[str, str, str]:
        """Names of the data's axes, ``("y", "x", "depth")``."""
        return tuple(self.metadata.get("axes", VOLUME_AXES))

    @property
    def voxel_size(self) -> tuple[float, float, float]:
        """Voxel size [m] along :attr:`axes` (y, x, depth; depth as displayed)."""
        return tuple(float(v) for v in self.metadata["voxel_size_m"])

    def voxel_size_of(self, axis: str) -> float:
        """Voxel size [m] along the axis called ``axis`` (``"x"``, ``"y"`` or ``"depth"``)."""
        if axis not in self.axes:
            raise ConfigError("axis", axis, f"one of {list(self.axes)}")
        return self.voxel_size[self.axes.index(axis)]

    def intensity(self) -> np.ndarray:
        """Linear intensity re a perfect reflector (float64) from dB or 8-bit data."""
        if self.data.dtype == np.uint8:
            lo, rng = self.metadata["uint8_floor_db"], self.metadata["dynamic_range_db"]
            return 10.0 ** ((lo + self.data.astype(float) * rng / 255.0) / 10.0)
        return 10.0 ** (self.data.astype(np.float64) / 10.0)


# float32 kernel outputs an OCTScanner keeps for reuse (two: a caller holding the last
# volume while it takes the next one still gets a free one)
OUT_POOL = 2


def _stage(st: dict, name: str, t0: float) -> float:
    t = _time.perf_counter()
    st[name] = t - t0
    return t


def _available_bytes() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class OCTScanner:
    """A Telesto-class SD-OCT scanner.

    Args:
        config: scanner configuration.
        rng: ``numpy.random.Generator`` or an int seed. The scatterer fields (speckle) are
            drawn once here; each volume draws its noise from the same generator, so the
            same seed and the same sequence of states give identical volumes.

    One scan at a time per scanner (its generator, caches and reused work buffers are
    its state; use one scanner per thread).
    """

    def __init__(self, config: OCTConfig | None = None, rng: np.random.Generator | int | None = None):
        if rng is None or isinstance(rng, bool):
            # no silent default seed: every random draw comes from a generator (or seed) the caller owns
            raise ConfigError("oct.rng", rng, "a numpy.random.Generator or an int seed")
        self.config = config or OCTConfig()
        avail = _available_bytes()
        need = self.config.working_bytes()
        if avail is not None and need > avail:
            raise ConfigError("oct.n_x*n_y*n_z", (self.config.n_x, self.config.n_y, self.config.n_z),
                              f"a pattern whose {need / 2**20:.0f} MiB fit the {avail / 2**20:.0f} MiB of free memory")
        self._draw(rng)
        # wall time [s] of each stage of the last scan: surface (tissue ray cast, optics),
        # rigid (MuJoCo ray casts), material (coordinates, displacement field), synthesis
        # (kernel, uint8), truth (ground truth, metadata)
        self.last_stage_s: dict[str, float] = {}
        self._consts: dict | None = None
        self._mesh_key: tuple | None = None
        self._mesh: SurfaceMesh | None = None
        self._out_pool: list[np.ndarray] = []  # float32 kernel outputs of earlier volumes (_out_buffer)

    def _draw(self, rng: np.random.Generator | int) -> None:
        """Take ``rng`` as the scanner's stream and draw from it, in this order, the tissue
        scatterer field, the rigid one (same table, its own hash seed) and the noise table."""
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        c = self.config
        lat = c.lateral_resolution
        self._tissue_field = ScattererField(self.rng, (lat, lat, c.axial_resolution_air))
        self._rigid_field = ScattererField(self.rng, (lat, lat, c.axial_resolution_air / c.rigid_group_index),
                                           table=self._tissue_field.table)
        self._noise_table = gaussian_table(self.rng)
        self.n_scans = 0

    def reset(self, rng: np.random.Generator | int | None = None) -> None:
        """Start over (the :class:`palpsim.sensors.Sensor` reset): scan count 0 and, with
        ``rng`` (a Generator or an int seed), that stream as the scanner's: new scatterer
        fields (speckle) and noise table drawn from it exactly as the constructor does, so
        the scanner then equals ``OCTScanner(config, rng)``. Without ``rng`` the fields stay."""
        if rng is None:
            self.n_scans = 0
            return
        if isinstance(rng, bool) or not isinstance(rng, (np.random.Generator, int, np.integer)):
            raise ConfigError("oct.rng", rng, "a numpy.random.Generator or an int seed")
        self._draw(rng)
        self._consts = None  # the packed tables come from the fields

    def _constants(self) -> dict:
        """Per-scanner constants (depend on the config only), built on first use and
        rebuilt if ``self.config`` is replaced."""
        c = self.config
        k = self._consts
        if k is not None and k["config"] is c:
            return k
        dz = c.axial_opl_per_px
        rolloff = optics.rolloff_factor(np.arange(c.n_z) * dz, c.rolloff_db_per_mm * 1e3)
        table = self._tissue_field.table
        sigma = math.sqrt(c.noise_floor) if c.noise else 0.0
        self._consts = k = {
            "config": c,
            "ray_grid": self.ray_grid(),
            "srolloff": np.sqrt(rolloff),
            # both tables packed for the kernel (16-bit re/im per int32, the same values)
            "noise_w": packed_table(self._noise_table),
            # |S| <= sqrt(8) max|table| (Cauchy-Schwarz on the renormalised trilinear sum)
            "field_max": math.sqrt(8.0) * float(np.sqrt(np.max(np.sum(table.astype(np.float64) ** 2, axis=1)))),
            "noise_sigma": sigma,
            # entry 0 repeated at the end: nodes e and e + 1 without wrapping
            "tab": packed_table(table, pad=1),
            "cut": sigma * 10.0 ** (-NEGLIGIBLE_DB / 20.0),
        }
        return k

    def _out_buffer(self, na: int, nz: int) -> np.ndarray:
        """A float32 (na, nz) array for the kernel to overwrite (it writes every voxel).

        The kernel's output of an earlier volume is reused when nothing outside this pool
        refers to it any more (the volume and every view of its data dropped: numpy views
        hold a reference to the array that owns the memory), which saves the first touch of a
        fresh 32 MiB array per volume (~8 ms, page faults). At most :data:`OUT_POOL`
        arrays are kept; a volume still held is never written."""
        pool = self._out_pool
        for i in range(len(pool)):
            # references: the list, the call's argument; any other is a volume or a view
            if pool[i].shape == (na, nz) and sys.getrefcount(pool[i]) <= 2:
                return pool[i]
        buf = np.empty((na, nz), dtype=np.float32)
        pool.append(buf)
        if len(pool) > OUT_POOL:
            del pool[0]
        return buf

    def _surface_mesh(self, tissue: TissueInput) -> SurfaceMesh:
        """The binned mesh of ``tissue``, reused while its arrays hold the same values."""
        arrs = (tissue.vertices, tissue.triangles, tissue.normals, tissue.reference)
        key = self._mesh_key
        if key is not None and all(
            (a is None and b is None) or (a is not None and b is not None and np.shape(a) == b.shape
                                          and np.array_equal(a, b)) for a, b in zip(arrs, key)):
            return self._mesh
        mesh = tissue.mesh()
        self._mesh_key = tuple(None if a is None else np.array(a, copy=True) for a in arrs)
        self._mesh = mesh
        return mesh

    # ---- geometry --------------------------------------------------------------
    def scan_pose(self, model=None, data=None, scan_pose=None, tool_pose=None) -> np.ndarray:
        """4×4 world pose of the scan frame for the configured placement."""
        c = self.config
        if scan_pose is not None:
            return np.asarray(scan_pose, dtype=float)
        off = c.frame_offset_matrix()
        if c.placement == "world":
            return off
        if tool_pose is None:
            if model is None or data is None:
                raise ConfigError("oct.placement", c.placement, "'world', or pass tool_pose or (model, data) with the tool site")
            import mujoco

            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, c.tool_site)
            if sid < 0:
                names = [model.site(i).name for i in range(model.nsite)]
                raise ConfigError("oct.tool_site", c.tool_site, f"one of {names}")
            tool_pose = pose_matrix(data.site_xpos[sid], data.site_xmat[sid])
        tool_pose = np.asarray(tool_pose, dtype=float)
        if c.placement == "tool":
            return tool_pose @ off
        return pose_matrix(tool_pose[:3, 3]) @ off

    def ray_grid(self) -> np.ndarray:
        """(ny*nx, 3) A-scan origins on the top plane, scan frame [m] (row-major [y, x])."""
        c = self.config
        px, py = c.pitch
        x = (np.arange(c.n_x) - 0.5 * (c.n_x - 1)) * px
        y = (np.arange(c.n_y) - 0.5 * (c.n_y - 1)) * py
        X, Y = np.meshgrid(x, y, indexing="xy")
        return np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)

    # ---- acquisition -----------------------------------------------------------
    def scan(self, tissue: TissueInput | None = None, model=None, data=None, *, scan_pose=None,
             tool_pose=None, time: float = 0.0, rng: np.random.Generator | None = None) -> OCTVolume:
        """Acquire one volume of the current state.

        Args:
            tissue: the tissue surface and optics (None: no tissue).
            model, data: MuJoCo model/data for rigid geoms (and the tool site).
            scan_pose: 4×4 world pose of the scan frame, overriding the placement.
            tool_pose: 4×4 world pose of the instrument tip for the "tool" placements.
            time: simulation time stamp [s].
            rng: noise generator for this volume (default: the scanner's).
        """
        c = self.config
        t_wall = _time.perf_counter()
        T_scan = self.scan_pose(model, data, scan_pose, tool_pose)
        Rs, ts = T_scan[:3, :3], T_scan[:3, 3]
        na, nz = c.n_ascans, c.n_z
        dz = c.axial_opl_per_px
        lead = max(c.working_distance_mm * 1e-3 - c.focus_opl, 1e-3)
        K = self._constants()
        o_top = K["ray_grid"] @ Rs.T + ts
        d_w = -Rs[:, 2]
        o_obj = o_top - lead * d_w
        zr_air = c.rayleigh_range_air
        s_f = c.focus_opl
        rolloff_per_m = c.rolloff_db_per_mm * 1e3

        st = {}  # stage wall times [s] (self.last_stage_s)
        t_st = _time.perf_counter()
        # tissue surface
        s_surf = np.full(na, np.inf)
        spec_amp = np.zeros(na)
        spec_phase = np.zeros(na)
        trans2 = np.ones(na)
        dfocus = np.zeros(na)
        J = c.displacement_samples
        Xc = np.zeros((na, 2, 3))  # material coordinates (replaced below where the tissue is hit)
        surf_pt = np.full((na, 3), np.nan)
        surf_n = np.full((na, 3), np.nan)
        materials = [GELATIN_TIO2 if tissue is None else tissue.matrix]
        nod_c = np.zeros((0, 3))
        nod_r2 = np.zeros(0)
        nod_m = np.zeros(0, dtype=np.int64)
        if tissue is not None:
            mat = tissue.matrix
            n_ph = mat.phase_index if c.refraction else 1.0
            for reg in tissue.regions:
                if reg.material not in materials:
                    materials.append(reg.material)
            nod_c = np.array([r.centre for r in tissue.regions], dtype=float).reshape(-1, 3)
            nod_r2 = np.array([r.radius**2 for r in tissue.regions], dtype=float)
            nod_m = np.array([materials.index(r.material) for r in tissue.regions], dtype=np.int64)
            P = np.linalg.inv(np.asarray(tissue.pose, dtype=float))
            Rp, tp = P[:3, :3], P[:3, 3]
            mesh = self._surface_mesh(tissue)
            o_p = o_obj @ Rp.T + tp
            d_p = Rp @ d_w
            hits = cast_surface(mesh, o_p, d_p)
            hit = np.isfinite(hits.t)
            s_m = hits.t - lead
            s_surf[hit] = s_m[hit] / dz
            n_hit = hits.normal[hit]
            cos_i = np.clip(-(n_hit @ d_p), 0.0, 1.0)
            R_F = optics.fresnel_reflectance(cos_i, 1.0, mat.phase_index)
            trans2[hit] = (1.0 - R_F) ** 2
            eta = optics.specular_coupling(np.arccos(cos_i), c.numerical_aperture)
            h = optics.confocal_function(s_m[hit], s_f, zr_air)
            roll = optics.rolloff_factor(np.maximum(s_m[hit], 0.0), rolloff_per_m)
            spec_amp[hit] = np.sqrt(R_F * eta * h * roll)
            spec_phase[hit] = np.mod(4.0 * np.pi / c.wavelength * s_m[hit], 2.0 * np.pi)
            dfocus[hit] = n_ph * (s_f - s_m[hit])
            d_t = refract_rays(d_p, n_hit, 1.0, mat.phase_index) if c.refraction \
                else np.broadcast_to(d_p, n_hit.shape)
            p_max = c.imaging_depth_opl / min(m.group_index for m in materials) + dz
            dpc = p_max / (J - 1)
            x_hit = hits.point[hit]
            ng_min = min(m.group_index for m in materials)
            surf_pt[hit] = (hits.point[hit] - tp) @ Rp  # back to world
            surf_n[hit] = n_hit @ Rp
        else:
            dpc = 1.0
        inv_dpc = 1.0 / dpc

        t_st = _stage(st, "surface", t_st)
        # rigid geoms
        s_rig = np.full(na, np.inf)
        rig_amp = np.zeros(na)
        rig_X0 = np.zeros((na, 3))
        rig_d = np.zeros((na, 3))
        rig_in_tissue = np.zeros(na, dtype=np.bool_)
        rig_geom = np.full(na, -1, dtype=np.int64)
        if model is not None and data is not None:
            import mujoco

            excl = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, c.exclude_body) if c.exclude_body else -1
            rh = cast_rigid(model, data, o_obj, d_w, lead + c.imaging_depth_opl, c.geom_groups, excl)
            rhit = rh.geom >= 0
            rig_geom[rhit] = rh.geom[rhit]
            g_m = rh.dist[rhit] - lead  # geometric depth below the top plane [m]
            ss_m = s_surf[rhit] * dz
            inside = np.isfinite(ss_m) & (g_m > ss_m)
            n_g = materials[0].group_index
            opl = np.where(inside, ss_m + n_g * (g_m - np.where(inside, ss_m, 0.0)), g_m)
            s_px = opl / dz
            s_px[g_m < 0.0] = -1e6  # the beam is blocked above the image: whole A-scan shadowed
            s_rig[rhit] = s_px
            rig_in_tissue[rhit] = inside
            h = optics.confocal_function(opl, s_f, zr_air)
            roll = optics.rolloff_factor(np.maximum(opl, 0.0), rolloff_per_m)
            rig_amp[rhit] = np.sqrt(c.rigid_reflectance * h * roll)
            gid = rh.geom[rhit]
            pw = o_obj[rhit] + rh.dist[rhit, None] * d_w
            gx = data.geom_xpos[gid]
            gR = data.geom_xmat[gid].reshape(-1, 3, 3)
            rig_X0[rhit] = np.einsum("nji,nj->ni", gR, pw - gx)
            rig_d[rhit] = np.einsum("nji,j->ni", gR, d_w)

        t_st = _stage(st, "rigid", t_st)
        # material coordinates, only where the kernel reads them: A-scans that reach the
        # tissue (not shadowed) and samples down to the image bottom (the kernel
        # interpolates between samples j0 and j0 + 1 with j0 = int(path / dpc))
        if tissue is not None and hit.any():
            used = ~(np.isfinite(s_rig[hit]) & (s_rig[hit] < s_surf[hit]))
            path_max = np.maximum(nz - s_surf[hit], 0.0) * dz / ng_min
            j_need = np.minimum(J - 1, (path_max / dpc).astype(np.int64) + 2)
            n_used = int(j_need[used].max()) + 1 if used.any() else 0
            # only the samples the kernel reads (it interpolates inside 0..n_used - 1)
            Xc = self._material_coords(x_hit, d_t, dpc, max(n_used, 2), hits, hit, mesh, tissue.displacement, used)

        t_st = _stage(st, "material", t_st)
        # synthesis
        lc_air = c.axial_resolution_air
        mat_mu_t = np.array([m.mu_t for m in materials])
        mat_ref = np.array([m.mu_b * lc_air / m.group_index for m in materials])
        mat_ng = np.array([m.group_index for m in materials])
        zr_t = zr_air * (materials[0].phase_index if c.refraction else 1.0)
        w_px = lc_air / dz
        psf_a = 2.0 * math.log(2.0) / (w_px * w_px)
        noise_rng = rng if rng is not None else self.rng
        seed_n = int(noise_rng.integers(0, 2**63 - 1))
        tf, rf = self._tissue_field, self._rigid_field
        inv_cell_t = np.array([1.0 / tf.cell[0], 1.0 / tf.cell[1], materials[0].group_index / tf.cell[2]])
        floor_db = -c.sensitivity_db
        top_db = floor_db + c.dynamic_range_db
        out = self._out_buffer(na, nz)
        synthesize(
            out, nz, s_surf, spec_amp, spec_phase, trans2, dfocus, Xc, inv_dpc,
            s_rig, rig_amp, rig_X0, rig_d, rig_in_tissue,
            mat_mu_t, mat_ref, mat_ng, nod_c, nod_r2, nod_m,
            K["srolloff"], dz, zr_t, zr_air, s_f, c.rigid_mu_t_per_mm * 1e3,
            c.rigid_mu_b_per_mm * 1e3 * lc_air / c.rigid_group_index, c.rigid_group_index,
            K["noise_sigma"], tf.table, K["noise_w"], np.uint64(tf.seed), np.uint64(rf.seed),
            np.uint64(seed_n), inv_cell_t, rf.inv_cell, psf_a, c.speckle, c.noise,
            K["field_max"], K["cut"] if c.noise else 0.0, LOG2_COEFFS, top_db, K["tab"],
        )
        vol = out.reshape(c.n_y, c.n_x, nz)
        if c.output == "uint8":
            vol = to_uint8(vol, floor_db, c.dynamic_range_db)

        t_st = _stage(st, "synthesis", t_st)
        # ground truth in the scan frame
        shape = (c.n_y, c.n_x)
        sd = np.where(np.isfinite(s_surf), s_surf, np.nan)
        pt_scan = (surf_pt - ts) @ Rs
        n_scan = surf_n @ Rs
        blocked = np.isfinite(s_rig) & (s_rig < np.where(np.isfinite(s_surf), s_surf, np.inf))
        truth = GroundTruth(
            surface_depth_px=sd.reshape(shape),
            surface_depth_m=(sd * dz).reshape(shape),
            surface_point=pt_scan.reshape(*shape, 3),
            surface_normal=n_scan.reshape(*shape, 3),
            instrument_mask=blocked.reshape(shape),
            rigid_depth_px=np.where(np.isfinite(s_rig), np.maximum(s_rig, -1.0), np.nan).reshape(shape),
            rigid_geom=rig_geom.reshape(shape),
        )
        self.n_scans += 1
        meta = {
            "timestamp_s": float(time),
            "acquisition_time_s": c.acquisition_time,
            "scan_index": self.n_scans - 1,
            "shape": [c.n_y, c.n_x, nz],
            "axes": ["y", "x", "depth"],
            "voxel_size_m": [c.pitch[1], c.pitch[0], c.axial_pixel],
            "axial_opl_per_px_m": dz,
            "scan_pose_world": T_scan.tolist(),
            "phantom_pose_world": None if tissue is None else np.asarray(tissue.pose, float).tolist(),
            "units": "dB re perfect reflector" if c.output == "db" else "uint8",
            "noise_floor_db": floor_db,
            "uint8_floor_db": floor_db,
            "dynamic_range_db": c.dynamic_range_db,
            "noise_seed": seed_n,
            "config": c.to_dict(),
            "materials": [m.__dict__ for m in materials],
            "compute_time_s": _time.perf_counter() - t_wall,
        }
        _stage(st, "truth", t_st)
        self.last_stage_s = st
        return OCTVolume(vol, meta, truth)

    def _material_coords(self, x_hit, d_t, dpc, n_samples: int, hits, hit, mesh: SurfaceMesh, displacement,
                         rows=None) -> np.ndarray:
        """Reference coordinates (n_ascans, n_samples, 3) of the points x = x_hit + j·dpc·d_t
        along the refracted rays of the A-scans ``hit`` (zero elsewhere, never read).

        The surface point's reference position comes from the mesh's reference vertices
        (exact, barycentric); below it X solves x = X + u(X) by fixed-point iteration
        X ← x − u(X) started from the surface displacement (exact for a rigid shift,
        first order in the displacement gradient otherwise). The iteration runs on the
        rays ``rows`` (n_hit,) bool (the others keep the surface shift; the kernel
        never reads them); None: all.

        The iteration runs on a coarse lateral grid (every :data:`COARSE_STRIDE` th
        A-scan in x and y of the scan grid) and the offsets X − x are interpolated
        bilinearly in between, cell by cell where it is smooth: each coarse cell is
        checked at its centre A-scan (solved exactly too), and solved on every A-scan
        where the interpolation misses the centre by more than :data:`COARSE_TOL_M`
        (a second batch), or where a corner or the centre is missing (shadow, edge of
        the tissue; in the first batch).
        """
        c = self.config
        J = int(n_samples)
        hit_idx = np.flatnonzero(hit)
        hrow = np.full(c.n_ascans, -1, dtype=np.int64)  # row of each grid A-scan in x_hit, -1: none
        hrow[hit_idx] = np.arange(len(hit_idx))
        xh = np.ascontiguousarray(x_hit)
        dt = np.ascontiguousarray(d_t)
        X = self._samples_buffer(c.n_ascans, J)
        ref = mesh.reference
        _ray_samples(X, hrow, xh, dt, hits.triangle, hits.bary, mesh.triangles,
                     ref if ref is not None else np.zeros((0, 3)), ref is not None, dpc)
        if displacement is None:
            return X
        r = np.arange(len(hit_idx)) if rows is None else np.flatnonzero(rows)
        if not len(r):
            return X
        ray_of = hit_idx[r]  # grid A-scan of each ray solved

        def solve(sel):
            # the fixed point on the grid A-scans sel, all J samples
            sub_x = _points(xh, dt, hrow, sel, dpc, J).reshape(-1, 3)
            Xf = _gather_rows(X, sel).reshape(-1, 3)
            n_it = c.displacement_iterations
            for it in range(n_it):
                u = np.asarray(displacement(Xf), dtype=float).reshape(-1, 3)
                if it < n_it - 1:
                    Xf = sub_x - u
                else:  # the last iterate straight into X (the same subtraction)
                    _scatter_difference(X, sel, sub_x, np.ascontiguousarray(u))

        row_of = np.full(c.n_ascans, -1, dtype=np.int64)
        row_of[ray_of] = ray_of
        plan = self._coarse_plan_cached(row_of) if COARSE_STRIDE > 1 else None
        if plan is None:
            solve(ray_of)
            return X
        first, corners, weights, cell_of, (cen, cw), n_cells = plan
        solve(first)
        bad = np.ones(n_cells, dtype=np.bool_)
        _check_cells(X, xh, dt, hrow, dpc, cen, cw, bad, COARSE_TOL_M)
        exact = _fill_offsets(X, xh, dt, hrow, dpc, corners, weights, cell_of, bad)
        if len(exact):
            solve(exact)
        return X

    def _samples_buffer(self, na: int, J: int) -> np.ndarray:
        """Scratch (na, J, 3) float64 array of the material coordinates, kept between scans
        (the kernel reads it during the scan only; :func:`_ray_samples` writes every entry)."""
        n = na * J * 3
        buf = getattr(self, "_xc_buf", None)
        if buf is None or buf.size < n:
            buf = self._xc_buf = np.empty(n)
        return buf[:n].reshape(na, J, 3)

    def _coarse_plan_cached(self, row_of: np.ndarray):
        """:func:`_coarse_plan` of the grid A-scans ``row_of`` (n_ascans,), reused while
        the set of A-scans to solve is the same."""
        key = getattr(self, "_plan_key", None)
        if key is not None and key.shape == row_of.shape and np.array_equal(key, row_of):
            return self._plan
        c = self.config
        self._plan = _coarse_plan(row_of.reshape(c.n_y, c.n_x), COARSE_STRIDE, c.n_ascans)
        self._plan_key = row_of.copy()
        return self._plan


def refract_rays(d, n, n1: float, n2: float) -> np.ndarray:
    """:func:`.optics.refract` of one direction ``d`` (3,) at the unit normals ``n`` (k, 3),
    compiled: the same operations in the same order (bit-identical: tests/test_oct.py),
    one pass without the numpy temporaries (issue 19)."""
    out = np.empty((n.shape[0], 3))
    _refract(np.asarray(d, dtype=np.float64), np.ascontiguousarray(n, dtype=np.float64), n1 / n2, out)
    return out


@njit(cache=True)
def _refract(d, n, eta, out):
    # optics.refract: cos_i = -((d0 n0 + d1 n1) + d2 n2), k = 1 - eta^2 (1 - cos_i^2),
    # t = eta d + (eta cos_i - sqrt(max(k, 0))) n where k >= 0, else the reflection
    # d + (2 cos_i) n; then t / sqrt((t0^2 + t1^2) + t2^2)
    for r in range(n.shape[0]):
        ci = -(d[0] * n[r, 0] + d[1] * n[r, 1] + d[2] * n[r, 2])
        k = 1.0 - eta * eta * (1.0 - ci * ci)
        if k >= 0.0:
            f = eta * ci - math.sqrt(k)
            x0 = eta * d[0] + f * n[r, 0]
            x1 = eta * d[1] + f * n[r, 1]
            x2 = eta * d[2] + f * n[r, 2]
        else:
            g = 2.0 * ci
            x0 = d[0] + g * n[r, 0]
            x1 = d[1] + g * n[r, 1]
            x2 = d[2] + g * n[r, 2]
        ln = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        out[r, 0] = x0 / ln
        out[r, 1] = x1 / ln
        out[r, 2] = x2 / ln


@njit(cache=True)
def _points(xh, dt, hrow, sel, dpc, J):
    # the points x = x_hit + j dpc d_t of the grid A-scans sel (len(sel), J, 3)
    out = np.empty((sel.shape[0], J, 3))
    for n in range(sel.shape[0]):
        h = hrow[sel[n]]
        for j in range(J):
            for q in range(3):
                out[n, j, q] = xh[h, q] + j * dpc * dt[h, q]
    return out


@njit(cache=True)
def _ray_samples(X, hrow, xh, dt, tri_of, bary, tris, ref, has_ref, dpc):
    """X[a, j] = x_hit + j dpc d_t - u_surf for the grid A-scans a with a hit (row
    h = hrow[a] of xh, dt), 0 for the others: the fixed point's start. u_surf = x_hit -
    X_hit, X_hit the hit's reference position ((1 - u - w) r0 + u r1 + w r2 of its
    triangle's reference vertices; u_surf = 0 without ``has_ref``), the numpy
    expressions' operations in their order."""
    for a in range(X.shape[0]):
        h = hrow[a]
        if h < 0:
            for j in range(X.shape[1]):
                for q in range(3):
                    X[a, j, q] = 0.0
            continue
        us0 = 0.0
        us1 = 0.0
        us2 = 0.0
        if has_ref:
            f = tri_of[a]
            u = bary[a, 0]
            w = bary[a, 1]
            cw = 1.0 - u - w
            a0, a1, a2 = tris[f, 0], tris[f, 1], tris[f, 2]
            us0 = xh[h, 0] - (cw * ref[a0, 0] + u * ref[a1, 0] + w * ref[a2, 0])
            us1 = xh[h, 1] - (cw * ref[a0, 1] + u * ref[a1, 1] + w * ref[a2, 1])
            us2 = xh[h, 2] - (cw * ref[a0, 2] + u * ref[a1, 2] + w * ref[a2, 2])
        for j in range(X.shape[1]):
            pj = j * dpc
            X[a, j, 0] = xh[h, 0] + pj * dt[h, 0] - us0
            X[a, j, 1] = xh[h, 1] + pj * dt[h, 1] - us1
            X[a, j, 2] = xh[h, 2] + pj * dt[h, 2] - us2


@njit(cache=True)
def _gather_rows(X, sel):
    # X[sel] (len(sel), J, 3), a copy
    out = np.empty((sel.shape[0], X.shape[1], 3))
    for n in range(sel.shape[0]):
        a = sel[n]
        for j in range(X.shape[1]):
            for q in range(3):
                out[n, j, q] = X[a, j, q]
    return out


@njit(cache=True)
def _scatter_difference(X, sel, sub_x, u):
    # X[sel] = (sub_x - u).reshape(len(sel), J, 3)
    J = X.shape[1]
    for n in range(sel.shape[0]):
        a = sel[n]
        for j in range(J):
            p = n * J + j
            for q in range(3):
                X[a, j, q] = sub_x[p, q] - u[p, q]


# Coarse lateral grid of the displacement solve (_material_coords): every COARSE_STRIDE-th
# A-scan in x and y is solved exactly, the offsets X - x in between are interpolated
# bilinearly where the cell's centre A-scan, solved too, lies within COARSE_TOL_M of the
# interpolation (elsewhere every A-scan of the cell is solved).
COARSE_STRIDE = 4
# [m] assumed: 0.2 % of the axial speckle lattice cell (7.46 um / 1.40 = 5.3 um); measured
# on the bench's indentation scene: largest error of an interpolated point 0.064 um
COARSE_TOL_M = 0.01e-6


def _coarse_plan(row_of: np.ndarray, s: int, n_rows: int):
    """Coarse grid of the displacement solve on the scan grid (every ``s``-th A-scan in x
    and y, plus the last row and column).

    ``row_of`` (ny, nx): the A-scan index of each grid A-scan to solve, -1 where none
    (shadow, off the tissue); ``n_rows`` = number of A-scans. Returns None if the grid
    is too small, else (first: A-scans to solve in the first batch, i.e. the grid
    nodes, the cell centres and every A-scan of a cell with a corner or its centre
    missing; corners (n_rows, 4): the A-scans [c00, c10, c01, c11] each interpolated
    A-scan reads, -1 where it is not interpolated; weights (n_rows, 2): (tx, ty);
    cell_of (n_rows,): its cell; (centres (n, 6): centre A-scan, cell, its four corners;
    (n, 2) the centre's weights); number of cells).
    """
    ny, nx = row_of.shape
    if ny < 2 * s or nx < 2 * s:
        return None
    gy = np.unique(np.r_[np.arange(0, ny, s), ny - 1])
    gx = np.unique(np.r_[np.arange(0, nx, s), nx - 1])
    node = row_of[np.ix_(gy, gx)]
    ncx = len(gx) - 1
    cy = np.clip(np.searchsorted(gy, np.arange(ny), side="right") - 1, 0, len(gy) - 2)
    cx = np.clip(np.searchsorted(gx, np.arange(nx), side="right") - 1, 0, ncx - 1)
    ty = (np.arange(ny) - gy[cy]) / (gy[cy + 1] - gy[cy])
    tx = (np.arange(nx) - gx[cx]) / (gx[cx + 1] - gx[cx])
    corner_ok = (node[:-1, :-1] >= 0) & (node[:-1, 1:] >= 0) & (node[1:, :-1] >= 0) & (node[1:, 1:] >= 0)
    my = (gy[:-1] + gy[1:]) // 2
    mx = (gx[:-1] + gx[1:]) // 2
    cen = row_of[np.ix_(my, mx)]
    cell_ok = corner_ok & (cen >= 0)
    is_node = np.zeros((ny, nx), dtype=bool)
    is_node[np.ix_(gy, gx)] = True
    is_cen = np.zeros((ny, nx), dtype=bool)
    is_cen[np.ix_(my, mx)] = cell_ok
    valid = row_of >= 0
    interp = valid & cell_ok[cy[:, None], cx[None, :]] & ~is_node & ~is_cen
    # first: the nodes, the centres and every A-scan of an incomplete cell (one batch)
    first = np.sort(row_of[valid & ~interp])
    rr = row_of[interp]
    Y, Xg = np.nonzero(interp)
    corners = np.full((n_rows, 4), -1, dtype=np.int64)
    corners[rr] = np.stack([node[cy[Y], cx[Xg]], node[cy[Y], cx[Xg] + 1], node[cy[Y] + 1, cx[Xg]],
                            node[cy[Y] + 1, cx[Xg] + 1]], axis=1)
    weights = np.zeros((n_rows, 2))
    weights[rr, 0] = tx[Xg]
    weights[rr, 1] = ty[Y]
    cell_of = np.full(n_rows, -1, dtype=np.int64)
    cell_of[rr] = cy[Y] * ncx + cx[Xg]
    ky, kx = np.nonzero(cell_ok)
    wcx = (mx[kx] - gx[kx]) / (gx[kx + 1] - gx[kx])
    wcy = (my[ky] - gy[ky]) / (gy[ky + 1] - gy[ky])
    centres = np.stack([cen[ky, kx], ky * ncx + kx, node[ky, kx], node[ky, kx + 1], node[ky + 1, kx],
                        node[ky + 1, kx + 1]], axis=1).astype(np.int64)
    cw = np.stack([wcx, wcy], axis=1)
    return first, corners, weights, cell_of, (centres, cw), (len(gy) - 1) * ncx


@njit(cache=True)
def _offset(X, xh, dt, hrow, dpc, a, j, q):
    # X - x of grid A-scan a, sample j, component q
    h = hrow[a]
    return X[a, j, q] - (xh[h, q] + j * dpc * dt[h, q])


@njit(cache=True)
def _check_cells(X, xh, dt, hrow, dpc, cen, cw, bad, tol):
    """bad[cell] = False where the bilinear interpolation of the corner offsets meets
    the cell's centre A-scan (solved) within ``tol`` [m] on every sample."""
    J = X.shape[1]
    for n in range(cen.shape[0]):
        a, cell = cen[n, 0], cen[n, 1]
        tx, ty = cw[n, 0], cw[n, 1]
        err = 0.0
        for j in range(J):
            for q in range(3):
                v = (1.0 - ty) * ((1.0 - tx) * _offset(X, xh, dt, hrow, dpc, cen[n, 2], j, q)
                                  + tx * _offset(X, xh, dt, hrow, dpc, cen[n, 3], j, q)) \
                    + ty * ((1.0 - tx) * _offset(X, xh, dt, hrow, dpc, cen[n, 4], j, q)
                            + tx * _offset(X, xh, dt, hrow, dpc, cen[n, 5], j, q))
                err = max(err, abs(v - _offset(X, xh, dt, hrow, dpc, a, j, q)))
        bad[cell] = err > tol


@njit(cache=True)
def _fill_offsets(X, xh, dt, hrow, dpc, corners, weights, cell_of, bad):
    """X = x + bilinear offsets on the A-scans of good cells (corners[a, 0] >= 0);
    returns the A-scans of bad cells (to solve exactly)."""
    J = X.shape[1]
    n_ex = 0
    exact = np.empty(X.shape[0], dtype=np.int64)
    for a in range(X.shape[0]):
        if corners[a, 0] < 0:
            continue
        if bad[cell_of[a]]:
            exact[n_ex] = a
            n_ex += 1
            continue
        tx, ty = weights[a, 0], weights[a, 1]
        h = hrow[a]
        for j in range(J):
            for q in range(3):
                v = (1.0 - ty) * ((1.0 - tx) * _offset(X, xh, dt, hrow, dpc, corners[a, 0], j, q)
                                  + tx * _offset(X, xh, dt, hrow, dpc, corners[a, 1], j, q)) \
                    + ty * ((1.0 - tx) * _offset(X, xh, dt, hrow, dpc, corners[a, 2], j, q)
                            + tx * _offset(X, xh, dt, hrow, dpc, corners[a, 3], j, q))
                X[a, j, q] = xh[h, q] + j * dpc * dt[h, q] + v
    return exact[:n_ex]
