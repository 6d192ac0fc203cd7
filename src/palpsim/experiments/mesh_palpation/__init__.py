"""Mesh phantoms: static indentation and seed 001's AR palpation on organ-shaped tissue from surface meshes (beyond the papers)."""

from .. import register_experiment

EXPERIMENT = register_experiment(
    "mesh_palpation", "mesh phantoms: palpation along the surface normal of a kidney-like body with a lobulated nodule (docs/mesh_phantoms.md)",
    trial_modules=("palpsim.experiments.mesh_palpation.trial",),
    report="palpsim.experiments.mesh_palpation.report", report_kinds=("mesh_palpation",),
    campaigns=("examples/campaigns/mesh_palpation.toml", "examples/campaigns/mesh_palpation_small.toml"),
    order=60,
)
