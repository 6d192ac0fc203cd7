"""Contact on a curved phantom surface: one :class:`Phantom` per site, in the site's frame.

A mesh body (``PhantomSpec(shape="mesh")``) is condensed once to the candidate nodes of
all its sites (:func:`palpsim.tissue.fe.build_condensed_fe`). Each site of interest is the
point ``s`` of the top surface above its (x, y), with the outward surface normal ``n``
there; its *site frame* has its origin at ``s`` and its z axis along ``n``. In that frame
the surface near the site is locally flat and faces +z, which is what the contact model of
:class:`Phantom` assumes (gap measured along its z: the small-deformation Signorini model
with the gap along the local normal), so each site gets its own :class:`Phantom` on the
site's candidates with every operator rotated into the site frame (block rotation of the
compliance, ``C' = Q^T C Q`` per node pair; base-reaction columns ``R Q``; reference
positions ``Q^T (X - s)``). The kernel is unchanged.

:class:`SurfacePhantom` steps every site's model with the probe pose in that site's frame
and sums the results back in the phantom frame (force, torque: rotated by ``Q``; the base
wrench is already in the phantom frame). Sites are independent: the cross-compliance
between two sites' candidates is left out, which is exact while one site at a time is
loaded (a probe palpates one site at a time; the candidates of different sites must not
overlap, checked here). The deformed surface sums every site's displacement field over
the whole top surface (linear elasticity superposes exactly).

On a flat top with the site normal +z (a box given as a mesh) the site frame is the phantom
frame shifted in x, y, so the contact is the native model's (tested: `bench hertz
--shape mesh-box` against the native box).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .fe import CondensedFE, build_condensed_fe
from .mesh import mesh_sites
from .phantom import ContactOptions, Phantom
from .spec import MeshSpec, PhantomSpec
from .types import ContactResult, ProbeShape, SurfaceState

__all__ = ["SurfacePhantom", "make_phantom", "surface_frame"]


def surface_frame(n: np.ndarray) -> np.ndarray:
    """(3, 3) rotation site -> phantom frame whose third column is the unit normal ``n``;
    the first column is the phantom x axis projected on the tangent plane (y when n is
    nearly along x), so a level surface (n = +z) gives the identity."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = ref - (ref @ n) * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.column_stack([t1, t2, n])


def make_phantom(spec: PhantomSpec, probe: ProbeShape, mesh: MeshSpec | None = None,
                 contact: ContactOptions | None = None, use_cache: bool = True):
    """A :class:`SurfacePhantom` for a mesh body, else a :class:`Phantom`."""
    if spec.shape == "mesh":
        return SurfacePhantom(spec, probe, mesh, contact, use_cache=use_cache)
    return Phantom(spec, probe, mesh, contact, use_cache=use_cache)


