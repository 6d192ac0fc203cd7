"""Load recorded force/torque samples from CSV.

Format: one header row, comma separated, then one row per sample. Required columns
``t, Fx, Fy, Fz``; optional ``Tx, Ty, Tz`` (all three or none); other columns are
ignored. Names are case-insensitive; ``time`` is accepted for ``t``. A unit may follow
the name in brackets or parentheses: ``t [ms]``, ``Fz (mN)``, ``Tx [N*mm]``. Without a
unit the default is SI: s, N, N·m (documented default). Lines starting with ``#`` are
comments.

Supported units: time s, ms, us; force N, mN, kN; torque N*m (also N.m, N·m, Nm),
N*mm (N.mm, N·mm, Nmm), mN*m (mNm).
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigError

__all__ = ["FTRecording", "load_ft_csv", "save_ft_csv", "UNIT_SCALE"]

UNIT_SCALE: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "force": {"n": 1.0, "mn": 1e-3, "kn": 1e3},
    "torque": {"n*m": 1.0, "n.m": 1.0, "n·m": 1.0, "nm": 1.0,
               "n*mm": 1e-3, "n.mm": 1e-3, "n·mm": 1e-3, "nmm": 1e-3,
               "mn*m": 1e-3, "mnm": 1e-3},
}
"""Unit name (lower case) -> factor to SI, per quantity."""

_QUANTITY = {"t": "time", "fx": "force", "fy": "force", "fz": "force",
             "tx": "torque", "ty": "torque", "tz": "torque"}
_HEADER = re.compile(r"^\s*([A-Za-z_]+)\s*(?:[\[(]\s*([^\])]+?)\s*[\])])?\s*$")


@dataclass(frozen=True)
class FTRecording:
    """Force/torque samples in SI.

    Attributes:
        t: (N,) strictly increasing times [s].
        force: (N, 3) Fx, Fy, Fz [N].
        torque: (N, 3) Tx, Ty, Tz [N·m], or None when the file has no torque columns.
        rate_hz: 1 / median sample interval [Hz].
        source: file path.
    """

    t: NDArray[np.float64]
    force: NDArray[np.float64]
    torque: NDArray[np.float64] | None
    rate_hz: float
    source: str

    @property
    def uniform(self) -> bool:
        """True when every interval is within 1 % of the median."""
        dt = np.diff(self.t)
        return bool(np.all(np.abs(dt * self.rate_hz - 1.0) < 0.01))


def _parse_header(row: list[str], path: str) -> dict[str, tuple[int, float]]:
    cols: dict[str, tuple[int, float]] = {}
    for i, raw in enumerate(row):
        m = _HEADER.match(raw)
        if not m:
            continue
        name = m.group(1).lower()
        name = "t" if name == "time" else name
        if name not in _QUANTITY:
            continue
        q = _QUANTITY[name]
        unit = (m.group(2) or {"time": "s", "force": "N", "torque": "N*m"}[q]).lower().replace(" ", "")
        if unit not in UNIT_SCALE[q]:
            raise ConfigError(f"{path}: column {raw.strip()!r} unit", m.group(2), f"one of {sorted(UNIT_SCALE[q])}")
        if name in cols:
            raise ConfigError(f"{path}: column {name!r}", raw, "appears once")
        cols[name] = (i, UNIT_SCALE[q][unit])
    return cols


def load_ft_csv(path: str | os.PathLike) -> FTRecording:
    """Read an F/T CSV (format in the module docstring) into SI units.

    Raises:
        ConfigError: missing column (named), partial torque columns, unknown unit,
            non-numeric cell (line number), fewer than 2 rows, non-increasing time.
    """
    p = os.fspath(path)
    with open(p, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ConfigError(f"{p}: header", None, "a header row with t, Fx, Fy, Fz[, Tx, Ty, Tz]")
    cols = _parse_header(rows[0], p)
    for name in ("t", "Fx", "Fy", "Fz"):
        if name.lower() not in cols:
            raise ConfigError(f"{p}: column {name!r}", rows[0], "a header with t, Fx, Fy, Fz[, Tx, Ty, Tz]")
    tq = [n for n in ("tx", "ty", "tz") if n in cols]
    if tq and len(tq) != 3:
        missing = [n.capitalize() for n in ("tx", "ty", "tz") if n not in cols]
        raise ConfigError(f"{p}: column {missing[0]!r}", rows[0], "all of Tx, Ty, Tz or none")
    names = ["t", "fx", "fy", "fz"] + (["tx", "ty", "tz"] if tq else [])
    data = np.empty((len(rows) - 1, len(names)))
    for li, r in enumerate(rows[1:]):
        for j, nm in enumerate(names):
            i, scale = cols[nm]
            try:
                data[li, j] = float(r[i]) * scale
            except (IndexError, ValueError):
                raise ConfigError(f"{p}: data row {li + 1}, column {nm!r}", r[i] if i < len(r) else None,
                                  "a number") from None
    if len(data) < 2:
        raise ConfigError(f"{p}: rows", len(data), ">= 2 samples")
    if not np.all(np.isfinite(data)):
        raise ConfigError(f"{p}: data", "non-finite value", "finite numbers")
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ConfigError(f"{p}: column 't'", f"row {int(np.argmax(dt <= 0)) + 2}", "strictly increasing times")
    return FTRecording(
        t=t, force=data[:, 1:4], torque=data[:, 4:7] if tq else None,
        rate_hz=float(1.0 / np.median(dt)), source=p,
    )


def save_ft_csv(
    path: str | os.PathLike, t: ArrayLike, force: ArrayLike, torque: ArrayLike | None = None
) -> None:
    """Write SI samples with a unit header (``t [s], Fx [N], …, Tx [N*m], …``).

    Args:
        t: (N,) [s]; force: (N, 3) [N]; torque: (N, 3) [N·m] or None.
    """
    ta = np.asarray(t, dtype=float).reshape(-1, 1)
    fa = np.asarray(force, dtype=float)
    if fa.shape != (len(ta), 3):
        raise ConfigError("force", f"array of shape {fa.shape}", f"shape ({len(ta)}, 3)")
    cols = [ta, fa]
    header = ["t [s]", "Fx [N]", "Fy [N]", "Fz [N]"]
    if torque is not None:
        qa = np.asarray(torque, dtype=float)
        if qa.shape != (len(ta), 3):
            raise ConfigError("torque", f"array of shape {qa.shape}", f"shape ({len(ta)}, 3)")
        cols.append(qa)
        header += ["Tx [N*m]", "Ty [N*m]", "Tz [N*m]"]
    np.savetxt(os.fspath(path), np.hstack(cols), delimiter=",", header=",".join(header), comments="",
               fmt="%.9g")
