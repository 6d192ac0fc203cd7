"""Global palpation: find the nodules of seeded layouts with a raster or GP planner (beyond the papers)."""

from .. import register_experiment

EXPERIMENT = register_experiment(
    "global_palpation", "global palpation: raster and GP level-set planners over seeded nodule layouts (docs/global_palpation.md)",
    trial_modules=("palpsim.experiments.global_palpation.trial",),
    report="palpsim.experiments.global_palpation.report", report_kinds=("global_palpation",),
    campaigns=("examples/campaigns/global_palpation.toml", "examples/campaigns/global_palpation_small.toml"),
    order=50,
)
