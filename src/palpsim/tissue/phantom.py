"""The tissue phantom: condensed P2 FE model + rigid-probe frictional contact.

One stateful object per phantom. Each call to :meth:`Phantom.step` takes the probe
pose (phantom frame) and the time step and returns the quasi-static contact
response (see :class:`ContactResult`).

Contact formulation (node-to-rigid-surface, small-deformation Signorini):
- candidate nodes are the top-surface P2 nodes near the sites of interest; their
  displacement is u = u0 + C' f with f the nodal forces from the probe on the tissue
  (C' = C / alpha and u0 the viscoelastic memory term, alpha = 1, u0 = 0 if elastic);
  each step works on the candidates under the probe's footprint (the working set);
- normal: the vertical gap phi = h(X, Y) - z between the probe's lower surface above the
  node's reference (X, Y) and the node's deformed height must be >= 0, the normal force
  pushes only (f_z <= 0), complementarity; solved exactly by a primal-dual active set;
- Coulomb friction (coefficient ``friction``, horizontal): a node in contact *sticks* to
  the probe point it touched (probe-frame coordinates xi) while |f_t| <= mu |f_z|;
  otherwise it *slides* with |f_t| = mu |f_z| and re-attaches where it ends the step.
  With the normal forces held, the tangential (Tresca) problem is solved by a stick
  trial and radial return; normal and tangential solves alternate ``friction_passes``
  times per step and keep converging over the following steps (warm start);
- the step runs in a numba kernel (``_kernel.contact_step``); ``engine="numpy"`` runs
  the same algorithm in numpy as a readable reference (tested to agree).

That is ``ContactOptions(geometry="reference")``, the default. ``geometry="current"``
(issue 13) evaluates the contact in the deformed configuration: each candidate's position
x = X + u against the probe's signed distance (``probes.probe_signed_distance``), the force
along the probe normal at the closest point, friction in that tangent plane, re-linearised
per pass to ``gap_tol`` / ``normal_tol`` (``_solve_numpy``; compiled twin
``_kernel.contact_step_current``). See docs/architecture.md "Contact geometry" for the
measurements, including why it is not the default with this linear bulk.

Viscoelasticity (optional): the matrix material's Prony series E(t) = E_inf(1 +
sum g_k exp(-t/tau_k)) applied to the whole body by the recursive convolution
f = alpha f_el + b, with f_el = K u (elastic internal force) and
h_k(n+1) = exp(-dt/tau_k) h_k(n) + gamma_k (f_el(n+1) - f_el(n)),
gamma_k = tau_k/dt (1 - exp(-dt/tau_k)), alpha = 1 + sum g_k gamma_k,
b = sum g_k (exp(-dt/tau_k) h_k(n) - gamma_k f_el(n)). Exact for a homogeneous body
(every load lives on the candidate DOFs, so the memory does too); with nodules, their
own relaxation is approximated by the matrix's (they are ~50x stiffer and carry little
compliance). Validity: linear elasticity (small strain) is exact for Hertz at small
depth; at depths comparable to the probe radius the FE force falls below paraboloid
Hertz x Dimitriadis, mostly because the probe is a sphere (`palpsim bench hertz`:
0.96 at 1 mm, 0.88 at 3 mm for R = 4 mm; 0.98 / 0.95 against Sneddon's sphere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, SimulationDiverged, check_range
from ..materials import get_material
from .fe import CondensedFE, build_condensed_fe
from .probes import probe_lowest_z, probe_shadow_distance, probe_signed_distance, probe_vertical_gap
from .spec import MeshSpec, PhantomSpec
from .types import CapsuleProbe, ContactResult, ParaboloidProbe, ProbeShape, SphereProbe, SurfaceState

__all__ = ["Phantom", "ContactOptions"]

_EMPTY = np.zeros(0)
_EMPTY2 = np.zeros((0, 0))
_EMPTY_PARTS = np.zeros((0, 7))  # no capsule parts (see Phantom._lowest_z_parts)


@dataclass(frozen=True)
class ContactOptions:
    """Contact solver settings.

    Attributes:
        friction: Coulomb coefficient mu [-] (0 = frictionless).
        viscoelastic: use the matrix material's Prony series (needs one).
        gap_tol: geometric tolerance on the gap [m].
        max_iterations: active-set passes per step before the step is declared failed.
        max_penetration: a converged state penetrating more than this is divergence [m].
        work_margin: candidates whose reference (x, y) is closer than this to the probe's
            vertical shadow join the step's working set [m]; must exceed the probe's motion
            per step plus the tissue's lateral displacement (an active node beyond it fails
            the step, so too small a margin is reported, never silent).
        work_reuse: extra margin of a rebuilt working set, so it serves many steps [m].
        engine: "numba" (compiled kernel, default) or "numpy" (readable reference).
        force_tol: tangential convergence tolerance, relative to the largest nodal normal
            force [-].
        friction_passes: normal/tangential alternations per step; the last normal solve
            always closes the gaps exactly, and the tangential forces, warm started, keep
            converging over the following steps (quasi-static loading changes slowly).
        geometry: "current": each candidate's deformed position X + u against the
            probe's signed distance, force along the probe normal at the closest point,
            friction in its tangent plane (issue 13); "reference" (default): the
            small-deformation vertical gap at the node's reference (x, y), vertical normal
            force, horizontal friction (version 1). The default stays "reference" because,
            with the linear-elastic bulk, "current" is 21 % softer than a neo-Hookean layer
            at 3 mm (the old model is 7 % stiffer) and its solution branch ends at about
            4.5 mm for the 4 mm sphere (both the 3-D and the axisymmetric solver), see
            docs/architecture.md "Contact geometry".
        normal_tol: ("current") the normal problem is re-linearised until every active
            gap is within gap_tol and the normals moved by less than this since the forces
            were set along them [rad], so the converged forces are normal to the probe.
    """

    friction: float = 0.0
    viscoelastic: bool = False
    gap_tol: float = 1e-7
    max_iterations: int = 60
    max_penetration: float = 1e-5
    work_margin: float = 0.5e-3
    work_reuse: float = 1.0e-3
    engine: str = "numba"
    force_tol: float = 1e-4
    friction_passes: int = 1
    geometry: str = "reference"
    normal_tol: float = 1e-4

    def __post_init__(self) -> None:
        if self.geometry not in ("current", "reference"):
            raise ConfigError("contact.geometry", self.geometry, "'current' or 'reference'")
        check_range("contact.friction", self.friction, 0.0, 5.0)
        check_range("contact.gap_tol", self.gap_tol, 1e-12, 1e-4, unit="m")
        check_range("contact.max_iterations", self.max_iterations, 1, 10_000)
        if self.engine not in ("numba", "numpy"):
            raise ConfigError("contact.engine", self.engine, "'numba' or 'numpy'")
        check_range("contact.force_tol", self.force_tol, 1e-12, 1e-1)
        check_range("contact.normal_tol", self.normal_tol, 1e-12, 1e-1, unit="rad")
        check_range("contact.friction_passes", self.friction_passes, 1, 1000)
        check_range("contact.max_penetration", self.max_penetration, 0.0, 1e-3, lo_inclusive=False, unit="m")


class Phantom:
    """A FE phantom ready for contact (build once; operators are cached on disk).

    Args:
        spec: the phantom.
        probe: rigid probe shape ("sphere" or "capsule").
        mesh: mesh resolution and sites of interest.
        contact: contact options.
        use_cache: reuse cached meshes/operators.
        fe: condensed operators of ``spec`` built elsewhere (:class:`~palpsim.tissue.sites.SiteCondenser`);
            None builds them for ``mesh.sites``.
    """

    def __init__(
        self,
        spec: PhantomSpec,
        probe: ProbeShape,
        mesh: MeshSpec | None = None,
        contact: ContactOptions | None = None,
        use_cache: bool = True,
        fe: CondensedFE | None = None,
    ) -> None:
        if not isinstance(probe, (SphereProbe, CapsuleProbe, ParaboloidProbe)):
            raise ConfigError("probe", type(probe).__name__, "SphereProbe, CapsuleProbe or ParaboloidProbe")
        self.spec = spec
        self.probe = probe
        self.mesh_spec = mesh or MeshSpec()
        # operators given (fe) were made, and their sites checked, by their builder (a
        # SiteCondenser, a SurfacePhantom's site frame); the footprint check is for ours
        for k, (x, y) in enumerate(self.mesh_spec.sites if fe is None else ()):
            if not spec.contains_xy(x, y, margin=self.mesh_spec.contact_radius):
                raise ConfigError(
                    f"mesh.sites[{k}]", (x, y),
                    f"a point at least contact_radius = {self.mesh_spec.contact_radius:g} m inside the footprint",
                )
        self.options = contact or ContactOptions()
        mat = get_material(spec.material)
        if self.options.viscoelastic and not mat.prony:
            raise ConfigError("contact.viscoelastic", True, f"False: material {mat.name!r} has no Prony terms")
        self.prony = mat.prony if self.options.viscoelastic else ()
        # fe: operators prepared elsewhere for this spec (e.g. SiteCondenser.operators for a
        # site chosen at run time); else condensed here for mesh.sites (cached on disk)
        self.fe: CondensedFE = fe if fe is not None else build_condensed_fe(spec, self.mesh_spec, use_cache=use_cache)
        fe = self.fe
        if getattr(fe, "loads", "xyz") != "xyz" and (self.options.friction > 0 or self.options.geometry != "reference"):
            raise ConfigError("fe.loads", fe.loads, "'xyz' (operators with every load column) for a contact with "
                              "friction or geometry='current'; 'z' holds only the vertical load columns")
        self.X = fe.top_nodes[fe.cand]  # (nc, 3) reference positions of the candidates
        self._upright_only = isinstance(probe, ParaboloidProbe)
        self.nc = len(fe.cand)
        # the rim of the condensed region: candidates within half an element (one P2 node
        # spacing) of contact_radius; contact there means the patch may be clipped
        sites = np.asarray(self.mesh_spec.sites, dtype=float)
        dxy = np.linalg.norm(self.X[:, None, :2] - sites[None, :, :], axis=2).min(axis=1)
        self._rim = dxy > self.mesh_spec.contact_radius - 0.5 * self.mesh_spec.size_local
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Undeformed, unloaded, no memory."""
        nc = self.nc
        self.f = np.zeros((nc, 3))  # force from the probe on each candidate node [N]
        self.active = np.zeros(nc, dtype=bool)
        self.xi = np.zeros((nc, 3))  # probe-frame attachment point of each active node [m]
        self.f_el = np.zeros(3 * nc)
        self.h = np.zeros((len(self.prony), 3 * nc))
        self._version = getattr(self, "_version", 0) + 1  # state counter for output caches
        self._touched = np.zeros(nc, dtype=bool)  # nodes carrying viscoelastic memory
        self._blocks: dict = {}
        self._cw_key = self._cw_alpha = self._cw = self._czw = None
        self._fast_consts = None  # (options, then the compiled step's scalar arguments)
        self._kernel = getattr(self, "_kernel", None)
        self._mem_key = None
        self._work = None
        self._work_idx = np.zeros(0, dtype=np.int64)
        self.time = 0.0
        self.rim_contact_steps = 0  # geometry="reference": steps whose patch touched the rim
        # geometry="reference": active nodes released because the probe moved sideways until
        # their vertical ray missed it (a deep sphere sliding: the model's limit, issue 13)
        self.footprint_releases = 0
        self.last: ContactResult | None = None
        self._pose = None
        self._X_key = self._R_key = None
        # the compiled whole step: default geometry, compiled engine, a union-of-capsules probe
        self._fast_path = (self.options.geometry == "reference" and self.options.engine == "numba"
                           and not isinstance(self.probe, ParaboloidProbe))
        if self._fast_path:
            if self._kernel is None:
                from . import _kernel

                self._kernel = _kernel
            self._capsule_parts()
            self._Xxy = np.ascontiguousarray(self.X[:, :2])
            self._kind = 0 if isinstance(self.probe, SphereProbe) else 1
            self._half = float(getattr(self.probe, "half_length", 0.0))

    # ------------------------------------------------------------------ step
    def step(self, position, rotation=None, dt: float = 1e-3) -> ContactResult:
        """Advance by ``dt`` [s] with the probe at ``position`` [m] / ``rotation`` (phantom frame)."""
        p = np.asarray(position, dtype=float).reshape(3)
        Rm = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        # NaN / inf propagate through sums (of Python floats: a tolist is cheaper than a numpy reduction)
        if not math.isfinite(sum(p.tolist()) + sum(Rm.ravel().tolist())):
            raise SimulationDiverged(f"non-finite probe pose at t = {self.time:.6f} s: {p}")
        if self._upright_only and Rm[2, 2] < 1.0 - 1e-6:
            raise ConfigError("probe.rotation", Rm.round(6).tolist(), "upright (probe z axis vertical) for a ParaboloidProbe")
        if self._fast_path and self._fast_ready(dt):
            res = self._step_fast(p, Rm, dt)
            if res is not None:
                return res
        alpha, b = self._visco_terms(dt)
        widx = self._working_set(p, Rm)
        if self._cw_key is not widx or self._cw_alpha != alpha:
            self._cw = self._block(widx, None, 1.0 / alpha)
            # the compiled reference-geometry step's u_z update reads the block's z columns
            zc = self.options.engine == "numba" and self.options.geometry == "reference"
            self._czw = self._block(widx, None, 1.0 / alpha, z_columns=True) if zc else None
            self._cw_key, self._cw_alpha = widx, alpha
        Cw = self._cw
        u0w = self._memory_displacement(widx, b, alpha) if b is not None else np.zeros(3 * len(widx))
        f, it, res = self._solve(p, Rm, widx, Cw, u0w)
        self._check_coverage(p, Rm)
        self._touched |= self.active
        # viscoelastic memory update
        f_el_new = (f.ravel() - (b if b is not None else 0.0)) / alpha
        if self.prony:
            _, e, gam, _ = self._visco_constants(dt)
            self.h *= e[:, None]
            self.h += gam[:, None] * (f_el_new - self.f_el)
            self._advance_memory_images(u0w, alpha, e, gam)
        self.f_el = f_el_new
        self.f = f
        self.time += dt
        self._version += 1
        self._pose = (p, Rm)
        self.last = self._result(p, Rm, it, res)
        return self.last

    def _fast_ready(self, dt: float) -> bool:
        """Whether the compiled whole step (:func:`_kernel.step_reference`) can run: the
        working set's blocks (C, R, X, memory images) are those of the kept set."""
        w = self._work_idx
        return (self._work is not None and self._cw_key is w and self._X_key is w and self._R_key is w
                and (not self.prony or (self._mem_key is w and self._vc_dt == dt)) and self._cw_alpha == self._alpha_of(dt))

    def _alpha_of(self, dt: float) -> float:
        return self._visco_constants(dt)[0] if self.prony else 1.0

    def _fast_args(self) -> tuple:
        """The arguments of :func:`_kernel.step_reference` after ``p, Rm`` (the kept working
        set's arrays, the state arrays it updates in place, the options' scalars): valid
        while :meth:`_fast_ready` holds (the Python path rebinds some of them)."""
        opt = self.options
        c = self._fast_consts
        if c is None or c[0] is not opt:
            c = self._fast_consts = (opt, self._kind, float(self.probe.radius), self._half, float(opt.work_margin),
                                     float(opt.friction), float(opt.gap_tol), float(opt.max_penetration),
                                     int(opt.max_iterations), int(opt.friction_passes), float(opt.force_tol))
        _, kind, radius, half, margin, mu, tol, max_pen, max_it, passes, force_tol = c
        if self.prony:
            alpha, e, gam, _ = self._vc  # _fast_ready checked that they are dt's
            ge, ggam, Y, Z = self._vc_ge, self._vc_ggam, self._mem_Y, self._mem_Z
        else:
            alpha, e, gam, ge, ggam, Y, Z = 1.0, _EMPTY, _EMPTY, _EMPTY, 0.0, _EMPTY2, _EMPTY
        return (self._Xxy, margin, self._work, self._work_idx, self._Xw, self._cw, self._czw, self._R_w, self._rim,
                self.active, self.xi, self.f, self._touched, self.h, self.f_el, ge, ggam, e, gam, alpha, Y, Z,
                mu, tol, max_pen, max_it, passes, force_tol), (kind, radius, half, self._parts)

    def _step_fast(self, p, Rm, dt) -> ContactResult | None:
        """The default path's step in one compiled call (the same arithmetic as the Python
        path below it, which runs when the working set must be rebuilt: returns None)."""
        opt = self.options
        args, (kind, radius, half, parts) = self._fast_args()
        w = self._work_idx
        status, it, res, rounds, rim_hit, n_active, F, T, base, u, u0w, nmiss = self._kernel.step_reference(
            kind, radius, half, parts, p, np.ascontiguousarray(Rm), *args)
        if status == 3:
            return None
        self.footprint_releases += nmiss
        if status == 1:
            raise SimulationDiverged(
                f"contact did not converge in {opt.max_iterations} passes at t = {self.time:.6f} s"
            )
        if status == 2:
            raise SimulationDiverged(f"contact residual {res:.3g} m at t = {self.time:.6f} s")
        self.rim_contact_steps += int(rim_hit)
        self._uw, self._u0w, self._widx, self._tangential_rounds = u, u0w, w, rounds
        self.time += dt
        self._version += 1
        self._pose = (p, Rm)
        depth = max(0.0, -self._lowest_z(p, Rm))
        self.last = ContactResult(F, T, base[:3], base[3:], depth, n_active, it, res)
        return self.last

    def _check_coverage(self, p, Rm) -> None:
        """The candidates and the working set must hold the whole contact patch: an active
        node on the rim of the condensed region, or farther than ``work_margin`` from the
        probe's shadow, means nodes left out could touch the probe (a clipped patch, a
        wrong force), so the step is a failure, with the reason (geometry="current"; the
        default "reference" path only counts rim steps in ``rim_contact_steps``)."""
        act = self.active
        if not act.any():
            return
        if self.options.geometry == "reference":
            # version-1 behaviour kept for the default path (campaigns of other work streams
            # depend on it); the clipped steps are counted, not raised. Measured: the demo's
            # arm OCT-training trials reach the rim of their 6 mm region after ~2 s.
            self.rim_contact_steps += int((act & self._rim).any())
            return
        if (act & self._rim).any():
            raise SimulationDiverged(
                f"contact patch reaches the edge of the condensed region (mesh.contact_radius = "
                f"{self.mesh_spec.contact_radius:g} m) at t = {self.time:.6f} s: enlarge mesh.contact_radius"
            )
        ia = np.nonzero(act)[0]
        dist = self._shadow(p, Rm, self.X[ia, :2])
        if dist.max() >= self.options.work_margin:
            raise SimulationDiverged(
                f"contact {dist.max():.3g} m outside the probe's shadow (>= contact.work_margin = "
                f"{self.options.work_margin:g} m) at t = {self.time:.6f} s: enlarge contact.work_margin"
            )

    def _memory_displacement(self, widx: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
        """Working-set displacement of the viscoelastic memory forces b [m]: -C[w, :] b / alpha.

        b = sum_k g_k e_k h_k - ggam f_el is linear in the Prony state, so C[w, :] b is kept
        as the same recursion on its images, Y_k = C[w, :] h_k and Z = C[w, :] f_el
        (:meth:`_advance_memory_images` after each solve: O(working set) per step, where a
        product with C[w, touched] costs O(working set x touched nodes)). The images are
        rebuilt from h and f_el by that product only when the working set changes. Equal
        to the direct product to round-off (tested)."""
        if self._mem_key is not widx:
            self._mem_key = widx
            k = len(self.prony)
            s = np.nonzero(self._touched)[0]
            if len(s):
                wd = (3 * widx[:, None] + np.arange(3)).ravel()
                cd = (3 * s[:, None] + np.arange(3)).ravel()
                blk = self.fe.C.take(wd, axis=0).take(cd, axis=1)
                self._mem_Y = self.h[:, cd] @ blk.T  # (K, 3nw)
                self._mem_Z = blk @ self.f_el[cd]
            else:
                self._mem_Y = np.zeros((k, 3 * len(widx)))
                self._mem_Z = np.zeros(3 * len(widx))
        self._mem_Cb = self._vc_ge @ self._mem_Y - self._vc_ggam * self._mem_Z  # C[w, :] b
        return self._mem_Cb * (-1.0 / alpha)

    def _advance_memory_images(self, u0w: np.ndarray, alpha: float, e: np.ndarray, gam: np.ndarray) -> None:
        """Step Y_k, Z like h_k, f_el: with f_el' = (f - b) / alpha, C f_el' = (C f - C b) / alpha,
        where C[w, :] f = alpha (u_w - u0_w) is the solve's own displacement (f acts on the
        working set only; the solve used Cw = C_ww / alpha)."""
        z_new = (alpha * (self._uw.ravel() - u0w) - self._mem_Cb) / alpha
        self._mem_Y *= e[:, None]
        self._mem_Y += gam[:, None] * (z_new - self._mem_Z)
        self._mem_Z = z_new

    def _memory_displacement_direct(self, widx: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
        """-C[w, touched] b[touched] / alpha by the product itself (the reference the
        recursion of :meth:`_memory_displacement` is tested against)."""
        s = np.nonzero(self._touched)[0]
        if not len(s):
            return np.zeros(3 * len(widx))
        wd = (3 * widx[:, None] + np.arange(3)).ravel()
        cd = (3 * s[:, None] + np.arange(3)).ravel()
        return self.fe.C.take(wd, axis=0).take(cd, axis=1) @ b[cd] * (-1.0 / alpha)

    def _visco_constants(self, dt: float):
        """(alpha, e_k, gamma_k) of the recursive Prony convolution for step dt (cached)."""
        if getattr(self, "_vc_dt", None) != dt:
            e = np.array([math.exp(-dt / tau) for _, tau in self.prony])
            gam = np.array([tau / dt * (1.0 - ek) for (_, tau), ek in zip(self.prony, e)])
            g = np.array([g for g, _ in self.prony])
            self._vc = (1.0 + float(g @ gam), e, gam, g)
            self._vc_ge, self._vc_ggam = g * e, float(g @ gam)
            self._vc_dt = dt
        return self._vc

    def _visco_terms(self, dt: float):
        if not self.prony:
            return 1.0, None
        alpha = self._visco_constants(dt)[0]
        b = self._vc_ge @ self.h - self._vc_ggam * self.f_el
        return alpha, b

    def _block(self, rows: np.ndarray, cols: np.ndarray | None, scale: float = 1.0,
               z_columns: bool = False) -> np.ndarray:
        """C[rows, cols] on node index sets (3 DOFs each), from a small LRU cache: a
        periodic motion revisits the same working sets, and extraction costs more than
        the contact solve itself. ``z_columns``: the block's vertical columns
        C[rows, cols][:, 2::3], contiguous (what the kernel's u_z update reads)."""
        key = (rows.tobytes(), None if cols is None else cols.tobytes(), scale, z_columns)
        hit = self._blocks.get(key)
        if hit is None:
            if z_columns:
                from ._kernel import z_columns as zc

                hit = zc(self._block(rows, cols, scale))
            else:
                rd = (3 * rows[:, None] + np.arange(3)).ravel()
                cd = rd if cols is None else (3 * cols[:, None] + np.arange(3)).ravel()
                hit = np.ascontiguousarray(self.fe.C.take(rd, axis=0).take(cd, axis=1))
                if scale != 1.0:
                    hit *= scale
            if len(self._blocks) >= 64:
                self._blocks.pop(next(iter(self._blocks)))
            self._blocks[key] = hit
        return hit

    def _working_set(self, p: np.ndarray, Rm: np.ndarray) -> np.ndarray:
        """Candidate nodes that can touch the probe this step: the active ones and those
        whose reference (x, y) lies under the probe footprint widened by work_margin.

        The set is kept while it still contains them, and rebuilt with an extra
        ``work_reuse`` margin when not, so that the dense block of C it needs is reused
        over many steps (block extraction costs more than the contact solve itself).
        """
        need = self.active | self._under_footprint(p, Rm, self.options.work_margin)
        cur = self._work
        if cur is not None and not (need & ~cur).any():
            return self._work_idx
        wide = self.active | self._under_footprint(p, Rm, self.options.work_margin + self.options.work_reuse)
        self._work = wide
        self._work_idx = np.nonzero(wide)[0]
        return self._work_idx

    def _R_block(self, w: np.ndarray) -> np.ndarray:
        """Base-reaction operator columns of the working set (cached with the set)."""
        if getattr(self, "_R_key", None) is not w:
            wd = (3 * w[:, None] + np.arange(3)).ravel()
            self._R_w = np.ascontiguousarray(self.fe.R[:, wd])
            self._R_key = w
        return self._R_w

    def _under_footprint(self, p, Rm, margin: float) -> np.ndarray:
        """Candidates whose reference (x, y) lies within ``margin`` [m] of the vertical shadow
        of the probe's part below z = work_margin (tissue near a deep probe moves inward
        and down by millimetres but laterally by less than the margin: checked per step,
        see :meth:`_check_coverage`)."""
        if getattr(self, "_Xxy", None) is None:
            self._Xxy = np.ascontiguousarray(self.X[:, :2])
        return self._shadow(p, Rm, self._Xxy) < margin

    def _shadow(self, p, Rm, xy) -> np.ndarray:
        """probe_shadow_distance of ``xy`` below z = work_margin [m]; compiled for the
        capsule-union probes unless engine="numpy" (the same formula, tested equal)."""
        if self.options.engine == "numpy" or isinstance(self.probe, ParaboloidProbe):
            return probe_shadow_distance(self.probe, p, Rm, xy, z_top=self.options.work_margin)
        if self._kernel is None:
            from . import _kernel

            self._kernel = _kernel
        out = np.empty(len(xy))
        self._kernel.shadow_distance(self._capsule_parts(), p, Rm, np.ascontiguousarray(xy),
                                     float(self.options.work_margin), out)
        return out

    def _capsule_parts(self) -> np.ndarray:
        """The probe as capsules (k, 7): a, b (probe frame) [m] and radius [m] (cached)."""
        if getattr(self, "_parts", None) is None:
            if isinstance(self.probe, ParaboloidProbe):
                self._parts = np.zeros((0, 7))
            else:
                from .probes import probe_parts

                self._parts = np.array([np.concatenate([a, b, [r]]) for a, b, r in probe_parts(self.probe)])
        return self._parts

    def _lowest_z_parts(self) -> np.ndarray | None:
        """What a compiled caller of :meth:`_lowest_z` needs: an empty (0, 7) array where it is
        ``p_z - radius`` (a bare sphere), the capsule parts where it is the kernel's
        ``lowest_z``, None where it is neither (``probe_lowest_z`` in Python)."""
        if isinstance(self.probe, SphereProbe) and self.probe.shaft is None:
            return _EMPTY_PARTS
        if isinstance(self.probe, SphereProbe) and self._kernel is not None:
            return self._capsule_parts()
        return None

    def _lowest_z(self, p, Rm) -> float:
        """probe_lowest_z [m], from the cached capsule parts where the probe is a union of capsules."""
        if isinstance(self.probe, ParaboloidProbe) or (isinstance(self.probe, SphereProbe) and self.probe.shaft is None):
            return float(p[2] - self.probe.radius)
        if isinstance(self.probe, SphereProbe) and self._kernel is not None:
            return float(self._kernel.lowest_z(self._capsule_parts(), p, Rm))
        return probe_lowest_z(self.probe, p, Rm)

    def _solve(self, p, Rm, widx, Ce, u0w):
        current = self.options.geometry == "current"
        if self.options.engine == "numpy":
            if current:
                return self._solve_numpy(p, Rm, widx, Ce, u0w)
            return self._solve_numpy_reference(p, Rm, widx, Ce, u0w)
        if self._kernel is None:
            from . import _kernel  # numba: imported on first use, then kept (an import statement per step costs ~60 us)

            self._kernel = _kernel
        if current:
            return self._solve_kernel_current(p, Rm, widx, Ce, u0w)
        contact_step = self._kernel.contact_step
        opt = self.options
        if getattr(self, "_X_key", None) is not widx:
            self._Xw = np.ascontiguousarray(self.X[widx])
            self._X_key = widx
        X = self._Xw
        active = self.active[widx].copy()
        xi = np.ascontiguousarray(self.xi[widx])
        f = np.ascontiguousarray(self.f[widx])
        kind = 0 if isinstance(self.probe, SphereProbe) else (2 if isinstance(self.probe, ParaboloidProbe) else 1)
        half = getattr(self.probe, "half_length", 0.0)
        Ce = np.ascontiguousarray(Ce)
        Cz = self._czw if Ce is self._cw else self._kernel.z_columns(Ce)
        status, it, res, rounds, u, phi, nmiss = contact_step(
            kind, float(self.probe.radius), float(half), p, np.ascontiguousarray(Rm), X,
            Ce, Cz, np.ascontiguousarray(u0w), active, xi, f, float(opt.friction),
            float(opt.gap_tol), float(opt.max_penetration), int(opt.max_iterations),
            int(opt.friction_passes), float(opt.force_tol),
        )
        self.footprint_releases += nmiss
        if status == 1:
            raise SimulationDiverged(
                f"contact did not converge in {opt.max_iterations} passes at t = {self.time:.6f} s"
            )
        if status == 2 or not math.isfinite(float(f.sum())):
            raise SimulationDiverged(f"contact residual {res:.3g} m at t = {self.time:.6f} s")
        self._u0w = u0w
        return self._store(widx, active, xi, f, u, rounds), it, res

    def _solve_kernel_current(self, p, Rm, widx, Ce, u0w):
        opt = self.options
        if getattr(self, "_X_key", None) is not widx:
            self._Xw = np.ascontiguousarray(self.X[widx])
            self._X_key = widx
        self._capsule_parts()
        kind = 2 if isinstance(self.probe, ParaboloidProbe) else 0
        active = self.active[widx].copy()
        xi = np.ascontiguousarray(self.xi[widx])
        f = np.ascontiguousarray(self.f[widx])
        try:
            status, it, res, rounds, u, g = self._kernel.contact_step_current(
                kind, self._parts, float(self.probe.radius), p, np.ascontiguousarray(Rm), self._Xw,
                np.ascontiguousarray(Ce), np.ascontiguousarray(u0w), active, xi, f, float(opt.friction),
                float(opt.gap_tol), float(opt.max_penetration), int(opt.max_iterations),
                int(opt.friction_passes), float(opt.force_tol), float(opt.normal_tol),
            )
        except np.linalg.LinAlgError as e:  # a Cholesky / LU of the contact matrices failed
            raise SimulationDiverged(f"contact matrices singular at t = {self.time:.6f} s: {e}") from e
        if status == 1:
            raise SimulationDiverged(
                f"contact did not converge in {opt.max_iterations} passes at t = {self.time:.6f} s"
            )
        if status == 2 or not math.isfinite(float(f.sum())):
            raise SimulationDiverged(f"contact residual {res:.3g} m at t = {self.time:.6f} s")
        self._u0w = u0w
        return self._store(widx, active, xi, f, u, rounds), it, res

    def _checked_residual(self, gap: np.ndarray, active: np.ndarray, f: np.ndarray, it: int) -> float:
        """The contact residual [m] of a converged solve (the active nodes' |gap|, the others'
        penetration); SimulationDiverged when it exceeds ``max_penetration`` or a force is
        not finite (both numpy solves)."""
        inact = ~active
        pen = max(0.0, -gap[inact].min()) if inact.any() else 0.0
        res = float(max(pen, np.abs(gap[active]).max() if active.any() else 0.0))
        if res > self.options.max_penetration or not np.all(np.isfinite(f)):
            raise SimulationDiverged(
                f"contact residual {res:.3g} m at t = {self.time:.6f} s (penetration {pen:.3g} m, "
                f"{int(active.sum())} active, {it} passes)"
            )
        return res

    def _solve_numpy(self, p: np.ndarray, Rm: np.ndarray, widx: np.ndarray, Ce: np.ndarray, u0w: np.ndarray):
        """Quasi-static contact on the working set, in the deformed configuration.

        Node i is at x_i = X_i + u_i, u = u0 + C f; its gap g_i is the signed distance of
        x_i to the probe (``probe_signed_distance``), n_i the probe's outward normal at the
        closest point cp_i, and the force on the node f_i = lambda_i n_i + t_i with
        lambda_i >= 0 and t_i in the tangent plane of n_i (|t_i| <= mu lambda_i).

        Alternates (i) the normal problem with the tangential forces held: a primal-dual
        active set on the gap linearised at the current positions, n_a . x_a = n_a . cp_a
        for the active nodes (M_ab = n_a^T C_ab n_b, SPD), re-linearised (new normals and
        closest points) after every solve until every active gap is within ``gap_tol``, no
        inactive node penetrates and no force is tensile; (ii) the tangential Coulomb
        problem in each node's tangent plane (basis T_i) with the normal forces held: stick
        to the probe point the node touched (probe-frame xi) or slide on the cone
        (Tresca solve with radial return, W_ab = T_a^T C_ab T_b). Repeats as in the vertical
        formulation (``friction_passes``, warm started over steps).

        The re-linearisation of (i) is a fixed point x_A = G(x_A) of the active nodes'
        positions that contracts by only ~0.6 per pass at 3 mm (`bench contact`); between
        passes on one active set, the next linearisation point is an Anderson step on it
        (``anderson`` below; 12.6 -> 8.2 passes per step with friction, 5.6 -> 4.2
        frictionless). The convergence test is the one above, at the true positions.
        """
        mu = self.options.friction
        tol = self.options.gap_tol
        opt = self.options

        def anderson(hist: list, r: np.ndarray, go: np.ndarray):
            """Next linearisation point of the active nodes for the fixed point x_A = G(x_A)
            (positions -> normals and closest points -> normal solve -> positions), whose
            plain iteration contracts by only ~0.6 per pass at 3 mm: Anderson acceleration,
            type II, depth 2. r = G(x) - x and go = G(x) join the history (restarted when the
            active set changes, by the caller, and when the residual grew); with the m <= 2
            differences dR, dG of consecutive entries, gamma minimises |r - dR gamma| (2 x 2
            normal equations, written out; nearly collinear differences drop the older one)
            and the next point is go - dG gamma; None: take the plain step x = go. The
            convergence test is unchanged (true gaps and normal turn at x_out), only the way
            to it is shorter. ``_kernel._anderson`` is the same arithmetic."""
            if hist and r @ r > hist[-1][0] @ hist[-1][0]:
                hist.clear()
            if len(hist) == 3:
                hist.pop(0)
            hist.append((r, go))
            if len(hist) == 3:
                d0, d1 = hist[1][0] - hist[0][0], hist[2][0] - hist[1][0]
                h00, h01, h11 = d0 @ d0, d0 @ d1, d1 @ d1
                det = h00 * h11 - h01 * h01
                if det > 1e-10 * h00 * h11:
                    g0 = (h11 * (d0 @ r) - h01 * (d1 @ r)) / det
                    g1 = (h00 * (d1 @ r) - h01 * (d0 @ r)) / det
                    return go - g0 * (hist[1][1] - hist[0][1]) - g1 * (hist[2][1] - hist[1][1])
                hist.pop(0)
            if len(hist) == 2:
                d0 = hist[1][0] - hist[0][0]
                h00 = d0 @ d0
                if h00 > 0.0:
                    return go - (d0 @ r) / h00 * (hist[1][1] - hist[0][1])
                hist.pop(0)
            return None

        X = self.X[widx]
        nw = len(widx)
        self._u0w = u0w
        u0 = u0w.reshape(-1, 3)
        C4 = Ce.reshape(nw, 3, nw, 3)
        active = self.active[widx].copy()
        xi = self.xi[widx].copy()
        f = self.f[widx].copy()
        f[~active] = 0.0
        released = np.zeros(nw, dtype=bool)
        u = self._displacement_w(Ce, np.arange(nw), f)
        g, nrm, cp = self._gap(p, Rm, X + u)
        it = 0
        rounds = 0
        final = final_done = False
        for outer in range(opt.max_iterations):
            final_done = final
            # split the forces at the current normals; sliding nodes (on the cone) keep their
            # direction s (re-projected on each new tangent plane), sticking nodes their t
            lam = np.einsum("ij,ij->i", f, nrm)
            t = np.where(active[:, None] & (mu > 0), f - lam[:, None] * nrm, 0.0)  # frictionless: none held
            tn = np.linalg.norm(t, axis=1)
            slide = active & (mu > 0) & (tn > 0) & (tn >= mu * np.maximum(lam, 0.0) * (1 - 1e-6))
            sdir = np.where(slide[:, None], t / np.maximum(tn, 1e-300)[:, None], 0.0)
            normal_ok = False
            x_in = X + u  # where the normals and closest points of this pass were evaluated
            hist: list = []  # Anderson history (x_in, x_out) of the current active set
            for _ in range(opt.max_iterations):
                it += 1
                thr = np.where(released, -0.5 * opt.max_penetration, -tol)
                new = (~active) & (g < thr)
                if new.any():
                    hist = []
                    active |= new
                    xi[new] = (cp[new] - p) @ Rm  # attachment point on the probe (probe frame)
                    t[new] = 0.0
                    slide[new] = False
                A = np.nonzero(active)[0]
                if len(A) == 0:
                    f[:] = 0.0
                    normal_ok = True
                    break
                nA = nrm[A]
                # keep the held tangential forces / slide directions in the current tangent planes
                t[A] -= np.einsum("ij,ij->i", t[A], nA)[:, None] * nA
                sdir[A] -= np.einsum("ij,ij->i", sdir[A], nA)[:, None] * nA
                sn = np.linalg.norm(sdir[A], axis=1)
                sdir[A] = np.where((sn > 0)[:, None], sdir[A] / np.maximum(sn, 1e-300)[:, None], 0.0)
                neff = nA + np.where(slide[A][:, None], mu * sdir[A], 0.0)  # force per unit lambda
                t_hold = np.where((active & ~slide)[:, None], t, 0.0)
                v = (Ce @ t_hold.ravel()).reshape(-1, 3)
                CAA = C4[A][:, :, A, :]
                M = np.einsum("ak,akbl,bl->ab", nA, CAA, neff)
                rhs = np.einsum("ij,ij->i", nA, cp[A] - X[A] - u0[A] - v[A])
                lamA = np.linalg.solve(M, rhs)
                f[:] = 0.0
                f[A] = lamA[:, None] * neff + t_hold[A]
                u = self._displacement_w(Ce, np.arange(nw), f)
                x_out = X + u
                g, nrm, cp = self._gap(p, Rm, x_out)
                rel = lamA < -1e-12 * max(1.0, np.abs(lamA).max())
                if rel.any():
                    gone = A[rel]
                    released[gone] = True
                    active[gone] = False
                    f[gone] = 0.0
                    t[gone] = 0.0
                    slide[gone] = False
                    x_in, hist = x_out, []
                    continue
                thr = np.where(released, -0.5 * opt.max_penetration, -tol)
                pending = (~active) & (g < thr)
                turn = np.abs(nrm[A] - nA).max()  # change of the normals the forces act along
                if not pending.any() and np.abs(g[A]).max() <= tol and turn <= opt.normal_tol:
                    normal_ok = True
                    break
                # not converged: the next linearisation point of the active nodes, by Anderson
                # acceleration of the fixed point x_A -> x_A(forces along n(x_A)) (the plain
                # re-linearisation contracts by only ~0.6 per pass at 3 mm)
                x_next = anderson(hist, (x_out[A] - x_in[A]).ravel(), x_out[A].ravel())
                x_in = x_out
                if x_next is not None:
                    x_in = x_out.copy()
                    x_in[A] = x_next.reshape(-1, 3)
                    g[A], nrm[A], cp[A] = self._gap(p, Rm, x_in[A])
            if not normal_ok:
                raise SimulationDiverged(
                    f"contact normal problem did not converge in {opt.max_iterations} passes at t = "
                    f"{self.time:.6f} s (largest active gap {np.abs(g[active]).max(initial=0.0):.3g} m)"
                )
            if mu <= 0 or final_done:
                break
            # ---- tangential: Coulomb discs in each node's tangent plane, normal forces held
            A = np.nonzero(active)[0]
            if len(A) == 0:
                break
            nA = nrm[A]
            lamA = np.maximum(np.einsum("ij,ij->i", f[A], nA), 0.0)
            T = _tangent_basis(nA)  # (na, 3, 2)
            fn = np.zeros((nw, 3))
            fn[A] = lamA[:, None] * nA  # the held normal forces
            vN = (Ce @ fn.ravel()).reshape(-1, 3)
            target = p + xi[A] @ Rm.T  # stick: back to the probe point first touched
            b = np.einsum("aki,ak->ai", T, target - X[A] - u0[A] - vN[A]).ravel()
            W = np.einsum("aki,akbl,blj->aibj", T, C4[A][:, :, A, :], T).reshape(2 * len(A), 2 * len(A))
            tau = np.einsum("aki,ak->ai", T, f[A]).ravel()
            t_old = f[A] - fn[A]
            rounds += _tresca_numpy(W, b, mu * lamA, tau, np.ones(len(A), dtype=bool))
            tA = np.einsum("aki,ai->ak", T, tau.reshape(-1, 2))
            f[A] = lamA[:, None] * nA + tA
            u = self._displacement_w(Ce, np.arange(nw), f)
            g, nrm, cp = self._gap(p, Rm, X + u)
            dz = np.abs(tA - t_old).max(initial=0.0)
            scale = max(lamA.max(initial=0.0), 1e-12)
            if dz <= opt.force_tol * scale or outer + 1 >= opt.friction_passes:
                final = True  # one more normal solve below makes the gaps exact again
            if final_done:
                break
        else:
            raise SimulationDiverged(
                f"contact did not converge in {opt.max_iterations} outer passes at t = {self.time:.6f} s"
            )
        res = self._checked_residual(g, active, f, it)
        if mu > 0:
            # sliding nodes (on the cone) re-attach where they now touch the probe
            lam = np.einsum("ij,ij->i", f, nrm)
            tn = np.linalg.norm(f - lam[:, None] * nrm, axis=1)
            sliding = active & (tn > 0) & (tn >= mu * lam * (1 - 1e-6))
            xi[sliding] = (cp[sliding] - p) @ Rm
        return self._store(widx, active, xi, f, u, rounds), it, res

    def _solve_numpy_reference(self, p: np.ndarray, Rm: np.ndarray, widx: np.ndarray, Ce: np.ndarray, u0w: np.ndarray):
        """Quasi-static contact on the working set, reference-configuration (vertical) gap
        (``geometry="reference"``, the small-deformation Signorini model of version 1).

        Alternates (i) the exact normal problem (vertical Signorini gap, primal-dual active
        set, tangential forces held) and (ii) the tangential Coulomb problem with the
        normal forces held (projected block Gauss-Seidel on the 2x2 nodal blocks, warm
        started: a node sticks to its probe attachment point while |f_t| < mu f_n, else
        slides with |f_t| = mu f_n opposing its slip). Repeats until the forces settle.
        """
        mu = self.options.friction
        tol = self.options.gap_tol
        opt = self.options
        X = self.X[widx]
        nw = len(widx)
        self._u0w = u0w
        u0 = u0w.reshape(-1, 3)
        active = self.active[widx].copy()
        xi = self.xi[widx].copy()
        f = self.f[widx].copy()
        f[~active] = 0.0
        zd = 3 * np.arange(nw) + 2
        Wzz = Ce[np.ix_(zd, zd)]
        if mu > 0:
            td = np.stack([3 * np.arange(nw), 3 * np.arange(nw) + 1], axis=1).ravel()
            Wtt = np.ascontiguousarray(Ce[np.ix_(td, td)])
            Wtz = Ce[np.ix_(td, zd)]
            Wzt = Ce[np.ix_(zd, td)]
        released = np.zeros(nw, dtype=bool)
        u = self._displacement_w(Ce, np.arange(nw), f)
        phi, _, cp = self._gap_vertical(p, Rm, X, X + u)
        # active nodes whose vertical ray now misses the probe are released (see the kernel)
        miss = active & np.isinf(phi)
        if miss.any():
            self.footprint_releases += int(miss.sum())
            active &= ~miss
            f[miss] = 0.0
            u = self._displacement_w(Ce, np.arange(nw), f)
            phi, _, cp = self._gap_vertical(p, Rm, X, X + u)
        it = 0
        rounds = 0
        final = final_done = False
        for outer in range(opt.max_iterations):
            final_done = final
            # ---- normal: active set on lam = -f_z. Sticking nodes' tangential forces are held;
            # sliding nodes' follow lam (t = mu lam tau), which the normal solve includes.
            if mu > 0:
                tn = np.linalg.norm(f[:, :2], axis=1)
                slide = active & (tn >= mu * np.maximum(-f[:, 2], 0.0) * (1 - 1e-6)) & (tn > 0)
                tau = np.zeros((nw, 2))
                tau[slide] = f[slide, :2] / tn[slide, None]
            for _ in range(opt.max_iterations):
                it += 1
                new = (~active) & (phi < np.where(released, -0.5 * opt.max_penetration, -tol))
                if new.any():
                    active |= new
                    xi[new] = (cp[new] - p) @ Rm  # attachment point on the probe
                    f[new, :2] = 0.0
                    if mu > 0:
                        slide[new] = False
                A = np.nonzero(active)[0]
                if len(A) == 0:
                    f[:] = 0.0
                    break
                # u_z = u0_z - Wzz lam + Wzt t = cp_z - X_z on active nodes
                rhs = cp[A, 2] - X[A, 2] - u0[A, 2]
                M = -Wzz[np.ix_(A, A)]
                if mu > 0:
                    t_hold = np.where((active & ~slide)[:, None], f[:, :2], 0.0)
                    rhs = rhs - (Wzt[A] @ t_hold.ravel())
                    S = A[slide[A]]
                    if len(S):
                        cols = np.nonzero(slide[A])[0]
                        M[:, cols] += mu * (Wzt[np.ix_(A, 2 * S)] * tau[S, 0] + Wzt[np.ix_(A, 2 * S + 1)] * tau[S, 1])
                lam = np.linalg.solve(M, rhs)
                f[:, 2] = 0.0
                f[A, 2] = -lam
                if mu > 0:
                    f[slide, :2] = mu * np.maximum(-f[slide, 2], 0.0)[:, None] * tau[slide]
                u = self._displacement_w(Ce, np.arange(nw), f)
                phi, _, cp = self._gap_vertical(p, Rm, X, X + u)
                rel = lam < -1e-12 * max(1.0, np.abs(lam).max())
                pending = (~active) & (phi < np.where(released, -0.5 * opt.max_penetration, -tol))
                if rel.any():
                    gone = A[rel]
                    released[gone] = True
                    active[gone] = False
                    f[gone] = 0.0
                    if mu > 0:
                        slide[gone] = False
                elif not pending.any():
                    break
            if mu <= 0 or final_done:
                break
            # ---- tangential: Coulomb discs, normal forces held
            lim = np.where(active, mu * np.maximum(-f[:, 2], 0.0), 0.0)
            target = (p + xi @ Rm.T)[:, :2] - X[:, :2] - u0[:, :2]
            b = (target - (Wtz @ f[:, 2]).reshape(-1, 2)).ravel()
            t_old = f[:, :2].copy()
            t = np.ascontiguousarray(f[:, :2].ravel())
            rounds += _tresca_numpy(Wtt, b, lim, t, active)
            f[:, :2] = t.reshape(-1, 2)
            u = self._displacement_w(Ce, np.arange(nw), f)
            phi, _, cp = self._gap_vertical(p, Rm, X, X + u)
            dz = np.abs(f[:, :2] - t_old).max(initial=0.0)
            scale = max(np.abs(f[:, 2]).max(initial=0.0), 1e-12)
            if dz <= opt.force_tol * scale or outer + 1 >= opt.friction_passes:
                final = True  # one more normal solve below makes the gaps exact again
            if final_done:
                break
        else:
            raise SimulationDiverged(
                f"contact did not converge in {opt.max_iterations} outer passes at t = {self.time:.6f} s"
            )
        res = self._checked_residual(phi, active, f, it)
        if mu > 0:
            # sliding nodes (on the cone) re-attach where they now are
            ftn = np.linalg.norm(f[:, :2], axis=1)
            sliding = active & (ftn >= mu * (-f[:, 2]) * (1 - 1e-6))
            xi[sliding] = (np.column_stack([X[sliding, :2] + u[sliding, :2], cp[sliding, 2]]) - p) @ Rm
        return self._store(widx, active, xi, f, u, rounds), it, res

    def _gap_vertical(self, p, Rm, X, x):
        """Vertical gap at the node's reference (x, y) (Signorini, small deformation: well
        posed also where the probe wall is steep, e.g. past a sphere's equator)."""
        q = np.column_stack([X[:, 0], X[:, 1], x[:, 2]])
        phi, nrm, cp = probe_vertical_gap(self.probe, p, Rm, q)
        cp[:, :2] = x[:, :2]  # contact point above the node's current lateral position
        return phi, nrm, cp

    def _store(self, widx, active, xi, f, u, rounds) -> np.ndarray:
        """Write the working set's contact state back; returns forces on all candidates."""
        self.active = np.zeros(self.nc, dtype=bool)
        self.active[widx] = active
        self.xi[widx] = xi
        f_full = np.zeros((self.nc, 3))
        f_full[widx] = f
        self._widx = widx
        self._uw = u
        self._tangential_rounds = rounds
        return f_full

    def _gap(self, p, Rm, x):
        """Signed distance g, probe normal and closest probe point of current positions x."""
        return probe_signed_distance(self.probe, p, Rm, x)

    def _displacement_w(self, Ce: np.ndarray, idx: np.ndarray, fA: np.ndarray) -> np.ndarray:
        """u (nw, 3) of the working-set nodes given forces on working-set nodes idx."""
        if len(idx) == 0:
            return self._u0w.reshape(-1, 3).copy()
        if len(idx) == Ce.shape[0] // 3:
            return (self._u0w + Ce @ fA.ravel()).reshape(-1, 3)
        dofs = (3 * idx[:, None] + np.arange(3)).ravel()
        return (self._u0w + Ce[:, dofs] @ fA.ravel()).reshape(-1, 3)

    # ------------------------------------------------------------------ outputs
    def _result(self, p, Rm, it, res) -> ContactResult:
        w = self._widx
        f = self.f[w]
        if self._kernel is not None:
            # the same sums compiled: probe force, torque of -f at x = X + u about p, base wrench
            F_probe, T_probe, base = self._kernel.wrench(self._Xw, self._uw, f, p, self._R_block(w))
        else:
            x = self.X[w] + self._uw
            F_probe = -f.sum(axis=0)
            # torque of the nodal forces -f at x about p (sum of r x F, written out: np.cross
            # costs more than the rest of this function)
            r = x - p
            T_probe = -np.array([
                r[:, 1] @ f[:, 2] - r[:, 2] @ f[:, 1],
                r[:, 2] @ f[:, 0] - r[:, 0] @ f[:, 2],
                r[:, 0] @ f[:, 1] - r[:, 1] @ f[:, 0],
            ])
            base = self._R_block(w) @ f.ravel()
        depth = max(0.0, -self._lowest_z(p, Rm))
        return ContactResult(F_probe, T_probe, base[:3], base[3:], depth, int(np.count_nonzero(self.active)), it, res)

    def displacement(self, points_ref: np.ndarray) -> np.ndarray:
        """Displacement [m] at reference points (n, 3), phantom frame: the top-surface
        field interpolated linearly over the surface triangulation at each point's
        (x, y) (points outside the top surface get zero). See Simulation.displacement.

        The values, triangles and weights of ``scipy.interpolate.LinearNDInterpolator`` on
        the Delaunay triangulation of the top nodes' (x, y) (``fill_value=0``, NaN -> 0),
        evaluated by the compiled :class:`~palpsim.tissue.tri_interp.TriangleInterpolator`
        (bucket grid built once per phantom; issue 19)."""
        from .tri_interp import top_surface_displacement

        return top_surface_displacement(self, points_ref)

    def surface(self) -> SurfaceState:
        """Deformed top surface (phantom frame) at the current state (cached per state;
        treat the arrays as read-only)."""
        if getattr(self, "_surface_version", None) == self._version:
            return self._surface
        self._surface = self._compute_surface()
        self._surface_version = self._version
        return self._surface

    def _compute_surface(self) -> SurfaceState:
        fe = self.fe
        u = (fe.G @ (self.f_el if self.prony else self.f.ravel()).astype(np.float32)).reshape(-1, 3)
        # the viscoelastic displacement is C f_el: G maps loads to displacements
        verts = fe.top_nodes + u.astype(float)
        tri = fe.top_tris
        fn = np.cross(verts[tri[:, 1]] - verts[tri[:, 0]], verts[tri[:, 2]] - verts[tri[:, 0]])
        vn = np.zeros_like(verts)
        for k in range(3):
            np.add.at(vn, tri[:, k], fn)
        vn /= np.linalg.norm(vn, axis=1, keepdims=True)
        pressure = np.zeros(len(verts))
        if self._pose is not None:
            fnorm = np.linalg.norm(self.f, axis=1)
            pressure[fe.cand] = fnorm / fe.top_area[fe.cand]
        return SurfaceState(verts, tri, vn, pressure, fe.top_nodes)


def _tangent_basis(n: np.ndarray) -> np.ndarray:
    """(n, 3, 2) orthonormal tangent bases of unit normals n (n, 3): t1 = normalised cross
    of n with the coordinate axis least aligned with it, t2 = n x t1 (numba: same rule)."""
    e = np.zeros_like(n)
    k = np.argmin(np.abs(n), axis=1)
    e[np.arange(len(n)), k] = 1.0
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2], axis=2)


