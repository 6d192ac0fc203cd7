"""On-disk cache for meshes and condensed FE operators, keyed by content hashes."""

from __future__ import annotations

import os
import pathlib
import tempfile

import numpy as np

__all__ = ["cache_dir", "load_npz", "save_npz"]


def cache_dir() -> pathlib.Path:
    """``$PALPSIM_CACHE`` or ``~/.cache/palpsim``; created on demand."""
    d = pathlib.Path(os.environ.get("PALPSIM_CACHE") or pathlib.Path.home() / ".cache" / "palpsim")
    d.mkdir(parents=True, exist_ok=True)
    return d


def load_npz(name: str) -> dict[str, np.ndarray] | None:
    path = cache_dir() / f"{name}.npz"
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError):  # a corrupt cache entry is recomputed, never trusted
        return None


def save_npz(name: str, **arrays: np.ndarray) -> None:
    """Write atomically (temporary file then rename) so a crash never leaves a bad entry."""
    d = cache_dir()
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, d / f"{name}.npz")
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
