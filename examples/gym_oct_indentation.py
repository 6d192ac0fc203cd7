"""A scripted policy on palpsim/OCTIndentation-v0, headless: press on what the OCT sees.

The policy reads only the OCT part of the observation (the 36 ΔS blocks ahead of the tip)
and steps the hexapod down until the median surface change reaches ``--dS-um``, then holds;
the Nano43 (under the phantom) and the FE force are printed as ground truth.

Run:  python examples/gym_oct_indentation.py [--dS-um 15] [--seconds 1.8] [--small]
"""

import argparse

import gymnasium as gym
import numpy as np

import palpsim.env  # noqa: F401  (registers the palpsim/ ids)


def policy(obs: np.ndarray, target_dS: float) -> np.ndarray:
    """0.1 mm down per 120 ms step while the median ΔS [m] is above -target_dS, else hold."""
    dS = float(np.median(obs[9:]))  # surface elevation change ahead of the tip (< 0: pressed)
    return np.array([0.0, 0.0, -1e-4 if dS > -target_dS else 0.0], dtype=np.float32)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dS-um", type=float, default=15.0, help="median surface change to reach [um]")
    ap.add_argument("--seconds", type=float, default=1.8)
    ap.add_argument("--small", action="store_true", help="32 x 32 x 384 OCT volumes (faster, coarser)")
    args = ap.parse_args(argv)
    small = {"oct_n_xy": 32, "oct_n_z": 384} if args.small else {}
    env = gym.make("palpsim/OCTIndentation-v0", duration_s=args.seconds, **small)
    obs, info = env.reset(seed=0)
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs, args.dS_um * 1e-6))
        if terminated or truncated:
            break
    env.close()
    out = {"reason": info["reason"], "depth_mm": info["depth"] * 1e3, "median_dS_um": float(np.median(obs[9:])) * 1e6,
           "nano43_mN": -float(obs[2]) * 1e3, "fe_mN": float(np.linalg.norm(info["true_force"])) * 1e3}
    print(out)
    return out


if __name__ == "__main__":
    main()
