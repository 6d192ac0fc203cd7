"""`palpsim report DIR`: figures, report.md and summary.json for a campaign directory.

Dispatches on the trial kind in the campaign's manifest: :data:`REPORTS` maps a kind to
the module that writes its report (a module exposing ``write_report(campaign_dir,
out_dir) -> dict``). Add a kind by adding one entry.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from ..errors import make_output_dir

__all__ = ["REPORTS", "add_arguments", "run", "campaign_kind"]

REPORTS: dict[str, str] = {
    "konstantinova2017_palpation": "palpsim.report.konstantinova2017",
    "otte2016_pose_set": "palpsim.report.otte2016",
    "closed_loop_indentation": "palpsim.report.closed_loop",
    "global_palpation": "palpsim.report.global_palpation",
    "oct_ar_palpation": "palpsim.report.oct_palpation",
}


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
    if kind not in REPORTS:
        print(f"palpsim report: no report for trial kind {kind!r}; known: {', '.join(sorted(REPORTS))}", file=sys.stderr)
        return 2
    mod = importlib.import_module(REPORTS[kind])
    out = make_output_dir("--out", Path(args.out) if args.out else d / "report")
    summary = mod.write_report(d, out)
    if isinstance(summary, dict) and summary.get("table_md"):
        print(summary["table_md"])  # paper | simulation, every row
    print(f"report written to {out}")
    return 0
