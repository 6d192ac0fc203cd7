"""Old import path of :mod:`palpsim.experiments.konstantinova2017.bench` (`palpsim bench palpation`, moved into
the experiment's package: docs/experiments.md). This name *is* that module."""

import sys

from ..experiments.konstantinova2017 import bench as _module

sys.modules[__name__] = _module
