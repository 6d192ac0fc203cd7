"""The README's Quickstart is what CI runs, and the documented CLI answers."""

import re
import subprocess
import sys


def test_ci_runs_the_readme_test_command(root):
    readme = (root / "README.md").read_text()
    ci = (root / ".ci" / "run").read_text()
    block = re.search(r"## Quickstart.*?```(?:bash)?\n(.*?)```", readme, re.S).group(1)
    cmds = [ln.strip() for ln in block.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(cmds) == 2, cmds
    assert cmds[1] in ci


def test_cli_version_and_groups():
    out = subprocess.run([sys.executable, "-m", "palpsim.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("palpsim ")
    out = subprocess.run([sys.executable, "-m", "palpsim.cli", "bench"], capture_output=True, text=True)
    assert out.returncode == 0 and "hertz" in out.stdout and "contact" in out.stdout


def test_cli_bad_input_names_the_field():
    out = subprocess.run([sys.executable, "-m", "palpsim.cli", "bench", "hertz", "--nu", "0.5"], capture_output=True, text=True)
    assert out.returncode == 2 and "--nu" in out.stderr and "0.5" in out.stderr
