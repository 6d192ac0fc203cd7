"""`palpsim bench ...` commands: each prints a table, or JSON with --json."""
