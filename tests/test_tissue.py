"""Physics checks of the FE phantom and its MuJoCo coupling (coarse meshes: fast).

Accuracy against Hertz on the fine default mesh is `palpsim bench hertz`; here we
check properties that wrong physics would break: force balance through MuJoCo,
monotonicity, Hertz scaling within the coarse mesh's error, friction direction,
viscoelastic relaxation, nodule stiffening, and input validation before meshing.
"""

import numpy as np
import pytest

from palpsim.contact_theory import dimitriadis_force
from palpsim.errors import ConfigError, SimulationDiverged
from palpsim.materials import Material
from palpsim.tissue import MeshSpec, Nodule, PhantomSpec, SphereProbe, otte2016_phantom
from palpsim.tissue.phantom import ContactOptions, Phantom
from palpsim.tissue.types import probe_from_config

R = 0.004
COARSE = MeshSpec(size_local=1.2e-3, size_far=6e-3, local_radius=4e-3, contact_radius=5e-3)


@pytest.fixture(scope="module")
def gel():
    return Phantom(otte2016_phantom(38.0), SphereProbe(R), COARSE, ContactOptions(friction=0.5))


def indent(ph, depth, x=0.0, y=0.0, n=20):
    ph.reset()
    for k in range(1, n + 1):
        r = ph.step([x, y, R - depth * k / n])
    return r


def test_bad_input_fails_before_meshing(monkeypatch):
    import palpsim.tissue.mesh as mesh

    monkeypatch.setattr(mesh, "_mesh_with_gmsh", lambda *a: pytest.fail("meshed bad input"))
    with pytest.raises(ConfigError, match=r"nu.*\[0, 0.5\)"):
        Material("bad", 1e4, 0.5, 1000.0)
    with pytest.raises(ConfigError, match=r"\.E "):
        Material("bad", 0.0, 0.4, 1000.0)
    with pytest.raises(ConfigError, match=r"nodules\[0\]\.depth"):
        PhantomSpec(nodules=(Nodule(0.006, 0.0),))
    with pytest.raises(ConfigError, match=r"nodules\[0\]\.\(x, y\)"):
        PhantomSpec(nodules=(Nodule(0.006, 0.005, x=0.024),))
    with pytest.raises(ConfigError, match="probe.shape"):
        probe_from_config({"shape": "cube", "radius_m": 0.004})
    with pytest.raises(ConfigError, match=r"mesh.sites\[0\]"):
        Phantom(otte2016_phantom(38.0), SphereProbe(R), MeshSpec(sites=((0.024, 0.0),)))


def test_force_monotonic_and_hertz_scaling(gel):
    depths = [0.25e-3, 0.5e-3, 1.0e-3, 1.5e-3]
    F = np.array([indent(gel, d).force_on_probe[2] for d in depths])
    assert np.all(np.diff(F) > 0)
    ref = dimitriadis_force(38e3, 0.49, R, np.array(depths), 0.020)
    # coarse mesh: within 10 % of Hertz x Dimitriadis (a wrong modulus or exponent fails)
    assert np.all(np.abs(F / ref - 1) < 0.10), F / ref
    # d^1.5 scaling between 0.5 and 1.5 mm, corrected for the layer factor
    slope = np.log(F[3] / F[1]) / np.log(3.0)
    slope_ref = np.log(ref[3] / ref[1]) / np.log(3.0)
    assert abs(slope - slope_ref) < 0.08


def test_base_reaction_balances_probe_force(gel):
    r = indent(gel, 1.0e-3)
    # the base reaction comes from the FE reaction forces at the bonded base DOFs
    np.testing.assert_allclose(r.base_force, -r.force_on_probe, rtol=5e-3, atol=1e-6)


def test_friction_drags_probe_back(gel):
    indent(gel, 1.0e-3)
    for k in range(1, 31):
        r = gel.step([0.5e-3 * k / 30, 0.0, R - 1.0e-3])
    assert r.force_on_probe[0] < -1e-3  # probe moved +x: tissue pulls it back (-x)
    assert abs(r.force_on_probe[0]) <= 0.5 * r.force_on_probe[2] * 1.01  # Coulomb bound


def test_frictionless_has_no_lateral_force():
    ph = Phantom(otte2016_phantom(38.0), SphereProbe(R), COARSE, ContactOptions(friction=0.0))
    indent(ph, 1.0e-3)
    for k in range(1, 11):
        r = ph.step([0.3e-3 * k / 10, 0.0, R - 1.0e-3])
    assert abs(r.force_on_probe[0]) < 1e-3 * r.force_on_probe[2]


