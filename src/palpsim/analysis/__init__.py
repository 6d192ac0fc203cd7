"""Analysis of palpation force recordings (seed 001 human-study measures).

- :mod:`.ar_models`: reactive/predictive AR fits, AIC, Wilcoxon order selection, NRMSE.
- :mod:`.demonstrations`: lateral ellipse, dominant frequency, correlations, and a
  seeded synthetic-demonstration generator.
- :mod:`.io`: CSV of F/T samples.
"""

from .ar_models import (
    PAPER_AR_RATE_HZ,
    PAPER_FIT_ACCEPT_PERCENT,
    PAPER_HORIZONS_S,
    PAPER_PREDICTIVE_AR3,
    PAPER_REACTIVE_AR2,
    ARFit,
    OrderSelection,
    aic,
    fit_ar,
    k_step_prediction,
    nrmse_fit,
    select_order,
    simulate_ar,
)
from .demonstrations import (
    PAPER_LATERAL_FREQ_HZ,
    PAPER_MA_SPAN,
    PAPER_MEAN_NORMAL_N,
    ROBOT_LOOP_S,
    Ellipse,
    dominant_frequency,
    fit_ellipse,
    force_correlations,
    moving_average_gain,
    sample_at_ar_rate,
    synthetic_demonstration,
)
from .io import FTRecording, load_ft_csv, save_ft_csv

__all__ = [
    "PAPER_AR_RATE_HZ", "PAPER_FIT_ACCEPT_PERCENT", "PAPER_HORIZONS_S", "PAPER_PREDICTIVE_AR3",
    "PAPER_REACTIVE_AR2", "ARFit", "OrderSelection", "aic", "fit_ar", "k_step_prediction",
    "nrmse_fit", "select_order", "simulate_ar",
    "PAPER_LATERAL_FREQ_HZ", "PAPER_MA_SPAN", "PAPER_MEAN_NORMAL_N", "ROBOT_LOOP_S", "Ellipse",
    "dominant_frequency", "fit_ellipse", "force_correlations", "moving_average_gain",
    "sample_at_ar_rate", "synthetic_demonstration",
    "FTRecording", "load_ft_csv", "save_ft_csv",
]
