"""Thin adapter: take an OCT volume of a :class:`palpsim.sim.Simulation`'s current state."""

from __future__ import annotations

import numpy as np

from .config import CLEAR_GELATIN, GELATIN_TIO2, OpticalMaterial, SphereRegion
from .scanner import OCTScanner, OCTVolume, TissueInput, pose_matrix

__all__ = ["scan_simulation", "tissue_from_simulation"]


def tissue_from_simulation(sim, matrix: OpticalMaterial = GELATIN_TIO2,
                           nodule_material: OpticalMaterial = CLEAR_GELATIN) -> TissueInput | None:
    """Tissue input from the simulation's phantom (None if the scene has no tissue).

    Surface: ``sim.surface()`` (phantom frame, with reference vertices); pose: the
    ``phantom_body`` frame; displacement: ``sim.phantom.displacement(X)`` if the phantom
    provides it (reference points -> displacement [m]), else the surface-only model
    (each A-scan's column moves with its surface point).
    """
    if getattr(sim, "phantom", None) is None:
        return None
    s = sim.surface()
    bid = sim._ph_body
    pose = pose_matrix(sim.data.xpos[bid], sim.data.xmat[bid])
    disp = getattr(sim.phantom, "displacement", None)
    spec = getattr(sim.phantom, "spec", None) or getattr(sim.scene, "phantom", None)
    regions = tuple(
        SphereRegion(tuple(n.centre), 0.5 * n.diameter, nodule_material) for n in getattr(spec, "nodules", ())
    )
    return TissueInput(s.vertices, s.triangles, pose, disp if callable(disp) else None, s.normals,
                       s.reference, matrix, regions)


def scan_simulation(sim, scanner: OCTScanner, *, scan_pose=None, matrix: OpticalMaterial = GELATIN_TIO2,
                    rng: np.random.Generator | None = None) -> OCTVolume:
    """One volume of ``sim``'s current state, stamped with ``sim.time``.

    The scan frame: ``scan_pose`` if given; for the "world" placement the scene's
    ``extras["oct_frame"]`` site (if any) times the configured offset; the ``tool``
    placements read the site ``config.tool_site`` from ``sim.data``.
    """
    tissue = tissue_from_simulation(sim, matrix)
    site = getattr(sim.scene, "extras", {}).get("oct_frame")
    if scan_pose is None and scanner.config.placement == "world" and site:
        import mujoco

        sid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid >= 0:
            # the scene's oct_frame has +z along the beam (down); ours has +z towards the
            # objective: rotate by pi about x, then apply the configured offset
            flip = np.diag([1.0, -1.0, -1.0, 1.0])
            scan_pose = pose_matrix(sim.data.site_xpos[sid], sim.data.site_xmat[sid]) @ flip @ \
                scanner.config.frame_offset_matrix()
    return scanner.scan(tissue, sim.model, sim.data, scan_pose=scan_pose, time=sim.time, rng=rng)
