"""Campaign reports (`palpsim report DIR`): one module per paper trial kind, see
:func:`palpsim.report.cli.reports` (from :mod:`palpsim.experiments`)."""
