"""``palpsim examples list|copy``: the campaign files shipped with palpsim.

A user without a source checkout has no ``examples/`` or ``scenes/`` folder; the wheel
carries both (:mod:`palpsim.assets`). ``copy DIR`` writes them into ``DIR`` with the
checkout's layout (``DIR/examples/campaigns/*.toml``, ``DIR/scenes/*.toml``,
``DIR/examples/custom_controller.py``), so the README's commands run unchanged from ``DIR``;
``palpsim campaign run --example NAME`` runs one in place.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from .assets import campaign_root, example_campaigns
from .errors import ConfigError, make_output_dir

__all__ = ["add_arguments", "run", "copy_examples"]


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    if command == "copy":
        parser.add_argument("dir", metavar="DIR", help="folder to copy the examples into (created)")
        parser.add_argument("--force", action="store_true", help="overwrite files that exist")


def _first_comment(path: Path) -> str:
    for line in path.read_text(encoding="utf-8").splitlines():
        s = line.strip()
        if s.startswith("#") and len(s) > 1:
            return s.lstrip("# ").strip()
    return ""


def copy_examples(dest: str | Path, force: bool = False) -> list[Path]:
    """Copy the shipped examples into ``dest``; returns the files written. Refuses to
    overwrite an existing file unless ``force``, naming it (nothing is copied then)."""
    root = campaign_root()
    out = make_output_dir("DIR", dest)
    srcs = [p for sub in ("examples", "scenes") for p in sorted((root / sub).rglob("*"))
            if p.is_file() and "__pycache__" not in p.parts]
    targets = [(s, out / s.relative_to(root)) for s in srcs]
    if not force:
        clash = [str(t) for _, t in targets if t.exists()]
        if clash:
            raise ConfigError("DIR", str(dest), f"a folder without these files (or --force): {clash[:3]}")
    for s, t in targets:
        t.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(s, t)
    return [t for _, t in targets]


def run(args: argparse.Namespace) -> int:
    if args.command == "list":
        for name, path in example_campaigns().items():
            print(f"{name:<28} {_first_comment(path)}")
        print(f"\n(run one with: palpsim campaign run --example NAME --out DIR; files in {campaign_root()})")
        return 0
    written = copy_examples(args.dir, force=args.force)
    print(f"copied {len(written)} files to {Path(args.dir).resolve()}", file=sys.stdout)
    return 0
