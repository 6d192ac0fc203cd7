"""The seed 000 part of ``palpsim demo``: pose sets at 38 kPa with fast64 OCT, and the report."""

from __future__ import annotations

from .. import DemoPart

SIZES = {
    "small": {"otte_trajectories": ["downwards", "left"], "otte_sets": [0, 1], "n_poses": 10, "report_repeats": 50},
    "full": {"otte_trajectories": ["downwards", "forward5", "forward10", "forward15", "left", "right"],
             "otte_sets": [0, 1], "n_poses": 10, "report_repeats": 200},
}


def campaigns(z: dict, rec: dict, toml) -> dict[str, str]:
    return {"demo_otte2016": toml(
        "demo_otte2016", "otte2016_pose_set", "seed 000 demo: 38 kPa, fast64 OCT, 1.5 mm mesh",
        {"E_kpa": 38.0, "oct": "fast64", "mesh_size_mm": 1.5, "friction": 0.0, "n_poses": z["n_poses"]},
        # plain axes, not a `case` table: the reports read params["trajectory"] / ["location"]
        {"trajectory": z["otte_trajectories"], "set_index": z["otte_sets"]}, rec)}


def _report(d, o, z: dict, seed: int) -> dict:
    from .report import write_report

    return write_report(d, o, n_repeats=z["report_repeats"], seed=seed)


DEMO = DemoPart(SIZES, campaigns, reports={"demo_otte2016": _report})
