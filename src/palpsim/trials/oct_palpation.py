"""Old import path of :mod:`palpsim.experiments.oct_palpation.trial` (the oct_palpation experiment's trial, which
moved into its package: docs/experiments.md). This name *is* that module (same objects), so
existing imports and patches keep working; new code imports the experiment's module."""

import sys

from ..experiments.oct_palpation import trial as _module

sys.modules[__name__] = _module