def test_viscoelastic_relaxation():
    mat = Material("visco_test", 20e3, 0.49, 1000.0, ((0.5, 0.05),))
    ph = Phantom(PhantomSpec(material=mat), SphereProbe(R), COARSE, ContactOptions(viscoelastic=True))
    el = Phantom(PhantomSpec(material=mat), SphereProbe(R), COARSE)  # same mesh, elastic
    d = 1.0e-3
    ph.reset()
    for k in range(1, 6):  # fast 5 ms ramp: nearly instantaneous response
        r0 = ph.step([0, 0, R - d * k / 5], dt=1e-3)
    for _ in range(500):  # 10 time constants
        r1 = ph.step([0, 0, R - d], dt=1e-3)
    F_el = indent(el, d).force_on_probe[2]
    assert r0.force_on_probe[2] > 1.3 * F_el  # E(0) = 1.5 E_inf
    assert r0.force_on_probe[2] < 1.5 * F_el * 1.01
    np.testing.assert_allclose(r1.force_on_probe[2], F_el, rtol=0.01)


def test_surface_output(gel):
    r = indent(gel, 1.0e-3)
    s = gel.surface()
    assert s.vertices.shape == s.reference.shape and s.triangles.shape[1] == 3
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, rtol=1e-6)
    # the deepest surface point is at the probe tip depth (node-to-surface contact)
    assert abs(s.vertices[:, 2].min() + r.max_indentation) < 0.05e-3
    assert s.pressure.max() > 0


def test_nodules_stiffen_and_grow_with_diameter():
    spec = PhantomSpec(
        shape="box", size_x=0.12, size_y=0.08, thickness=0.03, material="rtv6166",
        nodules=(Nodule(0.006, 0.005, -0.035, 0.0), Nodule(0.009, 0.005, 0.0, 0.0), Nodule(0.012, 0.005, 0.035, 0.0)),
    )
    sites = ((-0.035, 0.0), (0.0, 0.0), (0.035, 0.0), (0.0, 0.02))
    ph = Phantom(spec, SphereProbe(R), MeshSpec(size_local=1.5e-3, size_far=8e-3, local_radius=5e-3, contact_radius=5e-3, sites=sites))
    for d in (3e-3, 5e-3):
        F = [indent(ph, d, x, y, n=30).force_on_probe[2] for (x, y) in sites]
        assert F[0] > F[3] and F[1] > F[3] and F[2] > F[3], F
        assert F[0] < F[1] < F[2], F


def test_mujoco_coupling_sensor_reads_contact_force():
    from palpsim.minimal_scene import build_minimal_indentation
    from palpsim.sim import Simulation

    scene = build_minimal_indentation(otte2016_phantom(38.0), probe_radius=R)
    sim = Simulation(scene, mesh=COARSE)
    sim.step(5)
    tare = sim.sensor("nano43_force")[2]
    zi = scene.model.actuator("probe_z").id
    for k in range(1, 61):
        sim.data.ctrl[zi] = -1.0e-3 * k / 60
        sim.step()
    r = sim.step(60)
    F_sensor = sim.sensor("nano43_force")[2] - tare  # parent pushes the plate up by the load
    assert r.force_on_probe[2] > 0.05
    np.testing.assert_allclose(F_sensor, r.force_on_probe[2], rtol=5e-3)
    p, _ = sim.probe_pose()
    assert abs((R - p[2]) - 1.0e-3) < 0.05e-3  # the stiff carriage servo holds the depth


def test_simulation_limits_openblas_while_open_and_restores():
    from threadpoolctl import threadpool_info

    from palpsim.minimal_scene import build_minimal_indentation
    from palpsim.sim import Simulation

    def openblas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["internal_api"] == "openblas"]

    scene = build_minimal_indentation(otte2016_phantom(38.0), probe_radius=R)
    with Simulation(scene, mesh=COARSE) as sim:
        before = sim._blas.get_original_num_threads()["blas"] if sim._blas else None
        assert openblas_threads() and set(openblas_threads()) == {1}
        sim.step(2)
    assert before is not None and max(openblas_threads()) == before
    with pytest.raises(ConfigError, match="blas_threads"):
        Simulation(scene, mesh=COARSE, blas_threads=0)


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_numba_engine_matches_numpy_reference(mu):
    spec = otte2016_phantom(38.0)
    fast = Phantom(spec, SphereProbe(R), COARSE, ContactOptions(friction=mu))
    ref = Phantom(spec, SphereProbe(R), COARSE, ContactOptions(friction=mu, engine="numpy"))
    for ph in (fast, ref):
        indent(ph, 1.0e-3)
    for k in range(1, 16):
        pos = [0.4e-3 * np.sin(0.4 * k), 0.0, R - 1.0e-3]
        a, b = fast.step(pos), ref.step(pos)
        np.testing.assert_allclose(a.force_on_probe, b.force_on_probe, rtol=1e-6, atol=1e-9)
        assert a.n_active == b.n_active


