"""One loader of campaign datasets: :meth:`Dataset.from_campaign`.

Every reader of a campaign's results (the reports, the closed loop's and the OCT
palpation's training data, the GRNN bench) goes through it: it reads each trial file once
(``trials/*.h5``, in file-name order, the order the earlier loaders used) and re-validates
each trial's parameters through its kind's params model, so a reader gets typed,
range-checked parameters with the kind's defaults filled in (``record.model``), not a raw
dict whose missing keys each reader had to default on its own.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from ..errors import ConfigError
from .store import INDEX, MANIFEST, TRIALS_DIR, TrialData, read_manifest, read_trial

__all__ = ["Dataset", "TrialRecord"]


@dataclass(frozen=True)
class TrialRecord:
    """One trial of a campaign as read back.

    Attributes:
        file: the trial's HDF5 file.
        data: what :func:`palpsim.campaign.store.read_trial` read (attributes, raw params with
            ``case`` merged, arrays, units, summary scalars).
        model: the parameters validated by the kind's params model (None for a failed trial
            whose parameters do not validate; its ``validation_error`` says why).
    """

    file: Path
    data: TrialData
    model: BaseModel | None
    validation_error: str = ""

    @property
    def trial_id(self) -> str:
        return str(self.data.attrs.get("trial_id", self.file.stem))

    @property
    def kind(self) -> str:
        return str(self.data.attrs.get("kind", ""))

    @property
    def status(self) -> str:
        return self.data.status

    @property
    def ok(self) -> bool:
        return self.data.status == "ok"

    @property
    def attrs(self) -> dict[str, Any]:
        return self.data.attrs

    @property
    def params(self) -> dict[str, Any]:
        """The raw parameters as stored (``case`` merged in)."""
        return self.data.params

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        return self.data.arrays

    @property
    def units(self) -> dict[str, str]:
        return self.data.units

    @property
    def summary(self) -> dict[str, tuple[float, str]]:
        return self.data.summary


@dataclass(frozen=True)
class Dataset:
    """The trials of one campaign directory (see :meth:`from_campaign`)."""

    path: Path
    manifest: dict
    trials: tuple[TrialRecord, ...] = field(default_factory=tuple)

    def __iter__(self) -> Iterator[TrialRecord]:
        return iter(self.trials)

    def __len__(self) -> int:
        return len(self.trials)

    def ok(self) -> list[TrialRecord]:
        """The trials that completed (status ``ok``)."""
        return [t for t in self.trials if t.ok]

    @property
    def kinds(self) -> set[str]:
        return {t.kind for t in self.trials}

    @classmethod
    def from_campaign(cls, path: str | Path, kind: str | tuple[str, ...] | None = None) -> "Dataset":
        """Read a campaign output directory (or its ``manifest.json``).

        Args:
            path: the directory ``campaign run --out`` wrote (``manifest.json``, ``trials/``),
                or the manifest itself.
            kind: keep only trials of this kind (or kinds); None keeps all. A trial file
                without a ``kind`` attribute takes the manifest's kind, else ``kind`` when one
                is named.

        Each trial's parameters are validated through its kind's params model (the kinds the
        manifest's ``imports`` name are imported first). Paths in the parameters
        (``ExistingFile``) resolve against the campaign file's folder as at run time, or the
        campaign directory when that file is gone. A completed trial whose parameters no
        longer validate is an error naming the trial and the field.
        """
        from .trials import get_trial_kind, load_kind_modules

        d = Path(path).expanduser()
        if d.suffix == ".json" and d.name == MANIFEST:
            d = d.parent
        tdir = d / TRIALS_DIR
        if not tdir.is_dir():
            raise ConfigError("campaign", str(path), f"a campaign output directory (with {MANIFEST} and {TRIALS_DIR}/)")
        manifest = read_manifest(d) if (d / MANIFEST).is_file() else {}
        cfg = manifest.get("config") or {}
        load_kind_modules(tuple(cfg.get("imports") or ()), field_name="manifest.config.imports")
        cfile = manifest.get("config_file")
        base = Path(cfile).parent if cfile and Path(cfile).is_file() else d
        kinds = None if kind is None else ({kind} if isinstance(kind, str) else set(kind))
        out = []
        for f in sorted(tdir.glob("*.h5")):
            td = read_trial(f)
            k = str(td.attrs.get("kind") or manifest.get("kind") or (kind if isinstance(kind, str) else ""))
            if kinds is not None and k not in kinds:
                continue
            raw = json.loads(td.attrs["params"]) if td.attrs.get("params") else {}
            model, err = None, ""
            try:
                model = get_trial_kind(k, field_name=f"{f.name}: kind").params_model.model_validate(
                    raw, context={"base_dir": str(base)})
            except ValidationError as exc:
                err = "; ".join(f"{'.'.join(str(x) for x in e['loc']) or '(params)'}: {e['msg']}" for e in exc.errors())
                if td.status == "ok":
                    raise ConfigError(f"{f.name}: params", raw, f"parameters of kind {k!r} ({err})") from None
            out.append(TrialRecord(f, td, model, err))
        return cls(d, manifest, tuple(out))

    def index_file(self) -> Path:
        return self.path / INDEX
