"""Experiments registered in one place: one package per paper or experiment.

Each sub-package ``palpsim/experiments/<name>/`` makes one :func:`register_experiment` call
naming, as importable ``"module"`` / ``"module:attribute"`` strings (nothing heavy is
imported until it is used):

- its trial kind modules (they call :func:`palpsim.campaign.register_trial_kind`), and so
  its params models;
- its report module (``write_report(campaign_dir, out_dir) -> dict``) and the trial kinds
  whose campaigns it reports on;
- its bench commands (``palpsim bench <name>``: a module with ``add_arguments`` / ``run``);
- its demo part (a :class:`DemoPart`: the knobs per demo size and the campaign files it
  adds to ``palpsim demo``);
- its campaign files (paths of the shipped data: ``scenes/...``, ``examples/campaigns/...``).

The campaign machinery (:func:`palpsim.campaign.trials.load_kind_modules`), the CLI
(``palpsim bench``), the report command and the demo find them here. The packages are found
by listing this folder, so a new experiment is one new folder (docs/experiments.md); other
packages can add theirs through the ``palpsim.experiments`` entry point group.

Each built-in experiment owns its code: ``palpsim/experiments/<name>/trial.py`` (params
model, trial kind), ``report.py``, ``bench.py`` where it has a bench command, ``demo.py``.
The old module paths (``palpsim.trials.<name>``, ``palpsim.report.<name>``,
``palpsim.bench.grnn`` / ``palpsim.bench.palpation``) are the same module objects (thin
aliases).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Experiment", "DemoPart", "register_experiment", "experiments", "get_experiment", "report_for_kind",
           "bench_commands", "load_trial_modules", "resolve", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "palpsim.experiments"


@dataclass(frozen=True)
class DemoPart:
    """What an experiment adds to ``palpsim demo``.

    Attributes:
        sizes: demo size (``"small"``, ``"full"``) -> this experiment's knobs.
        campaigns: ``campaigns(knobs, record, toml) -> {campaign name: TOML text}``, in run
            order; ``toml(name, trial, description, base, sweep, record)`` writes one file with
            the demo's seed; ``record`` is the demo's default ``[record]`` table.
        reports: campaign name -> ``report(campaign_dir, out_dir, knobs, seed) -> dict``
            (campaigns without one get no report).
        extras: campaign name -> ``fn(campaign_dir) -> (key, value)`` for the demo summary.
    """

    sizes: Mapping[str, Mapping[str, Any]]
    campaigns: Callable[..., dict[str, str]]
    reports: Mapping[str, Callable[..., dict]] = field(default_factory=dict)
    extras: Mapping[str, Callable[..., tuple[str, Any]]] = field(default_factory=dict)


@dataclass(frozen=True)
class Experiment:
    """One registered experiment (see the module docstring)."""

    name: str
    title: str
    trial_modules: tuple[str, ...] = ()
    report: str | None = None
    report_kinds: tuple[str, ...] = ()
    bench: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    demo: str | None = None
    campaigns: tuple[str, ...] = ()
    order: int = 1000
    package: str = ""

    def demo_part(self) -> DemoPart | None:
        return None if self.demo is None else resolve(self.demo)

    def report_module(self):
        return None if self.report is None else importlib.import_module(self.report)


_EXPERIMENTS: dict[str, Experiment] = {}
_loaded = False


def resolve(ref: str):
    """``"module"`` -> the module, ``"module:attr"`` -> the attribute."""
    mod, _, attr = ref.partition(":")
    m = importlib.import_module(mod)
    return getattr(m, attr) if attr else m


def register_experiment(name: str, title: str, *, trial_modules=(), report: str | None = None, report_kinds=(),
                        bench: Mapping[str, tuple[str, str]] | None = None, demo: str | None = None, campaigns=(),
                        order: int = 1000, replace: bool = False) -> Experiment:
    """Register an experiment (one call per ``palpsim/experiments/<name>/__init__.py``).

    Args:
        name: the experiment's name (letters, digits, ``_``).
        title: one line (paper, what it shows).
        trial_modules: modules that register its trial kinds.
        report: module with ``write_report(campaign_dir, out_dir) -> dict``.
        report_kinds: trial kinds whose campaigns ``palpsim report`` sends to ``report``.
        bench: ``{command: (module, one-line help)}`` added to ``palpsim bench``.
        demo: ``"module:attribute"`` of its :class:`DemoPart` (None: not in the demo).
        campaigns: its campaign files, relative to the data root (``scenes/``, ``examples/``).
        order: position in listings and in the demo's run order (a demo campaign may read
            an earlier experiment's, e.g. training data).
        replace: allow re-registering a name.
    """
    from ..errors import ConfigError

    if not name or not name.replace("_", "").isalnum():
        raise ConfigError("experiment.name", name, "letters, digits and '_'")
    if name in _EXPERIMENTS and not replace:
        raise ConfigError("experiment.name", name, "a name not registered yet (or replace=True)")
    for k in report_kinds:
        for e in _EXPERIMENTS.values():
            if e.name != name and k in e.report_kinds:
                raise ConfigError(f"experiment {name}: report_kinds", k, f"a kind no other experiment reports ({e.name})")
    exp = Experiment(name, title, tuple(trial_modules), report, tuple(report_kinds), dict(bench or {}), demo,
                     tuple(campaigns), int(order), package=f"{__name__}.{name}")
    _EXPERIMENTS[name] = exp
    return exp


def experiments() -> dict[str, Experiment]:
    """The registered experiments by ``order``: the packages in this folder (each registers
    itself on import), then the ``palpsim.experiments`` entry points."""
    global _loaded
    if not _loaded:
        _loaded = True
        for m in pkgutil.iter_modules(__path__):
            if m.ispkg:
                importlib.import_module(f"{__name__}.{m.name}")
        from importlib.metadata import entry_points

        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                ep.load()
            except Exception as exc:  # a broken plugin must not break every command
                import warnings

                warnings.warn(f"palpsim experiment entry point {ep.name!r} failed to load: {exc}", stacklevel=2)
    return dict(sorted(_EXPERIMENTS.items(), key=lambda kv: (kv[1].order, kv[0])))


def get_experiment(name: str) -> Experiment:
    from ..errors import ConfigError

    ex = experiments()
    if name not in ex:
        raise ConfigError("experiment", name, f"one of {', '.join(ex)}")
    return ex[name]


def report_for_kind(kind: str) -> Experiment | None:
    """The experiment whose report reads campaigns of trial kind ``kind``."""
    for e in experiments().values():
        if kind in e.report_kinds:
            return e
    return None


def bench_commands() -> dict[str, tuple[str, str]]:
    """``palpsim bench`` commands the experiments add: name -> (module, help)."""
    out: dict[str, tuple[str, str]] = {}
    for e in experiments().values():
        out.update(e.bench)
    return out


def load_trial_modules() -> None:
    """Import every experiment's trial kind modules (registers the kinds)."""
    for e in experiments().values():
        for m in e.trial_modules:
            importlib.import_module(m)