def test_surface_mesh_in_the_scene_follows_the_deformed_surface():
    from palpsim.minimal_scene import build_minimal_indentation
    from palpsim.sim import Simulation

    scene = build_minimal_indentation(otte2016_phantom(38.0), probe_radius=R)
    sim = Simulation(scene, mesh=COARSE)
    sim.step(2)
    sim.sync_surface_mesh()
    v0 = sim.surface_mesh_vertices()
    np.testing.assert_allclose(v0[:, 2], 0.0, atol=1e-9)  # undeformed: the flat top face
    zi = scene.model.actuator("probe_z").id
    for k in range(1, 61):
        sim.data.ctrl[zi] = -1.0e-3 * k / 60
        sim.step()
    sim.step(40)
    assert sim.sync_surface_mesh() == scene.model.mesh("phantom_surface").id
    v = sim.surface_mesh_vertices()
    p, _ = sim.probe_pose()
    depth = R - p[2]
    r = np.hypot(v[:, 0] - p[0], v[:, 1] - p[1])
    # under the sphere the surface follows it (within the coarse display/FE interpolation);
    # 20 mm away it is nearly flat; the grid moves laterally only by the FE's small in-plane field
    assert abs(v[r < 0.4e-3, 2].min() + depth) < 0.1e-3
    assert np.abs(v[r > 20e-3, 2]).max() < 0.05 * depth
    np.testing.assert_allclose(v[:, :2], v0[:, :2], atol=0.1 * depth)
    # normals were recomputed: tilted in the contact bowl, +z far away
    m = scene.model
    mid = m.mesh("phantom_surface").id
    nrm = m.mesh_normal[m.mesh_normaladr[mid]: m.mesh_normaladr[mid] + m.mesh_vertnum[mid]]
    R_mesh = np.zeros(9)
    import mujoco

    mujoco.mju_quat2Mat(R_mesh, m.mesh_quat[mid])
    nb = nrm.astype(float) @ R_mesh.reshape(3, 3).T  # phantom frame
    assert nb[r > 20e-3, 2].min() > 0.99
    bowl = (r > 1.0e-3) & (r < 1.8e-3)  # inside the ~2 mm contact radius at 1 mm
    assert bowl.any() and np.hypot(nb[bowl, 0], nb[bowl, 1]).min() > 0.1


def test_paraboloid_indenter_matches_hertz_dimitriadis():
    # Hertz's own geometry: the FE must agree with the analytic bonded-layer solution far
    # more tightly than the sphere does (which falls below it as the depth grows)
    from palpsim.tissue import ParaboloidProbe

    spec = otte2016_phantom(38.0)
    par = Phantom(spec, ParaboloidProbe(R), COARSE)
    sph = Phantom(spec, SphereProbe(R), COARSE)
    depths = np.array([0.5e-3, 1.0e-3, 2.0e-3])
    ref = dimitriadis_force(38e3, 0.49, R, depths, 0.020)
    Fp = np.array([indent(par, d).force_on_probe[2] for d in depths])
    Fs = np.array([indent(sph, d).force_on_probe[2] for d in depths])
    assert np.all(np.abs(Fp / ref - 1) < 0.04), Fp / ref
    assert Fs[-1] / ref[-1] < Fp[-1] / ref[-1] - 0.04  # the sphere's shortfall is geometry
    # upright only, said before any solve
    with pytest.raises(ConfigError, match="probe.rotation"):
        par.step([0, 0, R], np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))


