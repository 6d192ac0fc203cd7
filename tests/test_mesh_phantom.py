"""Phantoms from surface meshes (issue 17): file checks and repair, meshing, site-frame
contact on a curved surface, box-as-mesh vs native box, ellipsoid vs its spheres, the
shipped kidney scenes and the reduced example campaign."""

from __future__ import annotations

import shutil

import json

import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.tissue.shapes import box_surface, ellipsoid_surface, write_shipped, write_stl
from palpsim.tissue.spec import BodyMesh, MeshNodule, MeshSpec, Nodule, PhantomSpec, kidney_phantom
from palpsim.tissue.surface_phantom import SurfacePhantom, surface_frame
from palpsim.tissue.types import SphereProbe

BOX = (0.040, 0.040, 0.020)  # [m] the verification body


def _box(tmp_path, name="box.stl", faces=None, units="mm"):
    V, F = box_surface(*BOX)
    return str(write_stl(tmp_path / name, V, F if faces is None else faces(F), units=units))


def _body(path, **kw):
    return PhantomSpec(shape="mesh", body=BodyMesh(path, kw.pop("units", "mm"), **kw), material="rtv6166")


# ---------------------------------------------------------------- files and their defects
def test_shipped_meshes_are_the_generator_output(root, tmp_path):
    for p in write_shipped(tmp_path):
        assert p.read_bytes() == (root / "models" / "phantom_kidney" / p.name).read_bytes(), p.name


def test_units_and_phantom_frame(tmp_path):
    mm = _body(_box(tmp_path))
    m = _body(_box(tmp_path, "box_m.stl", units="m"), units="m")
    for ph in (mm, m):
        V = ph.geometry.body.vertices
        np.testing.assert_allclose(V.max(axis=0), [0.02, 0.02, 0.0], atol=1e-12)
        assert ph.thickness == pytest.approx(0.020)
        assert ph.geometry.base_faces.sum() == 2  # the two bottom triangles
    with pytest.raises(ConfigError, match="units"):
        _body(_box(tmp_path), units="inch")


def test_key_is_the_file_content_not_its_path(tmp_path):
    a = _box(tmp_path)
    b = tmp_path / "elsewhere" / "same.stl"
    b.parent.mkdir()
    shutil.copy(a, b)
    assert _body(a).key() == _body(str(b)).key()
    c = str(write_stl(tmp_path / "taller.stl", *box_surface(0.04, 0.04, 0.021)))
    assert _body(c).key() != _body(a).key()


def test_missing_file_and_wrong_format(tmp_path):
    with pytest.raises(ConfigError, match=r"phantom\.body\.file.*existing file"):
        _body(str(tmp_path / "none.stl"))
    (tmp_path / "x.step").write_text("solid")
    with pytest.raises(ConfigError, match="STL, OBJ|.stl"):
        _body(str(tmp_path / "x.step"))


def test_not_watertight_is_named_and_repair_closes_the_hole(tmp_path):
    path = _box(tmp_path, "open.stl", faces=lambda F: F[1:])  # one bottom triangle missing
    with pytest.raises(ConfigError, match=r"open\.stl.*watertight.*1 hole|open\.stl.*watertight") as e:
        _body(path)
    assert "boundary edge" in str(e.value)
    ph = _body(path, repair=True)
    assert any("closed 1 hole" in r for r in ph.geometry.body.repairs)


def test_inverted_normals_are_named_and_repaired(tmp_path):
    path = _box(tmp_path, "inside_out.stl", faces=lambda F: F[:, ::-1])
    with pytest.raises(ConfigError, match=r"inside_out\.stl.*inside out"):
        _body(path)
    ph = _body(path, repair=True)
    assert any("inside out" in r for r in ph.geometry.body.repairs)
    assert ph.geometry.body.volume == pytest.approx(np.prod(BOX), rel=1e-9)


def test_inconsistent_winding_is_named_and_repaired(tmp_path):
    def flip_two(F):
        F = F.copy()
        F[4:6] = F[4:6, ::-1]  # one side face's two triangles wound inwards
        return F

    path = _box(tmp_path, "mixed.stl", faces=flip_two)
    with pytest.raises(ConfigError, match=r"mixed\.stl.*consistently wound"):
        _body(path)
    ph = _body(path, repair=True)
    assert any("re-oriented 2 face" in r for r in ph.geometry.body.repairs)


def test_non_manifold_edge_is_named(tmp_path):
    # two tetrahedra sharing one edge: closed, but that edge belongs to four faces
    V = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.5], [0, 1, 0.5], [-1, 0, 0.5], [0, -1, 0.5]], float) * 0.01
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [0, 4, 1], [0, 1, 5], [0, 5, 4], [1, 4, 5]])
    F[4:] = F[4:, ::-1]
    path = str(write_stl(tmp_path / "bowtie.stl", V, F, units="m"))
    with pytest.raises(ConfigError, match=r"bowtie\.stl.*manifold surface: 1 edge"):
        _body(path, units="m")


