"""The bench commands' tables: :mod:`palpsim.tables` (kept here for their relative imports)."""

from ..tables import emit, print_table

__all__ = ["emit", "print_table"]
