"""A user-written controller: a PI normal-force regulator on the palpsim controller interface.

Run headless:  .venv/bin/python examples/custom_controller.py --force-n 0.3 --duration-s 2
"""

from __future__ import annotations

import argparse

import numpy as np

from palpsim.control.base import Command, Observation


class PIForceController:
    """Hold ``target_n`` [N] of normal force with a PI law on the TCP depth (100 Hz)."""

    rate_hz = 100.0

    def __init__(self, target_n: float = 0.3, kp: float = 2e-3, ki: float = 2e-2) -> None:
        self.target_n, self.kp, self.ki = target_n, kp, ki  # gains in m/N and m/(N s)
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.integral = 0.0
        self.xy = None

    @property
    def done(self) -> bool:
        return False

    @property
    def reason(self) -> str:
        return ""

    def tick(self, obs: Observation) -> Command:
        if self.xy is None:
            self.xy = obs.setpoint[:2].copy()
        err = self.target_n - obs.normal_force
        self.integral += err / self.rate_hz
        depth = max(0.0, self.kp * err + self.ki * self.integral)
        return Command(position=np.array([*self.xy, obs.contact_height - depth]), state={"force_error": err})


def main() -> None:
    from palpsim.control.base import run_controller
    from palpsim.scenes.robotic_palpation import arm_kinematics
    from palpsim.sensors.ft import FTSensor
    from palpsim.trials.konstantinova2017 import KonstantinovaParams, build_location

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force-n", type=float, default=0.3)
    ap.add_argument("--duration-s", type=float, default=2.0)
    args = ap.parse_args()
    sim, site = build_location(KonstantinovaParams(location="d9", friction=0.0))
    rng = np.random.default_rng(1)
    ft = {"nano17": FTSensor("nano17", 1000.0, rng=rng, filter_span=21)}
    log = run_controller(sim, PIForceController(args.force_n), args.duration_s, ft, arm_kinematics(), site_xy=site, rng=rng)
    f = -log.ft["nano17"]["force"][-200:, 2]
    print(f"stop: {log.reason}; mean force over the last 0.2 s: {f.mean():.4f} N (target {args.force_n} N)")


if __name__ == "__main__":
    main()
