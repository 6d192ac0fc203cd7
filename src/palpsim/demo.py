"""`palpsim demo`: a small end-to-end run of both papers plus one closed-loop trial.

Every registered experiment with a demo part (:mod:`palpsim.experiments`, ``demo=``)
adds its campaigns, knobs per size and reports; the built-in ones give these campaigns,
written as TOML files into ``OUT/campaigns`` and run by
:func:`palpsim.campaign.run_campaign` into ``OUT/<name>`` (plus the OCT palpation's):

1. ``demo_otte2016`` (seed 000, ``otte2016_pose_set``): hexapod indentation with fast64 OCT
   on the 38 kPa gelatin, a few pose sets, coarse 1.5 mm mesh; its features and Nano43
   labels train the GRNN of step 3;
2. ``demo_konstantinova2017`` (seed 001, ``konstantinova2017_palpation``): AR palpation
   (combined) and the static baseline over the 3 mm nodule (``d3``) and the nodule-free site
   (``none``), shortened (see :data:`SIZES`), at the paper's depths;
3. ``demo_closed_loop`` (``closed_loop_indentation``): reach and hold 10 mN on the OCT/GRNN
   estimate only.

Then ``palpsim report`` of each (``OUT/<name>/report``), one Rerun recording per trial
(``--rerun``, default ``save:OUT/rerun``) plus ``OUT/demo.rrd`` (every trial's stored
signals on one recording, with the default blueprint), ``OUT/summary.json``, and a
summary table on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .errors import ConfigError, make_output_dir
from . import jsonio

__all__ = ["add_arguments", "run", "SIZES", "write_campaigns"]

SEED = 8  # GitHub issue 8


def demo_parts() -> dict:
    """Experiment name -> its :class:`palpsim.experiments.DemoPart`, in the demo's run order."""
    from .experiments import experiments

    return {n: part for n, e in experiments().items() if (part := e.demo_part()) is not None}


def sizes() -> dict[str, dict]:
    """Size -> knobs: every experiment's demo knobs of that size, merged (a knob two
    experiments set must agree). small: what the test runs (2 cores, a few minutes with a
    cold FE cache); full: the default (< 10 min on 2 cores)."""
    out: dict[str, dict] = {}
    for name, part in demo_parts().items():
        for size, knobs in part.sizes.items():
            z = out.setdefault(size, {})
            for k, v in knobs.items():
                if k in z and z[k] != v:
                    raise ValueError(f"demo knob {k!r} of size {size!r}: experiment {name} sets {v!r}, another {z[k]!r}")
                z[k] = v
    return out


SIZES: dict[str, dict] = sizes()


