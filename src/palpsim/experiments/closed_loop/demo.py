"""The closed loop's part of ``palpsim demo``: its own training campaign, then the loop.

The closed loop's GRNN trains on its own campaign of the same rig and motion: straight-down
pose sets with their zero-force samples at P0, on the normal force -Fz, with the scalar-depth
feature (issue 14). Measured on the small demo's 10 training sets (110 samples), leave-one-set-
out on the training data alone: features C RMSE 3.9-4.0 mN with a -1.5 mN bias at 8-14 mN
(the loop then held 11.7 mN FE / 11.4 mN Nano43 for 10 mN); the deepest-block depth
(A_depth) RMSE 0.95 mN, bias +0.07 mN. Before issue 14 (rigid rod, no zero samples, |F|
labels, C): ~7 mN at zero deformation, 7.9 mN held with 10 sets.
"""

from __future__ import annotations

from .. import DemoPart

SIZES = {"small": {"cl_duration_s": 1.8, "cl_training_sets": list(range(10)), "cl_n_poses": 10},
         "full": {"cl_duration_s": 3.6, "cl_training_sets": list(range(10)), "cl_n_poses": 10}}


def campaigns(z: dict, rec: dict, toml) -> dict[str, str]:
    return {
        "demo_closed_loop_training": toml(
            "demo_closed_loop_training", "otte2016_pose_set",
            "GRNN training data of the closed loop: seed 000 downwards pose sets on the same rig",
            {"E_kpa": 38.0, "oct": "fast64", "mesh_size_mm": 1.5, "friction": 0.0, "n_poses": z["cl_n_poses"],
             "trajectory": "downwards"},
            {"set_index": z["cl_training_sets"]}, {"ft": True, "ground_truth": True, "features": True}),
        "demo_closed_loop": toml(
            "demo_closed_loop", "closed_loop_indentation", "hold 10 mN on the OCT/GRNN estimate only",
            {"training": "../demo_closed_loop_training/manifest.json", "E_kpa": 38.0, "duration_s": z["cl_duration_s"],
             "mesh_size_mm": 1.5, "features": "A_depth"},
            {"target_force_mN": [10.0]}, rec),
    }


def _report(d, o, z: dict, seed: int) -> dict:
    from .report import write_report

    return write_report(d, o)


DEMO = DemoPart(SIZES, campaigns, reports={"demo_closed_loop": _report})
