"""Global palpation: find the nodules of a phantom with a planner of probe sites.

``layout``: seeded nodule layouts within stated ranges (or given explicitly);
``planners``: the :class:`Planner` interface, a raster baseline and GP level-set sampling;
``metrics``: stiffness map, detected nodules, cell sensitivity/specificity, per-nodule
detection and localisation error.
"""

from .layout import LayoutRanges, layout_phantom, nodules_from_dicts, sample_layout
from .metrics import Detection, detect, evaluate, reference_mask, stiffness_map, truth_mask
from .planners import (PLANNERS, GPPlanner, Planner, Probe, RasterPlanner, Region, make_planner, raster_sites,
                       register_planner)

__all__ = ["LayoutRanges", "sample_layout", "layout_phantom", "nodules_from_dicts", "Detection", "detect",
           "evaluate", "reference_mask", "stiffness_map", "truth_mask", "PLANNERS", "GPPlanner", "Planner", "Probe", "RasterPlanner",
           "Region", "make_planner", "raster_sites", "register_planner"]