class SurfacePhantom:
    """A mesh-body phantom: the :class:`Phantom` interface (``step``, ``reset``, ``surface``,
    ``displacement``, ``last``, ``fe``) over one site-frame contact model per site.

    Attributes:
        site_points, site_normals: (k, 3) each site's surface point [m] and outward unit
            normal, phantom frame; site_frames: (k, 3, 3) rotations site -> phantom.
        sites: the per-site :class:`Phantom` models (site frame).
    """

    contact_model = "signorini_site_normal_gap_small_strain"
    """Recorded with trial results: the small-deformation Signorini contact of :class:`Phantom`
    with its gap along each site's surface normal (site frame)."""

    def __init__(self, spec: PhantomSpec, probe: ProbeShape, mesh: MeshSpec | None = None,
                 contact: ContactOptions | None = None, use_cache: bool = True) -> None:
        if spec.shape != "mesh":
            raise ConfigError("phantom.shape", spec.shape, "'mesh' for a SurfacePhantom (else use Phantom)")
        self.spec, self.probe = spec, probe
        self.mesh_spec = ms = mesh or MeshSpec()
        self.options = contact or ContactOptions()
        for k, (x, y) in enumerate(ms.sites):
            if not spec.contains_xy(x, y, margin=ms.contact_radius):
                raise ConfigError(f"mesh.sites[{k}]", (x, y), f"a point of the top surface at least contact_radius = "
                                                              f"{ms.contact_radius:g} m inside the base outline")
        self.fe: CondensedFE = build_condensed_fe(spec, ms, use_cache=use_cache)
        self.site_points, self.site_normals = mesh_sites(spec, ms)
        self.site_frames = np.array([surface_frame(n) for n in self.site_normals])
        fe = self.fe
        Xc = fe.top_nodes[fe.cand]
        r = ms.contact_radius
        owner = -np.ones(len(Xc), dtype=np.int64)
        self.sites: list[Phantom] = []
        self._cols: list[np.ndarray] = []  # candidate DOF columns of each site
        for k, (s, Q) in enumerate(zip(self.site_points, self.site_frames)):
            d = Xc - s
            dn = d @ Q[:, 2]
            dt = np.linalg.norm(d - dn[:, None] * Q[:, 2], axis=1)
            sel = np.nonzero((dt <= r) & (dn >= -r))[0]
            if (owner[sel] >= 0).any():
                raise ConfigError(f"mesh.sites[{k}]", tuple(ms.sites[k]),
                                  f"a site whose contact region (radius {r:g} m) does not overlap mesh.sites"
                                  f"[{int(owner[sel][owner[sel] >= 0][0])}]'s")
            if len(sel) == 0:
                raise ConfigError("mesh.contact_radius", r, "a radius that holds top-surface nodes of the mesh")
            owner[sel] = k
            cols = (3 * sel[:, None] + np.arange(3)).ravel()
            n = len(sel)
            C4 = fe.C[np.ix_(cols, cols)].reshape(n, 3, n, 3)
            Cs = np.einsum("ai,pajb,bk->pijk", Q, C4, Q, optimize=True).reshape(3 * n, 3 * n)
            Cs = 0.5 * (Cs + Cs.T)
            Rs = np.einsum("mpa,ak->mpk", fe.R[:, cols].reshape(6, n, 3), Q).reshape(6, 3 * n)
            sub = CondensedFE((Xc[sel] - s) @ Q, np.zeros((0, 3), dtype=np.int64), fe.top_area[fe.cand[sel]],
                              np.arange(n), Cs, Cs.astype(np.float32), Rs, fe.n_dofs, fe.n_tets, fe.build_s)
            local = MeshSpec(size_local=ms.size_local, size_far=ms.size_far, local_radius=ms.local_radius,
                             grade_distance=ms.grade_distance, contact_radius=r, sites=((0.0, 0.0),))
            self.sites.append(Phantom(spec, probe, local, self.options, fe=sub))
            self._cols.append(cols)
        self.nc = int(sum(p.nc for p in self.sites))
        self.reset()

    def reset(self) -> None:
        """Undeformed, unloaded, no memory."""
        for p in self.sites:
            p.reset()
        self.time = 0.0
        self.last: ContactResult | None = None
        self._version = getattr(self, "_version", 0) + 1
        self._surface = None
        self._surface_version = -1
        self._interp_version = -1

    @property
    def rim_contact_steps(self) -> int:
        return int(sum(p.rim_contact_steps for p in self.sites))

    def step(self, position, rotation=None, dt: float = 1e-3) -> ContactResult:
        """Advance by ``dt`` [s] with the probe at ``position`` [m] / ``rotation`` (phantom frame)."""
        p = np.asarray(position, dtype=float).reshape(3)
        Rm = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        F, T, Fb, Tb = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        n_act, it, res_max = 0, 0, 0.0
        depth, best = 0.0, np.inf
        for s, Q, ph in zip(self.site_points, self.site_frames, self.sites):
            r = ph.step(Q.T @ (p - s), Q.T @ Rm, dt)
            F += Q @ r.force_on_probe
            T += Q @ r.torque_on_probe
            Fb += r.base_force
            Tb += r.base_torque
            n_act += r.n_active
            it += r.iterations
            res_max = max(res_max, r.residual)
            dist = float(np.linalg.norm(p - s))
            if dist < best:  # the depth below the tangent plane of the nearest site
                best, depth = dist, r.max_indentation
        self.time += dt
        self._version += 1
        self.last = ContactResult(F, T, Fb, Tb, depth, n_act, it, res_max)
        return self.last

    def surface(self) -> SurfaceState:
        """Deformed top surface (phantom frame): every site's displacement field summed."""
        if self._surface_version == self._version:
            return self._surface
        fe = self.fe
        u = np.zeros(fe.G.shape[0], dtype=np.float64)
        pressure = np.zeros(len(fe.top_nodes))
        for Q, ph, cols in zip(self.site_frames, self.sites, self._cols):
            f_site = (ph.f_el.reshape(-1, 3) if ph.prony else ph.f)
            if not np.any(f_site):
                continue
            fph = f_site @ Q.T  # nodal forces in the phantom frame
            u += fe.G[:, cols] @ fph.ravel().astype(np.float32)
            idx = fe.cand[cols[::3] // 3]
            pressure[idx] = np.linalg.norm(ph.f, axis=1) / fe.top_area[idx]
        verts = fe.top_nodes + u.reshape(-1, 3)
        tri = fe.top_tris
        fn = np.cross(verts[tri[:, 1]] - verts[tri[:, 0]], verts[tri[:, 2]] - verts[tri[:, 0]])
        vn = np.zeros_like(verts)
        for k in range(3):
            np.add.at(vn, tri[:, k], fn)
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        self._surface = SurfaceState(verts, tri, vn, pressure, fe.top_nodes)
        self._surface_version = self._version
        return self._surface

    def displacement(self, points_ref: np.ndarray) -> np.ndarray:
        """Displacement [m] at reference points (n, 3) of the top surface (phantom frame),
        interpolated linearly over the surface triangulation at each point's (x, y): the
        top surface of a body on a flat base seen from above (points elsewhere get 0); the
        compiled evaluation :func:`~palpsim.tissue.tri_interp.top_surface_displacement`, as
        :meth:`Phantom.displacement`."""
        from .tri_interp import top_surface_displacement

        return top_surface_displacement(self, points_ref)
