"""Sensor models: ATI force/torque (ft), SD-OCT emulator (oct).

Both are :class:`Sensor` components: each owns its random stream (``rng``: a child generator
the trial or environment core spawns for it, :func:`palpsim.rngs.spawn_streams`) and resets
with one (``reset(rng)``). Their per-step hooks differ on purpose: the F/T sensor is fed every
1 ms physics step by the rig's step path (``FTSensor.sample(t, wrench)`` from
:class:`palpsim.env.arm.ArmCore` / :class:`palpsim.env.hexapod.HexapodCore`), the OCT scanner
acquires a volume on demand (``OCTScanner.scan``, :func:`palpsim.sensors.oct.sim_adapter.scan_simulation`);
no wrapper sits on the 1 kHz path.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Sensor"]


@runtime_checkable
class Sensor(Protocol):
    """A sensor component with its own random stream."""

    rng: np.random.Generator
    """The stream every draw of this sensor comes from (noise, speckle)."""

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Forget the sensor's state; with ``rng``, draw from that stream from now on."""
        ...