def test_paraboloid_engines_agree():
    """The readable numpy engine and the compiled numba engine give the same forces."""
    from palpsim.tissue import ParaboloidProbe

    spec = otte2016_phantom(38.0)
    a = Phantom(spec, ParaboloidProbe(R), COARSE, ContactOptions(friction=0.5, engine="numpy"))
    b = Phantom(spec, ParaboloidProbe(R), COARSE, ContactOptions(friction=0.5, engine="numba"))
    for ph in (a, b):
        indent(ph, 1.0e-3)
    for k in range(1, 8):
        pos = [0.3e-3 * np.sin(0.5 * k), 0.0, R - 1.0e-3]
        np.testing.assert_allclose(a.step(pos).force_on_probe, b.step(pos).force_on_probe, rtol=1e-6, atol=1e-9)


def test_compiled_shadow_distance_matches_numpy():
    """The compiled footprint test (working set) equals probes.probe_shadow_distance for a
    sphere with its shaft, tilted, and a tilted capsule, at depths that clip the parts."""
    from palpsim.tissue import _kernel
    from palpsim.tissue.probes import probe_parts, probe_shadow_distance
    from palpsim.tissue.types import CapsuleProbe

    rng = np.random.default_rng(3)
    xy = rng.uniform(-12e-3, 12e-3, size=(500, 2))
    c, s = np.cos(0.6), np.sin(0.6)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    probes = [SphereProbe(4e-3, shaft=((0.0, 0.0, 0.0), (0.0, 0.0, 30e-3), 2e-3)),
              CapsuleProbe(1.5e-3, 10e-3)]
    checked = 0
    for probe in probes:
        parts = np.array([np.concatenate([a, b, [r]]) for a, b, r in probe_parts(probe)])
        for R in (np.eye(3), tilt):
            for pz in (5e-3, 2e-3, -1e-3, -4e-3):
                p = np.array([1e-3, -2e-3, pz])
                ref = probe_shadow_distance(probe, p, R, xy, z_top=0.5e-3)
                out = np.empty(len(xy))
                _kernel.shadow_distance(parts, p, R, xy, 0.5e-3, out)
                fin = np.isfinite(ref)
                assert np.array_equal(fin, np.isfinite(out))
                np.testing.assert_allclose(out[fin], ref[fin], rtol=0, atol=1e-15)
                checked += int(fin.sum())
    assert checked > 1000  # the comparison saw real footprints, not only "no part below z_top"


@pytest.mark.parametrize("engine,steps", [("numba", 300), ("numpy", 90)])
def test_viscoelastic_memory_recursion_equals_the_direct_product(engine, steps):
    """The working-set memory displacement kept by recursion on its images (Y_k = C h_k,
    Z = C f_el) equals -C[w, touched] b[touched] / alpha computed directly, at every step
    of a two-term Prony indentation with lateral sliding and friction (new nodes are
    touched, the working set is rebuilt), and it is not trivially zero."""
    mat = Material("visco_test2", 20e3, 0.49, 1000.0, ((0.3, 0.02), (0.2, 0.3)))
    ph = Phantom(PhantomSpec(material=mat), SphereProbe(R), COARSE,
                 ContactOptions(viscoelastic=True, friction=0.3, engine=engine))
    ph.reset()
    worst, peak, sets = 0.0, 0.0, []
    for k in range(1, steps + 1):
        z = R - 1.5e-3 * min(1.0, k / 20)
        x = -3e-3 + (1.5e-3 * (1.0 - np.cos(2 * np.pi * (k - 20) / 140)) if k > 20 else 0.0)
        alpha, b = ph._visco_terms(1e-3)
        if k > 1:
            widx = ph._working_set(np.array([x, 0.0, z]), np.eye(3))
            rec = ph._memory_displacement(widx, b, alpha)
            ref = ph._memory_displacement_direct(widx, b, alpha)
            if not any(w is widx for w in sets):
                sets.append(widx)
            peak = max(peak, np.abs(ref).max())
            worst = max(worst, np.abs(rec - ref).max())
        ph.step([x, 0.0, z], dt=1e-3)
    assert peak > 1e-5  # memory displacements of ~10 um and more: the check has teeth
    assert len(sets) >= 2  # the ramp rebuilt the working set (images re-derived)
    assert worst <= 1e-12 * peak


