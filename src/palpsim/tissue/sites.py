"""Contact operators for any probe site, on demand, from one factorisation.

:func:`palpsim.tissue.fe.build_condensed_fe` condenses the FE model to the candidate nodes
of the sites known when the phantom is built. Global palpation probes sites chosen while
it runs, so :class:`SiteCondenser` keeps the sparse Cholesky factorisation (PARDISO,
``mtype=2``) of the free-DOF stiffness of a mesh refined over the whole search region, and
condenses for a new site by solves with one right-hand side per loaded candidate DOF
(3 per candidate node, or 1 with ``loads="z"`` for frictionless contact), in blocks, or
by forward substitutions alone (``solve="forward"``: C = Y^T Y, Y = L^-1 P B; half the work):

- ``C`` (3nc x 3nc) compliance of the site's candidate DOFs [m/N];
- ``G`` (3nl x 3nc) displacement of the top nodes within ``display_radius`` of the site
  (the local surface; the whole top surface of a 60 mm phantom would be ~0.5 GB per site);
- ``R`` (6 x 3nc) base-plate wrench per unit load.

These are the fields of :class:`~palpsim.tissue.fe.CondensedFE` with ``top_nodes`` the local
surface, so a contact solve on them is the same as on the phantom built for that site
(tested against :func:`build_condensed_fe` on the same mesh). The assembled system is
cached on disk (key: phantom, mesh, FE and mesh versions, ``SITES_VERSION``).
Measurements: docs/global_palpation.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, check_positive
from .cache import load_npz, save_npz
from .fe import FE_VERSION, CondensedFE, _p2_nodes, _top_surface, assemble_stiffness, base_wrench, dof_layout
from .mesh import MESH_VERSION, build_mesh
from .spec import MeshSpec, PhantomSpec

__all__ = ["SiteCondenser", "SiteFE", "region_mesh"]


class SiteFE(CondensedFE):
    """A site's :class:`CondensedFE` whose ``G`` (the local surface's displacement per unit
    load: drawing only) is formed on first access, by full solves on the condenser's
    factorisation (``SiteCondenser.operators(solve="forward")``). The contact solve reads
    only ``C`` and ``R``; ``Phantom.surface()`` reads ``G``. After the condenser is closed
    the first access is an error naming it."""

    def __init__(self, *args, G_fn, **kw) -> None:
        self._G_fn = G_fn
        super().__init__(*args, **kw)

    @property
    def G(self) -> np.ndarray:  # type: ignore[override]
        if self._G is None:
            self._G = self._G_fn()
            self._G_fn = None
        return self._G

    @G.setter
    def G(self, value) -> None:
        self._G = value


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


SITES_VERSION = 1  # version of the cached assembled system below (bump when its content changes)


def _assembled(phantom: PhantomSpec, mesh: MeshSpec, use_cache: bool):
    """(Kff upper triangle csr, Kdf csr, nodes, tris, area, n_dofs, n_tets) of ``phantom`` on
    ``mesh``, cached on disk: the P2 assembly is the slowest part of a new condenser (measured
    61 s of 80 s for a 60 mm box at 1.5 mm under load 3), and every trial of a layout needs it."""
    import scipy.sparse as sp

    key = f"sitesK_v{SITES_VERSION}_fe{FE_VERSION}_m{MESH_VERSION}_{phantom.key()}_{mesh.key()}"
    if use_cache and (hit := load_npz(key)) is not None:
        n = int(hit["n_free"])
        Kup = sp.csr_matrix((hit["Kup_data"], hit["Kup_indices"], hit["Kup_indptr"]), shape=(n, n))
        Kdf = sp.csr_matrix((hit["Kdf_data"], hit["Kdf_indices"], hit["Kdf_indptr"]), shape=(int(hit["n_fixed"]), n))
        return Kup, Kdf, hit["nodes"], hit["tris"], hit["area"], int(hit["n_dofs"]), int(hit["n_tets"])
    tm = build_mesh(phantom, mesh, use_cache=use_cache)
    K, skmesh = assemble_stiffness(tm, phantom)
    nodes = _p2_nodes(skmesh)
    top, _, fixed, free, _ = dof_layout(nodes, phantom.thickness)
    tris, area = _top_surface(skmesh, nodes, top)
    Kup = sp.triu(K[free][:, free], format="csr")
    Kup.sort_indices()
    Kdf = K[np.nonzero(fixed)[0]][:, free].tocsr()
    n_dofs, n_tets = K.shape[0], len(tm.tets)
    if use_cache:
        save_npz(key, Kup_data=Kup.data, Kup_indices=Kup.indices, Kup_indptr=Kup.indptr, Kdf_data=Kdf.data,
                 Kdf_indices=Kdf.indices, Kdf_indptr=Kdf.indptr, n_free=np.array(len(free)),
                 n_fixed=np.array(Kdf.shape[0]), nodes=nodes, tris=tris, area=area, n_dofs=np.array(n_dofs),
                 n_tets=np.array(n_tets))
    return Kup, Kdf, nodes, tris, area, n_dofs, n_tets


class SiteCondenser:
    """One FE factorisation of ``phantom`` on ``mesh``; condensed operators per site.

    The free-DOF stiffness is symmetric positive definite (bonded base), so it is factorised
    by PARDISO's Cholesky (``mtype=2``, upper triangle): half the memory and ~60 % of the
    time of the general LU (measured 0.63 GB vs 1.18 GB, 8.2 s vs 13.6 s, 60 mm box at 1.5 mm,
    103 k free DOFs, one thread).

    Attributes after construction: ``n_dofs``, ``n_tets``, ``factor_s`` (assembly or cache
    load + factorisation wall time [s]), ``assembly_s``, ``factorise_s`` (PARDISO alone),
    ``factorise_cpu_s`` and ``setup_cpu_s`` (CPU time [s], which a shared machine's load
    inflates less than wall time), ``factor_bytes`` (PARDISO's reported
    peak memory of the factorisation [B], when available). ``block``: right-hand sides per
    solve call (bounds the dense blocks: 96 x 100 k DOFs x 8 B = 77 MB each).
    """

    def __init__(self, phantom: PhantomSpec, mesh: MeshSpec, use_cache: bool = True, block: int = 96) -> None:
        import pypardiso

        t0, c0 = time.perf_counter(), time.process_time()
        self.phantom, self.mesh_spec = phantom, mesh
        self._Kup, self._Kdf, nodes, tris, area, n, n_tets = _assembled(phantom, mesh, use_cache)
        top, bottom, fixed, free, pos = dof_layout(nodes, phantom.thickness)
        self._lay = _Layout(nodes, top, free, pos, np.nonzero(fixed)[0], bottom, tris, area)
        self.assembly_s = time.perf_counter() - t0
        tf, cf = time.perf_counter(), time.process_time()
        # size_limit_storage=0: pypardiso keeps a hash of the matrix, not a copy
        self._solver = pypardiso.PyPardisoSolver(mtype=2, size_limit_storage=0)
        self._solver.factorize(self._Kup)
        # No iterative refinement at the solve (PARDISO's default for mtype 2 is up to 2 steps,
        # and it took both on every solve: 3 solves for one). Cholesky of this SPD matrix is
        # backward stable without it: measured on the 60 mm box at 1.5 mm, 80 unit loads, the
        # residual max|K x - b| is 4.3e-13 without and 6.3e-13 with refinement, the solutions
        # differ by 4e-14 of their maximum, and the solve takes 1.43 s instead of 6.63 s (CPU).
        # iparm(1) = 1: use the iparm array as given (factorize has filled it with the defaults).
        self._solver.set_iparm(1, 1)
        self._solver.set_iparm(8, 0)
        self.n_dofs, self.n_tets = n, n_tets
        self.factor_s = time.perf_counter() - t0
        self.factorise_s = time.perf_counter() - tf  # the PARDISO factorisation alone [s]
        self.factorise_cpu_s = time.process_time() - cf
        self.setup_cpu_s = time.process_time() - c0
        try:  # iparm(15..17): peak / permanent memory of the factorisation [kB]
            ip = self._solver.get_iparms()
            self.factor_bytes = int(max(ip.get(15, 0), ip.get(16, 0) + ip.get(17, 0))) * 1024
        except Exception:  # pragma: no cover - iparm layout differs between MKL versions
            self.factor_bytes = None
        self.block = int(block)  # right-hand sides per PARDISO solve call
        self._factorized = True
        self.last_site_s = 0.0
        self.last_solve_s = 0.0
        self.last_solve_cpu_s = 0.0

    def key(self) -> str:
        """Identity of the factorised system (phantom and mesh)."""
        return f"{self.phantom.key()}_{self.mesh_spec.key()}"

    @property
    def top_nodes(self) -> np.ndarray:
        """(nt, 3) reference positions of every top-surface node [m]."""
        return self._lay.nodes[self._lay.top]

    def _pardiso(self, B: np.ndarray, phase: int) -> np.ndarray:
        """PARDISO on the stored factorisation: phase 33 (full solve) or 331 (forward
        substitution only). Calls pypardiso's ``_call_pardiso`` directly: its ``solve``
        re-hashes the 100 k-row matrix on every call to decide whether to refactorise."""
        s = self._solver
        if not self._factorized:
            raise ConfigError("SiteCondenser", "closed", "an open condenser (its factorisation was freed)")
        s.set_phase(phase)
        try:
            return s._call_pardiso(self._Kup, np.asfortranarray(B))
        finally:
            s.set_phase(33)

    def operators(self, site: tuple[float, float], contact_radius: float,
                  display_radius: float | None = None, loads: str = "xyz", solve: str | None = None) -> CondensedFE:
        """Condensed operators for a probe at ``site`` (x, y) [m]: candidates within
        ``contact_radius``, the local surface within ``display_radius`` (default 2 x).

        ``loads="z"``: only the vertical load columns are solved for (nc right-hand sides
        instead of 3 nc). That is all a frictionless contact on the reference geometry
        (``ContactOptions(friction=0, geometry="reference")``) ever loads: its nodal forces are
        vertical, exactly (the horizontal components are set to 0.0 and never changed).
        ``C[:, z]``, ``G[:, z]``, ``R[:, z]`` and, by the symmetry of C, ``C[z, :]`` equal
        those of ``loads="xyz"`` (tested); the horizontal-load block ``C[xy, xy]`` and the
        columns ``G[:, xy]``, ``R[:, xy]`` are not formed (zero), and the returned operator
        says so (``CondensedFE.loads == "z"``): :class:`~palpsim.tissue.phantom.Phantom`
        refuses it with friction or ``geometry="current"``.

        ``solve="forward"``: with the Cholesky factor P K P^T = L L^T, the compliance of
        the loaded DOFs is C = B^T K^-1 B = Y^T Y with Y = L^-1 P B, so only PARDISO's
        forward substitution is run (phase 331, half the work of a solve; measured 0.80 s
        instead of 1.69 s CPU per site on the 60 mm box at 1.5 mm, median of 10 sites,
        load 7). ``R`` then comes from the global equilibrium of the bonded body (the base
        carries every load: force e, torque p x e about the origin, p the candidate's
        reference position; the FE reactions satisfy it to 5e-14 of max |R|, tested), and
        ``G`` (the local surface: only drawing the deformed surface reads it) is formed by
        full solves on its first use, while the condenser is open (:class:`SiteFE`).
        ``solve="full"``: full solves for C, G and R at once (session 4's path).
        Default: "forward" for ``loads="zz"`` and "full" otherwise.

        ``loads="zz"`` (forward only): vertical loads and vertical displacements, ``C[z, z]``
        alone. The rows ``C[xy, z]`` (horizontal displacement of the candidates under
        vertical loads) would take 2 nc more forward solves; the frictionless reference
        contact's gap is vertical, so its normal force, base wrench, active set and
        indentation are those of the full operator to round-off (tested), but the probe
        torque, which uses the deformed lateral positions, is not (it reads zero lateral
        displacement): for the vertical force of a static indentation only.
        """
        check_positive("contact_radius", contact_radius, "m")
        dr = 2.0 * contact_radius if display_radius is None else check_positive("display_radius", display_radius, "m")
        if dr < contact_radius:
            raise ConfigError("display_radius", dr, f">= contact_radius = {contact_radius} m")
        if loads not in ("xyz", "z", "zz"):
            raise ConfigError("loads", loads, "'xyz', 'z' or 'zz'")
        solve = solve or ("forward" if loads == "zz" else "full")
        allowed = {"xyz": ("full", "forward"), "z": ("full",), "zz": ("forward",)}[loads]
        if solve not in allowed:
            raise ConfigError("solve", solve, f"one of {allowed} with loads={loads!r}")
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
        nc = len(cand_top)
        cand_dofs = (3 * L.top[cand_top][:, None] + np.arange(3)).ravel()
        local_dofs = (3 * L.top[local][:, None] + np.arange(3)).ravel()
        cols = np.arange(3 * nc) if loads == "xyz" else 3 * np.arange(nc) + 2  # loaded DOFs (into cand_dofs)
        Xc = np.empty((3 * nc, len(cols)))  # candidate displacements per unit load
        self.last_solve_s = self.last_solve_cpu_s = 0.0
        if solve == "full":
            G, R = self._full_solves(cols, cand_dofs, local_dofs, Xc)
        else:
            loaded = L.pos_in_free[cand_dofs[cols]]
            Y = np.empty((len(L.free), len(cols)), order="F")
            for b0 in range(0, len(cols), self.block):  # blocks of right-hand sides bound the memory
                blk = np.arange(b0, min(b0 + self.block, len(cols)))
                B = np.zeros((len(L.free), len(blk)), order="F")
                B[loaded[blk], np.arange(len(blk))] = 1.0
                ts, cs = time.perf_counter(), time.process_time()
                Y[:, blk] = self._pardiso(B, 331)
                self.last_solve_s += time.perf_counter() - ts
                self.last_solve_cpu_s += time.process_time() - cs
                del B
            # C[i, j] = e_i^T K^-1 e_j = y_i^T y_j over the loaded DOFs (loads="zz": the rows of
            # the horizontal DOFs are not formed, see the docstring)
            Xc[:] = 0.0
            Xc[cols] = Y.T @ Y
            del Y
            p = tn[cand_top]
            R = np.zeros((6, 3 * nc))
            for c in range(3):  # equilibrium: the base carries the unit load e_c at p: force e_c, torque p x e_c
                e = np.zeros(3)
                e[c] = 1.0
                R[:3, c::3] = e[:, None]
                R[3:, c::3] = np.cross(p, e).T
            if loads != "xyz":
                R[:, np.setdiff1d(np.arange(3 * nc), cols)] = 0.0
            G = None
        if loads == "xyz":
            C = 0.5 * (Xc + Xc.T)
        else:
            C = np.zeros((3 * nc, 3 * nc))
            C[:, cols] = Xc
            C[cols, :] = Xc.T
            C[np.ix_(cols, cols)] = 0.5 * (Xc[cols] + Xc[cols].T)
        # the local surface: triangles with all three nodes in it, renumbered
        g2l = -np.ones(len(L.top), dtype=np.int64)
        g2l[local] = np.arange(len(local))
        keep = np.all(g2l[L.tris] >= 0, axis=1)
        tris = g2l[L.tris[keep]]
        self.last_site_s = time.perf_counter() - t0
        args = (tn[local], tris, L.area[local], cand_in_local, C, G, R, self.n_dofs, self.n_tets, self.last_site_s)
        if G is not None:
            return CondensedFE(*args, loads=loads)
        return SiteFE(*args, loads=loads,
                      G_fn=lambda: self._full_solves(cols, cand_dofs, local_dofs, np.empty((3 * nc, len(cols))))[0])

    def _full_solves(self, cols, cand_dofs, local_dofs, Xc):
        """Full solves (phase 33) of the loaded columns: fills ``Xc`` and returns (G, R)."""
        L = self._lay
        G = np.zeros((len(local_dofs), len(cand_dofs)), dtype=np.float32)
        R = np.zeros((6, len(cand_dofs)))
        for b0 in range(0, len(cols), self.block):  # blocks of right-hand sides bound the memory
            blk = cols[b0:b0 + self.block]
            B = np.zeros((len(L.free), len(blk)), order="F")
            B[L.pos_in_free[cand_dofs[blk]], np.arange(len(blk))] = 1.0
            ts, cs = time.perf_counter(), time.process_time()
            X = self._pardiso(B, 33)
            self.last_solve_s += time.perf_counter() - ts
            self.last_solve_cpu_s += time.process_time() - cs  # CPU time of this process (all its threads)
            del B
            Xc[:, b0:b0 + len(blk)] = X[L.pos_in_free[cand_dofs]]
            G[:, blk] = X[L.pos_in_free[local_dofs]]
            R[:, blk] = base_wrench(self._Kdf, X, L.fixed_idx, L.bottom, L.nodes)
            del X
        return G, R

    def close(self) -> None:
        if self._factorized:
            self._solver.free_memory(everything=True)
        self._factorized = False
