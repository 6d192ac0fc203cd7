"""Where a trial's wall time goes: timers wrapped around named functions for one run.

``with Breakdown(TARGETS) as b: run()`` replaces each ``module:Class.method`` (or
``module:function``) by a wrapper that accumulates its wall time (``time.perf_counter``)
and call count, and restores the originals on exit. Times are inclusive (a method's
figure contains the wrapped functions it calls) and each wrapper adds ~0.3-1 us per call,
so the figures are for finding where the time goes, not for the headline speed (run the
bench without ``--breakdown`` for that).
"""

from __future__ import annotations

import importlib
import time
from collections import defaultdict

__all__ = ["Breakdown", "PALPATION_TARGETS"]

# the 1 kHz path of a seed 001 trial (run_controller -> Simulation.step -> Phantom.step ...)
PALPATION_TARGETS = (
    "palpsim.sim:Simulation.step",
    "palpsim.tissue.phantom:Phantom.step",
    "palpsim.tissue.phantom:Phantom._step_fast",
    "palpsim.tissue._kernel:step_reference",
    "palpsim.tissue.phantom:Phantom._solve",
    "palpsim.tissue._kernel:contact_step",
    "palpsim.tissue.phantom:Phantom._working_set",
    "palpsim.tissue.phantom:Phantom._memory_displacement",
    "palpsim.tissue.phantom:Phantom._result",
    "palpsim.scenes.arm_rig:ArmServo.command",
    "palpsim.robots.arm:ArmKinematics.ik",  # the servo's fallback (first command, no convergence)
    "palpsim.scenes._servo_kernel:ik_rates",  # the servo's per-step IK and joint rates
    "palpsim.scenes.arm_rig:ArmRig.sample_ft",
    "palpsim.control.ar_palpation:ARPalpationController.tick",
    "mujoco:mj_step",
    # the fused control loop (palpsim.env._fused): its compiled calls and their Python
    # callers; the phantom, servo and F/T parts above then time only the steps outside it
    # (settle, approach, retract, and any step that goes back to the Python path)
    "palpsim.env._fused:FusedArm.move",
    "palpsim.env._fused:FusedArm.advance_sense",
    "palpsim.env._arm_step:pre",
    "palpsim.env._arm_step:post_check",
    "palpsim.env._arm_step:post_sample",
)


class Breakdown:
    """Context manager timing ``targets`` (see the module docstring)."""

    def __init__(self, targets=PALPATION_TARGETS) -> None:
        self.targets = tuple(targets)
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._saved: list = []

    def __enter__(self) -> "Breakdown":
        for t in self.targets:
            mod_name, attr = t.split(":")
            owner = importlib.import_module(mod_name)
            parts = attr.split(".")
            for p in parts[:-1]:
                owner = getattr(owner, p)
            name = parts[-1]
            orig = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)
            self._saved.append((owner, name, orig))
            setattr(owner, name, self._wrap(t.split(":")[1], orig))
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, orig in reversed(self._saved):
            setattr(owner, name, orig)
        self._saved.clear()

    def _wrap(self, label: str, fn):
        seconds, calls, clock = self.seconds, self.calls, time.perf_counter

        def timed(*args, **kwargs):
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                seconds[label] += clock() - t0
                calls[label] += 1

        return timed

    def per_step_ms(self, steps: int) -> dict[str, float]:
        """label -> mean inclusive wall time per physics step [ms] (largest first)."""
        n = max(1, int(steps))
        return {k: 1e3 * v / n for k, v in sorted(self.seconds.items(), key=lambda kv: -kv[1])}
