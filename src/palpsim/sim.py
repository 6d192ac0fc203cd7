"""The one stateful simulation object: MuJoCo rigid world + FE tissue phantom.

Coupling, every physics step (explicit, 1 kHz by default):
1. the probe site pose is expressed in the phantom body's frame;
2. the phantom's quasi-static contact solve returns the contact wrench;
3. the wrench on the probe goes to the probe body's ``xfrc_applied`` and the base
   reaction (computed from the FE reaction forces at the bonded base) goes to the
   phantom body's ``xfrc_applied``, so MuJoCo force/torque sensors read it through
   the bodies exactly as on the real rig;
4. ``mj_step``, then ``mj_kinematics`` so that poses match the new state; non-finite state
   or MuJoCo warnings raise :class:`SimulationDiverged`.

Threads: the contact kernel's dense solves are ~100 x 100; multi-threaded OpenBLAS on them
costs more in thread hand-off than it saves, and on a loaded 2-core machine 1-2 % of the
steps stalled for 0.2-0.3 s (measured: 10.9 ms mean vs 0.66 ms single-threaded). A
Simulation therefore limits OpenBLAS (numpy's and scipy's, which numba's LAPACK calls use)
to ``blas_threads`` threads while it is open; :meth:`Simulation.close` (or leaving a
``with Simulation(...)`` block) restores the previous limits. MKL (PARDISO, the FE
factorisation) is not touched.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .errors import ConfigError, SimulationDiverged
from .scene import Scene
from .tissue.phantom import ContactOptions, Phantom
from .tissue.surface_phantom import make_phantom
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
        blas_threads: OpenBLAS threads while the simulation is open (default 1, see the
            module docstring); None leaves the process's setting alone.
    """

    def __init__(
        self,
        scene: Scene,
        mesh: MeshSpec | None = None,
        contact: ContactOptions | None = None,
        phantom: Phantom | None = None,
        blas_threads: int | None = 1,
    ) -> None:
        if blas_threads is not None and (isinstance(blas_threads, bool) or not isinstance(blas_threads, int)
                                         or blas_threads < 1):
            raise ConfigError("blas_threads", blas_threads, "None or an integer >= 1")
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        if phantom is None and scene.phantom is not None:
            mesh = mesh or MeshSpec(sites=tuple(tuple(s) for s in scene.sites_of_interest))
            phantom = make_phantom(scene.phantom, scene.probe, mesh, contact)
        self.phantom = phantom
        m = self.model
        self._ph_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, scene.phantom_body)
        self._pr_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, scene.probe_body)
        self._pr_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, scene.probe_site)
        for name, i in (("phantom_body", self._ph_body), ("probe_body", self._pr_body), ("probe_site", self._pr_site)):
            if i < 0:
                kind = "site" if name.endswith("site") else "body"
                raise ConfigError(f"scene.{name}", getattr(scene, name),
                                  f"the name of a {kind} in scene {scene.name!r}'s compiled model")
        self.last: ContactResult | None = None
        mujoco.mj_forward(m, self.data)
        self._blas = _limit_openblas(blas_threads)
        self._surf = None  # (mesh id, reference vertices, R, pos) of the display mesh, on first sync
        self._views = None  # MjData views of the coupled step, bound on its first call

    def close(self) -> None:
        """Restore the BLAS thread limits this simulation set (idempotent)."""
        lim, self._blas = getattr(self, "_blas", None), None
        if lim is not None:
            lim.restore_original_limits()

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def phantom_body_id(self) -> int:
        """MuJoCo id of the phantom's base body (carries the tissue's base reaction)."""
        return self._ph_body

    @property
    def probe_body_id(self) -> int:
        """MuJoCo id of the probe body (carries the contact wrench)."""
        return self._pr_body

    @property
    def probe_site_id(self) -> int:
        """MuJoCo id of the probe site (the contact geometry's frame)."""
        return self._pr_site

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

    def world_to_phantom(self, position, rotation=None):
        """A world-frame position (3,) or points (n, 3) [m], and optionally a rotation (3, 3)
        (body -> world), in the phantom frame: the frame of Rerun's ``world`` entity
        (:mod:`palpsim.viz.rerun`). Returns the position, or (position, rotation)."""
        R = self.data.xmat[self._ph_body].reshape(3, 3)
        p = (np.asarray(position, float) - self.data.xpos[self._ph_body]) @ R
        if rotation is None:
            return p
        return p, R.T @ np.asarray(rotation, float).reshape(3, 3)

    def step(self, n: int = 1) -> ContactResult | None:
        """Advance ``n`` physics steps; returns the last contact result."""
        m, d = self.model, self.data
        ph = self.phantom
        if ph is not None:
            if self._views is None:
                self._bind()
            # probe_pose() and _apply() compiled, on views of MjData bound once; the step
            # reads every name it needs once per call (a 1 kHz loop pays ~0.1-1 us per lookup)
            (xmat, xpos, xipos, sxmat, sxpos, xfrc, qpos, qvel, warn, phb, prb, prs, p, R, opt) = self._hot
            # the functions by name at each call (a profiler's or bench --breakdown's wrappers see them)
            cp = self._cp
            pose, apply, state_ok = cp.probe_pose, cp.apply_wrench, cp.state_ok
            mj_step, mj_kinematics = mujoco.mj_step, mujoco.mj_kinematics
            for _ in range(n):
                pose(xmat, xpos, sxmat, sxpos, phb, prs, p, R)
                res = ph.step(p.copy(), R.copy(), opt.timestep)  # = self.dt (the option struct's view)
                apply(xmat, xpos, xipos, sxpos, xfrc, phb, prb, prs,
                      res.force_on_probe, res.torque_on_probe, res.base_force, res.base_torque)
                self.last = res
                mj_step(m, d)
                # mj_step leaves the poses (xpos, site_xpos, ...) at the state *before* its
                # integration; recompute them for the new state, so that the next contact
                # solve and any reader between steps see the current pose (no one-step lag)
                mj_kinematics(m, d)
                # finite qpos / qvel and no MuJoCo warning, one compiled call: 1 non-finite, 2 a warning
                bad = state_ok(qpos, qvel, warn)
                if bad:
                    self._raise_state(bad)
            return self.last
        for _ in range(n):
            mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
            self._check()
        return self.last

    def _bind(self) -> None:
        """Views of the MjData arrays the coupled step reads and writes (MjData keeps its
        buffers for its lifetime), the model's option struct (a view: ``timestep`` read per
        step, as :attr:`dt` reads it) and the compiled coupling (:mod:`palpsim._coupling`)."""
        from . import _coupling

        d = self.data
        self._views = (d.xmat, d.xpos, d.xipos, d.site_xmat, d.site_xpos, d.xfrc_applied, d.qpos, d.qvel,
                       d.warning.number)
        self._cp = _coupling
        self._p, self._R = np.empty(3), np.empty((3, 3))
        # the arrays and ids step() reads, in one tuple (the body and site ids are fixed at __init__)
        self._hot = self._views + (self._ph_body, self._pr_body, self._pr_site, self._p, self._R, self.model.opt)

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

    def _raise_state(self, bad: int) -> None:
        """Raise for a state :func:`palpsim._coupling.state_ok` found bad (1 non-finite, 2 a warning)."""
        if bad == 1:
            raise SimulationDiverged(f"non-finite MuJoCo state at t = {self.data.time:.6f} s")
        self._check()

    def _check(self) -> None:
        d = self.data
        if not math.isfinite(float(d.qpos.sum()) + float(d.qvel.sum())):  # NaN / inf propagate
            raise SimulationDiverged(f"non-finite MuJoCo state at t = {d.time:.6f} s")
        if d.warning.number.any():
            names = [mujoco.mjtWarning(i).name for i, k in enumerate(d.warning.number) if k > 0]
            raise SimulationDiverged(f"MuJoCo warnings at t = {d.time:.6f} s: {names}")

    def sync_surface_mesh(self) -> int | None:
        """Move the scene's ``phantom_surface`` display mesh onto the deformed surface.

        Writes ``model.mesh_vert`` (and the per-vertex ``mesh_normal``) of that mesh from
        :meth:`displacement` at its undeformed grid points; call it per rendered frame, not
        per physics step (a viewer then uploads it: ``handle.update_mesh(id)``). Returns
        the mesh id, or None when the scene has no such mesh or no phantom.
        """
        from .scene import SURFACE_MESH

        m = self.model
        if self.phantom is None:
            return None
        if self._surf is None:
            mid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MESH, SURFACE_MESH)
            if mid < 0:
                return None
            a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, m.mesh_quat[mid])
            R = R.reshape(3, 3)
            pos = m.mesh_pos[mid].copy()
            ref = m.mesh_vert[a:a + n].astype(float) @ R.T + pos  # compiled verts -> phantom frame
            fa, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            tri = m.mesh_face[fa:fa + nf].astype(np.int64)
            per_vertex = (int(m.mesh_normalnum[mid]) == n
                          and np.array_equal(m.mesh_facenormal[fa:fa + nf], m.mesh_face[fa:fa + nf]))
            self._surf = (mid, a, n, ref, R, pos, tri, per_vertex)
        mid, a, n, ref, R, pos, tri, per_vertex = self._surf
        v = ref + self.phantom.displacement(ref)
        vc = (v - pos) @ R
        m.mesh_vert[a:a + n] = vc
        if per_vertex:
            fn = np.cross(vc[tri[:, 1]] - vc[tri[:, 0]], vc[tri[:, 2]] - vc[tri[:, 0]])
            vn = np.zeros_like(vc)
            for k in range(3):
                np.add.at(vn, tri[:, k], fn)
            vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)
            na = int(m.mesh_normaladr[mid])
            m.mesh_normal[na:na + n] = vn
        return mid

    def surface_mesh_vertices(self) -> np.ndarray | None:
        """Current display-mesh vertices in the phantom frame [m] (after :meth:`sync_surface_mesh`)."""
        if self._surf is None:
            return None
        mid, a, n, ref, R, pos, tri, per_vertex = self._surf
        return self.model.mesh_vert[a:a + n].astype(float) @ R.T + pos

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


def _limit_openblas(threads: int | None):
    """threadpoolctl limit on the loaded OpenBLAS libraries (None: no limit, returns None)."""
    if threads is None:
        return None
    import scipy.linalg.cython_lapack  # noqa: F401  (numba's LAPACK: load its OpenBLAS first)
    from threadpoolctl import ThreadpoolController

    ctl = ThreadpoolController().select(internal_api="openblas")
    return ctl.limit(limits=threads) if ctl.lib_controllers else None


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~10x more for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
