"""Finite-strain (neo-Hookean) axisymmetric reference solver for rigid-sphere indentation.

An independent check of the linear small-strain FE phantom (``fe.py``) and of the
Hertz x Dimitriadis acceptance reference at large depth. Not used by the simulator.

Problem (SI units throughout): a layer of thickness ``H`` [m] and outer radius ``Ro`` [m]
occupies ``0 <= r <= Ro, -H <= z <= 0`` in the reference configuration; its base
``z = -H`` is bonded (u_r = u_z = 0), the axis ``r = 0`` has u_r = 0, the side
``r = Ro`` and the top are traction-free except where a rigid, frictionless sphere of
radius ``R`` [m], centre ``(0, R - d)``, pressed to depth ``d`` [m] touches the top.

Formulation (total Lagrangian, axisymmetric, no torsion). With u = (u_r, u_z)(r, z)
the deformation gradient in the cylindrical basis is

    F = [[1 + u_r,r,  u_r,z,      0        ],
         [u_z,r,      1 + u_z,z,  0        ],
         [0,          0,          1 + u_r/r]],   J = det F,

and the compressible neo-Hookean energy density [J/m^3] is

    W(F) = mu/2 (I1 - 3) - mu ln J + lambda/2 (ln J)^2,   I1 = tr(F^T F),

with mu = E / (2 (1 + nu)), lambda = E nu / ((1 + nu)(1 - 2 nu)), so that W reduces to
linear isotropic elasticity (E, nu) for small strain. The first Piola-Kirchhoff stress
is P = mu (F - F^-T) + lambda ln J F^-T and the material tangent

    A_ijkl = dP_ij/dF_kl = mu d_ik d_jl + (mu - lambda ln J) Finv_li Finv_jk
             + lambda Finv_ji Finv_lk.

Weak form: find u with R(u; v) = int_Omega0 P(u) : dF(v) 2 pi r dA - sum_i lambda_i
grad g_i . v_i = 0 for all admissible v, where dF(v) has the same structure as F - I
(hoop entry v_r / r); its linearisation is int dF(v) : A : dF(du) 2 pi r dA. Because
the volume is weighted by 2 pi r, nodal forces are ring totals [N] and their sum is the
total force directly. Discretisation: quadratic (P2) triangles (scikit-fem
``ElementVector(ElementTriP2())``, 6-point degree-4 rule: exact for the r-weighted
gradient terms of the linear stiffness, not for the hoop term phi phi / r), on a gmsh
mesh graded from ``h_fine`` at the indenter axis (size = min(h_fine + grade |x|, h_max)).

Contact (node-to-rigid-surface, frictionless): the top-surface P2 nodes carry one
inequality constraint each, g_i(u) >= 0, with a nodal (ring) force lambda_i >= 0 [N]:

- ``model="neo-hookean"`` (``contact="current"``): g_i = |x_i - c| - R in the CURRENT
  configuration (x_i = X_i + u_i, c = (0, R - d) the sphere centre), grad g = n =
  (x - c)/|x - c|, so the nodes may slide along the sphere and the contact force is
  normal to the sphere at the deformed node;
- ``model="linear"`` (``contact="reference"``): small-strain material (P = A(I) : grad u,
  the tangent at F = I, so the discretisation is identical) and a vertical gap at the
  REFERENCE radius, g_i = z_s(X_r) - u_z with z_s = R - d - sqrt(R^2 - X_r^2)
  (``gap="sphere"``) or z_s = -d + X_r^2/(2R) (``gap="paraboloid"``, the Hertz geometry),
  as in the 3-D phantom (``probes.probe_vertical_gap``);
- ``model="linear", contact="current"`` (issue 13): the small-strain material with the
  current-configuration sphere above, the model of the 3-D phantom's
  ``ContactOptions(geometry="current")``;
- ``shaft_radius`` (current configuration, frictionless): the probe's stem as a cylinder
  of that radius on the axis above the sphere centre; the gap is the distance to the
  union (for nodes above the centre, x_r - R_s with normal (1, 0)).

No-slip option (``friction="no-slip"``, both models): a node that comes into contact
sticks to the material point of the rigid sphere it touched (full stick, infinite
friction) and is released only if its normal contact force becomes tensile. Because the
sphere translates vertically, a sphere material point keeps its radius, so a stuck node
keeps its radial position (current x_r for the current-configuration contact, u_r for
the reference/vertical one) and lies on the sphere surface at that radius: two linear
equality constraints x_i = p_i(d) per active node, with a 2-vector ring force
Lambda_i [N] (normal component Lambda . n >= 0, tangential component unbounded). The
radius is frozen at its value at the start of the depth increment in which the node
enters contact (first order in the increment; checked by halving ``max_step``).

It is solved by a primal-dual active-set (semi-smooth) Newton method: with the active
set A = {i : lambda_i - c_i g_i > 0} (c_i = z-DOF diagonal of the linear stiffness) each
iteration solves the saddle-point system

    [K_T(u)  -G_A^T] [du      ]   [-f_int(u)]
    [G_A       0   ] [lambda_A] = [-g_A(u)  ],   G_A = dg_A/du,

for the displacement increment and the NEW multipliers, sets lambda = 0 off A and
updates A, until A is unchanged, the residual is < 1e-9 of the contact force and the
penetration < 1e-9 d (so the constraint is met to round-off, far below the 1e-3 d
asked). The contact-force curvature term -lambda (I - n n^T)/|x - c| is left out of the
tangent (it is ~lambda/R, < 1e-3 of the nodal stiffness; convergence stays fast). Depth
is applied in increments (adaptive, <= ``max_step``) warm-started by linear
extrapolation; a step whose Newton iteration diverges is halved.

Outputs (:class:`IndentationResult`): the force on the sphere [N] both from the base
reaction (sum of the internal force over the bonded z DOFs) and from the sum of the
contact forces; the contact radius [m] (outermost node carrying force, reference and
current r); and the surface displacement profile.

Sources: Bonet & Wood, Nonlinear Continuum Mechanics for Finite Element Analysis (2nd
ed., 2008), ch. 6 (compressible neo-Hookean energy, stress and elasticity tensor);
Hintermueller, Ito & Kunisch 2002, SIAM J. Optim. 13:865 (primal-dual active set =
semi-smooth Newton); Hueeber & Wohlmuth 2005, Comput. Methods Appl. Mech. Eng. 194:3147
(active-set contact); Wu, Lin & Juang 2016, Tribol. Int. 97:71 (neo-Hookean sphere
indentation, the claim this solver tests); Hertz / Sneddon / Dimitriadis in
``contact_theory.py``. Verification and results: models/hyperelastic_reference/README.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from .. import jsonio

__all__ = [
    "AxisymMesh",
    "build_axisym_mesh",
    "AxisymIndentation",
    "IndentationResult",
    "indentation_curve",
    "lame",
]


def lame(E: float, nu: float) -> tuple[float, float]:
    """(mu, lambda) [Pa] from Young's modulus E [Pa] and Poisson ratio nu [-]."""
    from skfem.models.elasticity import lame_parameters

    lam, mu = lame_parameters(E, nu)
    return float(mu), float(lam)


