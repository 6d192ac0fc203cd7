"""Issue 19: the compiled displacement field u(X) the OCT scanner reads
(``Phantom.displacement`` through ``tissue.tri_interp.TriangleInterpolator``) gives what
scipy's LinearNDInterpolator on the same Delaunay triangulation gives: same triangles,
same weights, 0 outside. Random vertex values make a wrong triangle or weight an O(1)
error; the deformed phantom state checks the method the scanner calls."""

import numpy as np
import pytest
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import Delaunay

from palpsim.tissue import MeshSpec, SphereProbe, otte2016_phantom
from palpsim.tissue.phantom import ContactOptions, Phantom
from palpsim.tissue.tri_interp import TriangleInterpolator

R = 0.004
COARSE = MeshSpec(size_local=1.2e-3, size_far=6e-3, local_radius=4e-3, contact_radius=5e-3)


def _scipy(tri, vals, q):
    return np.nan_to_num(LinearNDInterpolator(tri, vals, fill_value=0.0)(q[:, :2]))


def _queries(tri, rng, n=20000):
    """(points (m, 3), strictly inside (m,) bool: min barycentric weight > 1e-9 in the
    triangle scipy finds, where the triangle is unique)."""
    P = tri.points
    lo, hi = P.min(axis=0), P.max(axis=0)
    span = hi - lo
    centre = 0.5 * (lo + hi)
    parts = [
        lo + rng.random((n, 2)) * span,  # anywhere in the box (outside the hull too where it is not a box)
        centre + rng.normal(0.0, 0.1, (n, 2)) * span,  # dense near the middle
        centre + rng.normal(0.0, 0.02, (n, 2)) * span,  # denser (the refined mesh of a contact site)
        P,  # the vertices
    ]
    a, b = tri.simplices[:, [0, 1, 2]], tri.simplices[:, [1, 2, 0]]
    t = rng.random((a.size, 1))
    parts.append((1 - t) * P[a.ravel()] + t * P[b.ravel()])  # on every edge (hull edges too)
    parts.append(lo - span * rng.random((500, 2)) * 0.5)  # outside the box
    parts.append(np.c_[np.full(200, hi[0] + 1e-9 * span[0]), lo[1] + rng.random(200) * span[1]])  # just outside
    q2 = np.concatenate(parts)
    q = np.c_[q2, rng.normal(0.0, 1e-3, len(q2))]  # depth: ignored
    q = np.concatenate([q, [[np.nan, 0.0, 0.0], [0.0, np.nan, 0.0]]])
    s = tri.find_simplex(q[:, :2])
    T = tri.transform[np.maximum(s, 0)]
    c = np.einsum("nij,nj->ni", T[:, :2], q[:, :2] - T[:, 2])
    c = np.c_[c, 1 - c.sum(axis=1)]
    strict = (s >= 0) & (c.min(axis=1) > 1e-9)
    return q, strict


def _check(tri, vals, rng):
    q, strict = _queries(tri, rng)
    ref = _scipy(tri, vals, q)
    got = TriangleInterpolator(tri)(vals, q)
    scale = np.abs(vals).max()
    # strictly inside one triangle: the same triangle and weights (bit for bit on x86-64;
    # a compiler that fuses multiply-adds in either code moves the last bit)
    assert np.abs(got[strict] - ref[strict]).max() <= 1e-14 * scale
    # on edges and vertices (another triangle holding the point may be picked): rounding
    assert np.abs(got - ref).max() <= 1e-12 * scale, np.abs(got - ref).max()
    outside = np.isnan(q[:, :2]).any(axis=1) | (q[:, 0] < tri.min_bound[0]) | (q[:, 0] > tri.max_bound[0])
    assert outside.sum() >= 700 and np.all(got[outside] == 0.0)
    assert strict.sum() > 30000  # the test covers the interior
    return got, ref


def test_random_values_on_an_irregular_triangulation():
    """Random points, clustered (triangle sizes over two decades) with a non-convex-box
    hull: points in the box but outside the hull must get 0."""
    rng = np.random.default_rng(19)
    P = np.concatenate([rng.random((400, 2)) * [0.06, 0.04], 0.03 + rng.normal(0, 5e-4, (600, 2))])
    tri = Delaunay(P)
    vals = rng.normal(size=(len(P), 3))
    got, ref = _check(tri, vals, rng)
    assert np.count_nonzero(ref == 0.0) > 1000  # points outside the hull (inside the box) were asked


def test_phantom_displacement_equals_linearnd_on_a_deformed_state():
    ph = Phantom(otte2016_phantom(38.0), SphereProbe(R), COARSE, ContactOptions(friction=0.5))
    for k in range(1, 21):
        ph.step([0.0, 0.0, R - 1.0e-3 * k / 20])
    for k in range(1, 11):  # drag: a lateral displacement field too
        ph.step([0.3e-3 * k / 10, 0.0, R - 1.0e-3])
    s = ph.surface()
    u = s.vertices - s.reference
    assert -u[:, 2].min() > 0.8e-3 and np.abs(u[:, 0]).max() > 20e-6  # deformed, laterally too
    tri = Delaunay(ph.fe.top_nodes[:, :2])
    rng = np.random.default_rng(5)
    q, strict = _queries(tri, rng)
    got = ph.displacement(q)
    ref = _scipy(tri, u, q)
    assert np.abs(got[strict] - ref[strict]).max() <= 1e-14 * np.abs(u).max()
    assert np.abs(got - ref).max() <= 1e-12 * np.abs(u).max()
    # the next state is evaluated with its own values (one value set per state)
    ph.step([0.3e-3, 0.0, R - 0.5e-3])
    s2 = ph.surface()
    got2 = ph.displacement(q)
    ref2 = _scipy(tri, s2.vertices - s2.reference, q)
    assert np.abs(got2 - got).max() > 1e-4 and np.abs(got2 - ref2).max() <= 1e-12 * np.abs(u).max()


def test_bad_values_and_points_are_refused():
    tri = Delaunay(np.random.default_rng(0).random((20, 2)))
    ti = TriangleInterpolator(tri)
    with pytest.raises(ValueError, match="values"):
        ti(np.zeros((19, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="points"):
        ti(np.zeros((20, 3)), np.zeros(5))
