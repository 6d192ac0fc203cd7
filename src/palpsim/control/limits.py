"""The seed 001 depths and limits, declared once.

:class:`PalpationLimits` is the one place the seed 001 palpation numbers are written: the
trial kinds' params models (``konstantinova2017_palpation``, ``oct_ar_palpation``,
``mesh_palpation``, ``arm_oct_training``) take their fields from it (:func:`with_limits`: every
field, in its order, as a base class; :func:`limit_field`: one field),
and the controller and runner dataclasses (:class:`palpsim.control.ar_palpation.ARPalpationConfig`,
:class:`palpsim.control.static_indentation.StaticIndentationConfig`,
:class:`palpsim.control.base.RunnerConfig`, hence the Gymnasium ``Palpation-v0`` core) take
their defaults from :data:`SEED001_LIMITS` (mm -> m at that edge). ``tests/test_one_source.py``
fails if a literal default for one of these fields reappears elsewhere.

Sources: the paper values of Konstantinova et al. 2017 as docs/palpation.md lists them: the
6 mm maximum depth of the probe, the 5 mm static indentation and lateral-only depth. Assumed (the paper gives no number): the first indentation
4 mm, the deepest commanded depth 5.75 mm (one 0.25 mm increment inside the 6 mm limit), the
10 N force limit (below the Nano17 SI-12-0.12 Fz range of 17 N, far above the < 2 N of
palpation).
"""

from __future__ import annotations

import copy
from typing import TypeVar

from pydantic import BaseModel, ConfigDict, Field, create_model
from pydantic.fields import FieldInfo

__all__ = ["PalpationLimits", "SEED001_LIMITS", "limit_field", "with_limits"]

_M = TypeVar("_M", bound=BaseModel)


class PalpationLimits(BaseModel):
    """Seed 001 depths and safety limits (mm / N at the edge)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    first_indentation_mm: float = Field(4.0, gt=0, le=10, description="first indentation depth [mm] (assumed)")
    max_depth_mm: float = Field(5.75, gt=0, le=10, description="deepest commanded depth [mm] (assumed)")
    fixed_depth_mm: float = Field(5.0, gt=0, le=10, description="lateral-only depth [mm] (paper: 5 mm)")
    static_depth_mm: float = Field(5.0, gt=0, le=10, description="static baseline depth [mm] (paper: 5 mm)")
    max_indentation_mm: float = Field(6.0, gt=0, le=10, description="safety limit [mm] (paper: 6 mm)")
    force_limit_N: float = Field(10.0, gt=0, le=17, description="safety force limit [N] (Nano17 Fz range 17 N)")


SEED001_LIMITS = PalpationLimits()
"""The defaults, as values (mm, N)."""


def limit_field(name: str, **changes) -> FieldInfo:
    """A fresh copy of :class:`PalpationLimits`' field ``name`` (default, bounds, description)
    for a params model; ``changes`` replace attributes (e.g. ``description=...``)."""
    if name not in PalpationLimits.model_fields:
        raise KeyError(f"{name!r}: not a field of PalpationLimits ({sorted(PalpationLimits.model_fields)})")
    f = copy.deepcopy(PalpationLimits.model_fields[name])
    for k, v in changes.items():
        setattr(f, k, v)
    return f


def with_limits(base: type[_M], name: str, module: str) -> type[_M]:
    """``base`` plus every field of :class:`PalpationLimits` (its list and order, each a
    :func:`limit_field` copy): the base class of a params model that takes all the seed 001
    depths and limits, so the list of fields is written once, here. ``name``, ``module``:
    the new class's name and module (bind it to that module attribute, so it pickles)."""
    fields = {n: (f.annotation, limit_field(n)) for n, f in PalpationLimits.model_fields.items()}
    return create_model(name, __base__=base, __module__=module, **fields)
