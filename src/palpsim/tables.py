"""Plain-text tables and strict JSON output for the command line (benches, scene check,
campaign plan/summary). A leaf module: any command may use it without an import cycle."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from typing import Any

from . import jsonio

__all__ = ["print_table", "emit"]


def print_table(headers: Sequence[str], rows: Iterable[Sequence[Any]], file=None) -> None:
    """Print rows as an aligned text table; floats get 4 significant digits."""
    file = file or sys.stdout
    cells = [[_fmt(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    print("  ".join(h.rjust(w) for h, w in zip(headers, widths)), file=file)
    print("  ".join("-" * w for w in widths), file=file)
    for r in cells:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)), file=file)


def emit(data: dict, as_json: bool, table_fn) -> None:
    """Print ``data`` as JSON (stable field names) or through ``table_fn(data)``."""
    if as_json:
        jsonio.dump(data, sys.stdout, indent=2)
        print()
    else:
        table_fn(data)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
