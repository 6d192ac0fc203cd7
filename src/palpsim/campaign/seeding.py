"""Trial seeds from the campaign seed and the trial's identity, never its queue position.

A trial's identity is a JSON-able dict (trial kind, the parameters that differ from the
kind's defaults, repetition index). Its canonical JSON (sorted keys, no whitespace,
``repr``-exact floats) is hashed with SHA-256; the campaign seed and the hash words feed
a :class:`numpy.random.SeedSequence`, whose first 64-bit state word is the trial seed.
So a trial gets the same seed whatever the worker count, the order, or which other
trials share its campaign; ``numpy.random.default_rng(seed)`` rebuilds its generator.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

import numpy as np

__all__ = ["canonical_json", "identity_hash", "trial_seed", "trial_id"]


def _canon(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _canon(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_canon(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        if not math.isfinite(f):
            return repr(f)
        # 38 and 38.0 are the same parameter value: integral floats hash as ints.
        return int(f) if f.is_integer() and abs(f) < 2**53 else f
    return x


def canonical_json(obj: Any) -> str:
    """Key-sorted, whitespace-free JSON with integral floats written as integers."""
    return json.dumps(_canon(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def identity_hash(identity: dict) -> str:
    """SHA-256 hex digest of the canonical JSON of a trial identity."""
    return hashlib.sha256(canonical_json(identity).encode()).hexdigest()


def trial_seed(campaign_seed: int, identity: dict) -> int:
    """Seed (0 <= seed < 2**64) of the trial with ``identity`` in a campaign seeded ``campaign_seed``."""
    digest = bytes.fromhex(identity_hash(identity))
    words = np.frombuffer(digest, dtype="<u4").tolist()
    ss = np.random.SeedSequence([int(campaign_seed) & 0xFFFFFFFF, int(campaign_seed) >> 32, *words])
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def trial_id(identity: dict) -> str:
    """Short stable id of a trial (``t`` + 12 hex digits of its identity hash)."""
    return "t" + identity_hash(identity)[:12]