# --------------------------------------------------------------------------- mesh
@dataclass
class AxisymMesh:
    """Linear triangle mesh of the (r, z) half-section (P2 nodes are added by skfem).

    Attributes:
        p: (2, nv) vertex coordinates (r, z) [m].
        t: (3, nt) triangles (counter-clockwise).
        H, Ro: layer thickness and outer radius [m].
        h_fine, grade, h_max: size field min(h_fine + grade |x|, h_max) [m], [-], [m].
    """

    p: np.ndarray
    t: np.ndarray
    H: float
    Ro: float
    h_fine: float
    grade: float
    h_max: float


def build_axisym_mesh(
    H: float = 0.02, Ro: float = 0.025, h_fine: float = 4e-5, grade: float = 0.05, h_max: float = 2e-3
) -> AxisymMesh:
    """gmsh triangle mesh of [0, Ro] x [-H, 0] graded from the indenter axis point (0, 0).

    Element size [m] = min(h_fine + grade * sqrt(r^2 + z^2), h_max). Meshed in mm
    internally (gmsh tolerances), returned in m.
    """
    from .mesh import gmsh_model

    s = 1e3  # m -> mm
    with gmsh_model("axisym_layer") as gmsh:
        occ = gmsh.model.occ
        occ.addRectangle(0.0, -H * s, 0.0, Ro * s, H * s)
        occ.synchronize()
        f = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(
            f, "F", f"Min({h_fine * s!r} + {grade!r}*Sqrt(x*x + y*y), {h_max * s!r})"
        )
        gmsh.model.mesh.field.setAsBackgroundMesh(f)
        for opt in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints", "Mesh.MeshSizeFromCurvature"):
            gmsh.option.setNumber(opt, 0)
        gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        gmsh.model.mesh.generate(2)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        etypes, _, enodes = gmsh.model.mesh.getElements(2)
        tri = np.asarray(enodes[list(etypes).index(2)], dtype=np.int64).reshape(-1, 3)
    xyz = np.asarray(coords).reshape(-1, 3)
    tags = np.asarray(tags, dtype=np.int64)
    lookup = -np.ones(int(tags.max()) + 1, dtype=np.int64)
    lookup[tags] = np.arange(len(tags))
    tri = lookup[tri]
    used = np.unique(tri)
    remap = -np.ones(len(xyz), dtype=np.int64)
    remap[used] = np.arange(len(used))
    p = xyz[used, :2].T / s
    t = remap[tri]
    # snap boundary coordinates exactly
    for val, ax in ((0.0, 0), (Ro, 0), (0.0, 1), (-H, 1)):
        p[ax, np.abs(p[ax] - val) < 1e-9 * max(H, Ro)] = val
    # counter-clockwise orientation
    a = p[:, t[:, 1]] - p[:, t[:, 0]]
    b = p[:, t[:, 2]] - p[:, t[:, 0]]
    cw = a[0] * b[1] - a[1] * b[0] < 0
    t[cw] = t[cw][:, [0, 2, 1]]
    return AxisymMesh(np.ascontiguousarray(p), np.ascontiguousarray(t.T), H, Ro, h_fine, grade, h_max)


# --------------------------------------------------------------------------- results
@dataclass
class IndentationResult:
    """Equilibrium state at one depth (SI units).

    Attributes:
        depth: indentation depth d [m] (sphere bottom below the undeformed top).
        force: force on the sphere from the base reaction, + = pushing the sphere up [N].
        contact_force: sum of the nodal contact forces (z component, on the sphere) [N].
        contact_radius: reference radius X_r of the outermost node carrying force [m].
        contact_radius_current: its current radius X_r + u_r [m].
        max_penetration: largest constraint violation max(-g) [m].
        surface_r, surface_ur, surface_uz: top-surface nodes, reference radius and
            displacement components [m], sorted by r.
        surface_lambda: nodal (ring) contact force magnitudes [N]; for the no-slip
            contact the normal component Lambda . n.
        surface_lambda_t: no-slip only (else zeros): tangential component Lambda . t of
            the nodal ring force on the tissue [N], t = (-n_z, n_r) (+ = outward along the
            surface).
        newton_iterations: active-set Newton iterations for this depth (including the
            intermediate load steps).
        wall_s: solve time for this depth [s].
    """

    depth: float
    force: float
    contact_force: float
    contact_radius: float
    contact_radius_current: float
    max_penetration: float
    surface_r: np.ndarray = field(repr=False)
    surface_ur: np.ndarray = field(repr=False)
    surface_uz: np.ndarray = field(repr=False)
    surface_lambda: np.ndarray = field(repr=False)
    newton_iterations: int = 0
    wall_s: float = 0.0
    surface_lambda_t: np.ndarray | None = field(default=None, repr=False)