def test_compiled_lowest_point_matches_numpy():
    """The compiled lowest point of a sphere with its shaft (the reported indentation
    depth) equals probes.probe_lowest_z, upright and tilted past the shaft's angle."""
    from palpsim.tissue import _kernel
    from palpsim.tissue.probes import probe_lowest_z, probe_parts

    probe = SphereProbe(4e-3, shaft=((0.0, 0.0, 0.0), (0.0, 0.0, 30e-3), 2e-3))
    parts = np.array([np.concatenate([a, b, [r]]) for a, b, r in probe_parts(probe)])
    for ang in (0.0, 0.4, 2.0, 3.0):  # 2 and 3 rad: the shaft points down, below the sphere
        c, s = np.cos(ang), np.sin(ang)
        R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        p = np.array([1e-3, 2e-3, -3e-3])
        assert abs(_kernel.lowest_z(parts, p, R) - probe_lowest_z(probe, p, R)) < 1e-15
    assert _kernel.lowest_z(parts, p, R) < p[2] - 4e-3 - 1e-3  # tilted down: the shaft is lowest


def test_large_nodule_centred_near_the_matrix_centre_of_mass_is_not_the_matrix():
    """Regression (global palpation layout 7): an 11.9 mm nodule 9.45 mm deep in a 20 mm
    layer has its centre within d/4 of the matrix's own centre of mass; only the sphere's
    volume may be labelled nodule."""
    from palpsim.tissue.mesh import build_mesh

    d = 11.9e-3
    spec = PhantomSpec(shape="box", size_x=40e-3, size_y=40e-3, thickness=20e-3,
                       nodules=(Nodule(d, 9.45e-3 - 0.5 * d),))  # centre 9.45 mm deep
    m = build_mesh(spec, MeshSpec(size_local=2e-3, size_far=5e-3, local_radius=3e-3, contact_radius=4e-3),
                   use_cache=False)
    p = m.points[m.tets]
    vol = np.abs(np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])) / 6
    v_nod = vol[m.region == 1].sum()
    v_sphere = np.pi / 6 * d ** 3
    assert abs(v_nod - v_sphere) < 0.2 * v_sphere  # the tet mesh of the sphere is ~10 % smaller at 2 mm
    assert vol[m.region == 0].sum() > 0.9 * (40e-3 * 40e-3 * 20e-3 - v_sphere)


