"""The old import paths of the trial kinds.

The experiments' trial kinds live in their packages (``palpsim.experiments.<name>.trial``);
``palpsim.trials.<name>`` for otte2016, konstantinova2017, closed_loop, oct_palpation,
mesh_palpation and global_palpation is the same module (an alias kept for existing imports
and campaign files that name it). Each trial module registers its kinds with the campaign
machinery on import; the experiments registry names the modules and
:func:`palpsim.campaign.trials.load_kind_modules` imports them. Nothing is listed here.
"""
