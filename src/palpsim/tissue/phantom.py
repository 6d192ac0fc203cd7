"""The tissue phantom: condensed P2 FE model + rigid-probe frictional contact.

One stateful object per phantom. Each call to :meth:`Phantom.step` takes the probe
pose (phantom frame) and the time step and returns the quasi-static contact
response (see :class:`ContactResult`).

Contact formulation (node-to-rigid-surface, exact active set):
- candidate nodes are the top-surface P2 nodes near the sites of interest; their
  displacement is u = u0 + C' f with f the nodal forces from the probe on the tissue
  (C' = C / alpha and u0 the viscoelastic memory term, alpha = 1, u0 = 0 if elastic);
- gap: the deformed node x = X + u must lie on or outside the probe (signed distance
  phi(x) >= 0), f . n >= 0 (push only), complementarity;
- Coulomb friction (coefficient ``friction``): a node in contact *sticks* to the probe
  material point it touched (its probe-frame coordinates xi are fixed) while
  |f_t| <= mu f_n; otherwise it *slips* with f_t = mu f_n tau, tau opposing its slip
  relative to the probe. Stick/slip/separation sets are found by an active-set
  iteration warm-started from the previous step, geometry re-linearised each pass
  (large slip and large probe rotation are handled; the tissue itself is linear).

Viscoelasticity (optional): the matrix material's Prony series E(t) = E_inf(1 +
sum g_k exp(-t/tau_k)) applied to the whole body by the recursive convolution
f = alpha f_el + b, with f_el = K u (elastic internal force) and
h_k(n+1) = exp(-dt/tau_k) h_k(n) + gamma_k (f_el(n+1) - f_el(n)),
gamma_k = tau_k/dt (1 - exp(-dt/tau_k)), alpha = 1 + sum g_k gamma_k,
b = sum g_k (exp(-dt/tau_k) h_k(n) - gamma_k f_el(n)). Exact for a homogeneous body
(every load lives on the candidate DOFs, so the memory does too); with nodules, their
own relaxation is approximated by the matrix's (they are ~50x stiffer and carry little
compliance). Validity: linear elasticity (small strain) is exact for Hertz at small
depth; at depths comparable to the probe radius the FE force falls below
Hertz x Dimitriadis (shared/ARCHITECTURE.md: 0.89 at 3 mm for R = 4 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, SimulationDiverged, check_range
from ..materials import get_material
from .fe import CondensedFE, build_condensed_fe
from .probes import probe_lowest_z, probe_vertical_gap
from .spec import MeshSpec, PhantomSpec
from .types import CapsuleProbe, ContactResult, ProbeShape, SphereProbe, SurfaceState

__all__ = ["Phantom", "ContactOptions"]


@dataclass(frozen=True)
class ContactOptions:
    """Contact solver settings.

    Attributes:
        friction: Coulomb coefficient mu [-] (0 = frictionless).
        viscoelastic: use the matrix material's Prony series (needs one).
        gap_tol: geometric tolerance on the gap [m].
        max_iterations: active-set passes per step before the step is declared failed.
        max_penetration: a converged state penetrating more than this is divergence [m].
        work_margin: nodes closer than this to the probe (vertically) join the step's
            working set [m]; must exceed the probe's motion per step.
        friction_passes: passes in which stick/slip states may change; later passes only
            settle the normal contact (bounds the work per step; the few nodes still at
            the stick/slip boundary then carry a friction force within ~1e-6 of the cone).
    """

    friction: float = 0.0
    viscoelastic: bool = False
    gap_tol: float = 1e-7
    max_iterations: int = 60
    max_penetration: float = 1e-5
    friction_passes: int = 6
    work_margin: float = 0.5e-3

    def __post_init__(self) -> None:
        check_range("contact.friction", self.friction, 0.0, 5.0)
        check_range("contact.gap_tol", self.gap_tol, 1e-12, 1e-4, unit="m")
        check_range("contact.max_iterations", self.max_iterations, 1, 10_000)
        check_range("contact.friction_passes", self.friction_passes, 0, 10_000)
        check_range("contact.max_penetration", self.max_penetration, 0.0, 1e-3, lo_inclusive=False, unit="m")


class Phantom:
    """A FE phantom ready for contact (build once; operators are cached on disk).

    Args:
        spec: the phantom.
        probe: rigid probe shape ("sphere" or "capsule").
        mesh: mesh resolution and sites of interest.
        contact: contact options.
        use_cache: reuse cached meshes/operators.
    """

    def __init__(
        self,
        spec: PhantomSpec,
        probe: ProbeShape,
        mesh: MeshSpec | None = None,
        contact: ContactOptions | None = None,
        use_cache: bool = True,
    ) -> None:
        if not isinstance(probe, (SphereProbe, CapsuleProbe)):
            raise ConfigError("probe", type(probe).__name__, "SphereProbe or CapsuleProbe")
        self.spec = spec
        self.probe = probe
        self.mesh_spec = mesh or MeshSpec()
        for k, (x, y) in enumerate(self.mesh_spec.sites):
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
        self.fe: CondensedFE = build_condensed_fe(spec, self.mesh_spec, use_cache=use_cache)
        fe = self.fe
        self.X = fe.top_nodes[fe.cand]  # (nc, 3) reference positions of the candidates
        self.nc = len(fe.cand)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Undeformed, unloaded, no memory."""
        nc = self.nc
        self.f = np.zeros((nc, 3))  # force from the probe on each candidate node [N]
        self.active = np.zeros(nc, dtype=bool)
        self.stick = np.zeros(nc, dtype=bool)
        self.xi = np.zeros((nc, 3))  # probe-frame attachment point of each active node [m]
        self.tau = np.zeros((nc, 3))  # friction direction of slipping nodes [-]
        self.f_el = np.zeros(3 * nc)
        self.h = np.zeros((len(self.prony), 3 * nc))
        self.u0 = np.zeros(3 * nc)
        self.time = 0.0
        self.last: ContactResult | None = None
        self._pose = None

    # ------------------------------------------------------------------ step
    def step(self, position, rotation=None, dt: float = 1e-3) -> ContactResult:
        """Advance by ``dt`` [s] with the probe at ``position`` [m] / ``rotation`` (phantom frame)."""
        p = np.asarray(position, dtype=float).reshape(3)
        Rm = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(Rm))):
            raise SimulationDiverged(f"non-finite probe pose at t = {self.time:.6f} s: {p}")
        alpha, b = self._visco_terms(dt)
        Ce = self.fe.C / alpha
        self.u0 = -(self.fe.C @ b) / alpha if b is not None else np.zeros(3 * self.nc)
        f, it, res = self._solve(p, Rm, Ce)
        # viscoelastic memory update
        f_el_new = (f.ravel() - (b if b is not None else 0.0)) / alpha
        if self.prony:
            for k, (g, tau) in enumerate(self.prony):
                e = math.exp(-dt / tau)
                gam = tau / dt * (1.0 - e)
                self.h[k] = e * self.h[k] + gam * (f_el_new - self.f_el)
        self.f_el = f_el_new
        self.f = f
        self.time += dt
        self._pose = (p, Rm)
        self.last = self._result(p, Rm, it, res)
        return self.last

    def _visco_terms(self, dt: float):
        if not self.prony:
            return 1.0, None
        alpha = 1.0
        b = np.zeros(3 * self.nc)
        for k, (g, tau) in enumerate(self.prony):
            e = math.exp(-dt / tau)
            gam = tau / dt * (1.0 - e)
            alpha += g * gam
            b += g * (e * self.h[k] - gam * self.f_el)
        return alpha, b

    def _displacement(self, Ce: np.ndarray, idx: np.ndarray, fA: np.ndarray) -> np.ndarray:
        """u (nc, 3) of all candidates given forces fA (len(idx), 3) on nodes idx."""
        if len(idx) == 0:
            return self.u0.reshape(-1, 3).copy()
        dofs = (3 * idx[:, None] + np.arange(3)).ravel()
        return (self.u0 + Ce[:, dofs] @ fA.ravel()).reshape(-1, 3)

    def _solve(self, p: np.ndarray, Rm: np.ndarray, Ce: np.ndarray):
        mu = self.options.friction
        tol = self.options.gap_tol
        X = self.X
        active, stick, xi, tau = self.active.copy(), self.stick.copy(), self.xi.copy(), self.tau.copy()
        f = self.f.copy()
        f[~active] = 0.0
        idx = np.nonzero(active)[0]
        u = self._displacement(Ce, idx, f[idx])
        x = X + u
        phi, nrm, cp = self._gap(p, Rm, X, x)
        # working set: active nodes and nodes within `margin` of the probe; only they can
        # change state in this step, so every pass works on this sub-block of C
        work = active | (phi < self.options.work_margin)
        widx = np.nonzero(work)[0]
        wd = (3 * widx[:, None] + np.arange(3)).ravel()
        Ce = Ce[np.ix_(wd, wd)]
        X = X[widx]
        self._u0w = self.u0[wd]
        u, phi, nrm, cp = u[widx], phi[widx], nrm[widx], cp[widx]
        active, stick, xi, tau, f = active[widx], stick[widx], xi[widx], tau[widx], f[widx]
        xi_prev = self.xi[widx].copy()
        # anti-cycling: a node released in this step needs a clear penetration to come back
        released = np.zeros(len(widx), dtype=bool)
        toggles = np.zeros(len(widx), dtype=np.int64)
        slip_tol = 1e-3 * tol
        for it in range(1, self.options.max_iterations + 1):
            changed = False
            # activate penetrating nodes (stick at the touched point when friction is on)
            new = (~active) & (phi < np.where(released, -0.5 * self.options.max_penetration, -tol))
            if new.any():
                changed = True
                active |= new
                stick[new] = mu > 0
                xi[new] = (cp[new] - p) @ Rm
                xi_prev[new] = xi[new]
            idx = np.nonzero(active)[0]
            if len(idx) == 0:
                break
            fA = self._solve_linear(Ce, idx, stick[idx], xi[idx], nrm[idx], cp[idx], tau[idx], p, Rm, mu, X)
            f[:] = 0.0
            f[idx] = fA
            u = self._displacement_w(Ce, idx, fA)
            x = X + u
            phi, nrm, cp = self._gap(p, Rm, X, x)
            lam = np.einsum("ij,ij->i", fA, nrm[idx])
            # separation: a node pulled by the probe leaves the contact
            release = lam < -1e-12 * max(1.0, np.abs(lam).max())
            if release.any():
                changed = True
                gone = idx[release]
                released[gone] = True
                active[gone] = False
                stick[gone] = False
                f[gone] = 0.0
            if mu > 0 and it <= self.options.friction_passes:
                keep = ~release
                ii = idx[keep]
                fa = fA[keep]
                ft = fa - lam[keep, None] * nrm[ii]
                ftn = np.linalg.norm(ft, axis=1)
                st = stick[ii]
                # stick -> slip where the cone is exceeded
                over = st & (ftn > mu * lam[keep] * (1 + 1e-6) + 1e-15)
                if over.any():
                    changed = True
                    jj = ii[over]
                    stick[jj] = False
                    toggles[jj] += 1
                    tau[jj] = ft[over] / ftn[over, None]
                # slip nodes: friction must oppose the slip relative to the probe
                sl = ~st & ~over
                if sl.any():
                    jj = ii[sl]
                    xi_now = (cp[jj] - p) @ Rm
                    slip = (xi_now - xi_prev[jj]) @ Rm.T  # world-frame slip since last step
                    slip -= np.einsum("ij,ij->i", slip, nrm[jj])[:, None] * nrm[jj]
                    sn = np.linalg.norm(slip, axis=1)
                    big = sn > slip_tol
                    tau_new = np.where(big[:, None], -slip / np.maximum(sn, 1e-300)[:, None], tau[jj])
                    back = big & (np.einsum("ij,ij->i", tau_new, tau[jj]) < -0.5) & (toggles[jj] < 4)
                    if back.any():
                        changed = True
                        kk = jj[back]
                        stick[kk] = True
                        toggles[kk] += 1
                        xi[kk] = xi_prev[kk]
                    moved = big & ~back & (np.linalg.norm(tau_new - tau[jj], axis=1) > 1e-3)
                    if moved.any():
                        changed = True
                        tau[jj[moved]] = tau_new[moved]
            # slip (and frictionless) nodes are re-linearised at their new position
            geo = active & ~stick & (np.abs(phi) > tol)
            pending = (~active) & (phi < np.where(released, -0.5 * self.options.max_penetration, -tol))
            if geo.any() or pending.any():
                changed = True
            if not changed:
                break
        else:
            raise SimulationDiverged(
                f"contact active set did not converge in {self.options.max_iterations} passes at t = {self.time:.6f} s"
            )
        inact = ~active
        pen = max(0.0, -phi[inact].min()) if inact.any() else 0.0
        # stick nodes sit on the probe surface by construction; slip nodes must close the gap
        slipping = active & ~stick
        res = float(max(pen, np.abs(phi[slipping]).max() if slipping.any() else 0.0))
        if res > self.options.max_penetration or not np.all(np.isfinite(f)):
            raise SimulationDiverged(
                f"contact residual {res:.3g} m at t = {self.time:.6f} s (penetration {pen:.3g} m, "
                f"{int(active.sum())} active, {int(slipping.sum())} slipping, {it} passes)"
            )
        # slip nodes take their new probe-frame location
        sl = active & ~stick
        xi[sl] = (cp[sl] - p) @ Rm
        for name, arr in (("active", active), ("stick", stick), ("xi", xi), ("tau", tau)):
            full_arr = getattr(self, name).copy()
            if name in ("active", "stick"):
                full_arr[:] = False
            full_arr[widx] = arr
            setattr(self, name, full_arr)
        f_full = np.zeros((self.nc, 3))
        f_full[widx] = f
        self._widx = widx
        self._uw = u
        return f_full, it, res

    def _gap(self, p, Rm, X, x):
        """Vertical gap at the node's reference (x, y) (Signorini, small deformation: well
        posed also where the probe wall is steep, e.g. past a sphere's equator); the contact
        point keeps the node's current lateral position for the friction kinematics."""
        q = np.column_stack([X[:, 0], X[:, 1], x[:, 2]])
        phi, nrm, cp = probe_vertical_gap(self.probe, p, Rm, q)
        cp[:, :2] = x[:, :2]
        return phi, nrm, cp

    def _displacement_w(self, Ce: np.ndarray, idx: np.ndarray, fA: np.ndarray) -> np.ndarray:
        """u (nw, 3) of the working-set nodes given forces on working-set nodes idx."""
        if len(idx) == 0:
            return self._u0w.reshape(-1, 3).copy()
        dofs = (3 * idx[:, None] + np.arange(3)).ravel()
        return (self._u0w + Ce[:, dofs] @ fA.ravel()).reshape(-1, 3)

    def _solve_linear(self, Ce, idx, stick, xi, nrm, cp, tau, p, Rm, mu, Xw):
        """Forces on the active nodes for the current stick/slip sets and linearisation."""
        nA = len(idx)
        X = Xw[idx]
        dofs = (3 * idx[:, None] + np.arange(3)).ravel()
        W = Ce[np.ix_(dofs, dofs)].reshape(nA, 3, nA, 3)
        u0 = self._u0w.reshape(-1, 3)[idx]
        st = np.nonzero(stick)[0]
        sl = np.nonzero(~stick)[0]
        v = nrm[sl] + mu * tau[sl]  # force direction per unit normal force of slip nodes
        # columns: stick nodes 3 unknowns each; slip nodes 1 unknown (normal force)
        Wc_st = W[:, :, st, :].reshape(nA, 3, -1)
        Wc_sl = np.einsum("iajc,jc->iaj", W[:, :, sl, :], v)
        Wc = np.concatenate([Wc_st, Wc_sl], axis=2)  # (nA, 3, nunk)
        rows_st = Wc[st].reshape(-1, Wc.shape[2])
        rows_sl = np.einsum("iak,ia->ik", Wc[sl], nrm[sl])
        M = np.concatenate([rows_st, rows_sl], axis=0)
        target_st = (p + xi[st] @ Rm.T) - X[st] - u0[st]
        target_sl = np.einsum("ij,ij->i", nrm[sl], cp[sl] - X[sl] - u0[sl])
        rhs = np.concatenate([target_st.ravel(), target_sl])
        z = np.linalg.solve(M, rhs)
        fA = np.zeros((nA, 3))
        fA[st] = z[: 3 * len(st)].reshape(-1, 3)
        fA[sl] = z[3 * len(st):, None] * v
        return fA

    # ------------------------------------------------------------------ outputs
    def _result(self, p, Rm, it, res) -> ContactResult:
        w = self._widx
        f = self.f[w]
        x = self.X[w] + self._uw
        F_probe = -f.sum(axis=0)
        T_probe = np.cross(x - p, -f).sum(axis=0)
        wd = (3 * w[:, None] + np.arange(3)).ravel()
        base = self.fe.R[:, wd] @ f.ravel()
        depth = max(0.0, -probe_lowest_z(self.probe, p, Rm))
        return ContactResult(F_probe, T_probe, base[:3], base[3:], depth, int(self.active.sum()), it, res)

    def displacement(self, points_ref: np.ndarray) -> np.ndarray:
        """Displacement [m] at reference points (n, 3), phantom frame: the top-surface
        field interpolated linearly over the surface triangulation at each point's
        (x, y) (points outside the top surface get zero). See Simulation.displacement."""
        from scipy.interpolate import LinearNDInterpolator

        pts = np.asarray(points_ref, dtype=float).reshape(-1, 3)
        s = self.surface()
        u = s.vertices - s.reference
        key = id(self.fe)
        if getattr(self, "_interp_key", None) != key:
            from scipy.spatial import Delaunay

            self._tri = Delaunay(self.fe.top_nodes[:, :2])
            self._interp_key = key
        return np.nan_to_num(LinearNDInterpolator(self._tri, u, fill_value=0.0)(pts[:, :2]))

    def surface(self) -> SurfaceState:
        """Deformed top surface (phantom frame) at the current state."""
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
