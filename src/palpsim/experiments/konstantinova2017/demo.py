"""The seed 001 part of ``palpsim demo``: a 3 mm nodule and a nodule-free site, static + combined AR."""

from __future__ import annotations

import math

from .. import DemoPart

SIZES = {"small": {"palp_duration_s": 1.5, "palp_friction": 0.0}, "full": {"palp_duration_s": 6.0, "palp_friction": 0.5}}


def campaigns(z: dict, rec: dict, toml) -> dict[str, str]:
    return {"demo_konstantinova2017": toml(
        "demo_konstantinova2017", "konstantinova2017_palpation",
        "seed 001 demo: 3 mm nodule and nodule-free site, static + combined AR, shortened",
        {"duration_s": z["palp_duration_s"], "mesh_size_mm": 1.5, "friction": z["palp_friction"]},
        {"location": ["none", "d3"], "strategy": ["static", "combined"]}, rec)}


def _report(d, o, z: dict, seed: int) -> dict:
    from .report import write_report

    return write_report(d, o)


def detection(campaign_dir) -> dict:
    """Nodule detection of the palpation demo with the F/T force: sensitivity, specificity.

    The threshold rule of :func:`palpsim.experiments.oct_palpation.report.detection` (a combined-AR trial
    is a "nodule" when its mean E exceeds ``NODULE_FACTOR`` x the nodule-free site's static
    E; assumed, the paper's classifier needs >= 2 repetitions per site), which the OCT
    palpation report applies to both force sources."""
    from ..oct_palpation.report import NODULE_FACTOR, collect
    from ..oct_palpation.report import detection as threshold_rule

    rows = collect(campaign_dir, force_source="ft")
    if not any(r["location"] == "none" and r["strategy"] == "static" for r in rows):
        return {"sensitivity": None, "specificity": None, "rule": "no nodule-free static baseline"}
    d = threshold_rule(rows, "ft")

    def rate(v):
        return None if not math.isfinite(v) else float(v)

    return {"sensitivity": rate(d["sensitivity"]), "specificity": rate(d["specificity"]),
            "calls": {t["location"]: t["nodule_predicted"] for t in d["trials"]},
            "E_baseline_none": d["baseline_kPa"] * 1e3,
            "rule": f"combined E_mean > {NODULE_FACTOR} x static E at the nodule-free site", "force_source": "Nano17 (F/T)",
            "oct_force": "see demo_oct_palpation (AR palpation on the OCT estimate, same rule)"}


DEMO = DemoPart(SIZES, campaigns, reports={"demo_konstantinova2017": _report},
                extras={"demo_konstantinova2017": lambda d: ("detection", detection(d))})
