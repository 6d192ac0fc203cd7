"""Campaign reports (`palpsim report DIR`): the command (:mod:`.cli`), which finds each trial
kind's report in :mod:`palpsim.experiments` (``palpsim.experiments.<name>.report``);
``global_palpation``'s report still lives here, the other ``palpsim.report.<name>`` are
aliases of the experiments' modules."""
