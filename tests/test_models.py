"""Every model folder is complete (xml, README with sources, CHANGELOG) and compiles."""

import mujoco
import numpy as np
import pytest

from palpsim.robots.hexapod import HexapodGeometry
from palpsim.robots.hexapod_mjcf import hexapod_spec
from palpsim.scenes import models_dir

MODELS = ["hexapod_h820", "arm_m6ib", "probe_sphere8mm", "instrument_oct", "ati_nano17", "ati_nano43", "ati_mini40"]
# .cal BasicTransform Dz [m], docs/hardware.md (C)
DZ = {"ati_nano17": 6.096e-3, "ati_nano43": 4.3434e-3, "ati_mini40": 5.3594e-3}


@pytest.mark.parametrize("name", MODELS)
def test_model_folder_complete(name):
    d = models_dir() / name
    for f in (f"{name}.xml", "README.md", "CHANGELOG.md"):
        assert (d / f).is_file(), f"{name}/{f} missing"
    readme = (d / "README.md").read_text()
    for section in ("## Geometry", "## Sources", "## Assumed"):
        assert section in readme, f"{name}/README.md lacks {section!r}"
    assert (d / "CHANGELOG.md").read_text().strip().startswith("# Changelog")


@pytest.mark.parametrize("name", MODELS)
def test_model_compiles_without_world(name):
    spec = mujoco.MjSpec.from_file(str(models_dir() / name / f"{name}.xml"))
    m = spec.compile()
    assert m.ngeom > 0
    # part models carry no floor or lights: those belong to scenes
    assert m.nlight == 0
    assert not any(m.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE for i in range(m.ngeom))
    assert m.body_parentid[1:].min() == 0


@pytest.mark.parametrize("name", list(DZ))
def test_ati_sensing_frame_at_dz(name):
    m = mujoco.MjModel.from_xml_path(str(models_dir() / name / f"{name}.xml"))
    np.testing.assert_allclose(m.site("sensing").pos, [0, 0, DZ[name]], atol=1e-12)
    assert m.sensor("force").type == mujoco.mjtSensor.mjSENS_FORCE
    assert m.sensor("torque").type == mujoco.mjtSensor.mjSENS_TORQUE


def test_hexapod_xml_is_the_default_geometry():
    """The shipped xml is hexapod_spec(HexapodGeometry()) (regenerate with
    `python -m palpsim.robots.hexapod_mjcf`); to_xml keeps 6 significant digits."""
    ref = hexapod_spec(HexapodGeometry()).compile()
    m = mujoco.MjModel.from_xml_path(str(models_dir() / "hexapod_h820" / "hexapod_h820.xml"))
    assert (m.nbody, m.njnt, m.nu, m.neq, m.nsensor) == (ref.nbody, ref.njnt, ref.nu, ref.neq, ref.nsensor)
    np.testing.assert_allclose(m.site_pos, ref.site_pos, atol=1e-6)
    np.testing.assert_allclose(m.jnt_range, ref.jnt_range, atol=1e-6)
    np.testing.assert_allclose(m.body_pos, ref.body_pos, atol=1e-6)


def test_probe_and_instrument_match_tissue_shapes():
    from palpsim.scenes.oct_indentation import INSTRUMENT_LENGTH, INSTRUMENT_RADIUS

    m = mujoco.MjModel.from_xml_path(str(models_dir() / "probe_sphere8mm" / "probe_sphere8mm.xml"))
    g = m.geom("sphere")
    assert g.size[0] == 0.004 and np.allclose(g.pos, m.site("tip_centre").pos)
    m = mujoco.MjModel.from_xml_path(str(models_dir() / "instrument_oct" / "instrument_oct.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g = m.geom("rod_tip")  # the FE contact's capsule: the tip segment
    assert all(m.geom(f"rod_{i}").size[0] == INSTRUMENT_RADIUS for i in range(8))
    assert g.size[0] == INSTRUMENT_RADIUS
    # straight chain: the tip site is L below the root, on the tip capsule's end
    np.testing.assert_allclose(d.site_xpos[m.site("tip").id], [0, 0, -INSTRUMENT_LENGTH], atol=1e-12)
    np.testing.assert_allclose(d.geom_xpos[g.id] - [0, 0, g.size[1] + g.size[0]], d.site_xpos[m.site("tip").id],
                               atol=1e-12)
    np.testing.assert_allclose(m.site("probe").pos, g.pos)
