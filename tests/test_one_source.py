"""One source per number (issue 15): the seed 001 limits are declared once
(palpsim.control.limits), part geometry is read from the compiled part models.

The scans fail if a second copy reappears: a literal default for a limit field in any
params model or dataclass, or a part dimension typed into Python source."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "palpsim"

# limit fields (params models in mm / N, dataclasses in m / N) -> where their one literal lives
LIMIT_FIELDS = {
    "first_indentation_mm", "max_depth_mm", "fixed_depth_mm", "static_depth_mm", "max_indentation_mm", "force_limit_N",
    "first_indentation", "max_depth", "fixed_depth", "static_depth", "max_indentation", "force_limit",
}
LIMITS_FILE = SRC / "control" / "limits.py"
# seed 000 / other rigs' own limits of the same name (not seed 001's): file -> fields allowed a literal
OTHER_RIGS = {
    SRC / "experiments" / "closed_loop" / "trial.py": {"max_depth_mm"},  # the hexapod's training range below P0 (1 mm)
    SRC / "env" / "oct_core.py": {"max_depth", "force_limit"},  # the hexapod env (1.5 mm, 40 mN)
}


def _py_files():
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


def _literal_number(node) -> bool:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return True
    if isinstance(node, ast.UnaryOp) and isinstance(node.operand, ast.Constant):
        return _literal_number(node.operand)
    if isinstance(node, ast.BinOp):  # 6.0e-3 written as 6 * 1e-3
        return _literal_number(node.left) and _literal_number(node.right)
    return False


def _field_default(value):
    """The default expression of a class-body field (``x = 1.0`` or ``x = Field(1.0, ...)``)."""
    if isinstance(value, ast.Call) and getattr(value.func, "id", getattr(value.func, "attr", "")) == "Field":
        if value.args:
            return value.args[0]
        for kw in value.keywords:
            if kw.arg == "default":
                return kw.value
        return None
    return value


def test_seed001_limits_are_declared_once():
    offenders = []
    for path in _py_files():
        if path == LIMITS_FILE:
            continue
        tree = ast.parse(path.read_text(), str(path))
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            for st in cls.body:
                if not isinstance(st, ast.AnnAssign) or not isinstance(st.target, ast.Name) or st.value is None:
                    continue
                name = st.target.id
                if name not in LIMIT_FIELDS or name in OTHER_RIGS.get(path, set()):
                    continue
                d = _field_default(st.value)
                if d is not None and _literal_number(d):
                    offenders.append(f"{path.relative_to(SRC)}:{st.lineno} {cls.name}.{name}")
    assert not offenders, "seed 001 limits with their own literal (take them from palpsim.control.limits): " + \
        ", ".join(offenders)


def test_limits_reach_every_model_and_dataclass():
    from palpsim.control.ar_palpation import ARPalpationConfig
    from palpsim.control.base import RunnerConfig
    from palpsim.control.limits import SEED001_LIMITS as L
    from palpsim.control.static_indentation import StaticIndentationConfig
    from palpsim.env.core import PalpationEnvConfig
    from palpsim.trials.konstantinova2017 import KonstantinovaParams
    from palpsim.trials.mesh_palpation import MeshPalpationParams
    from palpsim.trials.oct_palpation import ArmOCTTrainingParams, OCTPalpationParams

    from palpsim.control.limits import PalpationLimits

    for P in (KonstantinovaParams, OCTPalpationParams, MeshPalpationParams):
        f = P.model_fields
        for name, lf in PalpationLimits.model_fields.items():  # every limit, its default, bounds and text
            assert f[name].default == getattr(L, name), (P.__name__, name)
            assert (f[name].metadata, f[name].description) == (lf.metadata, lf.description), (P.__name__, name)
    assert ArmOCTTrainingParams.model_fields["max_depth_mm"].default == L.max_depth_mm
    a, r, s, e = ARPalpationConfig(), RunnerConfig(), StaticIndentationConfig(), PalpationEnvConfig()
    assert (a.first_indentation, a.max_depth, a.fixed_depth, a.static_depth) == (
        L.first_indentation_mm * 1e-3, L.max_depth_mm * 1e-3, L.fixed_depth_mm * 1e-3, L.static_depth_mm * 1e-3)
    assert s.depth == L.static_depth_mm * 1e-3
    assert (r.max_indentation, r.force_limit) == (L.max_indentation_mm * 1e-3, L.force_limit_N)
    assert (e.max_indentation, e.force_limit) == (r.max_indentation, r.force_limit)


# ------------------------------------------------------------------------------ geometry
def _part(name: str):
    from palpsim.assets import model_path

    m = mujoco.MjSpec.from_file(str(model_path(name))).compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    return m, d


def test_part_dimensions_are_the_compiled_models():
    from palpsim import minimal_scene as ms
    from palpsim.scenes import oct_indentation as oi
    from palpsim.scenes import robotic_palpation as rp

    def site_z(part, site):
        m, d = _part(part)
        return float(d.site_xpos[m.site(site).id][2])

    assert rp.NANO17_HEIGHT == site_z("ati_nano17", "tool_mount")
    assert rp.MINI40_HEIGHT == site_z("ati_mini40", "tool_mount")
    assert rp.PROBE_CENTRE == site_z("probe_sphere8mm", "tip_centre")
    m, _ = _part("probe_sphere8mm")
    assert rp.PROBE_RADIUS == float(m.geom("sphere").size[0])
    np.testing.assert_array_equal(rp.TCP_IN_TOOL0, [0.0, 0.0, rp.NANO17_HEIGHT + rp.PROBE_CENTRE])
    assert oi.NANO43_HEIGHT == site_z("ati_nano43", "tool_mount")
    assert oi.INSTRUMENT_LENGTH == -site_z("instrument_oct", "tip")
    m, _ = _part("instrument_oct")
    assert oi.INSTRUMENT_RADIUS == float(m.geom("rod_tip").size[0])
    assert ms.NANO43_HEIGHT == oi.NANO43_HEIGHT
    assert ms.NANO43_DZ == site_z("ati_nano43", "sensing")


@pytest.mark.parametrize("model, part", [("nano17", "ati_nano17"), ("nano43", "ati_nano43"),
                                         ("mini40_si_80_4", "ati_mini40")])
def test_ft_calibration_offset_is_the_models_sensing_site(model, part):
    """The .cal sensing offset Dz has one source, the part model's site ``sensing``: the
    calibration names its part and reads the site's z from the compiled model (exactly)."""
    from palpsim.sensors.ft import get_calibration

    cal = get_calibration(model)
    m, d = _part(part)
    assert cal.part == part
    assert cal.dz_m == float(d.site_xpos[m.site("sensing").id][2])  # the compiled value, not a copy of it