def _solve(A: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
    from .fe import _factor_solve

    return _factor_solve(A, b)


# --------------------------------------------------------------------------- solver
class AxisymIndentation:
    """Axisymmetric P2 sphere-indentation solver (see module docstring).

    Args:
        E: Young's modulus [Pa]; nu: Poisson ratio [-].
        R: sphere radius [m]; H: layer thickness [m]; Ro: outer radius [m] (free side).
        model: "neo-hookean" (finite strain) or "linear" (small strain).
        gap: "sphere" or "paraboloid" (only with the reference-configuration contact).
        contact: "current" (exact sphere, current configuration; default for neo-Hookean) or
            "reference" (vertical gap at the reference radius; default for linear).
            Neo-Hookean with "reference" is a diagnostic that separates the contact
            kinematics from the material/kinematic nonlinearity of the bulk.
        mesh: an :class:`AxisymMesh`, else one is built from h_fine [m], grade [-], h_max [m].
        max_step: largest depth increment [m].
        friction: "frictionless" (default) or "no-slip" (full stick to the sphere material
            point first touched, released when the normal force turns tensile).
        shaft_radius: stem radius [m] (0: none), see the module docstring.

    Attributes set after construction: ``verbose`` (0/1/2, Newton trace to stdout) and
    ``geometric_stiffness`` (False: leave the contact curvature term out of the tangent).
    Mesh data: ``node_X`` (2, n_nodes) P2 node positions [m], ``dof_r`` / ``dof_z`` their
    DOFs, ``top`` the contact-candidate nodes; state: ``u`` [m], ``lam`` [N], ``depth`` [m].
    """

    def __init__(
        self,
        E: float,
        nu: float,
        R: float = 4e-3,
        H: float = 0.02,
        Ro: float = 0.025,
        model: str = "neo-hookean",
        gap: str = "sphere",
        contact: str | None = None,
        mesh: AxisymMesh | None = None,
        h_fine: float = 4e-5,
        grade: float = 0.05,
        h_max: float = 2e-3,
        max_step: float = 1.5e-4,
        friction: str = "frictionless",
        shaft_radius: float = 0.0,
    ) -> None:
        from skfem import Basis, ElementTriP2, ElementVector, MeshTri

        if model not in ("neo-hookean", "linear"):
            raise ValueError(f"model must be 'neo-hookean' or 'linear', got {model!r}")
        if gap not in ("sphere", "paraboloid"):
            raise ValueError(f"gap must be 'sphere' or 'paraboloid', got {gap!r}")
        contact = contact or ("current" if model == "neo-hookean" else "reference")
        if contact not in ("current", "reference"):
            raise ValueError(f"contact must be 'current' or 'reference', got {contact!r}")
        if contact == "current" and gap != "sphere":
            raise ValueError("the current-configuration contact uses the exact sphere")
        if friction not in ("frictionless", "no-slip"):
            raise ValueError(f"friction must be 'frictionless' or 'no-slip', got {friction!r}")
        if shaft_radius and (contact != "current" or not 0.0 < shaft_radius <= R):
            raise ValueError(f"shaft_radius must be in (0, R] with contact='current', got {shaft_radius!r}")
        if shaft_radius and friction != "frictionless":
            raise ValueError("the shaft is implemented for frictionless contact only")
        self.shaft_radius = float(shaft_radius)
        self.contact = contact
        self.friction = friction
        self.E, self.nu, self.R, self.H, self.Ro = float(E), float(nu), float(R), float(H), float(Ro)
        self.mu, self.lmbda = lame(E, nu)  # Lame constants [Pa]
        self.model, self.gap = model, gap
        self.max_step = float(max_step)
        t0 = time.perf_counter()
        self.mesh = mesh if mesh is not None else build_axisym_mesh(H, Ro, h_fine, grade, h_max)
        m = MeshTri(self.mesh.p, self.mesh.t)
        self.skmesh = m
        basis = Basis(m, ElementVector(ElementTriP2()), intorder=4)
        self.basis = basis
        self.n_dofs = basis.N
        self.n_tris = m.t.shape[1]
        # P2 nodes: vertices then edge midpoints; their (r, z) DOFs
        self.node_X = np.hstack([m.p, 0.5 * (m.p[:, m.facets[0]] + m.p[:, m.facets[1]])])
        self.dof_r = np.concatenate([basis.nodal_dofs[0], basis.facet_dofs[0]])
        self.dof_z = np.concatenate([basis.nodal_dofs[1], basis.facet_dofs[1]])
        # quadrature data: B[e, q, i, a] = component a of dF for local basis function i
        r_q = np.asarray(basis.global_coordinates())[0]  # (nel, nqp) radius [m]
        self.w = 2.0 * np.pi * r_q * basis.dx  # (nel, nqp) [m^3]
        nb = len(basis.basis)
        B = np.empty((nb, 5) + r_q.shape)
        for i, (phi,) in enumerate(basis.basis):
            g, v = phi.grad, np.asarray(phi)
            B[i, 0], B[i, 1], B[i, 2], B[i, 3] = g[0, 0], g[0, 1], g[1, 0], g[1, 1]
            B[i, 4] = v[0] / r_q
        self.B = np.ascontiguousarray(B.transpose(2, 3, 0, 1))  # (nel, nqp, 12, 5)
        self.edofs = basis.element_dofs  # (12, nel)
        # boundary conditions
        X = self.node_X
        tol = 1e-9 * max(H, Ro)
        fixed = np.zeros(self.n_dofs, dtype=bool)
        bottom = np.abs(X[1] + H) < tol
        fixed[self.dof_r[bottom]] = True
        fixed[self.dof_z[bottom]] = True
        fixed[self.dof_r[np.abs(X[0]) < tol]] = True
        self.fixed = fixed
        self.bottom_z = self.dof_z[bottom]
        self.free = np.nonzero(~fixed)[0]
        self._sparse_pattern()
        # contact candidates: top-surface nodes (r < R for the vertical gap)
        top = np.nonzero(np.abs(X[1]) < tol)[0]
        if contact == "reference":
            top = top[X[0, top] < R * (1 - 1e-9)]
        self.top = top[np.argsort(X[0, top])]
        self.top_all = np.nonzero(np.abs(X[1]) < tol)[0]
        self.top_all = self.top_all[np.argsort(X[0, self.top_all])]
        # linear stiffness (tangent at F = I)
        self._A0 = self._tangent_moduli(np.zeros((5,) + r_q.shape))[1]
        self.K0 = self._assemble_K(self._A0)
        diag = self.K0.diagonal()  # K0 is free-free
        self.c_act = diag[self._pos[self.dof_z[self.top]]]  # [N/m] active-set switching constant
        self.setup_s = time.perf_counter() - t0
        self.u = np.zeros(self.n_dofs)
        self.lam = np.zeros(len(self.top))  # nodal (ring) contact forces [N]
        if friction == "no-slip":
            self.lam = np.zeros((2, len(self.top)))  # (r, z) ring force on the tissue [N]
        self._u_start = self.u
        self._prev = None
        self._h = 0.25 * self.max_step
        self.depth = 0.0
        self.verbose = False
        self.geometric_stiffness = False

    # ---------------------------------------------------------------- assembly
    def _sparse_pattern(self) -> None:
        ed = self.edofs
        nb = ed.shape[0]
        I = np.repeat(ed[:, None, :], nb, axis=1)  # (i, j, e) -> row
        J = np.repeat(ed[None, :, :], nb, axis=0)
        I = I.transpose(2, 0, 1).ravel()
        J = J.transpose(2, 0, 1).ravel()
        pos = -np.ones(self.n_dofs, dtype=np.int64)
        pos[self.free] = np.arange(len(self.free))
        keep = (pos[I] >= 0) & (pos[J] >= 0)
        nf = len(self.free)
        key = pos[I[keep]] * nf + pos[J[keep]]
        uniq, inv = np.unique(key, return_inverse=True)
        self._keep, self._inv = keep, inv
        rows, cols = uniq // nf, uniq % nf
        self._indptr = np.searchsorted(rows, np.arange(nf + 1)).astype(np.int64)
        self._indices = cols.astype(np.int64)
        self._nnz = len(uniq)
        self._pos = pos

    def _assemble_K(self, A5: np.ndarray) -> sp.csr_matrix:
        """Free-free tangent [N/m] from moduli A5 (nel, nqp, 5, 5)."""
        BA = np.matmul(self.B, A5)  # (nel, nqp, 12, 5)
        Ke = np.einsum("eqia,eqja,eq->eij", BA, self.B, self.w, optimize=True)
        data = np.bincount(self._inv, weights=Ke.ravel()[self._keep], minlength=self._nnz)
        nf = len(self.free)
        return sp.csr_matrix((data, self._indices, self._indptr), shape=(nf, nf))

    def _grad(self, u: np.ndarray) -> np.ndarray:
        """Displacement-gradient components (rr, rz, zr, zz, tt) at quadrature points (5, nel, nqp)."""
        Ue = u[self.edofs].T  # (nel, 12)
        return np.einsum("eqia,ei->aeq", self.B, Ue, optimize=True)

    def _tangent_moduli(self, Hd: np.ndarray):
        """(P5 (5, nel, nqp) [Pa], A5 (nel, nqp, 5, 5) [Pa], J) for the 5 axisymmetric components."""
        mu, lam = self.mu, self.lmbda
        a, b, c, d, t = Hd[0] + 1.0, Hd[1], Hd[2], Hd[3] + 1.0, Hd[4] + 1.0
        j2 = a * d - b * c
        J = j2 * t
        with np.errstate(invalid="ignore", divide="ignore"):
            lnJ = np.log(J)
        zero = np.zeros_like(a)
        Fi = [[d / j2, -b / j2, zero], [-c / j2, a / j2, zero], [zero, zero, 1.0 / t]]
        F = [[a, b, zero], [c, d, zero], [zero, zero, t]]
        comp = ((0, 0), (0, 1), (1, 0), (1, 1), (2, 2))
        P5 = np.empty_like(Hd)
        for k, (i, j) in enumerate(comp):
            P5[k] = mu * F[i][j] + (lam * lnJ - mu) * Fi[j][i]
        A5 = np.empty(a.shape + (5, 5))
        c1 = mu - lam * lnJ
        for p_, (i, j) in enumerate(comp):
            for q_, (k, l) in enumerate(comp):
                v = c1 * Fi[l][i] * Fi[j][k] + lam * Fi[j][i] * Fi[l][k]
                if i == k and j == l:
                    v = v + mu
                A5[..., p_, q_] = v
        return P5, A5, J

    def internal_force(self, u: np.ndarray):
        """(f_int (n_dofs,) [N], tangent moduli, min J) at displacement u [m]."""
        Hd = self._grad(u)
        if self.model == "linear":
            P5 = np.einsum("eqab,beq->aeq", self._A0, Hd, optimize=True)
            A5, Jmin = self._A0, 1.0
        else:
            P5, A5, J = self._tangent_moduli(Hd)
            Jmin = float(np.nanmin(J)) if np.all(np.isfinite(J)) else -1.0
        fe = np.einsum("eqia,aeq,eq->ie", self.B, P5, self.w, optimize=True)
        f = np.bincount(self.edofs.ravel(), weights=fe.ravel(), minlength=self.n_dofs)
        return f, A5, Jmin

    # ---------------------------------------------------------------- contact
    def _damped_step(self, u: np.ndarray, du_f: np.ndarray) -> tuple[np.ndarray, float]:
        """u + alpha du (du = the Newton increment on the free DOFs); alpha halved from 1 until
        every element keeps J > 0 (finite strain only). Returns (u_new, alpha)."""
        du = np.zeros_like(u)
        du[self.free] = du_f
        alpha = 1.0
        if self.model != "linear":
            while self.internal_force_Jmin(u + alpha * du) <= 0 and alpha > 1e-6:
                alpha *= 0.5
        return u + alpha * du, alpha

    def _gap(self, u: np.ndarray, depth: float):
        """Gaps g [m], gradients n = dg/dx (2, nc) and curvature 1/rho [1/m] of the candidates."""
        X = self.node_X[:, self.top]
        ur, uz = u[self.dof_r[self.top]], u[self.dof_z[self.top]]
        R = self.R
        if self.contact == "reference":
            r = X[0]
            if self.gap == "sphere":
                zs = R - depth - np.sqrt(R * R - r * r)
            else:
                zs = -depth + r * r / (2 * R)
            g = zs - (X[1] + uz)
            n = np.vstack([np.zeros_like(g), -np.ones_like(g)])
            return g, n, np.zeros_like(g)
        x = X + np.vstack([ur, uz])
        dx = x - np.array([[0.0], [R - depth]])
        rho = np.sqrt((dx * dx).sum(axis=0))
        g, n, kap = rho - R, dx / rho, 1.0 / rho
        if self.shaft_radius:
            # the stem: a cylinder of radius Rs on the axis above the sphere centre (its end
            # inside the sphere); distance to the union = the smaller of the two distances
            gs = np.where(dx[1] > 0, x[0] - self.shaft_radius, np.inf)
            use = gs < g
            g = np.where(use, gs, g)
            n = np.where(use, np.array([[1.0], [0.0]]), n)
            kap = np.where(use, 0.0, kap)  # (hoop curvature of the cylinder left out, as the sphere's)
        return g, n, kap

    # ---------------------------------------------------------------- Newton
    def _residual(self, u, lam, n):
        """Free-DOF residual f_int - sum lam_i n_i [N] and the internal-force data."""
        f, A5, Jmin = self.internal_force(u)
        res = f.copy()
        np.add.at(res, self.dof_r[self.top], -lam * n[0])
        np.add.at(res, self.dof_z[self.top], -lam * n[1])
        return res[self.free], f, A5, Jmin

    def _equilibrate(self, depth: float, tol: float = 1e-9, max_iter: int = 16):
        """Primal-dual active-set Newton at a fixed depth, from self.u / self.lam.

        Unknowns: free displacements and the multipliers of the active nodes (exact
        constraint g_i = 0 there, lambda_i = 0 elsewhere). Active set update:
        A = {i : lambda_i - c_i g_i > 0}, c_i the z-DOF diagonal of K0 [N/m].
        Returns the number of Newton iterations.
        """
        if self.friction == "no-slip":
            return self._equilibrate_noslip(depth, tol, max_iter)
        u, lam = self.u.copy(), self.lam.copy()
        r_min = np.inf
        g, n, kap = self._gap(u, depth)
        act = (lam - self.c_act * g) > 0
        pos = self._pos
        nf = len(self.free)
        dr, dz = self.dof_r[self.top], self.dof_z[self.top]
        pr, pz = pos[dr], pos[dz]
        scale = self.E * self.R**2  # [N] force scale
        it = 0
        for it in range(1, max_iter + 1):
            f, A5, _ = self.internal_force(u)
            K = self._assemble_K(A5)
            ia = np.nonzero(act)[0]
            na = len(ia)
            # geometric (curvature) stiffness of the contact force: -lambda kappa (I - n n^T)
            rows, cols, vals = [], [], []
            if self.contact == "current" and na and self.geometric_stiffness:
                for (ka, pa), (kb, pb) in (((0, pr), (0, pr)), ((0, pr), (1, pz)), ((1, pz), (0, pr)), ((1, pz), (1, pz))):
                    v = -lam[ia] * kap[ia] * (float(ka == kb) - n[ka, ia] * n[kb, ia])
                    ok = (pa[ia] >= 0) & (pb[ia] >= 0)
                    rows.append(pa[ia][ok]), cols.append(pb[ia][ok]), vals.append(v[ok])
            # constraint rows G (na x nf): dg/du of the active nodes
            gr, gc, gv = [], [], []
            for k, pp in ((0, pr), (1, pz)):
                ok = pp[ia] >= 0
                gr.append(np.arange(na)[ok]), gc.append(pp[ia][ok]), gv.append(n[k, ia][ok])
            G = sp.csr_matrix((np.concatenate(gv), (np.concatenate(gr), np.concatenate(gc))), shape=(na, nf))
            Kt = K
            if rows:
                Kt = K + sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nf, nf))
            # [Kt  -G^T] [du   ]   [-(f_int)_free]    (new multipliers, not increments)
            # [G     0 ] [lam_A] = [-g_A          ]
            fi = f[self.free]
            cs = float(np.mean(self.c_act))  # row scaling of the constraint equations
            Msys = sp.bmat([[Kt, -G.T], [cs * G, None]], format="csr")
            rhs = np.concatenate([-fi, -cs * g[ia]])
            sol = _solve(Msys, rhs)
            du_f, lam_a = sol[:nf], sol[nf:]
            u, alpha = self._damped_step(u, du_f)
            lam_new = np.zeros_like(lam)
            lam_new[ia] = lam_a
            lam = lam + alpha * (lam_new - lam)
            g, n, kap = self._gap(u, depth)
            act_new = (lam - self.c_act * g) > 0
            lam[~act_new] = 0.0
            rnorm = np.abs(self._residual(u, lam, n)[0]).max()
            if self.verbose > 1:
                gi = np.nonzero((g < 0) | act_new | act)[0]
                print("      r_mm act act_new g_um lam ur_um uz_um")
                for i in gi:
                    print(f"      {self.node_X[0, self.top[i]]*1e3:.4f} {act[i]:d} {act_new[i]:d} {g[i]*1e6:+.4f} "
                          f"{lam[i]:+.3e} {u[dr[i]]*1e6:+.3f} {u[dz[i]]*1e6:+.3f}")
            if self.verbose:
                print(f"    it {it} |r| {rnorm:.3e} alpha {alpha:g} |du| {np.abs(du_f).max():.3e} "
                      f"nact {na}->{int(act_new.sum())} pen {max(0.0, -g.min()):.2e}")
            done = (
                np.array_equal(act_new, act)
                and rnorm < tol * max(float(lam.sum()), 1e-6 * scale)
                and max(0.0, -g[act_new].min(initial=0.0)) < 1e-9 * depth
            )
            act = act_new
            if done:
                break
            r_min = min(r_min, rnorm)
            if alpha < 1e-3 or not np.isfinite(rnorm) or (it >= 4 and rnorm > 30.0 * r_min):
                raise RuntimeError(f"active-set Newton diverged at depth {depth:g} m")
        else:
            raise RuntimeError(f"active-set Newton did not converge at depth {depth:g} m")
        self.u, self.lam = u, lam
        return it

    def _stick_targets(self, depth: float) -> np.ndarray:
        """No-slip target displacements (2, nc) [m] of the candidates at depth ``depth`` [m].

        A stuck node keeps the radial position it had at the start of the increment
        (``self._u_start``; for a node already stuck this is its sticking radius, for a node
        entering contact the increment-start position) and lies on the rigid surface at that
        radius: current x_r and the sphere for ``contact="current"``, reference X_r with u_r
        frozen and the vertical gap for ``contact="reference"``.
        """
        X = self.node_X[:, self.top]
        ur0 = self._u_start[self.dof_r[self.top]]
        R = self.R
        if self.contact == "reference":
            r = X[0]
            if self.gap == "sphere":
                zs = R - depth - np.sqrt(R * R - r * r)
            else:
                zs = -depth + r * r / (2 * R)
        else:
            r = X[0] + ur0
            zs = R - depth - np.sqrt(np.maximum(R * R - r * r, 0.0))
        return np.vstack([ur0, zs - X[1]])

    def _equilibrate_noslip(self, depth: float, tol: float = 1e-9, max_iter: int = 16):
        """Active-set Newton for the no-slip contact at a fixed depth (see module docstring).

        Active nodes carry two linear equality constraints u_i = target_i (both free DOFs)
        with a 2-vector multiplier Lambda_i (ring force on the tissue [N]); the active set is
        A = {i : Lambda_i . n_i - c_i g_i > 0} (normal force compressive / penetration).
        Returns the number of Newton iterations.
        """
        u, lam = self.u.copy(), self.lam.copy()
        tgt = self._stick_targets(depth)
        r_min = np.inf
        g, n, _ = self._gap(u, depth)
        act = ((lam * n).sum(axis=0) - self.c_act * g) > 0
        pos = self._pos
        nf = len(self.free)
        dofs = (self.dof_r[self.top], self.dof_z[self.top])
        scale = self.E * self.R**2
        cs = float(np.mean(self.c_act))
        it = 0
        for it in range(1, max_iter + 1):
            f, A5, _ = self.internal_force(u)
            K = self._assemble_K(A5)
            ia = np.nonzero(act)[0]
            comp, nodes, cols = [], [], []
            for k in (0, 1):
                pp = pos[dofs[k][ia]]
                ok = pp >= 0
                comp.append(np.full(int(ok.sum()), k)), nodes.append(ia[ok]), cols.append(pp[ok])
            comp, nodes, cols = np.concatenate(comp), np.concatenate(nodes), np.concatenate(cols)
            nrow = len(cols)
            G = sp.csr_matrix((np.ones(nrow), (np.arange(nrow), cols)), shape=(nrow, nf))
            cval = u[np.where(comp == 0, dofs[0][nodes], dofs[1][nodes])] - tgt[comp, nodes]
            Msys = sp.bmat([[K, -G.T], [cs * G, None]], format="csr")
            rhs = np.concatenate([-f[self.free], -cs * cval])
            sol = _solve(Msys, rhs)
            du_f, mult = sol[:nf], sol[nf:]
            u, alpha = self._damped_step(u, du_f)
            lam_new = np.zeros_like(lam)
            lam_new[comp, nodes] = mult
            lam = lam + alpha * (lam_new - lam)
            g, n, _ = self._gap(u, depth)
            lam_n = (lam * n).sum(axis=0)
            act_new = (lam_n - self.c_act * g) > 0
            lam[:, ~act_new] = 0.0
            rnorm = np.abs(self._residual_fc(u, lam)).max()
            ia_new = np.nonzero(act_new)[0]
            drift = np.abs(np.vstack([u[dofs[0][ia_new]], u[dofs[1][ia_new]]]) - tgt[:, ia_new]).max(initial=0.0)
            if self.verbose:
                print(f"    it {it} |r| {rnorm:.3e} alpha {alpha:g} |du| {np.abs(du_f).max():.3e} "
                      f"nact {len(ia)}->{len(ia_new)} pen {max(0.0, -g.min()):.2e} stick {drift:.1e}")
            done = (
                np.array_equal(act_new, act)
                and rnorm < tol * max(float(np.abs(lam).sum()), 1e-6 * scale)
                and max(0.0, -g[act_new].min(initial=0.0)) < 1e-9 * depth
                and drift < 1e-9 * depth
            )
            act = act_new
            if done:
                break
            r_min = min(r_min, rnorm)
            if alpha < 1e-3 or not np.isfinite(rnorm) or (it >= 4 and rnorm > 30.0 * r_min):
                raise RuntimeError(f"no-slip active-set Newton diverged at depth {depth:g} m")
        else:
            raise RuntimeError(f"no-slip active-set Newton did not converge at depth {depth:g} m")
        self.u, self.lam = u, lam
        return it

    def _residual_fc(self, u, fc):
        """Free-DOF residual f_int - fc [N] for nodal contact forces fc (2, nc) on the tissue."""
        res = self.internal_force(u)[0]
        np.add.at(res, self.dof_r[self.top], -fc[0])
        np.add.at(res, self.dof_z[self.top], -fc[1])
        return res[self.free]

    def strain_energy(self, u: np.ndarray | None = None) -> float:
        """Total strain energy [J] of displacement u [m] (default: the current state)."""
        u = self.u if u is None else u
        Hd = self._grad(u)
        if self.model == "linear":
            W = 0.5 * np.einsum("aeq,eqab,beq->eq", Hd, self._A0, Hd, optimize=True)
        else:
            a, b, c, d, t = Hd[0] + 1.0, Hd[1], Hd[2], Hd[3] + 1.0, Hd[4] + 1.0
            lnJ = np.log((a * d - b * c) * t)
            I1 = a * a + b * b + c * c + d * d + t * t
            W = 0.5 * self.mu * (I1 - 3.0) - self.mu * lnJ + 0.5 * self.lmbda * lnJ**2
        return float((W * self.w).sum())

    def internal_force_Jmin(self, u: np.ndarray) -> float:
        """Smallest J = det F over the quadrature points at displacement u [m] (-1 if invalid)."""
        Hd = self._grad(u)
        J = (Hd[0] + 1) * (Hd[3] + 1) - Hd[1] * Hd[2]
        J = J * (Hd[4] + 1)
        return float(J.min()) if np.all(np.isfinite(J)) else -1.0

    def solve_depth(self, depth: float) -> IndentationResult:
        """Step from the current depth to ``depth`` [m] (warm start) and return the state.

        Increments start at ``max_step`` [m], are halved when the active-set Newton fails
        (down to max_step / 64) and grow again by 1.5x after easy steps; each step starts
        from a linear extrapolation (in depth) of the last two converged states.
        """
        t0 = time.perf_counter()
        n_newton = 0
        h = min(self._h, self.max_step)
        while self.depth < depth - 1e-15:
            d = min(depth, self.depth + h)
            if depth - d < 0.25 * h:  # avoid a sliver last step
                d = depth
            u0, lam0, d0 = self.u, self.lam, self.depth
            if self._prev is not None:  # linear extrapolation predictor in depth
                u_p, lam_p, d_p = self._prev
                fac = (d - d0) / (d0 - d_p)
                guess = u0 + fac * (u0 - u_p)
                if self.model == "linear" or self.internal_force_Jmin(guess) > 0:
                    self.u = guess
                    lam_g = lam0 + fac * (lam0 - lam_p)
                    self.lam = lam_g if self.friction == "no-slip" else np.maximum(0.0, lam_g)
            self._u_start = u0  # no-slip: radial positions frozen at the increment start
            try:
                it = self._equilibrate(d)
            except RuntimeError:
                self.u, self.lam = u0, lam0
                h *= 0.5
                if h < self.max_step / 64:
                    raise
                continue
            n_newton += it
            self._prev = (u0, lam0, d0)
            self.depth = d
            if it <= 6:
                h = min(1.5 * h, self.max_step)
        self._h = h
        return self._result(depth, n_newton, time.perf_counter() - t0)

    def _result(self, depth, n_newton, wall) -> IndentationResult:
        u = self.u
        f, _, _ = self.internal_force(u)
        force = float(f[self.bottom_z].sum())  # base reaction on the tissue (up) = force on sphere
        g, n, _ = self._gap(u, depth)
        lc = self.lam  # converged multipliers (nodal ring forces) [N]
        lt_all = None
        if self.friction == "no-slip":
            contact_force = float(-self.lam[1].sum())
            lt = -self.lam[0] * n[1] + self.lam[1] * n[0]  # tangential, t = (-n_z, n_r)
            lc = (self.lam * n).sum(axis=0)  # normal component
            lc = np.where(np.any(self.lam != 0.0, axis=0), lc, 0.0)
        else:
            contact_force = float(-(lc * n[1]).sum())
        X = self.node_X
        act = np.nonzero(lc > 0)[0]
        if len(act):
            i = self.top[act[np.argmax(X[0, self.top[act]])]]
            a_ref = float(X[0, i])
            a_cur = float(X[0, i] + u[self.dof_r[i]])
        else:
            a_ref = a_cur = 0.0
        ta = self.top_all
        lam_all = np.zeros(len(ta))
        where = {int(nd): k for k, nd in enumerate(ta)}
        idx = np.array([where[int(nd)] for nd in self.top])
        lam_all[idx] = lc
        if self.friction == "no-slip":
            lt_all = np.zeros(len(ta))
            lt_all[idx] = lt
        return IndentationResult(
            depth=float(depth), force=force, contact_force=contact_force,
            contact_radius=a_ref, contact_radius_current=a_cur,
            max_penetration=float(max(0.0, -g.min())),
            surface_r=X[0, ta].copy(), surface_ur=u[self.dof_r[ta]].copy(),
            surface_uz=u[self.dof_z[ta]].copy(), surface_lambda=lam_all,
            newton_iterations=n_newton, wall_s=wall,
            surface_lambda_t=lt_all if lt_all is not None else np.zeros(len(ta)),
        )

    def curve(self, depths) -> list[IndentationResult]:
        """Solve at increasing depths [m] (sorted), warm-starting each from the last."""
        return [self.solve_depth(float(d)) for d in sorted(depths)]


