"""Trial kinds of the paper and project experiments.

Each module registers its kinds with the campaign machinery on import; the experiments
registry (:mod:`palpsim.experiments`, one package per experiment) names the modules, and
:func:`palpsim.campaign.trials.load_kind_modules` imports them. Nothing is listed here.
"""
