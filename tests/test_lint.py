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
