"""The one stateful simulation object: MuJoCo rigid world + FE tissue phantom.

Coupling, every physics step (explicit, 1 kHz by default):
1. the probe site pose is expressed in the phantom body's frame;
2. the phantom's quasi-static contact solve returns the contact wrench;
3. the wrench on the probe goes to the probe body's ``xfrc_applied`` and the base
   reaction (computed from the FE reaction forces at the bonded base) goes to the
   phantom body's ``xfrc_applied``, so MuJoCo force/torque sensors read it through
   the bodies exactly as on the real rig;
4. ``mj_step``; non-finite state or MuJoCo warnings raise :class:`SimulationDiverged`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .errors import SimulationDiverged
from .scene import Scene
from .tissue.phantom import ContactOptions, Phantom
from .tissue.spec import MeshSpec
from .tissue.types import ContactResult, SurfaceState

__all__ = ["Simulation"]


class Simulation:
    """MuJoCo model/data + phantom + clock.

    Args:
        scene: a composed scene (see :mod:`palpsim.scene`).
        mesh: FE mesh resolution; sites default to the scene's sites of interest.
        contact: contact options (friction, viscoelasticity).
        phantom: an existing :class:`Phantom` to reuse (e.g. across trials).
    """

    def __init__(
        self,
        scene: Scene,
        mesh: MeshSpec | None = None,
        contact: ContactOptions | None = None,
        phantom: Phantom | None = None,
    ) -> None:
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        if phantom is None and scene.phantom is not None:
            mesh = mesh or MeshSpec(sites=tuple(tuple(s) for s in scene.sites_of_interest))
            phantom = Phantom(scene.phantom, scene.probe, mesh, contact)
        self.phantom = phantom
        m = self.model
        self._ph_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, scene.phantom_body)
        self._pr_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, scene.probe_body)
        self._pr_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, scene.probe_site)
        for name, i in (("phantom_body", self._ph_body), ("probe_body", self._pr_body), ("probe_site", self._pr_site)):
            if i < 0:
                raise SimulationDiverged(f"scene {scene.name!r}: {name} {getattr(scene, name)!r} not in the model")
        self.last: ContactResult | None = None
        mujoco.mj_forward(m, self.data)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def probe_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Probe site pose in the phantom frame: (position [m], rotation probe->phantom)."""
        d = self.data
        Rph = d.xmat[self._ph_body].reshape(3, 3)
        pph = d.xpos[self._ph_body]
        Rs = d.site_xmat[self._pr_site].reshape(3, 3)
        ps = d.site_xpos[self._pr_site]
        return Rph.T @ (ps - pph), Rph.T @ Rs

    def phantom_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Phantom frame in the world: (origin [m], rotation phantom->world)."""
        return self.data.xpos[self._ph_body].copy(), self.data.xmat[self._ph_body].reshape(3, 3).copy()

    def displacement(self, points_ref: np.ndarray) -> np.ndarray:
        """Tissue displacement [m] at reference points (n, 3) in the phantom frame.

        Exact on the top surface (P2 nodes, linear interpolation between them); below it
        the surface displacement of the same (x, y) is used, a good approximation within
        the ~2-3 mm OCT imaging depth only where the contact patch is wider than that
        depth (documented limitation; exact interior values need a full FE solve).
        """
        return self.phantom.displacement(points_ref)

    def phantom_to_world(self, points: np.ndarray) -> np.ndarray:
        """Map (n, 3) phantom-frame points to the world frame [m]."""
        R = self.data.xmat[self._ph_body].reshape(3, 3)
        return points @ R.T + self.data.xpos[self._ph_body]

    def step(self, n: int = 1) -> ContactResult | None:
        """Advance ``n`` physics steps; returns the last contact result."""
        m, d = self.model, self.data
        for _ in range(n):
            if self.phantom is not None:
                p, R = self.probe_pose()
                res = self.phantom.step(p, R, self.dt)
                self._apply(res)
                self.last = res
            mujoco.mj_step(m, d)
            self._check()
        return self.last

    def _apply(self, res: ContactResult) -> None:
        d = self.data
        Rph = d.xmat[self._ph_body].reshape(3, 3)
        # probe: force at the probe site, torque about it -> about the body COM
        F = Rph @ res.force_on_probe
        T = Rph @ res.torque_on_probe
        ps = d.site_xpos[self._pr_site]
        d.xfrc_applied[self._pr_body, :3] = F
        d.xfrc_applied[self._pr_body, 3:] = T + _cross(ps - d.xipos[self._pr_body], F)
        # phantom base: the FE reaction wrench (about the phantom origin) -> about its COM
        Fb = Rph @ res.base_force
        Tb = Rph @ res.base_torque
        d.xfrc_applied[self._ph_body, :3] = Fb
        d.xfrc_applied[self._ph_body, 3:] = Tb + _cross(d.xpos[self._ph_body] - d.xipos[self._ph_body], Fb)

    def _check(self) -> None:
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise SimulationDiverged(f"non-finite MuJoCo state at t = {d.time:.6f} s")
        bad = [i for i in range(len(d.warning)) if d.warning[i].number > 0]
        if bad:
            names = [mujoco.mjtWarning(i).name for i in bad]
            raise SimulationDiverged(f"MuJoCo warnings at t = {d.time:.6f} s: {names}")

    def sensor(self, name: str) -> np.ndarray:
        """Raw MuJoCo sensor reading by name (copy)."""
        return self.data.sensor(name).data.copy()

    def surface(self, world: bool = False) -> SurfaceState:
        """Deformed phantom top surface (phantom frame, or world frame if ``world``)."""
        s = self.phantom.surface()
        if world:
            R = self.data.xmat[self._ph_body].reshape(3, 3)
            s = SurfaceState(self.phantom_to_world(s.vertices), s.triangles, s.normals @ R.T, s.pressure,
                             self.phantom_to_world(s.reference))
        return s


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~10x more for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