def indentation_curve(
    E: float, nu: float, R: float, H: float, depths, model: str = "neo-hookean", gap: str = "sphere", **kw
) -> list[IndentationResult]:
    """Convenience wrapper: build an :class:`AxisymIndentation` and solve ``depths`` [m]."""
    return AxisymIndentation(E, nu, R, H, model=model, gap=gap, **kw).curve(depths)


# --------------------------------------------------------------------------- CLI
def _table(E, nu, R, H, results, ref=None):
    from ..contact_theory import dimitriadis_factor, hertz_force, sneddon_sphere_force

    rows = []
    for k, r in enumerate(results):
        dim = float(hertz_force(E, nu, R, r.depth) * dimitriadis_factor(R, r.depth, H))
        sned = float(sneddon_sphere_force(E, nu, R, r.depth)[0] * dimitriadis_factor(R, r.depth, H))
        row = {
            "depth_mm": r.depth * 1e3, "F_N": r.force, "F_contact_N": r.contact_force,
            "ratio_hertz_dim": r.force / dim, "ratio_sneddon_dim": r.force / sned,
            "a_ref_mm": r.contact_radius * 1e3, "a_cur_mm": r.contact_radius_current * 1e3,
            "a_hertz_mm": np.sqrt(R * r.depth) * 1e3, "pen_rel": r.max_penetration / r.depth,
            "newton": r.newton_iterations, "wall_s": r.wall_s,
        }
        if ref is not None:
            row["F_over_ref"] = r.force / ref[k].force
        rows.append(row)
    return rows


