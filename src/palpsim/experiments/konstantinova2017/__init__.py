"""Seed 001, Konstantinova et al. 2017: autoregressive palpation on the arm rig."""

from .. import register_experiment

EXPERIMENT = register_experiment(
    "konstantinova2017", "Konstantinova et al. 2017 (seed 001): AR palpation with the Nano17 over silicone nodules, arm rig",
    trial_modules=("palpsim.experiments.konstantinova2017.trial",),
    report="palpsim.experiments.konstantinova2017.report", report_kinds=("konstantinova2017_palpation",),
    bench={"palpation": ("palpsim.experiments.konstantinova2017.bench", "wall time of one 55 s AR palpation trial (seed 001)")},
    demo="palpsim.experiments.konstantinova2017.demo:DEMO",
    campaigns=("scenes/konstantinova2017.toml", "scenes/konstantinova2017_reduced.toml"),
    order=20,
)
