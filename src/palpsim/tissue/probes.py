"""Rigid probe geometry (vectorised), in the phantom frame: signed distance with normals and
closest points (the contact), the legacy vertical gap, the lowest point, the footprint."""

from __future__ import annotations

import numpy as np

from .types import CapsuleProbe, ParaboloidProbe, ProbeShape, SphereProbe

__all__ = ["probe_vertical_gap", "probe_lowest_z", "probe_signed_distance", "probe_shadow_distance", "probe_parts"]


def probe_lowest_z(probe: ProbeShape, position: np.ndarray, rotation: np.ndarray) -> float:
    """Lowest z [m] of the probe surface in the phantom frame."""
    if isinstance(probe, ParaboloidProbe) or (isinstance(probe, SphereProbe) and probe.shaft is None):
        return float(position[2] - probe.radius)  # the paraboloid is upright: its vertex
    if isinstance(probe, SphereProbe):
        return float(min(min(position[2] + (rotation @ a)[2], position[2] + (rotation @ b)[2]) - r
                         for a, b, r in probe_parts(probe)))
    assert isinstance(probe, CapsuleProbe)
    ends_z = position[2] + np.array([-1.0, 1.0]) * probe.half_length * rotation[2, 2]
    return float(ends_z.min() - probe.radius)


def _paraboloid_gap(probe: ParaboloidProbe, position: np.ndarray, x: np.ndarray):
    """The upright paraboloid's vertical gap at the points' (x, y): h(x, y) = p_z - R +
    rho^2 / (2 R) for rho <= R (else the ray misses: inf), normal -z, contact point (x, y, h)
    (the point itself where the ray misses)."""
    rho2 = (x[:, 0] - position[0]) ** 2 + (x[:, 1] - position[1]) ** 2
    r = probe.radius
    hz = np.where(rho2 <= r * r, position[2] - r + rho2 / (2.0 * r), np.inf)
    normal = np.tile(np.array([0.0, 0.0, -1.0]), (len(x), 1))
    cp = np.column_stack([x[:, 0], x[:, 1], np.where(np.isfinite(hz), hz, x[:, 2])])
    return hz - x[:, 2], normal, cp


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
        return _paraboloid_gap(probe, position, x)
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


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray, r: float):
    """Signed distance of points q (n, 3) to the capsule (segment a-b, radius r), all in
    one frame: (g (n,), outward unit normal (n, 3), closest surface point (n, 3))."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((q - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(q))
    s = a + t[:, None] * ab
    dq = q - s
    rho = np.sqrt(np.einsum("ij,ij->i", dq, dq))
    n = dq / np.maximum(rho, 1e-300)[:, None]
    return rho - r, n, s + r * n


def probe_parts(probe: ProbeShape) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The probe as a union of capsules (segment a, b in the probe frame [m], radius [m]):
    a sphere is a zero-length segment at the origin; its optional shaft
    (``SphereProbe.shaft``) a second capsule; a capsule probe one segment along z."""
    if isinstance(probe, SphereProbe):
        parts = [(np.zeros(3), np.zeros(3), float(probe.radius))]
        if probe.shaft is not None:
            a, b, rs = probe.shaft
            parts.append((np.asarray(a, dtype=float), np.asarray(b, dtype=float), float(rs)))
        return parts
    if isinstance(probe, CapsuleProbe):
        h = float(probe.half_length)
        return [(np.array([0.0, 0.0, -h]), np.array([0.0, 0.0, h]), float(probe.radius))]
    raise TypeError(f"no capsule decomposition for {type(probe).__name__}")


def probe_signed_distance(probe: ProbeShape, position: np.ndarray, rotation: np.ndarray, x: np.ndarray):
    """Signed distance of points ``x`` (n, 3, phantom frame, current positions) to the rigid
    probe surface: g > 0 outside, g < 0 inside (penetration), phantom frame.

    Sphere (with its optional shaft) and capsule: the exact distance to a union of capsules
    (the minimum over the parts), with the outward unit normal at the closest point and the
    closest point itself. Paraboloid (verification shape, upright only): the vertical gap
    h(x, y) - z at the point's current (x, y) with the normal -z, i.e. the small-slope
    geometry Hertz's solution assumes (``g = inf`` where rho > radius: no contact).

    Returns (g (n,) [m], normal (n, 3) pointing from the probe into the tissue, closest
    probe surface point cp (n, 3) [m]); the contact force on a node is lambda * normal,
    lambda >= 0.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    if isinstance(probe, ParaboloidProbe):
        return _paraboloid_gap(probe, position, x)
    q = (x - position) @ rotation  # probe frame
    g = np.full(n, np.inf)
    nl = np.zeros((n, 3))
    cl = np.zeros((n, 3))
    for a, b, r in probe_parts(probe):
        gk, nk, ck = _segment_distance(q, a, b, r)
        better = gk < g
        g[better], nl[better], cl[better] = gk[better], nk[better], ck[better]
    return g, nl @ rotation.T, cl @ rotation.T + position


def probe_shadow_distance(probe: ProbeShape, position: np.ndarray, rotation: np.ndarray, xy: np.ndarray,
                          z_top: float = 0.0) -> np.ndarray:
    """Horizontal distance [m] from points ``xy`` (n, 2) to the vertical shadow of the part of
    the probe below ``z_top`` (phantom frame); <= 0 inside the shadow, inf where no part of
    the probe reaches below z_top. Chooses the candidate nodes that can touch the probe."""
    xy = np.asarray(xy, dtype=float)
    if isinstance(probe, ParaboloidProbe):
        d = np.hypot(xy[:, 0] - position[0], xy[:, 1] - position[1]) - probe.radius
        return d if position[2] - probe.radius < z_top else np.full(len(xy), np.inf)
    out = np.full(len(xy), np.inf)
    for a, b, r in probe_parts(probe):
        A = position + rotation @ a
        B = position + rotation @ b
        # the part of the segment whose swept sphere reaches below z_top: z(t) - r < z_top
        za, zb = A[2] - r, B[2] - r
        if za >= z_top and zb >= z_top:
            continue
        t0, t1 = 0.0, 1.0
        if za >= z_top:
            t0 = (za - z_top) / (za - zb)
        elif zb >= z_top:
            t1 = (z_top - za) / (zb - za)
        P, Q = (A + t0 * (B - A))[:2], (A + t1 * (B - A))[:2]
        d = Q - P
        L2 = float(d @ d)
        t = np.clip(((xy - P) @ d) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(xy))
        dist = np.linalg.norm(xy - (P + t[:, None] * d), axis=1) - r
        out = np.minimum(out, dist)
    return out
