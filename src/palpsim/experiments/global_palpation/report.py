"""Report for ``global_palpation`` campaigns: strategies at equal probe budgets, maps.

- a strategies table: per (strategy, budget), over the campaign's layouts, the mean cell
  sensitivity and specificity, per-nodule detection (found / present), the mean localisation
  error of the found nodules [mm], probes, wall time; beside it the published figures the
  issue quotes (other phantoms, sensors and protocols: context, not a target);
- per strategy and budget, the map of the first layout next to its ground truth;
- which nodules are found, by diameter and by depth of the top (found / present, the trials'
  own matching rule :func:`palpsim.search.metrics.match`);
- ``summary.json`` with the same tables (strict JSON: null where a rate is undefined).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ... import jsonio
from ..common import save_figure

__all__ = ["write_report", "collect", "PUBLISHED"]

PUBLISHED = [
    ("Nichols & Okamura", "segmenting one inclusion", "sensitivity > 0.95, specificity > 0.92"),
    ("Garg et al. 2016", "GP adaptive sampling (ILS-UCB)", "raster-level boundary accuracy with >= 10x fewer probes"),
    ("Yan et al. 2021", "Bayesian optimisation", "nodule found within 30 probes; sensitivity 0.999, specificity 0.973"),
]


def collect(campaign_dir: str | Path) -> list[dict]:
    from ...campaign.dataset import Dataset

    rows = []
    for td in Dataset.from_campaign(campaign_dir):
        if td.status != "ok" or "estimator/map/E_mean" not in td.arrays:
            continue
        s = {k: v[0] for k, v in td.summary.items()}
        rows.append({"trial_id": td.trial_id, "strategy": td.params.get("strategy", "raster"),
                     "budget": int(td.params.get("budget", s.get("probes", 0))),
                     "layout": td.params.get("layout_seed", 0) if td.params.get("nodules") is None else "explicit",
                     "detection": td.params.get("detection", "reference"),
                     "measurement": td.params.get("measurement", "static"),
                     "summary": s, "a": td.arrays})
    return rows


def _mean(v):
    v = [x for x in v if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


def _table(rows) -> list[dict]:
    out = []
    for strat, budget in sorted({(r["strategy"], r["budget"]) for r in rows}):
        rs = [r for r in rows if r["strategy"] == strat and r["budget"] == budget]
        s = [r["summary"] for r in rs]
        found, present = sum(x["n_found"] for x in s), sum(x["n_nodules"] for x in s)
        out.append({"strategy": strat, "budget": budget, "n_trials": len(rs),
                    "sensitivity": _mean([x["sensitivity"] for x in s]),
                    "specificity": _mean([x["specificity"] for x in s]),
                    "nodules_found": int(found), "nodules_present": int(present),
                    "nodule_sensitivity": found / present if present else None,
                    "false_detections": int(sum(x["n_false"] for x in s)),
                    "localisation_error_mm": _mean([x["localisation_error_mm"] for x in s]),
                    "wall_s": _mean([x["wall_s"] for x in s]),
                    **{k: _mean([x.get(k) for x in s]) for k in _TIME_KEYS}})
    return out


# bins of the found-by-size / -depth table [m]: (label, low, high)
_DIAMETER_BINS = (("< 6 mm", 0.0, 6e-3), ("6-9 mm", 6e-3, 9e-3), ("9-12 mm", 9e-3, 12e-3), (">= 12 mm", 12e-3, math.inf))
_DEPTH_BINS = (("top < 5 mm deep", 0.0, 5e-3), ("top >= 5 mm deep", 5e-3, math.inf))


class _Point:
    def __init__(self, x, y, diameter):
        self.x, self.y, self.diameter = float(x), float(y), float(diameter)


def _found_by_size(rows) -> list[dict]:
    """Per (strategy, budget): found / present per diameter bin and per depth bin, pooled over
    the trials (the trials' matching: a detection within the nodule's radius + 2 mm, one each)."""
    from ...search.metrics import match

    out = []
    for strat, budget in sorted({(r["strategy"], r["budget"]) for r in rows}):
        bins = {lab: [0, 0] for lab, _, _ in _DIAMETER_BINS + _DEPTH_BINS}
        for r in rows:
            if r["strategy"] != strat or r["budget"] != budget:
                continue
            nod = np.asarray(r["a"]["ground_truth/nodules"]).reshape(-1, 4)  # x, y, depth, diameter
            det = np.asarray(r["a"]["estimator/detections"]).reshape(-1, 3)  # x, y, diameter
            found = {j for _, j, _ in match([_Point(*d) for d in det], [_Point(n[0], n[1], n[3]) for n in nod])}
            for j, n in enumerate(nod):
                for (lab, lo, hi), v in [(b, n[3]) for b in _DIAMETER_BINS] + [(b, n[2]) for b in _DEPTH_BINS]:
                    if lo <= v < hi:
                        bins[lab][0] += j in found
                        bins[lab][1] += 1
        out.append({"strategy": strat, "budget": budget,
                    "found": {lab: {"found": int(f), "present": int(n)} for lab, (f, n) in bins.items()}})
    return out


# where a trial's wall time goes (summary fields; absent in trials of earlier versions)
_TIME_KEYS = ("setup_s", "site_prepare_s_total", "site_prepare_s_median", "probe_s_total", "plan_s_total", "map_s")


def _fmt(v, f="{:.3g}"):
    return "-" if v is None else f.format(v)


def _figure(r: dict, out: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = r["a"]
    xs, ys = 1e3 * a["estimator/map/x"], 1e3 * a["estimator/map/y"]
    ext = [xs[0], xs[-1], ys[0], ys[-1]]
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    im = axs[0].imshow(a["estimator/map/E_mean"] / 1e3, origin="lower", extent=ext, cmap="viridis")
    fig.colorbar(im, ax=axs[0], label="E [kPa]")
    axs[0].plot(1e3 * a["estimator/probes/x"], 1e3 * a["estimator/probes/y"], "w.", ms=4)
    for d in np.asarray(a["estimator/detections"]).reshape(-1, 3):
        axs[0].add_patch(plt.Circle((1e3 * d[0], 1e3 * d[1]), 0.5e3 * d[2], fill=False, color="r"))
    axs[0].set_title("stiffness map (GP mean), probes, detections")
    im = axs[1].imshow(a["estimator/map/E_std"] / 1e3, origin="lower", extent=ext, cmap="magma")
    fig.colorbar(im, ax=axs[1], label="std [kPa]")
    axs[1].set_title("uncertainty")
    axs[2].imshow(a["ground_truth/map/nodule"], origin="lower", extent=ext, cmap="gray_r")
    for n in np.asarray(a["ground_truth/nodules"]).reshape(-1, 4):
        axs[2].annotate(f"{1e3 * n[3]:.0f} mm @ {1e3 * n[2]:.0f} mm", (1e3 * n[0], 1e3 * n[1]), color="r", fontsize=8)
    axs[2].set_title("ground truth (nodule discs; diameter @ depth)")
    for ax in axs:
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    return save_figure(fig, out, f"map_{r['strategy']}_{r['budget']}.png",
                       title=f"{r['trial_id']}: {r['strategy']}, budget {r['budget']}")


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None) -> dict:
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    rows = collect(campaign_dir)
    table = _table(rows)
    by_size = _found_by_size(rows)
    figs = []
    for strat, budget in sorted({(r["strategy"], r["budget"]) for r in rows}):
        first = next(r for r in rows if r["strategy"] == strat and r["budget"] == budget)
        figs.append(_figure(first, out))
    layouts = sorted({str(r["layout"]) for r in rows})
    rules = sorted({r["detection"] for r in rows})
    meas = sorted({r["measurement"] for r in rows})
    refs = sorted({round(float(r["summary"]["reference_Pa"]), 1) for r in rows if "reference_Pa" in r["summary"]})
    summary = {"strategies": table, "found_by_size": by_size, "n_trials_ok": len(rows), "layouts": layouts,
               "detection": rules,
               "measurement": meas, "reference_Pa": refs,
               "published": [{"source": a, "method": b, "reported": c} for a, b, c in PUBLISHED]}
    jsonio.write_json(out / "summary.json", summary)
    md = ["# Global palpation: strategies at equal probe budgets", "",
          f"{len(rows)} ok trials over {len(layouts)} layouts. Cell rates on a 1 mm grid of the search region; "
          "a nodule is found when a detection lies within its radius + 2 mm.", "",
          f"Detection rule: {', '.join(rules)} ('reference': cells where (mean - E_ref) / sqrt(std^2 + (u E_ref)^2) "
          f"> z, E_ref the nodule-free layer's contact-theory stiffness"
          + (f", {', '.join(f'{v / 1e3:.2f}' for v in refs)} kPa" if refs else "")
          + f"; 'median': 1.3 x the median probe value). Local measurement: {', '.join(meas)}.", "",
          "| strategy | budget | trials | sensitivity | specificity | nodules found | false detections "
          "| localisation error [mm] | wall [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        md.append(f"| {t['strategy']} | {t['budget']} | {t['n_trials']} | {_fmt(t['sensitivity'])} | "
                  f"{_fmt(t['specificity'])} | {t['nodules_found']} / {t['nodules_present']} | {t['false_detections']} | "
                  f"{_fmt(t['localisation_error_mm'])} | {_fmt(t['wall_s'], '{:.0f}')} |")
    labels = [lab for lab, _, _ in _DIAMETER_BINS + _DEPTH_BINS]
    md += ["", "Which nodules are found (found / present over the trials; by diameter, then by depth of the top):", "",
           "| strategy | budget | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]
    for t in by_size:
        md.append(f"| {t['strategy']} | {t['budget']} | "
                  + " | ".join(f"{t['found'][k]['found']} / {t['found'][k]['present']}" for k in labels) + " |")
    md += ["", "Where the wall time goes (means per trial, seconds): setup = phantom, mesh and assembly (or their "
           "disk cache) and the factorisation (0 when the worker's previous trial had the same layout); sites = "
           "the per-site condensation (PARDISO solves); probes = contact solves and the Nano17 model; "
           "planning = the planner (GP fits for gp); map = final GP map, detection and metrics.", "",
           "| strategy | budget | wall | setup | sites | per site | probes | planning | map |",
           "|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        md.append(f"| {t['strategy']} | {t['budget']} | {_fmt(t['wall_s'], '{:.1f}')} | "
                  + " | ".join(_fmt(t[k], '{:.2f}') for k in _TIME_KEYS) + " |")
    md += ["", "Published figures (other phantoms, sensors and protocols; context, not targets):", "",
           "| source | method | reported |", "|---|---|---|"]
    md += [f"| {a} | {b} | {c} |" for a, b, c in PUBLISHED]
    md += [""] + [f"![{f}]({f})" for f in figs]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return summary
