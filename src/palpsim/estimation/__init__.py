"""Force estimation from OCT deformation (Otte et al. 2016, seed 000).

The estimator sees only what the real one sees: OCT volumes (``pipeline``) and the Nano43
force as the label (``validation``); never the simulator's ground-truth geometry.

* :mod:`.pipeline` — MIP, tip segmentation and tracking, ROI, surface segmentation, features.
* :mod:`.grnn` — generalized regression neural network (Specht 1991).
* :mod:`.validation` — RRSV spread search, per-modulus RRSV, leave-one-group-out.
* :mod:`.data` — design-matrix files and a seeded synthetic stand-in.
"""

from .data import Dataset, load_dataset, synthetic_dataset
from .grnn import GRNNModel, fit_grnn, grnn_predict, grnn_predict_d2, sq_distances, zscore_fit
from .pipeline import (
    FEATURE_SETS,
    Roi,
    SequenceFeatures,
    TipDetection,
    TipTemplate,
    elevation,
    extract_roi,
    features,
    fill_invalid,
    make_template,
    mip,
    n_features,
    otsu_threshold,
    process_sequence,
    process_sequences,
    roi_in_front,
    segment_surface,
    segment_tip,
    smooth_mip,
    smooth_surface,
    surface_normals,
    track_tip,
)
from .validation import (
    SPREADS,
    HoldoutResult,
    RRSVResult,
    group_splits,
    leave_one_group_out,
    leave_one_modulus_out,
    leave_one_trajectory_out,
    rrsv,
    rrsv_masks,
    rrsv_per_modulus,
    scale_fields,
    spread_search,
)

__all__ = [
    "Dataset", "load_dataset", "synthetic_dataset",
    "GRNNModel", "fit_grnn", "grnn_predict", "grnn_predict_d2", "sq_distances", "zscore_fit",
    "FEATURE_SETS", "Roi", "SequenceFeatures", "TipDetection", "TipTemplate", "elevation",
    "extract_roi", "features", "fill_invalid", "make_template", "mip", "n_features",
    "otsu_threshold", "process_sequence", "process_sequences", "roi_in_front", "segment_surface", "segment_tip",
    "smooth_mip", "smooth_surface", "surface_normals", "track_tip",
    "SPREADS", "HoldoutResult", "RRSVResult", "group_splits", "leave_one_group_out",
    "leave_one_modulus_out", "leave_one_trajectory_out", "rrsv", "rrsv_masks",
    "rrsv_per_modulus", "scale_fields", "spread_search",
]