def main(argv=None) -> int:
    """``python -m palpsim.tissue.hyperelastic``: print one indentation curve as a table."""
    import argparse
    
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--E-kpa", type=float, default=38.0)
    ap.add_argument("--nu", type=float, default=0.49)
    ap.add_argument("--radius-mm", type=float, default=4.0)
    ap.add_argument("--thickness-mm", type=float, default=20.0)
    ap.add_argument("--outer-radius-mm", type=float, default=25.0)
    ap.add_argument("--depths-mm", type=str, default="0.1,0.25,0.5,1,2,3")
    ap.add_argument("--model", default="neo-hookean", choices=["neo-hookean", "linear"])
    ap.add_argument("--gap", default="sphere", choices=["sphere", "paraboloid"])
    ap.add_argument("--friction", default="frictionless", choices=["frictionless", "no-slip"])
    ap.add_argument("--h-fine-mm", type=float, default=0.04)
    ap.add_argument("--grade", type=float, default=0.05)
    ap.add_argument("--h-max-mm", type=float, default=2.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    E, R, H = a.E_kpa * 1e3, a.radius_mm * 1e-3, a.thickness_mm * 1e-3
    depths = [float(v) * 1e-3 for v in a.depths_mm.split(",") if v.strip()]
    t0 = time.perf_counter()
    s = AxisymIndentation(
        E, a.nu, R, H, Ro=a.outer_radius_mm * 1e-3, model=a.model, gap=a.gap, friction=a.friction,
        h_fine=a.h_fine_mm * 1e-3, grade=a.grade, h_max=a.h_max_mm * 1e-3,
    )
    res = s.curve(depths)
    rows = _table(E, a.nu, R, H, res)
    out = {"rows": rows, "n_dofs": s.n_dofs, "n_tris": s.n_tris, "setup_s": s.setup_s, "wall_s": time.perf_counter() - t0}
    if a.json:
        print(jsonio.dumps(out, indent=1))
    else:
        keys = list(rows[0])
        print(" ".join(f"{k:>14s}" for k in keys))
        for r in rows:
            print(" ".join(f"{r[k]:14.6g}" for k in keys))
        print(f"{s.n_tris} P2 triangles, {s.n_dofs} DOFs, setup {s.setup_s:.2f} s, total {out['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
