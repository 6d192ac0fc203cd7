"""Contact operators for any probe site, on demand, from one factorisation.

:func:`palpsim.tissue.fe.build_condensed_fe` condenses the FE model to the candidate nodes
of the sites known when the phantom is built. Global palpation probes sites chosen while
it runs, so :class:`SiteCondenser` keeps the sparse factorisation of the free-DOF
stiffness (PARDISO) of a mesh refined over the whole search region, and condenses for a
new site in one blocked solve with 3 x (candidate nodes) right-hand sides:

- ``C`` (3nc x 3nc) compliance of the site's candidate DOFs [m/N];
- ``G`` (3nl x 3nc) displacement of the top nodes within ``display_radius`` of the site
  (the local surface; the whole top surface of a 60 mm phantom would be ~0.5 GB per site);
- ``R`` (6 x 3nc) base-plate wrench per unit load.

These are the fields of :class:`~palpsim.tissue.fe.CondensedFE` with ``top_nodes`` the local
surface, so a contact solve on them is the same as on the phantom built for that site
(tested against :func:`build_condensed_fe` on the same mesh).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, check_positive
from .fe import CondensedFE, _p2_nodes, _top_surface, assemble_stiffness, base_wrench, dof_layout
from .mesh import build_mesh
from .spec import MeshSpec, PhantomSpec

__all__ = ["SiteCondenser", "region_mesh"]


def region_mesh(region: tuple[float, float, float, float], size_local: float, size_far: float = 6e-3,
                pitch: float | None = None, grade_distance: float = 10e-3) -> MeshSpec:
    """A :class:`MeshSpec` refined to ``size_local`` over the rectangle ``region``
    ``(x0, x1, y0, y1)`` [m]: sites on a grid of ``pitch`` (default 4 x size_local) with
    ``local_radius`` covering the gaps between them."""
    x0, x1, y0, y1 = region
    pitch = pitch or 4.0 * size_local
    xs = np.arange(x0, x1 + 0.5 * pitch, pitch)
    ys = np.arange(y0, y1 + 0.5 * pitch, pitch)
    sites = tuple((float(x), float(y)) for x in xs for y in ys)
    return MeshSpec(size_local=size_local, size_far=size_far, local_radius=0.75 * pitch,
                    grade_distance=grade_distance, contact_radius=0.5 * pitch, sites=sites)


@dataclass
class _Layout:
    nodes: np.ndarray
    top: np.ndarray
    free: np.ndarray
    pos_in_free: np.ndarray
    fixed_idx: np.ndarray
    bottom: np.ndarray
    tris: np.ndarray
    area: np.ndarray


class SiteCondenser:
    """One FE factorisation of ``phantom`` on ``mesh``; condensed operators per site.

    Attributes after construction: ``n_dofs``, ``n_tets``, ``factor_s`` (assembly +
    factorisation wall time [s]), ``factor_bytes`` (PARDISO's reported peak memory of the
    factorisation [B], when available).
    """

    def __init__(self, phantom: PhantomSpec, mesh: MeshSpec, use_cache: bool = True) -> None:
        import pypardiso

        t0 = time.perf_counter()
        self.phantom, self.mesh_spec = phantom, mesh
        tm = build_mesh(phantom, mesh, use_cache=use_cache)
        K, skmesh, _ = assemble_stiffness(tm, phantom)
        nodes = _p2_nodes(skmesh)
        top, bottom, fixed, free, pos = dof_layout(nodes, phantom.thickness)
        n = K.shape[0]
        tris, area = _top_surface(skmesh, nodes, top)
        self._lay = _Layout(nodes, top, free, pos, np.nonzero(fixed)[0], bottom, tris, area)
        self._Kff = K[free][:, free].tocsr()
        self._Kdf = K[self._lay.fixed_idx][:, free].tocsr()
        self._solver = pypardiso.PyPardisoSolver()
        self._solver.factorize(self._Kff)
        self.n_dofs, self.n_tets = n, len(tm.tets)
        self.factor_s = time.perf_counter() - t0
        try:  # iparm(15..17): peak / permanent memory of the factorisation [kB]
            ip = self._solver.get_iparms()
            self.factor_bytes = int(max(ip.get(15, 0), ip.get(16, 0) + ip.get(17, 0))) * 1024
        except Exception:  # pragma: no cover - iparm layout differs between MKL versions
            self.factor_bytes = None
        self.last_site_s = 0.0

    @property
    def top_nodes(self) -> np.ndarray:
        """(nt, 3) reference positions of every top-surface node [m]."""
        return self._lay.nodes[self._lay.top]

    def operators(self, site: tuple[float, float], contact_radius: float,
                  display_radius: float | None = None) -> CondensedFE:
        """Condensed operators for a probe at ``site`` (x, y) [m]: candidates within
        ``contact_radius``, the local surface within ``display_radius`` (default 2 x)."""
        check_positive("contact_radius", contact_radius, "m")
        dr = 2.0 * contact_radius if display_radius is None else check_positive("display_radius", display_radius, "m")
        if dr < contact_radius:
            raise ConfigError("display_radius", dr, f">= contact_radius = {contact_radius} m")
        if not self.phantom.contains_xy(site[0], site[1], margin=contact_radius):
            raise ConfigError("site", tuple(site), f"a point at least contact_radius = {contact_radius:g} m "
                                                   "inside the footprint")
        t0 = time.perf_counter()
        L = self._lay
        tn = L.nodes[L.top]
        d = np.hypot(tn[:, 0] - site[0], tn[:, 1] - site[1])
        local = np.nonzero(d <= dr)[0]  # indices into top
        cand_in_local = np.nonzero(d[local] <= contact_radius)[0]
        if len(cand_in_local) == 0:
            raise ConfigError("contact_radius", contact_radius, "a radius that holds top-surface nodes of the mesh")
        cand_top = local[cand_in_local]
        cand_dofs = (3 * L.top[cand_top][:, None] + np.arange(3)).ravel()
        local_dofs = (3 * L.top[local][:, None] + np.arange(3)).ravel()
        B = np.zeros((len(L.free), len(cand_dofs)))
        B[L.pos_in_free[cand_dofs], np.arange(len(cand_dofs))] = 1.0
        X = self._solver.solve(self._Kff, B)
        C = X[L.pos_in_free[cand_dofs]]
        C = 0.5 * (C + C.T)
        G = X[L.pos_in_free[local_dofs]].astype(np.float32)
        R = base_wrench(self._Kdf, X, L.fixed_idx, L.bottom, L.nodes)
        # the local surface: triangles with all three nodes in it, renumbered
        g2l = -np.ones(len(L.top), dtype=np.int64)
        g2l[local] = np.arange(len(local))
        keep = np.all(g2l[L.tris] >= 0, axis=1)
        tris = g2l[L.tris[keep]]
        self.last_site_s = time.perf_counter() - t0
        return CondensedFE(tn[local], tris, L.area[local], cand_in_local, C, G, R, self.n_dofs, self.n_tets,
                           self.last_site_s)

    def close(self) -> None:
        self._solver.free_memory(everything=True)