def test_ply_and_obj_files_load(tmp_path):
    import trimesh

    V, F = box_surface(*BOX)
    for ext in ("ply", "obj"):
        p = tmp_path / f"box.{ext}"
        trimesh.Trimesh(V * 1e3, F, process=False).export(str(p))
        assert _body(str(p)).geometry.body.volume == pytest.approx(np.prod(BOX), rel=1e-6)


def test_self_intersecting_is_named_never_repaired(tmp_path):
    Va, Fa = box_surface(*BOX)
    Vb = Va + np.array([0.01, 0.01, -0.005])  # a second box through the first
    V, F = np.vstack([Va, Vb]), np.vstack([Fa, Fa + len(Va)])
    path = str(write_stl(tmp_path / "crossed.stl", V, F))
    for repair in (False, True):
        with pytest.raises(ConfigError, match=r"crossed\.stl.*does not intersect itself.*crossing face pair"):
            _body(path, repair=repair)


def test_nodule_outside_or_crossing_the_body(tmp_path):
    body = BodyMesh(_box(tmp_path), "mm")
    with pytest.raises(ConfigError, match=r"nodules\[0\]\.\(x, y\).*under the top surface"):
        PhantomSpec(shape="mesh", body=body, nodules=(Nodule(0.004, 0.003, 0.05, 0.0),))
    # 10 mm sphere centred 3 mm inside the side wall: it pokes out of the body
    with pytest.raises(ConfigError, match=r"nodules\[0\].*inside the body.*box\.stl"):
        PhantomSpec(shape="mesh", body=body, nodules=(Nodule(0.010, 0.003, 0.017, 0.0),))
    ell = str(write_stl(tmp_path / "ell.stl", *ellipsoid_surface(0.004, 0.003, 0.015)))  # taller than the body
    with pytest.raises(ConfigError, match=r"nodules\[0\].*ell\.stl.*inside the body"):
        PhantomSpec(shape="mesh", body=body, nodules=(MeshNodule(ell, "mm", depth=0.002),))


def test_overlapping_nodules(tmp_path):
    body = BodyMesh(_box(tmp_path), "mm")
    ell = str(write_stl(tmp_path / "ell.stl", *ellipsoid_surface(0.004, 0.003, 0.002)))
    with pytest.raises(ConfigError, match=r"nodules\[1\].*does not overlap phantom\.nodules\[0\]"):
        PhantomSpec(shape="mesh", body=body, nodules=(Nodule(0.006, 0.004, 0.0, 0.0),
                                                       MeshNodule(ell, "mm", depth=0.005, x=0.003)))
    ok = PhantomSpec(shape="mesh", body=body, nodules=(Nodule(0.006, 0.004, -0.008, 0.0),
                                                        MeshNodule(ell, "mm", depth=0.005, x=0.008)))
    assert len(ok.geometry.nodule_surfaces) == 2


def test_base_selection_by_plane_and_by_obj_group(tmp_path):
    V, F = box_surface(*BOX)
    lines = [f"v {x * 1e3:.6f} {y * 1e3:.6f} {z * 1e3:.6f}" for x, y, z in V]
    lines += ["g plate"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[:2]]
    lines += ["g skin"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[2:]]
    obj = tmp_path / "grouped.obj"
    obj.write_text("\n".join(lines) + "\n")
    g = _body(str(obj), base_group="plate").geometry
    assert np.nonzero(g.base_faces)[0].tolist() == [0, 1]
    with pytest.raises(ConfigError, match=r"base_group.*one of \['plate', 'skin'\]"):
        _body(str(obj), base_group="bottom")
    # the lower 20.5 mm: every face, nothing left on top
    with pytest.raises(ConfigError, match="base_height"):
        _body(str(obj), base_height=0.0205)