def _tresca_numpy(W, b, lim, t, active) -> int:
    """Tangential forces for fixed normal forces (numpy reference of _kernel._tresca):
    stick trial by an exact solve, then radial return of the nodes over their disc."""
    n = len(lim)
    t2 = t.reshape(n, 2)
    b2 = b.reshape(n, 2)
    loaded = active & (lim > 0)
    t2[~loaded] = 0.0
    slide = np.zeros(n, dtype=bool)
    solves = 0
    for _ in range(n + 1):
        S = np.nonzero(loaded & ~slide)[0]
        if len(S) == 0:
            break
        sd = np.stack([2 * S, 2 * S + 1], axis=1).ravel()
        L = np.nonzero(slide)[0]
        ld = np.stack([2 * L, 2 * L + 1], axis=1).ravel()
        r = b2[S].ravel() - (W[np.ix_(sd, ld)] @ t2[L].ravel() if len(L) else 0.0)
        z = np.linalg.solve(W[np.ix_(sd, sd)], r).reshape(-1, 2)
        solves += 1
        nn = np.linalg.norm(z, axis=1)
        over = nn > lim[S] * (1 + 1e-9)
        z[over] *= (lim[S][over] / nn[over])[:, None]
        t2[S] = z
        if not over.any():
            break
        slide[S[over]] = True
    return solves
