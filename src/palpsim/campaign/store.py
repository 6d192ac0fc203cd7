"""Campaign dataset on disk: one HDF5 file per trial, a manifest and an index.

Layout (see docs/dataset.md)::

    OUT/manifest.json        versions, git commit, platform, config + hash, runs
    OUT/index.csv            one row per trial: id, status, seed, sweep values, wall time, reason, file
    OUT/trials/<id>.h5       one trial (complete = 1 written last; file appears by atomic rename)
    OUT/rerun/<id>.rrd       optional Rerun recordings

Every file is written under a temporary name in the same folder and renamed into place
(``os.replace``), so a crash never leaves a half-written file under a final name; a
trial file also carries ``complete = 1`` as its last attribute.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from .. import jsonio


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "TrialData",
    "trial_path",
    "write_trial",
    "trial_status",
    "trial_meta",
    "read_trial",
    "read_index",
    "write_index",
    "read_manifest",
    "write_manifest",
    "environment_info",
    "atomic_write_text",
    "utc_now",
]

FORMAT = "palpsim-trial"
FORMAT_VERSION = 1
TRIALS_DIR = "trials"
MANIFEST = "manifest.json"
INDEX = "index.csv"
_PACKAGES = ("numpy", "scipy", "h5py", "pydantic", "dask", "distributed", "rerun-sdk", "mujoco",
             "scikit-fem", "gmsh", "tqdm")
# gzip/lzf pay off only above a few hundred bytes; smaller datasets stay contiguous.
_MIN_COMPRESS_ELEMENTS = 64


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def trial_path(out_dir: str | Path, trial_id: str) -> Path:
    return Path(out_dir) / TRIALS_DIR / f"{trial_id}.h5"


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def atomic_write_text(path: str | Path, text: str) -> None:
    path = Path(path)
    tmp = _tmp_name(path)
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _attr(v: Any):
    """A value HDF5 (and MATLAB) can hold as an attribute."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return np.int8(bool(v))
    if isinstance(v, (int, np.integer)):
        return np.int64(v) if -(2**63) <= int(v) < 2**63 else np.uint64(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, str):
        return v
    return jsonio.dumps(v, sort_keys=True)


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def write_trial(path: str | Path, meta: dict[str, Any], result=None, record=None) -> int:
    """Write one trial file atomically; returns its size [bytes].

    Args:
        meta: root attributes (trial_id, status, seed, params, ...); ``params`` (a dict)
            also goes to the ``/params`` group, one attribute per (dotted) parameter.
        result: a :class:`palpsim.campaign.TrialResult` (``None`` for a failed trial).
        record: the :class:`RecordSpec` choosing what is stored and how it is compressed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    comp = {}
    if record is not None and record.compression == "gzip":
        comp = {"compression": "gzip", "compression_opts": record.compression_level, "shuffle": True}
    elif record is not None and record.compression == "lzf":
        comp = {"compression": "lzf", "shuffle": True}
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            params = meta.get("params", {})
            for k, v in meta.items():
                f.attrs[k] = _attr(v)
            g = f.create_group("params")
            for k, v in _flat(params).items():
                g.attrs[k] = _attr(v)
            if result is not None:
                for name, entry in result.arrays.items():
                    if record is not None and not record.keeps(name, entry.record):
                        continue
                    data = entry.data
                    kw = {}
                    if comp and data.ndim >= 1 and data.size >= _MIN_COMPRESS_ELEMENTS and data.dtype.kind in "fiub":
                        kw = dict(comp, chunks=entry.chunks if entry.chunks not in (None, False) else True)
                    ds = f.create_dataset(name, data=data, **kw)
                    ds.attrs["units"] = entry.units
                    for k, v in entry.attrs.items():
                        ds.attrs[k] = _attr(v)
                for grp, attrs in result.group_attrs.items():
                    if grp in f:
                        for k, v in attrs.items():
                            f[grp].attrs[k] = _attr(v)
                s = f.create_group("summary")
                for name, (value, units) in result.scalars.items():
                    ds = s.create_dataset(name, data=float(value))
                    ds.attrs["units"] = units
                for k, v in result.attrs.items():
                    f.attrs[f"result.{k}"] = _attr(v)
            f.attrs["complete"] = np.int8(1)  # last: its presence means the file is whole
            f.flush()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path.stat().st_size


def trial_meta(path: str | Path, trial_id: str | None = None) -> dict[str, Any] | None:
    """Root attributes of a complete trial file (of ``trial_id`` if given), else ``None``."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        with h5py.File(p, "r") as f:
            a = f.attrs
            if a.get("format") != FORMAT or int(a.get("complete", 0)) != 1:
                return None
            if trial_id is not None and a.get("trial_id") != trial_id:
                return None
            return {k: _py(v) for k, v in a.items()}
    except (OSError, KeyError, ValueError):
        return None


