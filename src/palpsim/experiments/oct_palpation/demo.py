"""The OCT palpation's part of ``palpsim demo`` (docs/oct_palpation.md): its own training on the
arm rig, 1.5 mm off the palpation spots, then the same trials driven by the OCT estimate and by
the Nano17 side by side."""

from __future__ import annotations

from .. import DemoPart

SIZES = {
    "small": {"octp_training_sites": ["none", "d9"], "octp_duration_s": 1.5,
              "octp_cases": [("none", "static", "oct"), ("none", "static", "ft"), ("none", "combined", "oct"),
                             ("none", "combined", "ft"), ("d9", "combined", "oct"), ("d9", "combined", "ft")]},
    "full": {"octp_training_sites": ["none", "d6", "d9", "d12"], "octp_duration_s": 6.0,
             "octp_cases": [(loc, st, src) for loc, st in (("none", "static"), ("none", "combined"), ("d9", "combined"))
                            for src in ("oct", "ft")]},
}


def campaigns(z: dict, rec: dict, toml) -> dict[str, str]:
    octp = {"mesh_size_mm": 1.5, "contact_radius_mm": 6.0, "friction": 0.5, "viscoelastic": True, "pattern": "oct32"}
    cases = [{"location": a, "strategy": b, "force_source": c} for a, b, c in z["octp_cases"]]
    return {
        "demo_oct_palpation_training": toml(
            "demo_oct_palpation_training", "arm_oct_training",
            "arm rig OCT step-down: features C + Nano17 labels for the OCT-driven AR palpation",
            {**octp, "site_dy_mm": 1.5, "oct_offset_y_mm": 6.0, "oct_top_mm": 0.3},
            {"location": z["octp_training_sites"]}, {"ft": True, "ground_truth": True, "features": True}),
        "demo_oct_palpation": toml(
            "demo_oct_palpation", "oct_ar_palpation", "AR palpation on the OCT force estimate vs on the Nano17",
            {**octp, "training": "../demo_oct_palpation_training/manifest.json", "duration_s": z["octp_duration_s"],
             "period_ms": 20.0}, {"case": cases}, rec),
    }


def _report(d, o, z: dict, seed: int) -> dict:
    from .report import write_report

    return write_report(d, o)


DEMO = DemoPart(SIZES, campaigns, reports={"demo_oct_palpation": _report})
