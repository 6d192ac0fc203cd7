"""``palpsim campaign validate|plan|run|summary``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..tables import print_table
from .. import jsonio
from ..errors import ConfigError

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    if command in ("validate", "plan", "run"):
        parser.add_argument("file", metavar="FILE", nargs="?", default=None, help="campaign TOML file")
        parser.add_argument("--example", metavar="NAME", default=None,
                            help="a campaign shipped with palpsim instead of FILE (palpsim examples list); "
                                 "relative paths in it resolve against the working directory")
    if command == "plan":
        parser.add_argument("--workers", type=int, default=None, help="workers for the wall-time estimate (default: CPUs)")
        parser.add_argument("--json", action="store_true", help="print the plan as JSON")
        parser.add_argument("--limit", type=int, default=50, help="show at most this many trial rows (0: all)")
    if command == "run":
        from ..viz.rerun import add_rerun_argument

        parser.add_argument("--out", required=True, metavar="DIR", help="output directory (new, or with --resume)")
        parser.add_argument("--workers", type=int, default=None,
                            help="local worker processes (default: CPUs; 0: run in this process)")
        parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                            help="run on a Dask cluster at ADDRESS (tcp://host:8786), or 'local' for a LocalCluster")
        parser.add_argument("--resume", action="store_true", help="run only trials without a complete result file")
        parser.add_argument("--retry-failed", action="store_true", help="with --resume, also rerun failed trials")
        parser.add_argument("--no-progress", action="store_true", help="no progress bar")
        add_rerun_argument(parser)
    if command == "summary":
        parser.add_argument("dir", metavar="DIR", help="campaign output directory")
        parser.add_argument("--json", action="store_true", help="print the index as JSON")
        parser.add_argument("--status", choices=("ok", "failed", "pending"), default=None, help="only these trials")


def _fmt_s(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def _fmt_b(b: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if b < 1000 or unit == "GB":
            return f"{b:.0f} {unit}" if unit == "B" else f"{b:.1f} {unit}"
        b /= 1000
    return f"{b:.1f} TB"


def run(args: argparse.Namespace) -> int:
    if args.command in ("validate", "plan", "run"):
        if (args.file is None) == (args.example is None):
            raise ConfigError("FILE", args.file, "a campaign TOML file, or --example NAME (exactly one)")
    return {"validate": _validate, "plan": _plan, "run": _run, "summary": _summary}[args.command](args)


def _load(args):
    """The campaign of FILE, or of the shipped ``--example`` (paths relative to the cwd)."""
    from .spec import load_campaign

    if args.example is not None:
        from ..assets import example_campaign

        return load_campaign(example_campaign(args.example), base_dir=Path.cwd())
    return load_campaign(args.file)


def _source(args) -> str:
    return args.file if args.example is None else f"--example {args.example}"


def _validate(args) -> int:
    c = _load(args)
    axes = ", ".join(f"{k} x{len(v)}" for k, v in c.axes.items()) or "none"
    print(f"{_source(args)}: OK: campaign {c.spec.name!r}, trial kind {c.spec.trial!r}, {len(c.trials)} trials "
          f"(axes: {axes}; repetitions {c.spec.repetitions}); config sha256 {c.config_hash[:12]}")
    return 0


def _plan(args) -> int:
    from .runner import default_workers
    from .spec import describe_value

    c = _load(args)
    workers = args.workers or default_workers()
    rows, total_s, total_b = [], 0.0, 0.0
    for t in c.trials:
        p = c.validated_params(t)
        s = float(c.kind.estimate_s(p))
        b = float(c.kind.estimate_bytes(p, c.spec.record))
        total_s += s
        total_b += b
        rows.append({"index": t.index, "trial_id": t.trial_id, "repetition": t.repetition, "seed": t.seed,
                     **{a: t.point[a] for a in c.axes}, "est_s": s, "est_bytes": b})
    # Trials are independent: wall time ~ CPU time / workers, bounded below by the longest trial.
    longest = max((r["est_s"] for r in rows), default=0.0)
    wall = max(total_s / max(workers, 1), longest)
    if args.json:
        jsonio.dump({"name": c.spec.name, "kind": c.spec.trial, "n_trials": len(rows), "workers": workers,
                     "est_cpu_s": total_s, "est_wall_s": wall, "est_bytes": total_b, "trials": rows},
                    sys.stdout, indent=2)
        print()
        return 0
    print(f"campaign {c.spec.name!r}: trial kind {c.spec.trial!r} ({c.kind.description})")
    shown = rows if args.limit <= 0 else rows[: args.limit]
    headers = ["#", "trial_id", "rep", "seed", *c.axes, "est_s"]
    print_table(headers, [[r["index"], r["trial_id"], r["repetition"], r["seed"],
                           *(describe_value(r[a]) for a in c.axes), r["est_s"]] for r in shown])
    if len(shown) < len(rows):
        print(f"... {len(rows) - len(shown)} more (--limit 0 shows all)")
    print(f"{len(rows)} trials; estimated CPU time {_fmt_s(total_s)}, wall time ~{_fmt_s(wall)} "
          f"with {workers} worker(s); disk ~{_fmt_b(total_b)}")
    return 0


def _run(args) -> int:
    from .runner import run_campaign
    c = _load(args)
    if args.retry_failed and not args.resume:
        raise ConfigError("--retry-failed", True, "only together with --resume")
    r = run_campaign(c, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                     retry_failed=args.retry_failed, rerun=args.rerun, progress=not args.no_progress)
    line = (f"{c.spec.name}: {r.n_ok} ok, {r.n_failed} failed, {r.n_skipped} already done, "
            f"{r.n_not_run} not run, in {_fmt_s(r.wall_s)} -> {r.out_dir}")
    print(line)
    if r.n_run:
        steal = "" if r.host_steal_pct is None else f"; the host took {r.host_steal_pct:.0f} % of the machine's CPU"
        print(f"  trials' CPU time {_fmt_s(r.trials_cpu_s)} in their workers{steal}")
    for f in r.failures[:10]:
        print(f"  failed {f['trial_id']} (#{f['index']}): {f['reason']}", file=sys.stderr)
    if len(r.failures) > 10:
        print(f"  ... {len(r.failures) - 10} more failures: palpsim campaign summary {r.out_dir} --status failed",
              file=sys.stderr)
    if r.interrupted:
        print(f"interrupted: continue with  palpsim campaign run {_source(args)} --out {args.out} --resume", file=sys.stderr)
        return 130
    return 1 if r.n_failed else 0


def _summary(args) -> int:
    from . import store

    d = Path(args.dir)
    if not (d / store.INDEX).is_file():
        raise ConfigError("DIR", str(d), f"a campaign output directory (no {store.INDEX} in it)")
    rows = store.read_index(d)
    manifest = store.read_manifest(d) if (d / store.MANIFEST).is_file() else {}
    axes = list(manifest.get("axes", {}))
    if args.status:
        rows = [r for r in rows if r["status"] == args.status]
    if args.json:
        jsonio.dump(rows, sys.stdout, indent=2)
        print()
        return 0
    print(f"campaign {manifest.get('name', '?')!r} ({manifest.get('kind', '?')}), {d}")
    reason_w = 60
    print_table(["#", "trial_id", "status", "rep", *axes, "wall_s", "reason"],
                [[r["index"], r["trial_id"], r["status"], r["repetition"], *(r.get(a, "") for a in axes),
                  r["wall_s"], (r["reason"][:reason_w] + "...") if len(r["reason"]) > reason_w else r["reason"]]
                 for r in rows])
    all_rows = store.read_index(d)
    counts = {s: sum(1 for r in all_rows if r["status"] == s) for s in ("ok", "failed", "pending")}
    print(f"{len(all_rows)} trials: {counts['ok']} ok, {counts['failed']} failed, {counts['pending']} pending")
    return 0
