"""What the experiments' trial kinds and reports share (one place, not a copy per experiment).

Trials:
- :func:`spread_field`: the ``spread`` parameter of a trial that trains a GRNN force
  estimator on a campaign (``closed_loop_indentation``, ``oct_ar_palpation``; 0 = search);
- :func:`estimator_streams`: such a trial's random streams and its GRNN spread (the
  parameter, or the RRSV search on the training data, drawing its splits from the trial's
  ``"spread_search"`` stream);
- :func:`hexapod_rig`: the seed 000 rig's trial components (``otte2016_pose_set``,
  ``closed_loop_indentation``): the hexapod, the Nano43 and the OCT scanner on the trial's
  ``"nano43"`` and ``"oct"`` streams, and the step path;
- :func:`window_steps`: a time window [s] as physics steps (at least one), for those
  trials' ramps, holds and averages.

Reports:
- :func:`save_figure`: how a report finishes a matplotlib figure (title, layout, PNG, close).

Not a package: :func:`palpsim.experiments.experiments` lists the sub-packages only.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydantic import Field

from ..errors import ConfigError
from ..rngs import spawn_streams

__all__ = ["spread_field", "estimator_streams", "hexapod_rig", "window_steps", "save_figure", "SPREAD_SEARCH_REPEATS",
           "MIN_TRAINING_SAMPLES"]

SPREAD_SEARCH_REPEATS = 50
"""RRSV repetitions (random train/test splits) of a trial's GRNN spread search."""

MIN_TRAINING_SAMPLES = 4
"""Fewest labelled training samples a trial's estimator accepts."""


def spread_field():
    """The ``spread`` field of a params model whose trial trains a GRNN (a fresh FieldInfo)."""
    return Field(0.0, ge=0, le=10, description="GRNN spread [z units]; 0 = RRSV search on the training data")


def estimator_streams(rng: np.random.Generator, names: Sequence[str], spread: float, X, y,
                      training) -> tuple[dict[str, np.random.Generator], float]:
    """(streams, spread) of a trial with a GRNN estimator trained on (``X``, ``y``).

    ``streams``: :func:`palpsim.rngs.spawn_streams` ``(rng, names)``; ``names`` holds
    ``"spread_search"``. ``spread``: the parameter where > 0 (as given), else the best spread
    [z units] of :func:`palpsim.estimation.spread_search` on (X, y) with
    :data:`SPREAD_SEARCH_REPEATS` splits drawn from ``streams["spread_search"]``.

    Raises:
        ConfigError: fewer than :data:`MIN_TRAINING_SAMPLES` samples (field ``training``,
            value ``training``: the campaign they came from), or no ``"spread_search"`` stream.
    """
    if len(y) < MIN_TRAINING_SAMPLES:
        raise ConfigError("training", training, f"a campaign with >= {MIN_TRAINING_SAMPLES} labelled samples")
    if "spread_search" not in names:
        raise ConfigError("rng streams", tuple(names), "names that include 'spread_search'")
    streams = spawn_streams(rng, names)
    if spread > 0:
        return streams, spread
    from ..estimation import spread_search

    return streams, float(spread_search(X, y, streams["spread_search"], n_repeats=SPREAD_SEARCH_REPEATS).best_spread)


def hexapod_rig(sim, streams: dict[str, np.random.Generator], noise_scale: float, oct_config, **hooks):
    """(rig, ft, scanner, hx) of the seed 000 rig on ``sim`` (an ``oct_indentation``
    :class:`palpsim.sim.Simulation`): its :class:`~palpsim.scenes.oct_indentation.HexapodRig`,
    the Nano43 model (1 kHz, ``noise_scale`` [-], on ``streams["nano43"]``), an
    :class:`~palpsim.sensors.oct.OCTScanner` of ``oct_config`` on ``streams["oct"]`` (its
    speckle fields drawn here, each volume's noise later from the same stream) and the step
    path :class:`~palpsim.env.hexapod.HexapodCore` (``hooks``: its ``on_coupled``,
    ``on_samples``)."""
    from ..env.hexapod import HexapodCore
    from ..scenes.oct_indentation import HexapodRig
    from ..sensors.ft import FTSensor
    from ..sensors.oct import OCTScanner

    rig = HexapodRig(sim.scene)
    ft = FTSensor("nano43", 1000.0, noise_scale, rng=streams["nano43"])
    scanner = OCTScanner(oct_config, rng=streams["oct"])
    return rig, ft, scanner, HexapodCore(sim, rig, ft, **hooks)


def window_steps(duration: float, dt: float) -> int:
    """Physics steps [-] of a window of ``duration`` [s] at step ``dt`` [s]: the nearest
    whole number, at least 1."""
    return max(1, int(round(duration / dt)))


def save_figure(fig, out: Path, name: str, *, dpi: int = 90, title: str | None = None, tight: bool = True) -> str:
    """Finish a report figure: ``title`` as its suptitle (if given), the tight layout (if
    ``tight``), saved as ``out / name`` at ``dpi``, closed. Returns ``name``."""
    import matplotlib.pyplot as plt

    if title is not None:
        fig.suptitle(title)
    if tight:
        fig.tight_layout()
    fig.savefig(out / name, dpi=dpi)
    plt.close(fig)
    return name
