"""Contact in the deformed configuration (issue 13), coarse meshes: properties that wrong
contact physics breaks. Accuracy on the fine meshes is `palpsim bench contact-physics`."""

import json

import numpy as np
import pytest

from palpsim.errors import SimulationDiverged
from palpsim.tissue import MeshSpec, Nodule, PhantomSpec, SphereProbe, otte2016_phantom
from palpsim.tissue.phantom import ContactOptions, Phantom
from palpsim.tissue.probes import probe_signed_distance
from palpsim.tissue.types import CapsuleProbe

R = 0.004
SHAFT = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.03), 2e-3)
WIDE = MeshSpec(size_local=1.2e-3, size_far=6e-3, local_radius=7e-3, contact_radius=7e-3)
CUR = ContactOptions(geometry="current")
TILT = np.deg2rad(45.0)
RX = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(TILT), -np.sin(TILT)], [0.0, np.sin(TILT), np.cos(TILT)]])


@pytest.fixture(scope="module")
def gel():
    return Phantom(otte2016_phantom(38.0), SphereProbe(R, shaft=SHAFT), WIDE, CUR)


def indent(ph, depth, x=0.0, n=30):
    ph.reset()
    for k in range(1, n + 1):
        r = ph.step([x, 0.0, R - depth * k / n])
    return r


def capsule_push(ph, s, n=10):
    cap = ph.probe
    p0 = np.array([0.0, 0.0, cap.radius]) - RX @ np.array([0.0, 0.0, -cap.half_length])
    ph.reset()
    for k in range(1, n + 1):
        r = ph.step(p0 - RX[:, 2] * s * k / n, RX)
    return r


