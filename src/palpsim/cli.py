"""`palpsim` command line.

Commands are grouped (`bench`, `scene`, `campaign`, `report`, `demo`). Each command
lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``;
this file only maps names to modules, and imports just the module that runs, so
`palpsim --version` stays fast and one broken command cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from . import __version__

__all__ = ["main", "COMMANDS"]

# group -> command -> (module, one-line help). A group with a single command
# named "" runs directly (e.g. `palpsim demo`). The experiments add their bench commands
# (palpsim.experiments: `bench grnn`, `bench palpation`, ...), see commands().
COMMANDS: dict[str, dict[str, tuple[str, str]]] = {
    "bench": {
        "hertz": ("palpsim.bench.hertz", "FE sphere indentation vs Hertz x Dimitriadis, through MuJoCo"),
        "contact": ("palpsim.bench.contact", "time per coupled physics step, held indentation + 22.3 Hz lateral"),
        "contact-physics": ("palpsim.bench.contact_physics", "deformed-configuration contact checks (issue 13): deep, sliding, nodule, capsule"),
        "oct": ("palpsim.bench.oct", "OCT emulator speed and physics checks"),
        "campaign": ("palpsim.bench.campaign", "campaign throughput with 1 and 2 workers"),
    },
    "scene": {
        "list": ("palpsim.scene_cli", "list the scenes"),
        "check": ("palpsim.scene_cli", "compile and step scenes, report sizes and warnings"),
        "view": ("palpsim.scene_cli", "open a scene in the MuJoCo viewer (needs a display)"),
    },
    "campaign": {
        "validate": ("palpsim.campaign.cli", "validate a campaign TOML file"),
        "plan": ("palpsim.campaign.cli", "expand a campaign into trials, estimate time and disk"),
        "run": ("palpsim.campaign.cli", "run a campaign (local processes or Dask)"),
        "summary": ("palpsim.campaign.cli", "print a campaign's trial index"),
    },
    "examples": {
        "list": ("palpsim.examples_cli", "list the campaign files shipped with palpsim"),
        "copy": ("palpsim.examples_cli", "copy the shipped campaign files and examples into a folder"),
    },
    "report": {"": ("palpsim.report.cli", "write figures, report.md and summary.json for a campaign")},
    "demo": {"": ("palpsim.demo", "small end-to-end campaign with report and Rerun recording")},
}


def commands() -> dict[str, dict[str, tuple[str, str]]]:
    """:data:`COMMANDS` with the experiments' bench commands (their packages hold only names)."""
    from .experiments import bench_commands

    out = {g: dict(c) for g, c in COMMANDS.items()}
    for name, entry in bench_commands().items():
        if name in out["bench"]:
            raise ValueError(f"bench command {name!r} of an experiment clashes with a built-in one")
        out["bench"][name] = entry
    return out


def _top_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="palpsim", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"palpsim {__version__}")
    lines = []
    for group, cmds in commands().items():
        for name, (_, help_) in cmds.items():
            lines.append(f"  {(group + ' ' + name).strip():<20} {help_}")
    p.epilog = "commands:\n" + "\n".join(lines)
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("group", choices=list(COMMANDS), help="command group")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0].startswith("-"):
        top.parse_args(argv or ["--help"])
        return 0
    group, rest = argv[0], argv[1:]
    if group not in COMMANDS:
        top.error(f"unknown command group {group!r}; choose from {', '.join(COMMANDS)}")
    cmds = commands()[group] if group == "bench" else COMMANDS[group]
    if "" in cmds:
        name = ""
    else:
        if not rest or rest[0] in ("-h", "--help"):
            print(f"usage: palpsim {group} {{{','.join(cmds)}}} ...\n")
            for n, (_, h) in cmds.items():
                print(f"  {n:<12} {h}")
            return 0
        name, rest = rest[0], rest[1:]
        if name not in cmds:
            print(f"palpsim {group}: unknown command {name!r}; choose from {', '.join(cmds)}", file=sys.stderr)
            return 2
    module_name, help_ = cmds[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("palpsim"):
            print(f"palpsim {group} {name}: not available in this version ({exc.name} missing)", file=sys.stderr)
            return 2
        raise
    parser = argparse.ArgumentParser(prog=f"palpsim {group} {name}".strip(), description=help_)
    if name:
        module.add_arguments(parser, name) if _takes_name(module) else module.add_arguments(parser)
    else:
        module.add_arguments(parser)
    args = parser.parse_args(rest)
    args.command = name
    from .errors import ConfigError

    try:
        return int(module.run(args) or 0)
    except ConfigError as exc:
        print(f"palpsim {group} {name}: error: {exc}".replace("  ", " "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _takes_name(module) -> bool:
    import inspect

    return len(inspect.signature(module.add_arguments).parameters) >= 2


if __name__ == "__main__":
    raise SystemExit(main())
