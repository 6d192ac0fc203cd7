"""Strict JSON: the one way palpsim writes JSON (benches, reports, manifests).

``NaN`` and ``inf`` are not JSON (RFC 8259); ``jq``, JavaScript and most readers reject the
bare tokens Python's ``json`` writes by default. Every value goes through :func:`jsonable`
first: non-finite floats become ``null`` (a missing value), numpy scalars and arrays become
Python numbers and lists, paths and other objects become strings. The dump itself runs with
``allow_nan=False``, so anything that slips past raises instead of writing invalid JSON.

A leaf module: standard library and numpy only.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import tempfile
from typing import Any

import numpy as np

__all__ = ["jsonable", "dumps", "dump", "write_json"]


def jsonable(v: Any) -> Any:
    """``v`` as plain JSON types; non-finite floats -> ``None``."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, set, frozenset)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if hasattr(v, "model_dump"):  # pydantic models
        return jsonable(v.model_dump(mode="json"))
    return str(v)


def dumps(obj: Any, **kw) -> str:
    """Strict ``json.dumps`` of :func:`jsonable` ``(obj)``."""
    return json.dumps(jsonable(obj), allow_nan=False, **kw)


def dump(obj: Any, fp, **kw) -> None:
    """Strict ``json.dump``."""
    json.dump(jsonable(obj), fp, allow_nan=False, **kw)


def write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> pathlib.Path:
    """Write ``obj`` as strict JSON to ``path`` atomically (temp file + rename)."""
    path = pathlib.Path(path)
    text = dumps(obj, indent=indent) + "\n"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
