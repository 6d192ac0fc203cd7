"""Seed 000, Otte et al. 2016: force estimation from OCT deformation on the hexapod rig."""

from .. import register_experiment

EXPERIMENT = register_experiment(
    "otte2016", "Otte et al. 2016 (seed 000): GRNN force estimation from OCT surface deformation, hexapod rig",
    trial_modules=("palpsim.experiments.otte2016.trial",),
    report="palpsim.experiments.otte2016.report", report_kinds=("otte2016_pose_set",),
    bench={"grnn": ("palpsim.experiments.otte2016.bench", "GRNN spread search with RRSV (seed 000)")},
    demo="palpsim.experiments.otte2016.demo:DEMO",
    campaigns=("scenes/otte2016.toml", "examples/campaigns/otte2016_small.toml"),
    order=10,
)
