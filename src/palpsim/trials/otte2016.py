"""Old import path of :mod:`palpsim.experiments.otte2016.trial` (the otte2016 experiment's trial, which
moved into its package: docs/experiments.md). This name *is* that module (same objects), so
existing imports and patches keep working; new code imports the experiment's module."""

import sys

from ..experiments.otte2016 import trial as _module

sys.modules[__name__] = _module
