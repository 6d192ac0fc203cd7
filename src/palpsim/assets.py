"""Where palpsim's data files live: part models, example and paper campaign files.

A leaf module (it imports only the standard library and :mod:`palpsim.errors`), so every
layer may use it without an import cycle.

The repository keeps one copy of each: ``models/``, ``examples/`` and ``scenes/`` at the
top of the source tree. A built wheel carries them inside the package (the build maps
``models/`` to ``palpsim/models/`` and ``examples/``, ``scenes/`` to ``palpsim/data/``; see
``[tool.hatch.build.targets.wheel.force-include]`` in pyproject.toml). Lookup order:

1. ``$PALPSIM_MODELS`` (models only), for people developing their own part models;
2. the installed package (``palpsim/models``, ``palpsim/data``);
3. a source checkout (the folder above ``src/palpsim`` that holds ``models/hexapod_h820``).
"""

from __future__ import annotations

import os
import pathlib

from .errors import ConfigError

__all__ = ["models_dir", "model_path", "campaign_root", "example_campaigns", "example_campaign",
           "MODELS_ENV"]

MODELS_ENV = "PALPSIM_MODELS"
_PKG = pathlib.Path(__file__).resolve().parent
_MARKER = "hexapod_h820"  # a models/ folder is recognised by this part


def _checkout_root() -> pathlib.Path | None:
    """The source checkout this module was imported from (editable install), if any."""
    for parent in _PKG.parents:
        if (parent / "models" / _MARKER).is_dir() and (parent / "pyproject.toml").is_file():
            return parent
    return None


def models_dir() -> pathlib.Path:
    """The folder holding one sub-folder per part model (``<name>/<name>.xml``)."""
    env = os.environ.get(MODELS_ENV)
    if env:
        p = pathlib.Path(env)
        if not p.is_dir():
            raise ConfigError(MODELS_ENV, env, "an existing directory with one folder per part model")
        return p
    installed = _PKG / "models"
    if (installed / _MARKER).is_dir():
        return installed
    root = _checkout_root()
    if root is not None:
        return root / "models"
    raise ConfigError("models_dir", str(installed),
                      f"an installed palpsim with its models/ (reinstall the wheel), a source checkout, "
                      f"or ${MODELS_ENV} set to a models folder")


def model_path(name: str) -> pathlib.Path:
    """``<models_dir>/<name>/<name>.xml``; an unknown name lists the available models."""
    root = models_dir()
    p = root / name / f"{name}.xml"
    if not p.is_file():
        avail = sorted(d.name for d in root.iterdir() if (d / f"{d.name}.xml").is_file())
        raise ConfigError("model", name, f"one of {avail}")
    return p


def campaign_root() -> pathlib.Path:
    """The folder holding ``examples/`` and ``scenes/`` (the paper campaigns).

    ``palpsim/data`` in an installed package, the checkout root in a source tree; laid out
    the same way in both, so the relative paths inside the campaign files hold in either.
    """
    installed = _PKG / "data"
    if (installed / "examples" / "campaigns").is_dir():
        return installed
    root = _checkout_root()
    if root is not None:
        return root
    raise ConfigError("campaign_root", str(installed), "an installed palpsim with its data/ or a source checkout")


def example_campaigns() -> dict[str, pathlib.Path]:
    """Name -> path of every shipped campaign file: ``examples/campaigns/*.toml`` and the
    papers' ``scenes/*.toml`` (names are the file stems; they do not clash)."""
    root = campaign_root()
    out: dict[str, pathlib.Path] = {}
    for folder in (root / "examples" / "campaigns", root / "scenes"):
        for f in sorted(folder.glob("*.toml")):
            out[f.stem] = f
    return out


def example_campaign(name: str) -> pathlib.Path:
    """The shipped campaign file called ``name`` (see :func:`example_campaigns`)."""
    avail = example_campaigns()
    if name not in avail:
        raise ConfigError("--example", name, f"one of {sorted(avail)}")
    return avail[name]