# ---------------------------------------------------------------- physics on mesh bodies
def test_box_as_mesh_gives_the_native_box_hertz_forces(tmp_path):
    """`bench hertz --shape mesh-box`'s comparison: same forces within 1 %, at depths whose
    contact radius sqrt(R d) spans two or more 1 mm elements (1 and 2 mm; measured 1.0042,
    1.0029 on this 30 mm box). Below that neither mesh resolves the contact and they differ
    by their discretisation (0.988 at 0.5 mm here; docs/mesh_phantoms.md has the bench's
    0.6 mm mesh: within 0.16 % from 0.1 to 2.9 mm)."""
    from palpsim.bench.hertz import run_hertz

    depths = [1.0e-3, 2.0e-3]
    # a 30 mm box (the bench's default is 50 mm): the comparison is like with like
    mesh_rows, fe_m = run_hertz(38e3, 0.49, 4e-3, 0.02, depths, 1.0e-3, 0.03, shape="mesh-box")
    box_rows, fe_b = run_hertz(38e3, 0.49, 4e-3, 0.02, depths, 1.0e-3, 0.03, shape="box")
    for a, b in zip(mesh_rows, box_rows):
        assert a["force_N"] > 0
        assert a["force_N"] == pytest.approx(b["force_N"], rel=0.01), (a["depth_m"], a["force_N"], b["force_N"])
    # and both are the Hertz x Dimitriadis physics, not just each other
    assert 0.85 < mesh_rows[0]["ratio"] < 1.05


def _stiffening(tmp_path, nodule) -> float:
    """F(with nodule) / F(without) at 1.5 mm above the nodule, 30 x 30 x 16 mm box body."""
    V, F = box_surface(0.030, 0.030, 0.016)
    body = BodyMesh(str(write_stl(tmp_path / "box30.stl", V, F)), "mm")
    ms = MeshSpec(size_local=1.5e-3, size_far=6e-3, local_radius=4e-3, contact_radius=4e-3, sites=((0.0, 0.0),))
    R, d = 4e-3, 1.5e-3
    forces = []
    for nods in ((), (nodule,)):
        ph = SurfacePhantom(PhantomSpec(shape="mesh", body=body, material="rtv6166", nodules=nods), SphereProbe(R), ms)
        r = ph.step([0.0, 0.0, R - d])
        np.testing.assert_allclose(r.base_force, -r.force_on_probe, atol=1e-9)  # force balance
        forces.append(r.force_on_probe[2])
    return forces[1] / forces[0]


def test_ellipsoid_stiffening_between_its_inscribed_and_circumscribed_spheres(tmp_path):
    a, c = 4.5e-3, 2.5e-3  # oblate ellipsoid, semi-axes a, a, c; centre 6.5 mm deep
    zc = 6.5e-3
    ell = str(write_stl(tmp_path / "oblate.stl", *ellipsoid_surface(a, a, c)))
    s_ell = _stiffening(tmp_path, MeshNodule(ell, "mm", depth=zc - c, material="rtv615"))
    s_in = _stiffening(tmp_path, Nodule(2 * c, zc - c, material="rtv615"))
    s_out = _stiffening(tmp_path, Nodule(2 * a, zc - a, material="rtv615"))
    assert 1.0 < s_in < s_ell < s_out, (s_in, s_ell, s_out)


def test_surface_frame_is_a_rotation_with_z_along_the_normal():
    rng = np.random.default_rng(0)
    for n in [np.array([0, 0, 1.0]), np.array([1.0, 0, 0])] + list(rng.normal(size=(5, 3))):
        Q = surface_frame(n)
        np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
        assert np.linalg.det(Q) == pytest.approx(1.0)
        np.testing.assert_allclose(Q[:, 2], n / np.linalg.norm(n), atol=1e-12)
    np.testing.assert_allclose(surface_frame([0, 0, 1.0]), np.eye(3), atol=0)


def test_kidney_indentation_along_the_normal_balances_and_shows_the_real_surface():
    """The shipped scene: display mesh = the body's top faces; indenting along the tilted
    normal at x = +15 mm gives a force along the normal, carried by the base sensor."""
    from palpsim.minimal_scene import build_kidney_indentation
    from palpsim.scene import SURFACE_MESH
    from palpsim.sim import Simulation

    scene = build_kidney_indentation()
    m = scene.model
    mid = m.mesh(SURFACE_MESH).id
    ph = scene.phantom
    assert m.mesh_vertnum[mid] == len(np.unique(ph.geometry.top_faces))
    assert m.mesh_facenum[mid] == len(ph.geometry.top_faces)
    site = (0.015, 0.0)
    ms = MeshSpec(size_local=2e-3, size_far=6e-3, local_radius=5e-3, contact_radius=5e-3, sites=(site,))
    sp = SurfacePhantom(ph, scene.probe, ms)
    s, n = sp.site_points[0], sp.site_normals[0]
    assert 10 < np.degrees(np.arccos(n[2])) < 30  # a curved surface: the normal is tilted
    R = scene.probe.radius
    r = sp.step(s + n * (R - 2e-3))
    cosang = r.force_on_probe @ n / np.linalg.norm(r.force_on_probe)
    assert cosang > np.cos(np.radians(2.0))  # frictionless: the force is along the normal
    assert r.max_indentation == pytest.approx(2e-3, rel=1e-9)
    np.testing.assert_allclose(r.base_force, -r.force_on_probe, atol=1e-9)
    # the deformed surface moves inwards under the probe and the display mesh follows it
    sim = Simulation(scene, phantom=sp)
    vid = sim.sync_surface_mesh()
    assert vid == mid
    v = sim.surface_mesh_vertices()
    near = np.linalg.norm(v[:, :2] - s[:2], axis=1) < 1e-3
    assert near.any()
    a = int(m.mesh_vertadr[mid])
    assert np.isfinite(m.mesh_vert[a:a + m.mesh_vertnum[mid]]).all()
    ref = sp.displacement(v[near])
    assert (ref @ n).min() < -1e-3  # pushed in along -n by more than 1 mm
    # the compiled evaluation is scipy's linear interpolation on the same triangulation
    from scipy.interpolate import LinearNDInterpolator

    st = sp.surface()
    want = np.nan_to_num(LinearNDInterpolator(sp._tri, st.vertices - st.reference, fill_value=0.0)(v[:, :2]))
    np.testing.assert_allclose(sp.displacement(v), want, rtol=0.0, atol=1e-12)
    # what Rerun logs: the FE top surface, curved (not a flat grid), outward normals
    srf = sim.surface(world=False)
    assert np.ptp(srf.reference[:, 2]) > 0.019 and len(srf.triangles) > 1000
    up = srf.reference[:, 2] > -0.005
    assert (srf.normals[up, 2] > 0).mean() > 0.95