def detection(campaign_dir: Path) -> dict:
    """Nodule detection of the palpation demo with the F/T force (moved to
    :func:`palpsim.experiments.konstantinova2017.demo.detection`)."""
    from .experiments.konstantinova2017.demo import detection as det

    return det(campaign_dir)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .viz.rerun import add_rerun_argument

    parser.add_argument("--out", default="runs/demo", help="output directory (default runs/demo); must not hold a demo")
    parser.add_argument("--size", choices=list(SIZES), default="full", help="small (CI) or full (default)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    add_rerun_argument(parser)
    parser.set_defaults(rerun=None)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _toml(name: str, trial: str, description: str, base: dict, sweep: dict, record: dict) -> str:
    lines = ["# written by `palpsim demo`", f"name = {_toml_value(name)}", f"seed = {SEED}",
             f"trial = {_toml_value(trial)}", f"description = {_toml_value(description)}", "", "[base]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in base.items()]
    lines += ["", "[sweep]"] + [f"{k} = {_toml_value(v)}" for k, v in sweep.items()]
    lines += ["", "[record]"] + [f"{k} = {_toml_value(v)}" for k, v in record.items()]
    return "\n".join(lines) + "\n"


def write_campaigns(out: Path, size: str) -> dict[str, Path]:
    """The campaign files of ``size`` in ``out/campaigns`` (in run order); name -> path."""
    if size not in SIZES:
        raise ConfigError("--size", size, f"one of {', '.join(SIZES)}")
    z = SIZES[size]
    d = out / "campaigns"
    d.mkdir(parents=True, exist_ok=True)
    rec = {"ft": True, "poses": True, "ground_truth": True, "controller": True, "estimator": True, "features": True}
    files: dict[str, str] = {}
    for part in demo_parts().values():  # each experiment's campaigns, in the registry's order
        for name, text in part.campaigns(z, rec, _toml).items():
            if name in files:
                raise ValueError(f"demo campaign {name!r} written by two experiments")
            files[name] = text
    paths = {}
    for name, text in files.items():
        p = d / f"{name}.toml"
        p.write_text(text)
        paths[name] = p
    return paths


def _demo_rrd(path: Path, campaign_dirs: list[Path]) -> int:
    """Every trial's stored F/T, ground-truth, estimator and controller signals on one recording."""
    from .campaign.dataset import Dataset
    from .viz.rerun import RerunSink

    n = 0
    sink = RerunSink("save", str(path)).prepare()
    with sink.open("demo", 0) as rec:
        for cd in campaign_dirs:
            for td in Dataset.from_campaign(cd):
                if td.status != "ok":
                    continue
                rec.trial_index = n
                tag = f"{cd.name}/{td.trial_id}"
                for group in ("ft", "ground_truth", "estimator", "controller"):
                    for key, v in td.arrays.items():
                        parts = key.split("/")
                        if parts[0] != group or parts[-1] == "time" or "iterations" in parts:
                            continue
                        tkey = "/".join(parts[:-1] + ["time"]) if group == "ft" else f"{group}/time"
                        t = td.arrays.get(tkey)
                        if t is None or len(t) != len(v) or getattr(v, "ndim", 0) not in (1, 2) or v.dtype.kind != "f":
                            continue
                        root = {"ft": "sensors/ft"}.get(group, group)
                        rec.log_scalars(f"{root}/{tag}/{'/'.join(parts[1:])}", t, v)
                n += 1
    return n



def run(args) -> int:
    from .campaign import load_campaign, read_index, run_campaign
    from .viz.rerun import parse_rerun_arg

    t0 = time.perf_counter()
    out = Path(args.out).expanduser().resolve()
    if (out / "summary.json").exists():
        raise ConfigError("--out", str(args.out), "a directory without a finished demo (summary.json exists)")
    if args.workers < 0:
        raise ConfigError("--workers", args.workers, ">= 0")
    rerun = args.rerun if args.rerun is not None else f"save:{out / 'rerun'}"
    sink = parse_rerun_arg(rerun)  # ConfigError on a bad value, before any work
    make_output_dir("--out", out)
    z = SIZES[args.size]
    paths = write_campaigns(out, args.size)
    reports, extras = {}, {}
    for part in demo_parts().values():
        reports.update(part.reports)
        extras.update(part.extras)
    summary: dict = {"size": args.size, "out": str(out), "rerun": str(sink), "campaigns": {}}
    rc = 0
    for name, path in paths.items():
        t1 = time.perf_counter()
        camp = load_campaign(path)  # after the previous campaign: the closed loop's training file exists then
        rr = rerun if not sink.enabled or sink.mode != "save" else f"save:{Path(sink.target) / name}"
        rep = run_campaign(camp, out / name, workers=args.workers, rerun=rr, progress=not args.no_progress)
        rows = read_index(out / name)
        entry = {"trials": len(rows), "ok": sum(r["status"] == "ok" for r in rows), "wall_s": time.perf_counter() - t1,
                 "failed": {r["trial_id"]: r["reason"] for r in rows if r["status"] != "ok"}}
        if entry["ok"] < entry["trials"]:
            rc = 1
        try:
            if name in reports:
                entry["report"] = reports[name](out / name, out / name / "report", z, SEED)
        except Exception as exc:  # a report that cannot be made is a demo failure, said in the table
            entry["report_error"] = f"{type(exc).__name__}: {exc}"
            rc = 1
        if name in extras:
            key, value = extras[name](out / name)
            entry[key] = value
        entry["wall_s"] = time.perf_counter() - t1
        summary["campaigns"][name] = entry
        del rep
    if sink.enabled and sink.mode == "save":
        summary["demo_rrd"] = str(out / "demo.rrd")
        summary["demo_rrd_trials"] = _demo_rrd(out / "demo.rrd", [out / n for n in paths])
    summary["wall_s"] = time.perf_counter() - t0
    jsonio.write_json(out / "summary.json", summary)
    print(format_table(summary))
    return rc


def _json_default(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def _g(d: dict, *keys, fmt="{:.2f}"):
    for k in keys:
        if not isinstance(d, dict) or k not in d or d[k] is None:
            return "-"
        d = d[k]
    try:
        return fmt.format(d)
    except (TypeError, ValueError):
        return str(d)


def format_table(summary: dict) -> str:
    """The summary table printed at the end of the demo."""
    c = summary["campaigns"]
    o, k, cl = (c.get(n, {}) for n in ("demo_otte2016", "demo_konstantinova2017", "demo_closed_loop"))
    rows = [("campaign", "trials ok", "wall [s]", "result")]
    rows.append(("demo_otte2016", f"{o.get('ok', 0)}/{o.get('trials', 0)}", f"{o.get('wall_s', 0):.0f}",
                 f"GRNN RMSE (RRSV median) A {_g(o, 'report', 'rmse_mN', 'A')} / B {_g(o, 'report', 'rmse_mN', 'B')} / "
                 f"C {_g(o, 'report', 'rmse_mN', 'C')} mN, spread {_g(o, 'report', 'best_spread')}"))
    rows.append(("demo_konstantinova2017", f"{k.get('ok', 0)}/{k.get('trials', 0)}", f"{k.get('wall_s', 0):.0f}",
                 f"nodule detection with F/T: sensitivity {_g(k, 'detection', 'sensitivity')} specificity "
                 f"{_g(k, 'detection', 'specificity')} (OCT force: demo_oct_palpation)"))
    tr = c.get("demo_closed_loop_training", {})
    rows.append(("demo_closed_loop_training", f"{tr.get('ok', 0)}/{tr.get('trials', 0)}", f"{tr.get('wall_s', 0):.0f}",
                 "closed-loop GRNN training data: downwards pose sets, same rig (no report)"))
    t = (cl.get("report") or {}).get("trials") or [{}]
    rows.append(("demo_closed_loop", f"{cl.get('ok', 0)}/{cl.get('trials', 0)}", f"{cl.get('wall_s', 0):.0f}",
                 f"target {_g(t[0], 'target_mN', fmt='{:.1f}')} mN, hold FE {_g(t[0], 'hold_mean_true_mN')} mN, "
                 f"Nano43 {_g(t[0], 'hold_mean_nano43_mN')} mN, OCT at P0 {_g(t[0], 'estimate_at_p0_mN')} mN, "
                 f"RMSE OCT vs Nano43 {_g(t[0], 'rmse_oct_vs_nano43_mN')} / vs FE {_g(t[0], 'rmse_oct_vs_true_mN')} mN, "
                 f"stop {t[0].get('stop_reason', '-')}"))
    tr = c.get("demo_oct_palpation_training", {})
    rows.append(("demo_oct_palpation_training", f"{tr.get('ok', 0)}/{tr.get('trials', 0)}", f"{tr.get('wall_s', 0):.0f}",
                 "OCT GRNN training data on the arm rig (no report)"))
    op = c.get("demo_oct_palpation", {})
    rep = op.get("report") or {}
    det = rep.get("detection") or {}
    rows.append(("demo_oct_palpation", f"{op.get('ok', 0)}/{op.get('trials', 0)}", f"{op.get('wall_s', 0):.0f}",
                 f"AR palpation on OCT force: RMSE OCT vs Nano17 {_g(rep, 'rmse_oct_vs_ft_mean_N', fmt='{:.3f}')} N; "
                 f"nodule detection OCT sens {_g(det, 'oct', 'sensitivity')} spec {_g(det, 'oct', 'specificity')} | "
                 f"F/T sens {_g(det, 'ft', 'sensitivity')} spec {_g(det, 'ft', 'specificity')}"))
    for n, e in c.items():
        for tid, reason in (e.get("failed") or {}).items():
            rows.append((n, "FAILED", tid, reason[:120]))
        if "report_error" in e:
            rows.append((n, "REPORT", "-", e["report_error"][:120]))
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [" | ".join(r[i].ljust(w[i]) if i < 3 else r[i] for i in range(4)) for r in rows]
    lines.insert(1, "-+-".join("-" * x for x in w) + "-+-" + "-" * 10)
    lines.append(f"total wall time {summary['wall_s']:.0f} s; output {summary['out']}; rerun {summary['rerun']}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    from .cli import main

    sys.exit(main(["demo", *sys.argv[1:]]))
