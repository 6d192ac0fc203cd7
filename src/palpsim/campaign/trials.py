"""Registry of trial kinds, the result a trial returns and the context it runs in.

A trial kind is a name, a pydantic parameter model and a function::

    from palpsim.campaign import TrialParams, TrialResult, register_trial_kind

    class MyParams(TrialParams):
        E_kpa: float = Field(gt=0, description="matrix modulus [kPa]")

    def run_my_trial(params: MyParams, rng: numpy.random.Generator, ctx: TrialContext) -> TrialResult:
        res = TrialResult()
        res.add("ground_truth/force", f, "N", description="true contact force")
        return res

    register_trial_kind("my_trial", MyParams, run_my_trial, estimate_s=lambda p: 2.0)

Kinds are found by name from the campaign file's ``trial`` field. Built-in kinds live in
:mod:`palpsim.campaign.kinds`; other modules register theirs when imported, and a
campaign lists those modules in ``imports = [...]`` (imported in every worker), or a
package declares them under the ``palpsim.trial_kinds`` entry-point group.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from ..errors import ConfigError, SimulationDiverged

__all__ = [
    "TrialParams",
    "TrialResult",
    "ArrayEntry",
    "TrialContext",
    "TrialKind",
    "register_trial_kind",
    "get_trial_kind",
    "trial_kinds",
    "load_kind_modules",
    "RECORD_GROUPS",
]

# First path segment of a result array -> the [record] switch that keeps it.
RECORD_GROUPS = {
    "ft": "ft",
    "poses": "poses",
    "ground_truth": "ground_truth",
    "controller": "controller",
    "estimator": "estimator",
    "features": "features",
}
ENTRY_POINT_GROUP = "palpsim.trial_kinds"
_BUILTIN_MODULES = ("palpsim.campaign.kinds",)
# the paper and project experiments register their kinds' modules in palpsim.experiments (one
# package each); it is looked up by name at run time, so this layer imports nothing above it
_EXPERIMENTS_REGISTRY = "palpsim.experiments"


class TrialParams(BaseModel):
    """Base class of trial parameter models: unknown keys are errors, no silent type coercion.

    Name fields with their unit when it is not SI (``depth_mm``, ``E_kpa``) and convert
    to SI inside the trial function.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def merge_case(data: Any, keys: set[str]) -> Any:
    """Flatten a ``case = {k = v, ...}`` sweep table into ordinary parameters.

    A campaign's sweep is a cartesian product; a ``case`` axis varies several parameters
    together (e.g. (trajectory, set_index) pairs with different counts). Use it in a
    kind's params model as a ``model_validator(mode="before")``.
    """
    if isinstance(data, dict) and "case" in data:
        data = dict(data)
        case = data.pop("case")
        if not isinstance(case, dict) or not set(case) <= keys:
            raise ValueError(f"case: a table with keys {sorted(keys)}")
        clash = [k for k in case if k in data]
        if clash:
            raise ValueError(f"case: {clash} also given outside the case")
        data.update(case)
    return data


@dataclass
class ArrayEntry:
    """One result array: data, its units (``"N"``, ``"m"``, ``"s"``, ``"Pa"``, ``"1"``) and attributes."""

    data: np.ndarray
    units: str
    attrs: dict[str, Any] = field(default_factory=dict)
    chunks: tuple[int, ...] | bool | None = None
    record: str | None = None
    allow_nan: bool = False


