"""Campaign files: typed models, validation with field-named errors, expansion into trials.

A campaign file (TOML) holds::

    name = "smoke"                 # letters, digits, '_', '-', '.'
    seed = 20240501                # campaign seed, 0 <= seed < 2**63
    trial = "hertz_analytic"       # a registered trial kind
    repetitions = 2                # each sweep point run this many times (own seed each)
    imports = []                   # extra modules that register trial kinds
    description = "..."

    [base]                         # parameters of the trial kind (its model validates them)
    radius_mm = 4.0

    [sweep]                        # axes: parameter (dotted path for nested tables) -> values
    E_kpa = [18.1, 38.0, 82.7]     # cartesian product of all axes
    depth_mm = [1.0, 2.0]

    [record]                       # what each trial file keeps
    ft = true

Every problem is reported at once, one line each, as ``path = value: allowed ...``
(``sweep.E_kpa[2] = -5.0: allowed > 0``) inside a :class:`CampaignConfigError`, a
:class:`palpsim.errors.ConfigError`.
"""

from __future__ import annotations

import itertools
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, ValidationInfo

from ..errors import ConfigError
from .seeding import canonical_json, identity_hash, trial_id, trial_seed
from .trials import TrialKind, get_trial_kind, load_kind_modules

__all__ = [
    "RecordSpec",
    "CampaignSpec",
    "Campaign",
    "TrialSpec",
    "Issue",
    "CampaignConfigError",
    "ExistingFile",
    "load_campaign",
    "campaign_from_dict",
    "format_validation_error",
]


# ----------------------------------------------------------------------------- errors
@dataclass(frozen=True)
class Issue:
    """One problem in a campaign file."""

    field: str
    value: Any
    allowed: str
    missing: bool = False

    def __str__(self) -> str:
        if self.missing:
            return f"{self.field}: missing; allowed {self.allowed}"
        return f"{self.field} = {_show(self.value)}: allowed {self.allowed}"


def _show(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


class CampaignConfigError(ConfigError):
    """A campaign file has one or more problems (:attr:`issues`, one line each in the message)."""

    def __init__(self, issues: list[Issue], source: str = "campaign"):
        issues = list({str(i): i for i in issues}.values()) or [Issue(source, None, "a valid campaign")]
        self.issues = issues
        self.field, self.value, self.allowed = issues[0].field, issues[0].value, issues[0].allowed
        head = f"{len(issues)} problem{'s' if len(issues) > 1 else ''} in {source}:"
        ValueError.__init__(self, head + "".join(f"\n  {i}" for i in issues))


def _loc_str(loc: Iterable) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _loc_suffix(loc: Iterable) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc)


def _model_at(model: type | None, loc: tuple) -> type[BaseModel] | None:
    """The pydantic model class reached by following ``loc`` from ``model`` (None if not a model)."""
    for part in loc:
        if model is None:
            return None
        if isinstance(part, int):
            continue
        f = getattr(model, "model_fields", {}).get(part)
        if f is None:
            return None
        model = _find_model(f.annotation)
    return model


def _find_model(ann) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in typing.get_args(ann):
        m = _find_model(a)
        if m is not None:
            return m
    return None


_CMP = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", ">="), "less_than": ("lt", "<"),
        "less_than_equal": ("le", "<=")}


