"""Design matrices for the GRNN: loading a campaign's features, and a synthetic stand-in.

File format (until the campaign store's HDF5 reader lands): one ``.npz`` with

* ``X`` ``(n, d)`` float — features of each pose (``pipeline.features``),
* ``y`` ``(n,)`` float — Nano43 force label [N],
* ``modulus`` ``(n,)`` — Young's modulus of the phantom [Pa] (a group label),
* ``trajectory`` ``(n,)`` — trajectory class label (e.g. ``"down"``, ``"fwd5"``, ``"left"``),
* optional ``pose`` ``(n,)`` int (1 … 10) and ``set_id`` ``(n,)`` int.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .pipeline import n_features

__all__ = ["Dataset", "load_dataset", "synthetic_dataset", "MODULI_PA", "TRAJECTORY_SETS", "POSES_PER_SET"]

MODULI_PA = (18.1e3, 38.0e3, 82.7e3)  # Otte 2016 Sec. II-A
# Otte 2016 Table I: sets per trajectory class (per modulus) → 45 sets
TRAJECTORY_SETS = {"fwd5": 5, "fwd10": 5, "fwd15": 5, "left": 10, "right": 10, "down": 10}
POSES_PER_SET = 10  # Otte 2016 Sec. II-A: 10 poses Pi, 0.1 mm apart
POSE_STEP_M = 0.1e-3  # Otte 2016 Sec. II-A


@dataclass(frozen=True)
class Dataset:
    """Samples (one per pose) with their labels and group labels."""

    X: np.ndarray
    y: np.ndarray
    modulus: np.ndarray
    trajectory: np.ndarray
    pose: np.ndarray | None = None
    set_id: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        n = len(self.y)
        if self.X.ndim != 2 or self.X.shape[0] != n:
            raise ConfigError("X", self.X.shape, f"(n_samples = {n}, n_features)")
        for name in ("modulus", "trajectory", "pose", "set_id"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (n,):
                raise ConfigError(name, np.shape(v), f"one label per sample ({n},)")


def load_dataset(path, feature_set: str = "C") -> Dataset:
    """Load a ``.npz`` design matrix (module docstring), or ``features.npz`` inside a directory.
    A seed 000 campaign directory is read by :func:`palpsim.experiments.otte2016.trial.load_design`
    (through the campaign loader, a layer above this one); ``feature_set`` is for that case
    and is checked here only for a campaign directory, which is an error naming it."""
    p = pathlib.Path(path)
    if p.is_dir() and any((p / "trials").glob("*.h5")) and not (p / "features.npz").is_file():
        raise ConfigError("data", str(path), "a .npz design matrix; a campaign directory is read by "
                          f"palpsim.experiments.otte2016.trial.load_design(path, feature_set={feature_set!r})")
    if p.is_dir():
        p = p / "features.npz"
    if p.suffix != ".npz" or not p.is_file():
        raise ConfigError(
            "data", str(path),
            "a seed 000 campaign directory (trials/*.h5), a .npz file, or a "
            "directory holding features.npz with X, y, modulus, trajectory",
        )
    with np.load(p, allow_pickle=False) as z:
        missing = [k for k in ("X", "y", "modulus", "trajectory") if k not in z.files]
        if missing:
            raise ConfigError("data", str(p), f"arrays X, y, modulus, trajectory (missing {missing})")
        return Dataset(
            X=np.asarray(z["X"], dtype=np.float64),
            y=np.asarray(z["y"], dtype=np.float64),
            modulus=z["modulus"],
            trajectory=z["trajectory"],
            pose=z["pose"] if "pose" in z.files else None,
            set_id=z["set_id"] if "set_id" in z.files else None,
            source=str(p),
        )


def synthetic_dataset(rng: np.random.Generator, n_features_: int | None = None, noise_n: float = 0.3e-3) -> Dataset:
    """Seeded stand-in of the seed 000 campaign's size: 3 moduli × 45 sets × 10 poses = 1350.

    Not physics (assumed, for timing and tests only): latent indentation ``d = 0.1 mm · i`` and
    trajectory direction; features are a fixed random smooth map of ``(d, d·cos α, d·sin α,
    d·log E)`` plus noise; the force grows as ``E · d^1.5`` up to ≈ 20 mN (paper Fig. 5) with a
    ±10 % per-set factor (random location) and ``noise_n`` [N] of label noise.
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", type(rng).__name__, "a numpy.random.Generator")
    d_out = n_features("C") if n_features_ is None else int(n_features_)
    if d_out < 1:
        raise ConfigError("n_features", n_features_, "a positive integer")
    angles = {"fwd5": 0.0, "fwd10": 0.0, "fwd15": 0.0, "left": np.pi / 2, "right": -np.pi / 2, "down": 0.0}
    tilt = {"fwd5": 5.0, "fwd10": 10.0, "fwd15": 15.0, "left": 10.0, "right": 10.0, "down": 0.0}
    W = rng.normal(size=(4, d_out))
    rows, y, mod, traj, pose, sid = [], [], [], [], [], []
    s = 0
    for E in MODULI_PA:
        for name, n_sets in TRAJECTORY_SETS.items():
            for _ in range(n_sets):
                k = 1.0 + 0.1 * rng.uniform(-1, 1)
                lateral = np.sin(np.deg2rad(tilt[name]))
                for i in range(1, POSES_PER_SET + 1):
                    d = i * POSE_STEP_M / 1e-3  # [mm], dimensionless here
                    lat = np.array([d, d * lateral * np.cos(angles[name]), d * lateral * np.sin(angles[name]),
                                    d * np.log(E / MODULI_PA[1])])
                    rows.append(np.tanh(lat @ W) + 0.05 * rng.normal(size=d_out))
                    y.append(20e-3 * k * (E / MODULI_PA[2]) * d**1.5 + noise_n * rng.normal())
                    mod.append(E)
                    traj.append(name)
                    pose.append(i)
                    sid.append(s)
                s += 1
    return Dataset(
        X=np.array(rows), y=np.array(y), modulus=np.array(mod), trajectory=np.array(traj),
        pose=np.array(pose), set_id=np.array(sid), source="synthetic (seeded; not the campaign)",
    )
