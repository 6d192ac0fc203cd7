"""Old import path of :mod:`palpsim.experiments.otte2016.bench` (`palpsim bench grnn`, moved into
the experiment's package: docs/experiments.md). This name *is* that module."""

import sys

from ..experiments.otte2016 import bench as _module

sys.modules[__name__] = _module
