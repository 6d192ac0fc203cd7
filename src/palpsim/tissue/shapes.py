"""Closed surface meshes made from formulas (no downloads): the shipped kidney-like body
and lobulated nodule, and the verification shapes (box, ellipsoid, sphere).

Regenerate the shipped files (deterministic, byte for byte)::

    python -m palpsim.tissue.shapes models/phantom_kidney

All functions return ``(vertices (n, 3), faces (m, 3))`` in metres, outward wound.
"""

from __future__ import annotations

import argparse
import math
import pathlib

import numpy as np

__all__ = ["box_surface", "ellipsoid_surface", "kidney_surface", "lobulated_nodule_surface", "write_stl",
           "write_shipped", "KIDNEY", "NODULE"]

# kidney-like body [m] (assumed: a small phantom, ~ 2/3 of an adult kidney's 110 x 60 mm
# outline, so its FE operators build in about a minute): an ellipsoid 72 x 44 x 50 mm
# cut at cos(theta_c) = 0.2 of its half height (cap height 20 mm, a height field above
# the plate), bent into a bean (ends 6 mm towards +y) with a 3 mm hilum dent on +y
KIDNEY = {"a": 0.036, "b": 0.022, "c": 0.025, "cos_cut": 0.2, "bend": 0.006, "dent": 0.003, "dent_width": 0.012}
# lobulated nodule [m]: a 3.5 mm sphere with five Gaussian lobes of +25 % (assumed shape)
NODULE = {"r0": 0.0035, "amp": 0.25, "width_rad": 0.6,
          "lobes": ((1, 0, 0.3), (-0.5, 0.8, 0.1), (-0.4, -0.7, 0.5), (0.2, 0.1, -1), (0.6, -0.6, -0.4))}


def box_surface(size_x: float, size_y: float, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """A box in the phantom frame (top face z = 0, base z = -thickness), 12 triangles."""
    x, y, H = 0.5 * size_x, 0.5 * size_y, thickness
    V = np.array([[-x, -y, -H], [x, -y, -H], [x, y, -H], [-x, y, -H],
                  [-x, -y, 0], [x, -y, 0], [x, y, 0], [-x, y, 0]], dtype=float)
    F = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], dtype=np.int64)
    return V, F


def _icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def ellipsoid_surface(a: float, b: float, c: float, subdivisions: int = 3,
                      centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid with semi-axes a, b, c [m] along x, y, z (a sphere when equal)."""
    V, F = _icosphere(subdivisions)
    return V * np.array([a, b, c]) + np.asarray(centre, float), F


def lobulated_nodule_surface(subdivisions: int = 3, p: dict = NODULE) -> tuple[np.ndarray, np.ndarray]:
    """Star-shaped (so never self-intersecting) lobulated nodule centred at the origin:
    r(d) = r0 (1 + amp sum_k exp(-angle(d, d_k)^2 / width^2))."""
    V, F = _icosphere(subdivisions)
    dirs = np.array(p["lobes"], float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ang = np.arccos(np.clip(V @ dirs.T, -1.0, 1.0))
    r = p["r0"] * (1.0 + p["amp"] * np.exp(-(ang / p["width_rad"]) ** 2).sum(axis=1))
    V = V * r[:, None]
    return V - 0.5 * (V.max(axis=0) + V.min(axis=0)), F


def kidney_surface(n_theta: int = 14, n_phi: int = 48, n_base: int = 4, p: dict = KIDNEY) -> tuple[np.ndarray, np.ndarray]:
    """The kidney-like body: a bent, dented ellipsoid cap on a flat base, phantom frame
    (highest point z = 0, footprint centred on the origin). Latitude rings from the top
    pole to the cut, then rings in to the base centre."""
    a, b, c = p["a"], p["b"], p["c"]
    th_c = math.acos(p["cos_cut"])
    phi = 2 * math.pi * np.arange(n_phi) / n_phi
    pts = [[0.0, 0.0, c]]
    for i in range(1, n_theta + 1):
        th = th_c * i / n_theta
        pts += [[a * math.sin(th) * math.cos(f), b * math.sin(th) * math.sin(f), c * math.cos(th)] for f in phi]
    zc = c * p["cos_cut"]
    for k in range(1, n_base):
        rho = math.sin(th_c) * (1 - k / n_base)
        pts += [[a * rho * math.cos(f), b * rho * math.sin(f), zc] for f in phi]
    pts.append([0.0, 0.0, zc])
    V = np.array(pts)
    faces = []

    def ring(i):  # vertex index of ring i (1..), angle j
        return lambda j: 1 + (i - 1) * n_phi + (j % n_phi)

    r1 = ring(1)
    faces += [[0, r1(j), r1(j + 1)] for j in range(n_phi)]
    n_rings = n_theta + n_base - 1
    for i in range(1, n_rings):
        ra, rb = ring(i), ring(i + 1)
        for j in range(n_phi):
            faces += [[ra(j), rb(j), rb(j + 1)], [ra(j), rb(j + 1), ra(j + 1)]]
    last, centre = ring(n_rings), len(V) - 1
    faces += [[centre, last(j + 1), last(j)] for j in range(n_phi)]
    F = np.array(faces, dtype=np.int64)
    # bean: bend the ends towards +y, dent the middle of the +y side (a hilum); xy only,
    # so the base stays a plane
    x, y = V[:, 0], V[:, 1]
    y2 = y + p["bend"] * (x / a) ** 2 - p["dent"] * np.exp(-(x / p["dent_width"]) ** 2) * np.clip(y / b, 0.0, None) ** 2
    V = np.column_stack([x, y2, V[:, 2]])
    lo, hi = V.min(axis=0), V.max(axis=0)
    V -= np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]])
    # outward winding (the ring order above runs counter-clockwise seen from +z)
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0
    if vol < 0:
        F = F[:, ::-1].copy()
    return V, F


def write_stl(path: str | pathlib.Path, V: np.ndarray, F: np.ndarray, units: str = "mm") -> pathlib.Path:
    """Binary STL of (V [m], F) written in ``units`` ("mm" or "m")."""
    import trimesh

    scale = {"mm": 1e3, "m": 1.0}[units]
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(V * scale, F, process=False).export(str(path), file_type="stl")
    return path


def write_shipped(folder: str | pathlib.Path) -> list[pathlib.Path]:
    """Write ``kidney_body.stl`` and ``lobulated_nodule.stl`` (mm) into ``folder``."""
    folder = pathlib.Path(folder)
    return [write_stl(folder / "kidney_body.stl", *kidney_surface()),
            write_stl(folder / "lobulated_nodule.stl", *lobulated_nodule_surface())]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="output folder (models/phantom_kidney in the checkout)")
    args = ap.parse_args(argv)
    for p in write_shipped(args.folder):
        print(p)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
