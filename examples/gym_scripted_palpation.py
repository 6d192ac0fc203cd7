"""A scripted policy on palpsim/Palpation-v0, headless: press to 0.5 N, then palpate.

Run:  python examples/gym_scripted_palpation.py [--location d9] [--seconds 2]
Prints the mean normal force and true FE force over the last half of the episode.
"""

import argparse

import gymnasium as gym
import numpy as np

import palpsim.env  # noqa: F401  (registers the palpsim/ ids)


AMP, FREQ, DT = 1e-3, 2.0, 0.02  # lateral sweep amplitude [m] and rate [Hz]; env control period [s]


def policy(obs: np.ndarray, t: float, target_n: float = 0.5) -> np.ndarray:
    """Proportional force control along z plus a +-1 mm, 2 Hz lateral sweep once in contact."""
    fn = -float(obs[2])  # pressing force [N] (sensor z runs down the probe)
    dz = np.clip(-2e-3 * (target_n - fn), -0.25e-3, 0.25e-3)  # m per step, deeper if too soft
    dx = 0.0 if fn < 0.1 else AMP * 2 * np.pi * FREQ * np.cos(2 * np.pi * FREQ * t) * DT
    return np.array([dx, 0.0, dz], dtype=np.float32)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--location", default="d9")
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args(argv)
    env = gym.make("palpsim/Palpation-v0", location=args.location, duration_s=args.seconds)
    obs, info = env.reset(seed=0)
    fn, ft, total = [], [], 0.0
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs, info["t"]))
        total += r
        fn.append(-float(obs[2]))
        ft.append(float(info["true_force"][2]))
        if terminated or truncated:
            break
    env.close()
    half = len(fn) // 2
    out = {"steps": len(fn), "reason": info["reason"], "return": total,
           "mean_force_N": float(np.mean(fn[half:])), "mean_true_force_N": float(np.mean(ft[half:]))}
    print(out)
    return out


if __name__ == "__main__":
    main()
