"""Force-regulated indentation on the OCT/GRNN estimate alone (seed 000 rig, beyond the paper)."""

from .. import register_experiment

EXPERIMENT = register_experiment(
    "closed_loop", "closed-loop indentation on the OCT force estimate (seed 000 rig; its GRNN trains on an otte2016 campaign)",
    trial_modules=("palpsim.experiments.closed_loop.trial",),
    report="palpsim.experiments.closed_loop.report", report_kinds=("closed_loop_indentation",),
    demo="palpsim.experiments.closed_loop.demo:DEMO",
    order=30,
)
