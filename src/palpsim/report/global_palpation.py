"""Old import path of :mod:`palpsim.experiments.global_palpation.report` (the global_palpation experiment's report, which
moved into its package: docs/experiments.md). This name *is* that module (same objects), so
existing imports and patches keep working; new code imports the experiment's module."""

import sys

from ..experiments.global_palpation import report as _module

sys.modules[__name__] = _module
