"""The wheel carries every part model and the shipped campaign files; palpsim.assets finds
them; the examples command and --example reach them; strict JSON; output-directory errors."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from palpsim import assets, jsonio
from palpsim.errors import ConfigError


def _cli(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", "palpsim.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


@pytest.fixture(scope="module")
def wheel(root, tmp_path_factory):
    d = tmp_path_factory.mktemp("wheel")
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(root), "-w", str(d)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    (whl,) = d.glob("palpsim-*.whl")
    return whl


def test_wheel_lists_every_model_folder_and_campaign_file(root, wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    folders = sorted(p for p in (root / "models").iterdir() if p.is_dir())
    assert len(folders) >= 8
    for folder in folders:
        for f in folder.rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts:
                assert f"palpsim/models/{f.relative_to(root / 'models').as_posix()}" in names, f
    for sub in ("examples/campaigns", "scenes"):
        for f in (root / sub).glob("*.toml"):
            assert f"palpsim/data/{sub}/{f.name}" in names, f
    assert "palpsim/assets.py" in names and "palpsim/py.typed" in names
    # one copy in git: nothing under src/palpsim duplicates the top-level folders
    assert not (root / "src" / "palpsim" / "models").exists()


def test_assets_find_checkout_and_honour_override(root, tmp_path, monkeypatch):
    assert assets.models_dir() == root / "models"
    assert assets.model_path("probe_sphere8mm").is_file()
    with pytest.raises(ConfigError, match="model") as e:
        assets.model_path("no_such_part")
    assert "probe_sphere8mm" in str(e.value)
    ex = assets.example_campaigns()
    assert {"smoke", "otte2016", "konstantinova2017", "otte2016_small"} <= set(ex)
    with pytest.raises(ConfigError, match="--example"):
        assets.example_campaign("nope")
    monkeypatch.setenv(assets.MODELS_ENV, str(tmp_path))
    assert assets.models_dir() == tmp_path
    monkeypatch.setenv(assets.MODELS_ENV, str(tmp_path / "missing"))
    with pytest.raises(ConfigError, match=assets.MODELS_ENV):
        assets.models_dir()


def test_examples_copy_reproduces_the_checkout_layout(root, tmp_path):
    p = _cli("examples", "copy", str(tmp_path / "ex"))
    assert p.returncode == 0, p.stderr
    for f in (root / "examples" / "campaigns").glob("*.toml"):
        assert (tmp_path / "ex" / "examples" / "campaigns" / f.name).read_text() == f.read_text()
    assert (tmp_path / "ex" / "scenes" / "otte2016.toml").is_file()
    # the copied paper campaign validates from the copy, as the README's command does from a checkout
    p = _cli("campaign", "validate", "scenes/konstantinova2017.toml", cwd=tmp_path / "ex")
    assert p.returncode == 0 and "OK" in p.stdout, p.stderr
    p = _cli("examples", "copy", str(tmp_path / "ex"))  # never overwrites silently
    assert p.returncode == 2 and "--force" in p.stderr


def test_campaign_run_example_and_bad_out(tmp_path):
    p = _cli("campaign", "run", "--example", "smoke", "--out", str(tmp_path / "smoke"), "--no-progress", cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    m = json.loads((tmp_path / "smoke" / "manifest.json").read_text(), parse_constant=_strict)
    assert m["name"] == "smoke"
    p = _cli("campaign", "validate", cwd=tmp_path)
    assert p.returncode == 2 and "--example" in p.stderr
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    p = _cli("campaign", "run", "--example", "smoke", "--out", str(blocker / "sub"), cwd=tmp_path)
    assert p.returncode == 2 and "--out" in p.stderr and "Traceback" not in p.stderr, p.stderr
    p = _cli("report", str(tmp_path / "smoke"), "--out", str(blocker / "rep"))
    assert p.returncode == 2 and "Traceback" not in p.stderr


def _strict(const):
    raise ValueError(f"non-strict JSON constant {const}")


def test_strict_json_writer(tmp_path):
    obj = {"a": math.nan, "b": [1.0, math.inf, np.float32(2.5)], "c": np.array([np.nan, 3]), "d": np.int64(4),
           "e": tmp_path, "f": (np.bool_(True), None)}
    text = jsonio.dumps(obj)
    back = json.loads(text, parse_constant=_strict)
    assert back == {"a": None, "b": [1.0, None, 2.5], "c": [None, 3.0], "d": 4, "e": str(tmp_path),
                    "f": [True, None]}
    jsonio.write_json(tmp_path / "x.json", obj)
    assert json.loads((tmp_path / "x.json").read_text(), parse_constant=_strict) == back
    assert not list(tmp_path.glob("*.tmp"))


def test_bench_json_is_strict():
    p = _cli("scene", "check", "--json")
    assert p.returncode == 0, p.stderr[-2000:]
    json.loads(p.stdout, parse_constant=_strict)


def test_no_source_cites_a_path_outside_the_repository(root):
    bad = []
    for sub in ("src", "docs", "models", "examples", "scenes", "tests"):
        for f in (root / sub).rglob("*"):
            if f.suffix in (".py", ".md", ".xml", ".toml") and f.is_file():
                text = f.read_text(encoding="utf-8", errors="replace")
                for needle in ("shared/specs", "shared/papers", "shared/ARCHITECTURE", "shared/analyses"):
                    if needle in text and f.name != "test_packaging.py":
                        bad.append(f"{f.relative_to(root)}: {needle}")
    assert not bad, bad
    assert (root / "docs" / "hardware.md").is_file()


def test_installed_layout_is_found_first(tmp_path, monkeypatch):
    """A package folder holding models/ and data/ (as the wheel installs it) wins over the checkout."""
    import importlib.util
    import shutil

    pkg = tmp_path / "palpsim"
    pkg.mkdir()
    shutil.copyfile(assets.__file__, pkg / "assets.py")
    (pkg / "errors.py").write_text("class ConfigError(ValueError):\n"
                                   "    def __init__(self, f, v, a): super().__init__(f'{f} = {v!r}: {a}')\n")
    (pkg / "__init__.py").write_text("")
    (pkg / "models" / "hexapod_h820").mkdir(parents=True)
    (pkg / "data" / "examples" / "campaigns").mkdir(parents=True)
    (pkg / "data" / "examples" / "campaigns" / "x.toml").write_text("# x\n")
    env = {k: v for k, v in os.environ.items() if k != assets.MODELS_ENV}
    code = ("import palpsim.assets as a; print(a.models_dir()); print(a.campaign_root()); "
            "print(sorted(a.example_campaigns()))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={**env, "PYTHONPATH": str(tmp_path)}, timeout=60)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0] == str(pkg / "models") and lines[1] == str(pkg / "data") and lines[2] == "['x']"
    assert importlib.util.find_spec("palpsim") is not None


def test_bench_timing_warms_up_repeats_and_reports_load():
    from palpsim.bench._timing import repeat

    calls = []
    out, tm = repeat(lambda: calls.append(1) or len(calls), runs=4, warmup=2)
    assert len(calls) == 6 and out == 6 and tm.runs == 4 and tm.warmup == 2
    assert tm.best_s <= tm.median_s and tm.spread >= 0
    f = tm.fields("x_")
    assert f["x_runs"] == 4 and f["x_median_s"] == tm.median_s and len(f["x_load_before"]) == 3
    json.loads(jsonio.dumps(f), parse_constant=_strict)
    with pytest.raises(ValueError):
        repeat(lambda: None, runs=0)


def test_bench_steal_share_from_proc_stat(monkeypatch):
    """Host steal is the steal ticks' share of all ticks between two /proc/stat readings."""
    import io

    import palpsim.bench._timing as tmod

    lines = iter(["cpu  100 0 50 800 0 0 0 50 0 0\n",     # total 1000, steal 50
                  "cpu  200 0 100 1300 0 0 0 400 7 0\n"])  # +1000 ticks, +350 steal (guest not added)
    monkeypatch.setattr("builtins.open", lambda *a, **k: io.StringIO(next(lines)))
    a, b = tmod.cpu_counters(), tmod.cpu_counters()
    assert a == (50, 1000) and b == (400, 2000)
    assert tmod.steal_pct(a, b) == pytest.approx(35.0)
    assert tmod.steal_pct(None, b) is None and tmod.steal_pct(b, b) is None
