"""One random stream per component of a trial (issue 15).

A trial gets one ``numpy.random.Generator`` from the campaign (its seed). It does not hand
that generator to every consumer: :func:`spawn_streams` spawns one child per named consumer
(``Generator.spawn``: independent ``SeedSequence`` children), in the order of the names, so
a component that draws more (or less) never shifts another component's stream. Each trial
kind keeps its names in a module constant (``RNG_STREAMS``); a new consumer is appended at
the end of that tuple (inserting one would move the ones after it). The environment cores
(:mod:`palpsim.env.core`, :mod:`palpsim.env.oct_core`) spawn their components the same way.

A leaf module: numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ConfigError

__all__ = ["spawn_streams"]


def spawn_streams(rng: np.random.Generator, names: Sequence[str]) -> dict[str, np.random.Generator]:
    """``{name: child generator}``: ``rng.spawn(len(names))`` assigned to ``names`` in order.

    The same parent seed gives the same children; each child is independent of the others
    and of how much any other child draws. Spawning again from ``rng`` gives new children
    (the parent counts its spawns), so a trial spawns once, at its start.

    Raises:
        ConfigError: ``rng`` is not a Generator, or ``names`` is empty or repeats a name.
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", rng, "a numpy.random.Generator")
    names = tuple(names)
    if not names or len(set(names)) != len(names):
        raise ConfigError("rng streams", names, "one or more distinct names")
    return dict(zip(names, rng.spawn(len(names))))
