import os
import pathlib

# offscreen OpenGL for the tests that render (the Gymnasium env's rgb_array): MuJoCo picks its
# backend when it is first imported, so this must come before any test module imports it
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def root() -> pathlib.Path:
    return ROOT


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    # FE meshes and operators are cached per test session unless the user points
    # PALPSIM_CACHE somewhere persistent.
    if "PALPSIM_CACHE" not in os.environ:
        os.environ["PALPSIM_CACHE"] = str(ROOT / ".palpsim_cache")
    yield