@dataclass
class TrialResult:
    """What a trial returns.

    Attributes:
        arrays: ``"group/sub/name"`` -> :class:`ArrayEntry` (becomes an HDF5 dataset of that path).
        scalars: name -> (value, units): summary numbers (e.g. a fitted modulus), stored
            under ``/summary``.
        group_attrs: ``"group/sub"`` -> attributes (e.g. sensor metadata for ``ft/base``).
        attrs: free-form root attributes (str, int, float, bool).
        status: ``"ok"`` (the runner records exceptions as ``"failed"``).
    """

    arrays: dict[str, ArrayEntry] = field(default_factory=dict)
    scalars: dict[str, tuple[float, str]] = field(default_factory=dict)
    group_attrs: dict[str, dict[str, Any]] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    status: str = "ok"
    reason: str = ""

    def add(
        self, path: str, data, units: str, *, chunks=None, record: str | None = None, allow_nan: bool = False, **attrs
    ) -> None:
        """Add array ``path`` (e.g. ``"ft/base/force"``) with ``units``; ``attrs`` become HDF5 attributes.

        ``record`` names the ``[record]`` switch that keeps it (default: from the first
        path segment, see :data:`RECORD_GROUPS`; ``oct/volumes`` -> ``oct_volumes``,
        other ``oct/`` arrays -> ``oct_bscans``). Float arrays must be finite unless
        ``allow_nan`` (e.g. an estimator's "no estimate yet"): the runner checks.
        """
        path = path.strip("/")
        if not path or path.split("/")[0] in ("summary",):
            raise ValueError(f"result array path {path!r}: '/summary' is reserved for scalars")
        self.arrays[path] = ArrayEntry(np.asarray(data), units, dict(attrs), chunks, record, allow_nan)

    def add_scalar(self, name: str, value: float, units: str) -> None:
        self.scalars[name] = (float(value), units)

    def set_group_attrs(self, group: str, **attrs) -> None:
        self.group_attrs.setdefault(group.strip("/"), {}).update(attrs)


class TrialContext:
    """What a running trial gets besides its parameters and generator.

    Attributes:
        trial_id: stable id (``t`` + 12 hex digits).
        index: position in the campaign's expanded trial list (for display only).
        seed: the trial's seed (already used to build ``rng``).
        repetition: repetition index, 0-based.
        record: the campaign's ``[record]`` options (skip work nobody stores).
        rerun: a :class:`palpsim.viz.rerun.RerunRecorder` or a no-op recorder
            (``ctx.rerun.enabled`` tells which).
        base_dir: directory of the campaign file (relative paths resolve against it).
    """

    def __init__(self, trial_id: str, index: int, seed: int, repetition: int, record, rerun, base_dir: Path):
        self.trial_id = trial_id
        self.index = index
        self.seed = seed
        self.repetition = repetition
        self.record = record
        self.rerun = rerun
        self.base_dir = Path(base_dir)

    def resolve_path(self, p: str | Path) -> Path:
        p = Path(p).expanduser()
        return p if p.is_absolute() else self.base_dir / p

    def check_finite(self, name: str, value, step: int | None = None) -> None:
        """Raise :class:`SimulationDiverged` if ``value`` has a NaN or infinity."""
        a = np.asarray(value, dtype=float)
        ok = np.isfinite(a)
        if not np.all(ok):
            if step is not None:
                where = f" at step {step}"
            elif a.ndim >= 1:
                where = f" at index {np.unravel_index(int(np.argmin(ok)), a.shape)[0]}"
            else:
                where = ""
            bad = int(a.size - np.count_nonzero(ok))
            raise SimulationDiverged(f"{name} is not finite{where} ({bad} non-finite value(s))")

    def check_bound(self, name: str, value: float, limit: float, units: str = "", step: int | None = None) -> None:
        """Raise :class:`SimulationDiverged` if ``|value| > limit`` (e.g. penetration beyond a bound)."""
        v = float(value)
        if not math.isfinite(v) or abs(v) > limit:
            where = f" at step {step}" if step is not None else ""
            raise SimulationDiverged(f"{name} = {v:g} {units} exceeds the bound {limit:g} {units}{where}".replace("  ", " "))


@dataclass(frozen=True)
class TrialKind:
    """A registered trial kind (see :func:`register_trial_kind`)."""

    name: str
    params_model: type[BaseModel]
    run_fn: Callable[[Any, np.random.Generator, TrialContext], TrialResult]
    estimate_s: Callable[[Any], float]
    estimate_bytes: Callable[[Any, Any], float]
    description: str = ""
    affinity: Callable[[Any], str] | None = None


