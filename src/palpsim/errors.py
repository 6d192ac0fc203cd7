"""Error types shared by every layer.

Every validation error names the field path, the bad value and what is allowed,
so a user can fix a config without reading a traceback.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

__all__ = ["ConfigError", "SimulationDiverged", "check_range", "check_positive", "make_output_dir"]


class ConfigError(ValueError):
    """A configuration value is invalid.

    Attributes:
        field: dotted path of the offending field, e.g. ``"phantom.nodules[0].depth_m"``.
        value: the value given.
        allowed: human-readable description of what is allowed.
    """

    def __init__(self, field: str, value: Any, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r} is invalid: allowed {allowed}")


class SimulationDiverged(RuntimeError):
    """The simulation produced non-finite or unphysical state; never recorded as data."""


def check_range(
    field: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_inclusive: bool = True,
    hi_inclusive: bool = True,
    unit: str = "",
) -> float:
    """Return ``float(value)`` or raise :class:`ConfigError` naming ``field`` and the range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field, value, "a real number") from None
    ok = v == v  # NaN fails
    if lo is not None:
        ok &= v >= lo if lo_inclusive else v > lo
    if hi is not None:
        ok &= v <= hi if hi_inclusive else v < hi
    if not ok:
        lb = "[" if lo_inclusive else "("
        rb = "]" if hi_inclusive else ")"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ConfigError(field, value, f"{lb}{lo_s}, {hi_s}{rb}{(' ' + unit) if unit else ''}")
    return v


def check_positive(field: str, value: float, unit: str = "") -> float:
    """Shorthand for a strictly positive value."""
    return check_range(field, value, 0.0, None, lo_inclusive=False, unit=unit)


def make_output_dir(field: str, path: str | os.PathLike) -> pathlib.Path:
    """Create the output directory ``path`` (and missing parents) or raise :class:`ConfigError`
    naming ``field`` (e.g. ``"--out"``) when it cannot be created or written: a read-only
    parent, a file in the way, no permission. Returns the resolved path."""
    p = pathlib.Path(path).expanduser()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(field, str(path), f"a directory that can be created ({exc.strerror or exc})") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(field, str(path), "a writable directory")
    return p.resolve()