def test_ft_calibration_reads_the_offset_from_the_part_model(tmp_path, monkeypatch):
    """Move the Nano43's sensing site in a copy of the models: the calibration follows it (so
    no second copy of the offset can be what it reports)."""
    import shutil

    from palpsim.assets import MODELS_ENV, models_dir
    from palpsim.sensors import ft

    src = models_dir()
    dst = tmp_path / "models"
    shutil.copytree(src / "ati_nano43", dst / "ati_nano43")
    xml = dst / "ati_nano43" / "ati_nano43.xml"
    text = xml.read_text()
    m0, d0 = _part("ati_nano43")
    spec = mujoco.MjSpec.from_file(str(xml))
    site = spec.site("sensing")
    site.pos = np.asarray(site.pos) + [0.0, 0.0, 1e-3]
    xml.write_text(spec.to_xml())
    assert xml.read_text() != text
    monkeypatch.setenv(MODELS_ENV, str(dst))
    ft.sensing_offset.cache_clear()
    try:
        moved = ft.get_calibration("nano43").dz_m
    finally:
        monkeypatch.delenv(MODELS_ENV)
        ft.sensing_offset.cache_clear()
    assert moved == pytest.approx(float(d0.site_xpos[m0.site("sensing").id][2]) + 1e-3, abs=1e-12)
    assert ft.get_calibration("nano43").dz_m == float(d0.site_xpos[m0.site("sensing").id][2])


def test_ft_calibration_keeps_no_offset_of_its_own():
    """ATICalibration has no offset field: dz_m is a property over the part model."""
    import dataclasses

    from palpsim.sensors.ft import ATICalibration

    names = {f.name for f in dataclasses.fields(ATICalibration)}
    assert not names & {"dz_m", "dz_mm", "dz"}, names
    assert isinstance(ATICalibration.__dict__["dz_m"], property)


# part dimensions that live in models/*.xml: none of them typed into Python source again
PART_LITERALS = {
    r"0\.0145\b|14\.5e-3": "Nano17 height (models/ati_nano17)",
    r"0\.0115\b|11\.5e-3": "Nano43 height (models/ati_nano43)",
    r"0\.0122\b|12\.2e-3": "Mini40 height (models/ati_mini40)",
    r"0\.0043434|4\.3434e-3": "Nano43 sensing offset (models/ati_nano43)",
    r"0\.006096|6\.096e-3": "Nano17 sensing offset (models/ati_nano17)",
    r"0\.0053594|5\.3594e-3": "Mini40 sensing offset (models/ati_mini40)",
    r"\b4\.3434\b": "Nano43 sensing offset in mm (models/ati_nano43)",
    r"\b6\.096\b": "Nano17 sensing offset in mm (models/ati_nano17)",
    r"\b5\.3594\b": "Mini40 sensing offset in mm (models/ati_mini40)",
}


def test_no_part_dimension_typed_into_source():
    offenders = []
    for path in _py_files():
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            for pat, what in PART_LITERALS.items():
                if re.search(pat, code):
                    offenders.append(f"{path.relative_to(SRC)}:{i} {what}: {line.strip()}")
    assert not offenders, "read these from the compiled part model instead:\n" + "\n".join(offenders)
