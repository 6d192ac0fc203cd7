"""Static checks CI runs with the tests: ruff (pyflakes + pycodestyle errors) and the
import-linter layer contracts in pyproject.toml (an upward import fails the build)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _tool(name: str) -> str:
    exe = BIN / name
    if exe.is_file():
        return str(exe)
    found = shutil.which(name)
    if not found:
        pytest.fail(f"{name} is not installed (pip install -e '.[test]' installs it)")
    return found


def test_ruff(root):
    p = subprocess.run([_tool("ruff"), "check", "src", "tests", "examples"], cwd=root, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]


def test_import_layers(root):
    p = subprocess.run([_tool("lint-imports")], cwd=root, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]


def test_no_import_cycles():
    """No module of palpsim imports, directly or through others, a module that imports it
    (the issue-15 cycles: estimation.data <-> report.otte2016, robots <-> scenes,
    campaign.cli -> bench <- bench.campaign -> campaign). grimp is import-linter's graph."""
    import grimp

    g = grimp.build_graph("palpsim")
    cycles = [(a, b) for a in sorted(g.modules) for b in sorted(g.find_modules_directly_imported_by(a))
              if g.chain_exists(b, a)]
    assert not cycles, "\n".join(f"{a} -> {b} -> ... -> {a}: {g.find_shortest_chain(b, a)}" for a, b in cycles[:10])
