"""`palpsim report DIR`: figures, report.md and summary.json for a campaign directory.

Dispatches on the trial kind in the campaign's manifest to the experiment that reports
on it (:func:`palpsim.experiments.report_for_kind`; its report module exposes
``write_report(campaign_dir, out_dir) -> dict``). A new experiment registers its report in
its own package (docs/experiments.md); nothing is listed here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from ..errors import make_output_dir

__all__ = ["reports", "add_arguments", "run", "campaign_kind"]


def reports() -> dict[str, str]:
    """Trial kind -> report module, from the experiments registry."""
    from ..experiments import experiments

    return {k: e.report for e in experiments().values() if e.report for k in e.report_kinds}


def add_arguments(parser: argparse.ArgumentParser, command: str = "") -> None:
    parser.add_argument("dir", help="campaign output directory (with manifest.json)")
    parser.add_argument("--out", default=None, help="report directory (default DIR/report)")


def campaign_kind(campaign_dir: str | Path) -> str:
    """The trial kind of the campaign in ``campaign_dir`` (from its manifest)."""
    from ..campaign.store import read_manifest

    m = read_manifest(campaign_dir)
    kind = m.get("kind") or m.get("trial") or (m.get("config") or {}).get("trial")
    if not kind:
        raise KeyError("manifest.json has no trial kind ('kind', 'trial' or 'config.trial')")
    return str(kind)


def run(args) -> int:
    d = Path(args.dir)
    if not (d / "manifest.json").is_file():
        print(f"palpsim report: {d} holds no campaign (no manifest.json)", file=sys.stderr)
        return 2
    try:
        kind = campaign_kind(d)
    except (KeyError, ValueError) as exc:
        print(f"palpsim report: {exc}", file=sys.stderr)
        return 2
    known = reports()
    if kind not in known:
        print(f"palpsim report: no report for trial kind {kind!r}; known: {', '.join(sorted(known))}", file=sys.stderr)
        return 2
    mod = importlib.import_module(known[kind])
    out = make_output_dir("--out", Path(args.out) if args.out else d / "report")
    summary = mod.write_report(d, out)
    if isinstance(summary, dict) and summary.get("table_md"):
        print(summary["table_md"])  # paper | simulation, every row
    print(f"report written to {out}")
    return 0
