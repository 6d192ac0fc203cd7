"""Timings that hold still: warm-up, N repeats, median / best / spread, and the load.

Every timing bench reports the median of its repeats as its headline number (the field
the JSON has always had), the best run (what the code can do when the machine leaves it
alone), the spread, and the machine's load average before and after, so a reader can tell
a slow kernel from a busy machine. On a virtual machine the host can also take CPU time from
it (*steal*, which the load average does not show): the share of the timed interval's CPU
time the host took is reported too (``steal_pct``, from ``/proc/stat``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..machine import cpu_counters, loadavg, steal_pct

__all__ = ["Timing", "repeat", "loadavg", "cpu_counters", "steal_pct"]


@dataclass(frozen=True)
class Timing:
    """Wall and CPU seconds of ``runs`` timed calls after ``warmup`` untimed ones."""

    wall_s: tuple[float, ...]
    cpu_s: tuple[float, ...]
    warmup: int
    load_before: list[float] | None
    load_after: list[float] | None
    steal_pct: float | None = None  # host steal over the timed runs [%] (:func:`steal_pct`)

    @property
    def runs(self) -> int:
        return len(self.wall_s)

    @property
    def median_s(self) -> float:
        return float(np.median(self.wall_s))

    @property
    def best_s(self) -> float:
        return float(np.min(self.wall_s))

    @property
    def cpu_median_s(self) -> float:
        return float(np.median(self.cpu_s))

    @property
    def spread(self) -> float:
        """(max - min) / median of the wall times [-]."""
        return float((np.max(self.wall_s) - np.min(self.wall_s)) / self.median_s) if self.median_s > 0 else 0.0

    def fields(self, prefix: str = "") -> dict:
        """JSON fields: median, best, spread, runs, warm-up, load before/after, host steal."""
        return {f"{prefix}median_s": self.median_s, f"{prefix}best_s": self.best_s,
                f"{prefix}cpu_median_s": self.cpu_median_s, f"{prefix}spread": self.spread,
                f"{prefix}runs": self.runs, f"{prefix}warmup": self.warmup,
                f"{prefix}load_before": self.load_before, f"{prefix}load_after": self.load_after,
                f"{prefix}steal_pct": self.steal_pct}


def repeat(fn: Callable[[], object], runs: int, warmup: int = 1) -> tuple[object, Timing]:
    """Call ``fn`` ``warmup`` times untimed (JIT, caches, first allocation), then ``runs``
    times timed; returns the last result and the :class:`Timing`."""
    if runs < 1:
        raise ValueError("runs must be >= 1")
    out = None
    for _ in range(max(0, warmup)):
        out = fn()
    before, ticks = loadavg(), cpu_counters()
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return out, Timing(tuple(wall), tuple(cpu), warmup, before, loadavg(), steal_pct(ticks, cpu_counters()))
