"""What the machine is doing: load average and, on a virtual machine, the CPU time the host
takes from it (*steal*), which the load average does not show. Benches report both beside
their timings (:mod:`palpsim.bench._timing`), campaign runs their run's steal
(:func:`palpsim.campaign.runner.run_campaign`), so a reader can tell a slow kernel from a busy host.
"""

from __future__ import annotations

__all__ = ["loadavg", "cpu_counters", "steal_pct"]


def loadavg() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where /proc/loadavg is missing)."""
    try:
        with open("/proc/loadavg") as f:
            return [float(x) for x in f.read().split()[:3]]
    except (OSError, ValueError):
        return None


def cpu_counters() -> tuple[int, int] | None:
    """(steal, total) CPU time of all CPUs since boot [clock ticks], from the first line of
    ``/proc/stat`` (None where it is missing): two readings give :func:`steal_pct`."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    # user nice system idle iowait irq softirq steal [guest guest_nice: inside user/nice]
    ticks = [int(x) for x in fields[1:9]]
    return ticks[7], sum(ticks)


def steal_pct(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """Percentage of the CPU time between two :func:`cpu_counters` readings that the host
    took from this (virtual) machine; None without readings or without elapsed ticks."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return 100.0 * (after[0] - before[0]) / (after[1] - before[1])
