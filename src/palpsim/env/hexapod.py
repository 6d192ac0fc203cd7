"""The step path of the seed 000 hexapod rig: platform ramps and holds with the Nano43.

:class:`HexapodCore` is what the ``otte2016_pose_set`` and ``closed_loop_indentation`` trial
kinds and the Gymnasium core :class:`palpsim.env.oct_core.OCTIndentationCore` step. Per
physics step it runs, in this order:

- coupled (:meth:`HexapodCore.coupled`): ``Simulation.step`` (FE contact and MuJoCo), the
  ``on_coupled`` observer, then the Nano43 model sampled from MuJoCo's sensordata;
- tissue-free (:meth:`HexapodCore.free`, the approach before P0): ``mujoco.mj_step``, then
  the Nano43 model (its clock and noise draws keep running).

:meth:`HexapodCore.ramp` moves the strut commands linearly to a pose
(:meth:`palpsim.scenes.oct_indentation.HexapodRig.ramp`), :meth:`HexapodCore.hold` holds
them, :meth:`HexapodCore.touch_lift` is the rig's tissue-free P0 placement. Each returns the
F/T samples of its steps.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from ..sensors.ft import FTSample, FTSensor, mujoco_to_ati

__all__ = ["HexapodCore"]


class HexapodCore:
    """The hexapod of a built ``oct_indentation`` Simulation with its Nano43 model.

    Args:
        sim: a :class:`palpsim.sim.Simulation` of the ``oct_indentation`` scene.
        rig: its :class:`palpsim.scenes.oct_indentation.HexapodRig`.
        ft: the Nano43 :class:`FTSensor` model (None: no F/T, e.g. an OCT bench scene).
        on_coupled: observer called with ``sim`` after every coupled physics step, before
            the F/T model samples; it must not change the simulation.
        on_samples: callback with every physics step's new F/T samples (coupled or free).
    """

    def __init__(self, sim, rig, ft: FTSensor | None, *, on_coupled: Callable[[object], None] | None = None,
                 on_samples: Callable[[list[FTSample]], None] | None = None) -> None:
        self.sim, self.rig, self.ft = sim, rig, ft
        self.on_coupled, self.on_samples = on_coupled, on_samples
        mount = sim.scene.ft_sensors["nano43"]
        self._force, self._torque = mount.force_sensor, mount.torque_sensor

    def feed(self) -> list[FTSample]:
        """Sample the Nano43 model from the current sensordata (ATI convention)."""
        if self.ft is None:
            return []
        d = self.sim.data
        F, T = mujoco_to_ati(d.sensor(self._force).data, d.sensor(self._torque).data)
        s = self.ft.sample(self.sim.time, np.concatenate([F, T]))
        if self.on_samples is not None:
            self.on_samples(s)
        return s

    def coupled(self) -> list[FTSample]:
        """One coupled physics step (FE contact + MuJoCo), then the F/T model."""
        self.sim.step(1)
        if self.on_coupled is not None:
            self.on_coupled(self.sim)
        return self.feed()

    def free(self) -> list[FTSample]:
        """One tissue-free physics step (``mujoco.mj_step``), then the F/T model."""
        mujoco.mj_step(self.sim.model, self.sim.data)
        return self.feed()

    def hold(self, n: int) -> list[FTSample]:
        """``n`` coupled steps at the current strut commands."""
        return [x for _ in range(n) for x in self.coupled()]

    def ramp(self, pose, n: int) -> list[FTSample]:
        """Strut commands linearly to ``pose`` (:class:`HexapodPose`) over ``n`` coupled steps."""
        return self.rig.ramp(self.sim.data, pose, n, self.coupled)

    def touch_lift(self, pose, surface_z: float, clearance: float) -> float:
        """Platform z offset [m] that puts the tip on the plane ``surface_z`` at ``pose``,
        by tissue-free moves (:meth:`HexapodRig.touch_lift`)."""
        return self.rig.touch_lift(self.sim.data, pose, surface_z, clearance, self.free)