def trial_status(path: str | Path, trial_id: str | None = None) -> str | None:
    """``"ok"``/``"failed"`` for a complete trial file (of ``trial_id`` if given), else ``None``."""
    m = trial_meta(path, trial_id)
    return None if m is None else str(m.get("status"))


@dataclass
class TrialData:
    """A trial read back: root attributes, parameters, arrays with units, summary scalars."""

    attrs: dict[str, Any]
    params: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    summary: dict[str, tuple[float, str]] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.attrs.get("status"))


def _py(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_trial(path: str | Path) -> TrialData:
    """Read a trial file into numpy (needs only h5py)."""
    with h5py.File(path, "r") as f:
        attrs = {k: _py(v) for k, v in f.attrs.items()}
        params = json.loads(attrs["params"]) if attrs.get("params") else {}
        # a sweep axis `case = {a = .., b = ..}` varies several parameters together: expose
        # them as ordinary parameters (the kinds' validators merge them the same way)
        if isinstance(params.get("case"), dict):
            params = {**{k: v for k, v in params.items() if k != "case"}, **params["case"]}
        td = TrialData(attrs, params)

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                if name.startswith("summary/"):
                    td.summary[name[len("summary/"):]] = (float(obj[()]), _py(obj.attrs.get("units", "")))
                else:
                    td.arrays[name] = obj[()]
                    td.units[name] = _py(obj.attrs.get("units", ""))

        f.visititems(visit)
    return td


# ----------------------------------------------------------------------------- index
INDEX_FIELDS = ("index", "trial_id", "status", "repetition", "seed")
INDEX_TAIL = ("wall_s", "reason", "file", "params_json")


def write_index(out_dir: str | Path, rows: list[dict[str, Any]], axes: list[str]) -> None:
    """Write ``index.csv`` atomically (one row per trial; sweep axes as columns)."""
    buf = io.StringIO()
    cols = [*INDEX_FIELDS, *axes, *INDEX_TAIL]
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    atomic_write_text(Path(out_dir) / INDEX, buf.getvalue())


def read_index(out_dir: str | Path) -> list[dict[str, str]]:
    p = Path(out_dir) / INDEX
    with open(p, encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


# ----------------------------------------------------------------------------- manifest
def _git_info() -> dict | None:
    """Commit of the source checkout palpsim runs from; None for an installed wheel (a venv
    that happens to sit inside some git repository must not report that repository)."""
    from ..assets import _checkout_root

    root = _checkout_root()
    if root is None:
        return None
    src = root
    try:
        commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(dirty)} if commit else None


def environment_info() -> dict[str, Any]:
    """palpsim version, git commit, package versions and platform of this process."""
    from .. import __version__

    pk = {}
    for name in _PACKAGES:
        try:
            pk[name] = version(name)
        except PackageNotFoundError:
            pass
    return {
        "palpsim_version": __version__,
        "git": _git_info(),
        "packages": pk,
        "platform": {
            "python": sys.version.split()[0],
            "implementation": platform.python_implementation(),
            "system": platform.platform(),
            "machine": platform.machine(),
            "cpu_count": os.cpu_count(),
            "host": socket.gethostname(),
        },
    }


def write_manifest(out_dir: str | Path, manifest: dict) -> None:
    atomic_write_text(Path(out_dir) / MANIFEST, jsonio.dumps(manifest, indent=2) + "\n")


def read_manifest(out_dir: str | Path) -> dict:
    with open(Path(out_dir) / MANIFEST, encoding="utf-8") as f:
        return json.load(f)
