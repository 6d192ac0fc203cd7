"""Where the part models live."""

from __future__ import annotations

import os
import pathlib

from ..errors import ConfigError

__all__ = ["models_dir", "model_path"]


def models_dir() -> pathlib.Path:
    """The repository's ``models/`` folder.

    palpsim is used from a source checkout (or an editable install of one): the part
    models are not package data. The folder is found by walking up from this file until
    a ``models/`` directory holding ``hexapod_h820/`` appears; ``PALPSIM_MODELS`` overrides.
    """
    env = os.environ.get("PALPSIM_MODELS")
    if env:
        p = pathlib.Path(env)
        if not p.is_dir():
            raise ConfigError("PALPSIM_MODELS", env, "an existing models/ directory")
        return p
    here = pathlib.Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "models"
        if (cand / "hexapod_h820").is_dir():
            return cand
    raise ConfigError("models_dir", str(here), "a source checkout with models/ above src/palpsim "
                      "(or set PALPSIM_MODELS)")


def model_path(name: str) -> pathlib.Path:
    """``models/<name>/<name>.xml``; unknown names list the available models."""
    root = models_dir()
    p = root / name / f"{name}.xml"
    if not p.is_file():
        avail = sorted(d.name for d in root.iterdir() if (d / f"{d.name}.xml").is_file())
        raise ConfigError("model", name, f"one of {avail}")
    return p
