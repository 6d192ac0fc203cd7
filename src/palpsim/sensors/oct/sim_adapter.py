"""Thin adapter: take an OCT volume of a :class:`palpsim.sim.Simulation`'s current state."""

from __future__ import annotations

import numpy as np

from .config import CLEAR_GELATIN, GELATIN_TIO2, OpticalMaterial, SphereRegion
from .scanner import OCTScanner, OCTVolume, TissueInput, pose_matrix

__all__ = ["scan_simulation", "tissue_from_simulation", "OCT_SCANNER_BODY"]

OCT_SCANNER_BODY = "oct_scanner"  # body of the scanner housing in the scenes (oct_indentation)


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
    bid = sim.phantom_body_id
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

    The scan frame: ``scan_pose`` if given; for the "world" placement the ``oct_frame`` site
    of the scene's rig (``HexapodRigSpec.oct_frame``: the objective, if any) moved along the beam by
    ``working_distance - focus_opl`` to the image's top plane, times the configured
    offset; the ``tool`` placements read the site ``config.tool_site`` from ``sim.data``.
    Rays ignore the scene's ``phantom_body`` when ``config.exclude_body`` is not in the
    model (the scanner's config is replaced by a copy with that body).
    """
    import mujoco

    tissue = tissue_from_simulation(sim, matrix)
    c = scanner.config
    site = getattr(getattr(sim.scene, "rig", None), "oct_frame", None)
    if scan_pose is None and c.placement == "world" and site:
        sid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid >= 0:
            # The scene's oct_frame is the objective (+z along the beam, down); the scan
            # frame is the image's top plane (+z towards the objective). Rotate by pi about
            # x, then move down the beam to the top plane: the focus (focus_opl below the
            # top plane) lies working_distance below the objective, so the top plane is
            # working_distance - focus_opl below it (the scanner's own ray-origin lead).
            flip = np.diag([1.0, -1.0, -1.0, 1.0])
            lead = np.eye(4)
            lead[2, 3] = -(c.working_distance_mm * 1e-3 - c.focus_opl)
            scan_pose = pose_matrix(sim.data.site_xpos[sid], sim.data.site_xmat[sid]) @ flip @ lead @ \
                c.frame_offset_matrix()
    # the rays must ignore the phantom's own visual geom: use the scene's phantom body when
    # the configured exclude_body is not in this model
    ph_body = getattr(sim.scene, "phantom_body", None)
    if (c.exclude_body and ph_body and mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, c.exclude_body) < 0
            and mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, ph_body) >= 0):
        scanner.config = c.with_(exclude_body=ph_body)
    # The scanner's rays start at the objective (working_distance - focus_opl above the top
    # plane), i.e. on the objective housing's own face: hide that housing's geoms (MuJoCo's
    # ray casts skip geoms with rgba alpha 0 and no material) for the scan, then restore.
    m = sim.model
    hidden = []
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, OCT_SCANNER_BODY)
    if bid >= 0:
        hidden = [g for g in range(m.ngeom) if m.geom_bodyid[g] == bid and m.geom_matid[g] < 0]
    alpha = m.geom_rgba[hidden, 3].copy()
    m.geom_rgba[hidden, 3] = 0.0
    try:
        return scanner.scan(tissue, m, sim.data, scan_pose=scan_pose, time=sim.time, rng=rng)
    finally:
        m.geom_rgba[hidden, 3] = alpha