@pytest.mark.parametrize("name", ["kidney_palpation", "kidney_indentation"])
def test_shipped_mesh_scenes_pass_scene_check(name):
    from palpsim.scene_cli import check_scene

    r = check_scene(name)
    assert r["warnings"] == 0 and r["nbody"] > 0


def test_kidney_phantom_spec():
    ph = kidney_phantom()
    assert ph.shape == "mesh" and ph.thickness == pytest.approx(0.020, abs=1e-9)
    lo, hi = ph.geometry.body.vertices.min(axis=0), ph.geometry.body.vertices.max(axis=0)
    assert 0.06 < hi[0] - lo[0] < 0.08 and 0.035 < hi[1] - lo[1] < 0.05
    with pytest.raises(ConfigError, match="nodule"):
        kidney_phantom("cube")
    for k in ("sphere", "none"):
        assert len(kidney_phantom(k).nodules) == (k == "sphere")


def test_example_campaign_reduced_size_palpates_across_the_kidney(root, tmp_path):
    """examples/campaigns/mesh_palpation_small.toml (CI size of mesh_palpation.toml): the
    static 5 mm indentation along the normal finds the nodule stiffer, the seed 001 AR
    palpation runs on the curved surface."""
    from palpsim.campaign import load_campaign, read_index, read_trial
    from palpsim.campaign.runner import run_campaign

    camp = load_campaign(root / "examples" / "campaigns" / "mesh_palpation_small.toml")
    run_campaign(camp, tmp_path / "out", workers=1, progress=False)
    rows = read_index(tmp_path / "out")
    assert [r["status"] for r in rows] == ["ok"] * 3, rows
    E, frc = {}, {}
    for r in rows:
        td = read_trial(tmp_path / "out" / r["file"])
        key = (td.params["site_x_mm"], td.params["strategy"])
        n = np.array([td.summary[f"site_normal_{ax}"][0] for ax in "xyz"])
        assert 10 < np.degrees(np.arccos(n[2])) < 30
        if key[1] == "static":
            assert td.attrs["result.stop_reason"] == "complete"
            E[key[0]] = td.summary["E_static"][0]
            gf = td.arrays["ground_truth/force"]  # on the probe: the tissue pushes it out, along +n
            f = gf[np.argmax(np.linalg.norm(gf, axis=1))]
            frc[key[0]] = np.degrees(np.arccos(f @ n / np.linalg.norm(f)))
        else:
            assert td.attrs["result.stop_reason"] == "duration"
            assert len(td.arrays["controller/iterations/E"]) >= 3
    assert E[15.0] > 1.2 * E[-15.0], E  # the lobulated nodule under x = +15 mm stiffens the site
    from palpsim.report.mesh_palpation import write_report

    rep = write_report(tmp_path / "out")  # the experiment's report: one row per trial, strict JSON
    assert len(rep["trials"]) == 3 and rep["failed"] == 0
    static = {r["site_mm"][0]: r["summary"]["E_static"] for r in rep["trials"] if r["strategy"] == "static"}
    assert static == E
    assert json.loads((tmp_path / "out" / "report" / "summary.json").read_text())["kind"] == "mesh_palpation"
    assert "| static |" in (tmp_path / "out" / "report" / "report.md").read_text()
    assert max(frc.values()) < 15.0, frc  # the probe pressed along the surface normal (friction 0.5)
