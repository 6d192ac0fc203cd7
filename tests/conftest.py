import os
import pathlib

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
