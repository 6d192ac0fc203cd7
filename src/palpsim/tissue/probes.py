"""Rigid probe geometry (vectorised), in the phantom frame: vertical contact gap, lowest point."""

from __future__ import annotations

import numpy as np

from .types import CapsuleProbe, ParaboloidProbe, ProbeShape, SphereProbe

__all__ = ["probe_vertical_gap", "probe_lowest_z"]


def probe_lowest_z(probe: ProbeShape, position: np.ndarray, rotation: np.ndarray) -> float:
    """Lowest z [m] of the probe surface in the phantom frame."""
    if isinstance(probe, (SphereProbe, ParaboloidProbe)):  # the paraboloid is upright: its vertex
        return float(position[2] - probe.radius)
    assert isinstance(probe, CapsuleProbe)
    ends_z = position[2] + np.array([-1.0, 1.0]) * probe.half_length * rotation[2, 2]
    return float(ends_z.min() - probe.radius)


def probe_vertical_gap(probe: ProbeShape, position: np.ndarray, rotation: np.ndarray, x: np.ndarray):
    """Vertical (Signorini) gap of points ``x`` (n, 3) below the probe, phantom frame.

    The probe's lower surface height h(x, y) is found by casting a vertical ray up
    through (x, y); ``phi = h - z`` (>= 0: the point is below the probe, no
    penetration; +inf where the ray misses the probe). The contact normal is -z (the
    probe pushes tissue down) and tangential (friction) directions are horizontal:
    the small-deformation contact of a flat elastic body consistent with linear
    elasticity and with Hertz theory.

    Returns (phi (n,), normal (n, 3) = (0, 0, -1), contact point (n, 3) = (x, y, h)).
    """
    n = len(x)
    if isinstance(probe, ParaboloidProbe):
        # upright: h(x, y) = p_z - R + rho^2 / (2 R) for rho <= R (else the ray misses)
        rho2 = (x[:, 0] - position[0]) ** 2 + (x[:, 1] - position[1]) ** 2
        r = probe.radius
        hz = np.where(rho2 <= r * r, position[2] - r + rho2 / (2.0 * r), np.inf)
        normal = np.tile(np.array([0.0, 0.0, -1.0]), (n, 1))
        cp = np.column_stack([x[:, 0], x[:, 1], np.where(np.isfinite(hz), hz, x[:, 2])])
        return hz - x[:, 2], normal, cp
    o_world = np.column_stack([x[:, 0], x[:, 1], np.full(n, position[2] - 1.0)])
    o = (o_world - position) @ rotation  # probe frame
    d = rotation[2, :]  # world +z in the probe frame
    r = probe.radius
    h = probe.half_length if isinstance(probe, CapsuleProbe) else 0.0
    t_best = np.full(n, np.inf)
    for cz in ((-h, h) if h > 0 else (0.0,)):
        oc = o - np.array([0.0, 0.0, cz])
        b = oc @ d
        c = np.einsum("ij,ij->i", oc, oc) - r * r
        disc = b * b - c
        ok = disc >= 0
        t = np.where(ok, -b - np.sqrt(np.where(ok, disc, 0.0)), np.inf)
        t_best = np.minimum(t_best, t)
    if h > 0:
        a = d[0] ** 2 + d[1] ** 2
        if a > 1e-14:
            b = o[:, 0] * d[0] + o[:, 1] * d[1]
            c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
            disc = b * b - a * c
            ok = disc >= 0
            t = np.where(ok, (-b - np.sqrt(np.where(ok, disc, 0.0))) / a, np.inf)
            zloc = o[:, 2] + t * d[2]
            t = np.where(ok & (np.abs(zloc) <= h), t, np.inf)
            t_best = np.minimum(t_best, t)
    hz = o_world[:, 2] + t_best
    phi = hz - x[:, 2]
    normal = np.tile(np.array([0.0, 0.0, -1.0]), (n, 1))
    cp = np.column_stack([x[:, 0], x[:, 1], np.where(np.isfinite(hz), hz, x[:, 2])])
    return phi, normal, cp
