"""Pure optical formulas of a spectral-domain OCT system (SI units).

Gaussian-beam, single-mode-fibre confocal optics and the SD-OCT source/detector
terms used by the A-scan model; each function is checked against its analytic
value in the tests. Sources: Drexler & Fujimoto, *Optical Coherence Tomography*
(2nd ed. 2015), ch. 2 (axial resolution of a Gaussian spectrum); Faber et al.
2004, Opt. Express 12:4353 and Gong et al. 2020, J. Biomed. Opt. 25(4):040901
(confocal function, single-scattering model); Born & Wolf (Fresnel equations).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "axial_resolution",
    "beam_waist",
    "lateral_resolution",
    "rayleigh_range",
    "confocal_function",
    "rolloff_factor",
    "fresnel_reflectance",
    "fresnel_reflectance_normal",
    "specular_coupling",
    "refract",
    "db",
]


def axial_resolution(center_wavelength: float, bandwidth: float, group_index: float = 1.0) -> float:
    """Coherence-gate FWHM Δz = (2 ln2 / π) λ0² / (n_g Δλ) [m] for a Gaussian spectrum.

    Args:
        center_wavelength: λ0 [m].
        bandwidth: spectral FWHM Δλ [m].
        group_index: n_g of the medium (1 in air) [-].
    """
    return (2.0 * math.log(2.0) / math.pi) * center_wavelength**2 / (bandwidth * group_index)


def beam_waist(center_wavelength: float, numerical_aperture: float) -> float:
    """1/e² intensity radius of the focused Gaussian beam w0 = λ0 / (π NA) [m].

    NA is the far-field 1/e² half-angle (paraxial Gaussian beam).
    """
    return center_wavelength / (math.pi * numerical_aperture)


def lateral_resolution(center_wavelength: float, numerical_aperture: float) -> float:
    """Lateral FWHM of the focal intensity spot, w0 √(2 ln2) [m]."""
    return beam_waist(center_wavelength, numerical_aperture) * math.sqrt(2.0 * math.log(2.0))


def rayleigh_range(center_wavelength: float, numerical_aperture: float, index: float = 1.0) -> float:
    """Rayleigh range z_R = π n w0² / λ0 [m] (in a medium of phase index n)."""
    w0 = beam_waist(center_wavelength, numerical_aperture)
    return math.pi * index * w0**2 / center_wavelength


def confocal_function(z, z_focus: float, z_rayleigh: float):
    """Confocal (single-mode fibre) axial response h(z) = 1 / (1 + ((z − z_f)/z_R)²) [-].

    Faber et al. 2004 / Gong et al. 2020 form; h = 1 at the focus, 1/2 at ±z_R.
    """
    q = (np.asarray(z, dtype=float) - z_focus) / z_rayleigh
    return 1.0 / (1.0 + q * q)


def rolloff_factor(path, rolloff_db_per_m: float):
    """SD-OCT sensitivity roll-off with optical path from zero delay, as intensity factor [-].

    Exponential (linear in dB) approximation of the spectrometer's finite resolution
    and pixel width: 10^(−r·s/10) with r in dB/m and s the optical path [m].
    """
    return 10.0 ** (-rolloff_db_per_m * np.asarray(path, dtype=float) / 10.0)


def fresnel_reflectance_normal(n1: float, n2: float) -> float:
    """Power reflectance at normal incidence R = ((n1 − n2)/(n1 + n2))² [-]."""
    return ((n1 - n2) / (n1 + n2)) ** 2


def fresnel_reflectance(cos_i, n1: float, n2: float):
    """Unpolarised power reflectance (mean of s and p) for incidence cosine ``cos_i`` [-].

    Born & Wolf Fresnel equations; returns 1 beyond the critical angle.
    """
    ci = np.clip(np.abs(np.asarray(cos_i, dtype=float)), 0.0, 1.0)
    si2 = (n1 / n2) ** 2 * (1.0 - ci * ci)
    tir = si2 >= 1.0
    ct = np.sqrt(np.clip(1.0 - si2, 0.0, 1.0))
    rs = ((n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)) ** 2
    rp = ((n1 * ct - n2 * ci) / (n1 * ct + n2 * ci)) ** 2
    return np.where(tir, 1.0, 0.5 * (rs + rp))


def specular_coupling(tilt, numerical_aperture: float):
    """Fraction of a mirror's reflection coupled back into the fibre mode [-].

    A mirror tilted by ``tilt`` [rad] from normal incidence turns the reflected
    Gaussian beam by 2·tilt; the overlap with the collection mode of far-field
    half-angle NA is exp(−(2 tilt / NA)²) (Gaussian mode overlap, paraxial).
    """
    t = np.asarray(tilt, dtype=float)
    return np.exp(-((2.0 * t / numerical_aperture) ** 2))


def refract(d, n, n1: float, n2: float):
    """Snell refraction of unit directions ``d`` (k,3) at unit normals ``n`` (k,3).

    ``n`` faces the incoming ray (d·n < 0). Returns refracted unit directions; rays
    beyond the critical angle are returned reflected (total internal reflection).
    """
    d = np.asarray(d, dtype=float)
    n = np.asarray(n, dtype=float)
    eta = n1 / n2
    cos_i = -np.sum(d * n, axis=-1, keepdims=True)
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    t = eta * d + (eta * cos_i - np.sqrt(np.clip(k, 0.0, None))) * n
    r = d + 2.0 * cos_i * n
    out = np.where(k >= 0.0, t, r)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def db(x):
    """10·log10(x) [dB]."""
    return 10.0 * np.log10(x)
