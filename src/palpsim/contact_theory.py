"""Analytic contact mechanics used to verify the FE phantom and by the controllers.

Sources:
- Hertz (1882), rigid sphere of radius R on an elastic half-space (E, nu):
  F = 4/3 * E/(1-nu^2) * sqrt(R) * d^1.5, contact radius a = sqrt(R d).
- Dimitriadis et al. 2002, Biophys. J. 82:2798, eqs. 11-12: finite layer of thickness h,
  chi = sqrt(R d)/h, nu ~ 0.5; bonded to a rigid base
  F = F_Hertz (1 + 1.133 chi + 1.283 chi^2 + 0.769 chi^3 + 0.0975 chi^4),
  not bonded F = F_Hertz (1 + 0.884 chi + 0.781 chi^2 + 0.386 chi^3 + 0.0048 chi^4).
  (The published coefficients are for nu = 0.5; we apply them for nu near 0.5.)
  For general nu (bonded), Dimitriadis eq. 12 with
  alpha0 = -(1.2876 - 1.4678 nu + 1.3442 nu^2)/(1 - nu),
  beta0 = (0.6387 - 1.0277 nu + 1.5164 nu^2)/(1 - nu):
  F/F_Hertz = 1 - 2 alpha0/pi chi + 4 alpha0^2/pi^2 chi^2
              - 8/pi^3 (alpha0^3 + 4 pi^2 beta0/15) chi^3
              + 16 alpha0/pi^4 (alpha0^3 + 3 pi^2 beta0/5) chi^4,
  which reproduces 1.133, 1.283, 0.769, 0.0975 at nu = 0.5.
- Sneddon (1965), Int. J. Eng. Sci. 3:47, rigid *sphere* (not paraboloid) on a half-space:
  d = a/2 ln((R+a)/(R-a)), F = E*/2 [(a^2 + R^2) ln((R+a)/(R-a)) - 2 a R], E* = E/(1-nu^2).
  It separates the sphere-vs-paraboloid geometry effect from the FE's discretisation error.
- Konstantinova et al. 2017 (seed 001) eq. 2: E = 3 f (1 + nu) / (8 d sqrt(r d)),
  which for nu = 0.5 is the inversion of Hertz with E/(1-nu^2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "hertz_force",
    "hertz_contact_radius",
    "dimitriadis_factor",
    "dimitriadis_force",
    "dimitriadis_factor_nu",
    "sneddon_sphere_force",
    "hertz_stiffness_konstantinova",
    "homogeneous_eq2_stiffness",
]

_BONDED = (1.133, 1.283, 0.769, 0.0975)
_UNBONDED = (0.884, 0.781, 0.386, 0.0048)


def hertz_force(E: float, nu: float, R: float, d: ArrayLike) -> np.ndarray:
    """Hertz force [N] of a rigid sphere (radius R [m]) indenting d [m] into a half-space (E [Pa])."""
    d = np.clip(np.asarray(d, dtype=float), 0.0, None)
    return 4.0 / 3.0 * E / (1.0 - nu**2) * np.sqrt(R) * d**1.5


def hertz_contact_radius(R: float, d: ArrayLike) -> np.ndarray:
    """Hertz contact radius a = sqrt(R d) [m]."""
    return np.sqrt(R * np.clip(np.asarray(d, dtype=float), 0.0, None))


def dimitriadis_factor(R: float, d: ArrayLike, h: float, bonded: bool = True) -> np.ndarray:
    """Finite-thickness correction factor F/F_Hertz [-] (Dimitriadis et al. 2002)."""
    chi = hertz_contact_radius(R, d) / h
    c = _BONDED if bonded else _UNBONDED
    return 1.0 + c[0] * chi + c[1] * chi**2 + c[2] * chi**3 + c[3] * chi**4


def dimitriadis_force(
    E: float, nu: float, R: float, d: ArrayLike, h: float, bonded: bool = True
) -> np.ndarray:
    """Hertz force corrected for a layer of thickness h [m] on a rigid base [N]."""
    return hertz_force(E, nu, R, d) * dimitriadis_factor(R, d, h, bonded)


def hertz_stiffness_konstantinova(f: ArrayLike, d: ArrayLike, r: float, nu: float = 0.5) -> np.ndarray:
    """Young's modulus [Pa] from force f [N] at indentation d [m], sphere radius r [m].

    Seed 001 eq. 2: E = 3 f (1 + nu) / (8 d sqrt(r d)). Returns NaN where d <= 0.
    """
    f = np.asarray(f, dtype=float)
    d = np.asarray(d, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 3.0 * f * (1.0 + nu) / (8.0 * d * np.sqrt(r * np.abs(d)))
    return np.where(d > 0, out, np.nan)


def dimitriadis_factor_nu(R: float, d: ArrayLike, h: float, nu: float) -> np.ndarray:
    """Bonded-layer correction F/F_Hertz [-] for a general Poisson ratio (Dimitriadis eq. 12)."""
    chi = hertz_contact_radius(R, d) / h
    a0 = -(1.2876 - 1.4678 * nu + 1.3442 * nu**2) / (1.0 - nu)
    b0 = (0.6387 - 1.0277 * nu + 1.5164 * nu**2) / (1.0 - nu)
    pi = np.pi
    return (
        1.0
        - 2.0 * a0 / pi * chi
        + 4.0 * a0**2 / pi**2 * chi**2
        - 8.0 / pi**3 * (a0**3 + 4.0 * pi**2 * b0 / 15.0) * chi**3
        + 16.0 * a0 / pi**4 * (a0**3 + 3.0 * pi**2 * b0 / 5.0) * chi**4
    )


def sneddon_sphere_force(E: float, nu: float, R: float, d: ArrayLike) -> np.ndarray:
    """Force [N] of a rigid sphere (exact spherical profile, Sneddon 1965) at depth d [m] < R."""
    from scipy.optimize import brentq

    d = np.atleast_1d(np.asarray(d, dtype=float))
    Es = E / (1.0 - nu**2)
    out = np.zeros_like(d)
    for i, di in enumerate(d):
        if di <= 0:
            continue
        depth = lambda a: 0.5 * a * np.log((R + a) / (R - a)) - di  # noqa: E731
        a = brentq(depth, 1e-12 * R, R * (1 - 1e-12))
        L = np.log((R + a) / (R - a))
        out[i] = 0.5 * Es * ((a * a + R * R) * L - 2.0 * a * R)
    return out


def homogeneous_eq2_stiffness(E: float, nu: float, R: float, d: float, h: float) -> float:
    """The eq. 2 stiffness [Pa] (nu = 0.5 in eq. 2) that a rigid sphere (radius R [m]) pressed
    d [m] into a homogeneous layer (E [Pa], nu [-], thickness h [m], bonded to a rigid base)
    reads: the force of the exact sphere (Sneddon 1965) times the bonded-layer correction
    for nu (Dimitriadis et al. 2002, eq. 12), inverted by eq. 2. The nodule-free reference of
    global palpation's detection rule (``palpsim.search.reference_mask``)."""
    f = float(np.ravel(sneddon_sphere_force(E, nu, R, d))[0]) * float(np.ravel(dimitriadis_factor_nu(R, d, h, nu))[0])
    return float(np.ravel(hertz_stiffness_konstantinova(f, d, R))[0])
