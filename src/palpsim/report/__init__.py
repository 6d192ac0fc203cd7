"""Campaign reports (`palpsim report DIR`): one module per paper trial kind, see
:data:`palpsim.report.cli.REPORTS`."""