_KINDS: dict[str, TrialKind] = {}
_entry_points_loaded = False


def _as_fn(v, what: str) -> Callable:
    if callable(v):
        return v
    try:
        c = float(v)
    except (TypeError, ValueError):
        raise TypeError(f"{what} must be a number or a callable") from None
    return lambda *a: c


def register_trial_kind(
    name: str,
    params_model: type[BaseModel],
    run_fn: Callable[[Any, np.random.Generator, TrialContext], TrialResult],
    *,
    estimate_s: float | Callable[[Any], float] = 1.0,
    estimate_bytes: float | Callable[[Any, Any], float] = 1.0e5,
    description: str = "",
    replace: bool = False,
    affinity: Callable[[Any], str] | None = None,
) -> TrialKind:
    """Register a trial kind.

    Args:
        name: the value of ``trial = "..."`` in campaign files.
        params_model: pydantic model of the parameters (subclass :class:`TrialParams`).
        run_fn: ``run_fn(params, rng, ctx) -> TrialResult``; must be importable at
            module level (it runs in worker processes) and draw all randomness from ``rng``.
        estimate_s: wall time of one trial [s] on one core, or ``f(params) -> s`` (for ``plan``).
        estimate_bytes: trial file size [bytes], or ``f(params, record) -> bytes``.
        description: one line shown by ``campaign plan``.
        replace: allow replacing an existing kind of the same name.
        affinity: optional ``f(params) -> str``: trials with the same key share expensive
            per-process state (e.g. a factorisation); the local process pool then gives a
            worker that finished a trial the next queued trial with the same key, so each key
            tends to run in one worker, one trial after the other (order only: every trial's
            seed and result are the same).
    """
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"trial kind name {name!r}: use letters, digits and '_'")
    if name in _KINDS and not replace and _KINDS[name].run_fn is not run_fn:
        raise ValueError(f"trial kind {name!r} is already registered (pass replace=True to override)")
    if affinity is not None and not callable(affinity):
        raise TypeError("affinity must be None or a callable f(params) -> str")
    kind = TrialKind(name, params_model, run_fn, _as_fn(estimate_s, "estimate_s"), _as_fn(estimate_bytes, "estimate_bytes"),
                     description, affinity)
    _KINDS[name] = kind
    return kind


def load_kind_modules(imports: tuple[str, ...] | list[str] = (), field_name: str = "imports") -> None:
    """Import the built-in kinds (``palpsim.campaign.kinds`` and every registered experiment's
    trial modules, :mod:`palpsim.experiments`), the entry points of ``palpsim.trial_kinds``
    and ``imports``."""
    global _entry_points_loaded
    for m in _BUILTIN_MODULES:
        importlib.import_module(m)
    importlib.import_module(_EXPERIMENTS_REGISTRY).load_trial_modules()
    if not _entry_points_loaded:
        _entry_points_loaded = True
        from importlib.metadata import entry_points

        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                ep.load()
            except Exception as exc:  # a broken plugin must not break every campaign
                import warnings

                warnings.warn(f"palpsim trial-kind entry point {ep.name!r} failed to load: {exc}", stacklevel=2)
    for k, m in enumerate(imports):
        try:
            importlib.import_module(m)
        except ImportError as exc:
            raise ConfigError(f"{field_name}[{k}]", m, f"an importable Python module ({exc})") from None


def trial_kinds() -> Mapping[str, TrialKind]:
    """The registered kinds (after loading built-ins and entry points)."""
    load_kind_modules()
    return dict(_KINDS)


def get_trial_kind(name: str, field_name: str = "trial") -> TrialKind:
    load_kind_modules()
    if name not in _KINDS:
        raise ConfigError(field_name, name, f"a registered trial kind: {', '.join(sorted(_KINDS)) or '(none)'}")
    return _KINDS[name]