def _allowed(err: dict, model: type[BaseModel] | None) -> str:
    t, ctx, msg = err["type"], err.get("ctx") or {}, err["msg"]
    if t == "missing":
        return "a value (required)"
    if t == "extra_forbidden":
        m = _model_at(model, tuple(err["loc"][:-1]))
        keys = ", ".join(m.model_fields) if m is not None else ""
        return f"no unknown keys; known keys: {keys}" if keys else "no unknown keys"
    if t in _CMP:
        k, op = _CMP[t]
        v = ctx[k]
        return f"{op} {v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{op} {v}"
    for prefix in ("Input should be ", "Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            return msg[len(prefix):]
    return msg[0].lower() + msg[1:] if msg else t


def format_validation_error(exc: ValidationError, model: type[BaseModel] | None, locate=None) -> list[Issue]:
    """Pydantic errors -> :class:`Issue` lines. ``locate(loc) -> (field, value)`` maps locations."""
    issues = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        field_, value = locate(loc, err) if locate else (_loc_str(loc), err.get("input"))
        missing = err["type"] == "missing"
        issues.append(Issue(field_, None if missing else value, _allowed(err, model), missing))
    return issues


# ----------------------------------------------------------------------------- path fields
def _check_existing_file(v: str, info: ValidationInfo) -> str:
    base = Path((info.context or {}).get("base_dir", "."))
    p = Path(v).expanduser()
    p = p if p.is_absolute() else base / p
    if not p.is_file():
        raise ValueError(f"an existing file (relative paths start at the campaign file's folder; not found: {p})")
    return v


#: A parameter that names a file: checked to exist at validation time, relative to the
#: campaign file's folder; kept as written (so seeds do not depend on where the campaign
#: lives) and resolved at run time with ``ctx.resolve_path``.
ExistingFile = Annotated[str, AfterValidator(_check_existing_file)]


# ----------------------------------------------------------------------------- models
class RecordSpec(BaseModel):
    """What each trial file keeps (``[record]``). Arrays are grouped by their first path segment."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    ft: bool = Field(True, description="force/torque time series (/ft)")
    poses: bool = Field(True, description="robot and tool poses (/poses)")
    ground_truth: bool = Field(True, description="true contact force, depth (/ground_truth)")
    controller: bool = Field(True, description="controller state and commands (/controller)")
    estimator: bool = Field(True, description="estimator outputs (/estimator)")
    features: bool = Field(True, description="derived features, e.g. OCT features (/features)")
    oct_bscans: bool = Field(False, description="OCT B-scans (/oct/bscans)")
    oct_volumes: bool = Field(False, description="OCT volumes (/oct/volumes), chunked and compressed")
    compression: Literal["gzip", "lzf", "none"] = "gzip"
    compression_level: int = Field(4, ge=0, le=9, description="gzip level")

    def keeps(self, path: str, record: str | None = None) -> bool:
        """Whether an array at ``path`` (or with explicit switch ``record``) is stored."""
        if record is None:
            top = path.split("/")[0]
            if top == "oct":
                record = "oct_volumes" if path.startswith("oct/volume") else "oct_bscans"
            else:
                record = top
        return bool(getattr(self, record, True)) if record in type(self).model_fields else True


_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$"


class CampaignSpec(BaseModel):
    """The top level of a campaign file (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    name: str = Field(pattern=_NAME, max_length=100)
    seed: int = Field(ge=0, lt=2**63)
    trial: str = Field(min_length=1)
    description: str = ""
    repetitions: int = Field(1, ge=1, le=100_000)
    imports: list[str] = Field(default_factory=list)
    base: dict[str, Any] = Field(default_factory=dict)
    sweep: dict[str, Any] = Field(default_factory=dict)
    record: RecordSpec = Field(default_factory=RecordSpec)


@dataclass(frozen=True)
class TrialSpec:
    """One expanded trial.

    Attributes:
        index: position in the expanded list (display and file order only; not in the seed).
        trial_id: ``t`` + 12 hex digits of the identity hash.
        seed: from the campaign seed and the identity (:mod:`palpsim.campaign.seeding`).
        repetition: 0-based repetition index.
        point: sweep axis -> value of this trial.
        params: the kind's parameters as given (base merged with the point), JSON-able.
        identity: what the seed and id hash: kind, non-default parameters, repetition.
    """

    index: int
    trial_id: str
    seed: int
    repetition: int
    point: dict[str, Any]
    params: dict[str, Any]
    identity: dict[str, Any]


@dataclass
class Campaign:
    """A validated campaign: the spec, the kind, and the expanded trials."""

    spec: CampaignSpec
    kind: TrialKind
    axes: dict[str, list]
    trials: list[TrialSpec]
    base_dir: Path
    path: Path | None = None
    text: str = ""
    config: dict = field(default_factory=dict)

    @property
    def config_hash(self) -> str:
        """SHA-256 of the canonical JSON of the validated spec (comments and layout do not count)."""
        return identity_hash(self.spec.model_dump(mode="json"))

    def validated_params(self, t: TrialSpec):
        return self.kind.params_model.model_validate(t.params, context={"base_dir": str(self.base_dir)})


# ----------------------------------------------------------------------------- expansion
def _flatten_sweep(sweep: dict, prefix: str = "") -> tuple[dict[str, list], list[Issue]]:
    axes: dict[str, list] = {}
    issues: list[Issue] = []
    for k, v in sweep.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            sub, iss = _flatten_sweep(v, name + ".")
            axes.update(sub)
            issues += iss
        elif isinstance(v, list) and v:
            axes[name] = v
        else:
            issues.append(Issue(f"sweep.{name}", v, "a non-empty list of values (an array in TOML)"))
    return axes, issues


def _set_dotted(d: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    for p in parts[:-1]:
        nxt = d.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
        d[p] = nxt = dict(nxt)
        d = nxt
    d[parts[-1]] = value


def _deepcopy_json(x):
    if isinstance(x, dict):
        return {k: _deepcopy_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_deepcopy_json(v) for v in x]
    return x


def _merged(base: dict, point: dict[str, Any]) -> dict:
    d = _deepcopy_json(base)
    for k, v in point.items():
        _set_dotted(d, k, _deepcopy_json(v))
    return d


def campaign_from_dict(
    data: dict, base_dir: str | Path = ".", source: str = "campaign", path: Path | None = None, text: str = ""
) -> Campaign:
    """Validate a parsed campaign (a TOML document as a dict) and expand its trials.

    Raises:
        CampaignConfigError: naming every bad field, its value and what is allowed.
    """
    base_dir = Path(base_dir).resolve()
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise CampaignConfigError(format_validation_error(exc, CampaignSpec), source) from None
    issues: list[Issue] = []
    try:
        load_kind_modules(spec.imports)
        kind = get_trial_kind(spec.trial)
    except ConfigError as exc:
        raise CampaignConfigError([Issue(exc.field, exc.value, exc.allowed)], source) from None
    model = kind.params_model
    axes, iss = _flatten_sweep(spec.sweep)
    issues += iss
    if issues:
        raise CampaignConfigError(issues, source)

    names = list(axes)
    points = [dict(zip(names, combo)) for combo in itertools.product(*(axes[n] for n in names))]
    combos_idx = list(itertools.product(*(range(len(axes[n])) for n in names)))

    def locate_for(ix: tuple[int, ...]):
        def locate(loc: tuple, err: dict):
            parts = [str(p) for p in loc]
            for k in range(len(parts), 0, -1):
                dotted = ".".join(parts[:k])
                if dotted in axes and all(isinstance(p, str) for p in loc[:k]):
                    i = ix[names.index(dotted)]
                    return f"sweep.{dotted}[{i}]" + _loc_suffix(loc[k:]), err.get("input")
            return "base." + _loc_str(loc), err.get("input")

        return locate

    ctx = {"base_dir": str(base_dir)}
    trials: list[TrialSpec] = []
    seen: dict[str, int] = {}
    n = 0
    for point, ix in zip(points, combos_idx):
        params = _merged(spec.base, point)
        try:
            validated = model.model_validate(params, context=ctx)
        except ValidationError as exc:
            issues += format_validation_error(exc, model, locate_for(ix))
            continue
        non_default = validated.model_dump(mode="json", exclude_defaults=True)
        for rep in range(spec.repetitions):
            identity = {"kind": spec.trial, "params": non_default, "repetition": rep}
            tid = trial_id(identity)
            if tid in seen:
                where = ", ".join(f"sweep.{nm}[{i}]" for nm, i in zip(names, ix)) or "base"
                issues.append(Issue(where, point, f"distinct trials (same parameters as trial {seen[tid]})"))
                break
            seen[tid] = n
            trials.append(TrialSpec(n, tid, trial_seed(spec.seed, identity), rep, point, params, identity))
            n += 1
    if issues:
        raise CampaignConfigError(_missing_hint(issues), source)
    return Campaign(spec, kind, axes, trials, base_dir, path, text, spec.model_dump(mode="json"))


def _missing_hint(issues: list[Issue]) -> list[Issue]:
    # a missing parameter is missing from both tables
    return [Issue(i.field, i.value, i.allowed + "; set it in [base] or [sweep]", True) if i.missing else i for i in issues]


def load_campaign(path: str | Path, base_dir: str | Path | None = None) -> Campaign:
    """Read, validate and expand a campaign TOML file (any problem -> :class:`CampaignConfigError`).

    Relative paths inside it resolve against ``base_dir`` (default: the file's folder)."""
    p = Path(path).expanduser()
    src = str(path)
    if not p.is_file():
        raise CampaignConfigError([Issue("FILE", src, "an existing campaign TOML file (not found)")], src)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignConfigError([Issue("FILE", src, f"a readable UTF-8 text file ({exc})")], src) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignConfigError([Issue("FILE", src, f"valid TOML ({exc})")], src) from None
    base = p.resolve().parent if base_dir is None else Path(base_dir).resolve()
    return campaign_from_dict(data, base, src, p.resolve(), text)


def describe_value(v: Any) -> str:
    """Short text of a sweep value for tables."""
    return v if isinstance(v, str) else canonical_json(v)