@pytest.mark.parametrize("viscoelastic", [False, True])
def test_compiled_whole_step_equals_the_python_path(viscoelastic):
    """The default path's compiled whole step (working-set test, memory, write-back, Prony
    update, wrench in one call) gives the Python path's results step by step, on a
    friction + sliding indentation that rebuilds the working set, and it really ran."""
    mat = Material("visco_test3", 20e3, 0.49, 1000.0, ((0.3, 0.02), (0.2, 0.3)))
    spec = PhantomSpec(material=mat)
    opts = ContactOptions(viscoelastic=viscoelastic, friction=0.3)
    fast, slow = Phantom(spec, SphereProbe(R), COARSE, opts), Phantom(spec, SphereProbe(R), COARSE, opts)
    slow._fast_path = False
    calls = {"n": 0}
    kern = fast._step_fast

    def counted(*a):
        r = kern(*a)
        calls["n"] += r is not None
        return r

    fast._step_fast = counted
    peak = 0.0
    for k in range(1, 201):
        z = R - 1.5e-3 * min(1.0, k / 20)
        x = -3e-3 + (1.5e-3 * (1.0 - np.cos(2 * np.pi * (k - 20) / 140)) if k > 20 else 0.0)
        a, b = fast.step([x, 0.0, z]), slow.step([x, 0.0, z])
        for fa, fb in ((a.force_on_probe, b.force_on_probe), (a.torque_on_probe, b.torque_on_probe),
                       (a.base_force, b.base_force), (a.base_torque, b.base_torque)):
            np.testing.assert_allclose(fa, fb, rtol=1e-9, atol=1e-12)
        assert (a.n_active, a.iterations, a.max_indentation) == (b.n_active, b.iterations, b.max_indentation)
        peak = max(peak, abs(a.force_on_probe[0]))
    np.testing.assert_allclose(fast.f_el, slow.f_el, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(fast.h, slow.h, rtol=1e-9, atol=1e-14)
    assert fast.rim_contact_steps == slow.rim_contact_steps
    assert calls["n"] > 150 and peak > 1e-3  # mostly compiled steps, with real lateral force


def test_deep_sphere_sliding_releases_nodes_that_leave_its_footprint():
    """At depth > R the contact patch reaches the sphere's equator; sliding sideways moves
    some active nodes' reference (x, y) out of its vertical shadow while they are still
    pressed (here an 8 mm layer on its bonded base keeps the patch edge in compression),
    where the vertical-gap model cannot touch them. They are released and counted (seed
    001's combined trials over the 12 and 15 mm nodules at the 5.75 mm cap diverged there
    with an infinite residual), and both engines agree on it."""
    mesh = MeshSpec(size_local=1.2e-3, size_far=6e-3, local_radius=6e-3, contact_radius=8e-3)
    spec = PhantomSpec(thickness=0.008)
    fast = Phantom(spec, SphereProbe(R), mesh, ContactOptions(friction=0.5))
    ref = Phantom(spec, SphereProbe(R), mesh, ContactOptions(friction=0.5, engine="numpy"))
    for ph in (fast, ref):
        indent(ph, 5.5e-3, n=12)
    for k in range(1, 21):
        pos = [1.0e-3 * np.sin(2 * np.pi * k / 40), 0.0, R - 5.5e-3]
        a, b = fast.step(pos), ref.step(pos)
        np.testing.assert_allclose(a.force_on_probe, b.force_on_probe, rtol=1e-6, atol=1e-9)
        assert a.n_active == b.n_active and a.max_indentation == b.max_indentation
    assert fast.footprint_releases == ref.footprint_releases > 0


def test_compiled_coupling_equals_the_numpy_reference():
    """Simulation.step's compiled probe pose and wrench transfer (palpsim._coupling) equal
    Simulation.probe_pose / _apply, on a tilted, offset phantom (a rotation that is not the
    identity, COMs off the frames' origins) under a real contact load."""
    import mujoco

    from palpsim import _coupling
    from palpsim.minimal_scene import build_minimal_indentation
    from palpsim.sim import Simulation

    scene = build_minimal_indentation(otte2016_phantom(38.0), probe_radius=R)
    sim = Simulation(scene, mesh=COARSE)
    zi = scene.model.actuator("probe_z").id
    for k in range(1, 41):
        sim.data.ctrl[zi] = -1.0e-3 * k / 40
        r = sim.step()
    d = sim.data
    # a pose with a tilted phantom frame: the reference and the compiled code must agree on it
    d.xmat[sim.phantom_body_id] = np.array(_rotation([0.1, -0.2, 0.3])).ravel()
    d.xpos[sim.phantom_body_id] += [0.01, -0.02, 0.005]
    p_ref, R_ref = sim.probe_pose()
    p, Rm = np.empty(3), np.empty((3, 3))
    _coupling.probe_pose(d.xmat, d.xpos, d.site_xmat, d.site_xpos, sim.phantom_body_id, sim.probe_site_id, p, Rm)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Rm, R_ref, rtol=0, atol=1e-15)
    assert r.force_on_probe[2] > 0.02
    sim._apply(r)
    ref = d.xfrc_applied.copy()
    d.xfrc_applied[:] = 0.0
    _coupling.apply_wrench(d.xmat, d.xpos, d.xipos, d.site_xpos, d.xfrc_applied, sim.phantom_body_id,
                           sim.probe_body_id, sim.probe_site_id, r.force_on_probe, r.torque_on_probe,
                           r.base_force, r.base_torque)
    np.testing.assert_allclose(d.xfrc_applied, ref, rtol=1e-14, atol=1e-18)
    assert np.abs(ref).max() > 0.02
    mujoco.mj_forward(scene.model, d)


def _rotation(v):
    import mujoco

    q, r = np.zeros(4), np.zeros(9)
    ang = float(np.linalg.norm(v))
    mujoco.mju_axisAngle2Quat(q, np.asarray(v, float) / ang, ang)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


@pytest.mark.parametrize("bad", [("p", np.nan), ("p", np.inf), ("R", np.nan), ("R", -np.inf)])
def test_non_finite_probe_pose_is_a_reported_divergence(gel, bad):
    """A NaN or inf in the probe pose stops the step before any solve (the check sums Python
    floats since session 9) and leaves the phantom's state as it was."""
    which, v = bad
    p = np.array([0.0, 0.0, R - 1e-4])
    Rm = np.eye(3)
    if which == "p":
        p[1] = v
    else:
        Rm[2, 0] = v
    t0, f0 = gel.time, gel.f.copy()
    with pytest.raises(SimulationDiverged, match="non-finite probe pose"):
        gel.step(p, Rm)
    assert gel.time == t0 and np.array_equal(gel.f, f0)