def test_signed_distance_of_sphere_shaft_and_capsule():
    pr = SphereProbe(R, shaft=SHAFT)
    p = np.array([0.0, 0.0, 1e-3])
    x = np.array([[0.0, 0.0, -4e-3], [5e-3, 0.0, 1e-3], [3e-3, 0.0, 10e-3]])
    g, n, cp = probe_signed_distance(pr, p, np.eye(3), x)
    np.testing.assert_allclose(g, [1e-3, 1e-3, 1e-3], atol=1e-15)  # bottom, equator, shaft
    np.testing.assert_allclose(n, [[0, 0, -1], [1, 0, 0], [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(cp, x - g[:, None] * n, atol=1e-15)
    # tilted capsule: a point beside the rod, along the rod's normal
    cap = CapsuleProbe(1.5e-3, 0.05)
    q = RX @ np.array([0.0, 2.5e-3, 0.01])
    g, n, _ = probe_signed_distance(cap, np.zeros(3), RX, q[None])
    assert g[0] == pytest.approx(1.0e-3) and n[0] @ RX[:, 2] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_numba_matches_numpy_reference_in_deformed_configuration(mu):
    spec = otte2016_phantom(38.0)
    a = Phantom(spec, SphereProbe(R, shaft=SHAFT), WIDE, ContactOptions(friction=mu, geometry="current"))
    b = Phantom(spec, SphereProbe(R, shaft=SHAFT), WIDE, ContactOptions(friction=mu, engine="numpy", geometry="current"))
    for ph in (a, b):
        indent(ph, 2.5e-3, n=15)
    for k in range(1, 11):
        pos = [0.6e-3 * np.sin(0.5 * k), 0.2e-3 * k / 10, R - 2.5e-3]
        ra, rb = a.step(pos), b.step(pos)
        np.testing.assert_allclose(ra.force_on_probe, rb.force_on_probe, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(ra.torque_on_probe, rb.torque_on_probe, rtol=1e-6, atol=1e-12)
        assert ra.n_active == rb.n_active
    ca = Phantom(spec, CapsuleProbe(1.5e-3, 0.05), WIDE, ContactOptions(friction=mu, geometry="current"))
    cb = Phantom(spec, CapsuleProbe(1.5e-3, 0.05), WIDE, ContactOptions(friction=mu, engine="numpy", geometry="current"))
    np.testing.assert_allclose(capsule_push(ca, 0.5e-3).force_on_probe, capsule_push(cb, 0.5e-3).force_on_probe,
                               rtol=1e-6, atol=1e-9)


def test_contact_forces_are_normal_to_the_probe(gel):
    # frictionless sphere (no shaft contact at 3 mm): every nodal force lies along the
    # sphere normal, so the torque about the centre vanishes, also off-centre after sliding
    indent(gel, 3e-3)
    for k in range(1, 11):
        r = gel.step([0.5e-3 * k / 10, 0.0, R - 3e-3])
    w = gel._widx
    x = gel.X[w] + gel._uw
    f = gel.f[w]
    g, n, _ = probe_signed_distance(gel.probe, np.array([0.5e-3, 0.0, R - 3e-3]), np.eye(3), x)
    act = gel.active[w]
    cosang = np.einsum("ij,ij->i", f[act], n[act]) / np.linalg.norm(f[act], axis=1)
    assert cosang.min() > 1 - 1e-8  # normal_tol 1e-4 rad
    assert np.linalg.norm(r.torque_on_probe) < 2e-4 * R * np.linalg.norm(r.force_on_probe)  # normal_tol
    # past 2 mm the flanks carry load: some forces are far from vertical
    assert (np.abs(n[act, 2]) < 0.7).any()


def test_tilted_frictionless_capsule_feels_a_sideways_force():
    # the case: a 45 degree rod pushed 2 mm along its axis, frictionless: past
    # ~0.75 mm of vertical depth the contact leaves the round end cap (whose normals give a
    # vertical resultant, as for a sphere) and the rod's lower flank presses the tissue, so
    # the force gains a horizontal part toward +y (normal to the rod, away from the holder);
    # the small-deformation vertical gap gives none at all
    spec = otte2016_phantom(38.0)
    cur = capsule_push(Phantom(spec, CapsuleProbe(1.5e-3, 0.05), WIDE, CUR), 2e-3, n=20)
    ref = capsule_push(Phantom(spec, CapsuleProbe(1.5e-3, 0.05), WIDE, ContactOptions(geometry="reference")), 2e-3, n=20)
    F = cur.force_on_probe
    assert F[2] > 0 and F[1] > 0.05 * F[2], F
    assert abs(ref.force_on_probe[1]) < 1e-9
    # every normal of a capsule passes through its axis: no torque about the axis
    assert abs(cur.torque_on_probe @ RX[:, 2]) < 1e-4 * np.linalg.norm(cur.torque_on_probe)  # normal_tol


def test_deep_indentation_follows_the_current_configuration_reference(gel):
    # stored axisymmetric linear-elastic references (models/hyperelastic_reference/deep_results.json):
    # the coarse 3-D mesh must be much nearer the current-configuration one than the old
    # vertical-gap one (they differ by 26 % at 3 mm)
    from palpsim.assets import models_dir

    ref = json.loads((models_dir() / "hyperelastic_reference" / "deep_results.json").read_text())["cases"]

    def at(case, d):
        return next(r["force_N"] for r in ref[case]["rows"] if abs(r["depth_m"] - d) < 1e-9)

    F = indent(gel, 3e-3).force_on_probe[2]
    cur, old = at("linear_current", 3e-3), at("linear_reference", 3e-3)
    assert abs(F / cur - 1) < 0.15, F / cur
    assert abs(F / cur - 1) < 0.5 * abs(F / old - 1)


def test_the_shaft_is_part_of_the_contact():
    # a sphere on a horizontal stem of the same radius (probe z along phantom +x) pressed
    # 0.5 mm: the stem indents the surface beyond the sphere, so the contact patch and the
    # force grow over the sphere's alone, and the stem's forces are normal to it (no x part)
    Ry = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # probe z -> phantom x
    spec = otte2016_phantom(38.0)
    both = Phantom(spec, SphereProbe(R, shaft=((0, 0, 0), (0, 0, 2e-3), R)), WIDE, CUR)  # 2 mm stem: inside the region
    alone = Phantom(spec, SphereProbe(R), WIDE, CUR)
    for ph in (both, alone):
        for k in range(1, 11):
            ph.step([0.0, 0.0, R - 0.5e-3 * k / 10], Ry)
    w = both._widx
    on_stem = both.active[w] & (both.X[w, 0] > 1.5e-3)
    assert on_stem.sum() > 5
    assert both.last.force_on_probe[2] > 1.5 * alone.last.force_on_probe[2]
    xc = both.X[w, 0] + both._uw[:, 0]
    mid = both.active[w] & (xc > 0.2e-3) & (xc < 1.8e-3)  # current x on the stem's cylinder
    assert mid.any()
    assert np.abs(both.f[w][mid, 0]).max() < 1e-3 * np.abs(both.f[w][mid, 2]).max()


def test_clipped_patch_and_nonconvergence_fail_with_a_reason():
    small = MeshSpec(size_local=1.2e-3, size_far=6e-3, local_radius=3e-3, contact_radius=3e-3)
    ph = Phantom(otte2016_phantom(38.0), SphereProbe(R), small, CUR)
    with pytest.raises(SimulationDiverged, match="mesh.contact_radius"):
        indent(ph, 3e-3)
    old = Phantom(otte2016_phantom(38.0), SphereProbe(R), small)  # default path: counted, not raised
    indent(old, 3e-3)
    assert old.rim_contact_steps > 0
    ph = Phantom(otte2016_phantom(38.0), SphereProbe(R), WIDE, ContactOptions(max_iterations=1, geometry="current"))
    with pytest.raises(SimulationDiverged, match="converge"):
        indent(ph, 3e-3, n=3)


def test_nodule_pushes_the_probe_away():
    off = 5e-3
    spec = PhantomSpec(shape="box", size_x=0.06, size_y=0.06, thickness=0.03, material="rtv6166",
                       nodules=(Nodule(0.009, 0.003, 0.0, 0.0, "rtv615"),))
    ph = Phantom(spec, SphereProbe(R, shaft=SHAFT),
                 MeshSpec(size_local=1.5e-3, size_far=8e-3, local_radius=7e-3, contact_radius=7e-3,
                          sites=((-off, 0.0), (off, 0.0))), CUR)
    Fm = indent(ph, 3e-3, x=-off).force_on_probe
    Fp = indent(ph, 3e-3, x=off).force_on_probe
    assert Fm[0] < -0.01 * Fm[2] and Fp[0] > 0.01 * Fp[2], (Fm, Fp)


def test_viscoelastic_sliding_work_equals_prony_dissipation():
    from palpsim.bench.contact_physics import run_viscoelastic

    # (a 30 s hold relaxes the slow tau = 10 s branch to 5 %; the bench holds 60 s, both depths)
    (c,) = run_viscoelastic("numba", h=2.0e-3, cycles=10, hold_s=30.0, depths=(3e-3,))
    for row in c["depths"]:
        assert row["lateral_force_opposes_motion"], row
        assert abs(row["ratio"] - 1) < 0.1, row


def test_seed001_probe_shape_comes_from_the_compiled_model():
    import mujoco

    from palpsim.scenes.robotic_palpation import build_robotic_palpation

    s = build_robotic_palpation()
    m, d = s.model, mujoco.MjData(s.model)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    pr = s.probe
    assert pr.radius == m.geom("probe/sphere").size[0] and pr.shaft[2] == m.geom("probe/stem").size[0]
    # in the world, the stem's ends (from the probe site frame) are the stem geom's ends
    site = m.site(s.probe_site).id
    Rs, ps = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
    g = m.geom("probe/stem").id
    Rg, pg, half = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g][1]
    ends = sorted([tuple(np.round(ps + Rs @ np.array(e), 9)) for e in pr.shaft[:2]])
    want = sorted([tuple(np.round(pg + sgn * half * Rg[:, 2], 9)) for sgn in (-1, 1)])
    np.testing.assert_allclose(ends, want, atol=1e-9)
    assert min(e[2] for e in ends) > ps[2]  # pointing down at home: the stem is above the sphere
