"""AR palpation driven by the OCT force estimate on the arm rig (seed 001 rig, beyond the paper)."""

from .. import register_experiment

EXPERIMENT = register_experiment(
    "oct_palpation", "AR palpation on the OCT/GRNN force estimate next to the Nano17 (seed 001 rig, own training campaign)",
    trial_modules=("palpsim.experiments.oct_palpation.trial",),
    report="palpsim.experiments.oct_palpation.report", report_kinds=("oct_ar_palpation",),
    demo="palpsim.experiments.oct_palpation.demo:DEMO",
    campaigns=("examples/campaigns/oct_palpation_training.toml", "examples/campaigns/oct_palpation.toml"),
    order=40,
)
