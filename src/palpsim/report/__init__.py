"""Campaign reports (`palpsim report DIR`): the command (:mod:`.cli`), which finds each trial
kind's report in :mod:`palpsim.experiments` (``palpsim.experiments.<name>.report``); the
``palpsim.report.<name>`` modules are aliases of the experiments' modules (old import paths)."""
