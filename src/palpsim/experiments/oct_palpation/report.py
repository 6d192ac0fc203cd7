"""Report for ``oct_ar_palpation`` campaigns: AR palpation on the OCT force estimate (issue 8).

Per trial with OCT estimates: one figure with the OCT/GRNN estimate (held between releases,
what an OCT-driven controller sees), the Nano17 (-Fz, 1 kHz, filtered as configured) and
the FE normal force on one time axis, titled with the RMSE of the estimate against the
Nano17 and against the FE (at the volume snapshots).

Nodule detection, computed the same way for each force source (``force_source`` "oct":
the controller ran on the OCT estimate; "ft": on the Nano17, from this campaign or from
``konstantinova2017_palpation`` campaigns passed as ``ft_campaigns``):

* threshold rule (any number of trials): a combined-strategy trial is "nodule" when its
  mean iteration E exceeds 1.15 x the baseline of the nodule-free site, the baseline being
  the mean E_static of that source's static trials at ``none`` (fallback: the mean
  first-indentation E_threshold of its ``none`` palpation trials); the rule of the demo
  (docs/demo.md), assumed;
* the seed 001 leave-one-repetition-out nearest-centroid classifier
  (:func:`palpsim.experiments.konstantinova2017.report.classify_loo`) where a source has >= 2
  repetitions and per-location static baselines; n/a otherwise.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from ... import jsonio
from ..common import save_figure

__all__ = ["write_report", "collect", "detection", "NODULE_FACTOR"]

NODULE_FACTOR = 1.15  # assumed, as the demo's rule


def _scalar(td, k):
    v = td.summary.get(k)
    return float(v[0]) if v is not None else math.nan


def collect(campaign_dir: str | Path, force_source: str | None = None) -> list[dict]:
    """One dict per ok palpation trial of an ``oct_ar_palpation`` or
    ``konstantinova2017_palpation`` campaign (the latter: ``force_source`` "ft")."""
    from ...campaign.dataset import Dataset

    rows = []
    for td in Dataset.from_campaign(campaign_dir):
        if td.status != "ok":
            continue
        p, a = td.params, td.arrays
        row = {
            "trial_id": td.trial_id, "file": str(td.file),
            "location": p["location"], "strategy": p.get("strategy", "combined"),
            "force_source": force_source or p.get("force_source", "ft"),
            "repetition": int(td.attrs.get("repetition", 0)),
            "stop_reason": str(td.attrs.get("result.stop_reason", "")),
            "E": np.asarray(a.get("controller/iterations/E", np.zeros(0)), float),
            "t": np.asarray(a.get("controller/iterations/time", np.zeros(0)), float),
            "E_static": _scalar(td, "E_static"), "E_threshold": _scalar(td, "E_threshold"), "E_mean": _scalar(td, "E_mean"),
            "summary": {k: float(v[0]) for k, v in td.summary.items()},
        }
        if "estimator/force" in a:
            row.update(
                est_t=np.asarray(a["estimator/time"], float), est_release=np.asarray(a["estimator/release_time"], float),
                est=np.asarray(a["estimator/force"], float), est_ft=np.asarray(a["estimator/ft_force"], float),
                est_true=np.asarray(a["estimator/true_force"], float),
                ft_t=np.asarray(a["ft/nano17/time"], float), ft_F=-np.asarray(a["ft/nano17/force"], float)[:, 2],
                gt_t=np.asarray(a["ground_truth/time"], float), gt_F=np.abs(np.asarray(a["ground_truth/force"], float)[:, 2]),
            )
        rows.append(row)
    return rows


def detection(rows: list[dict], source: str) -> dict:
    """Sensitivity/specificity of the threshold rule (and the seed 001 LOO classifier) for one source."""
    from ..konstantinova2017.report import _stats, classify_loo

    rs = [r for r in rows if r["force_source"] == source]
    stat = [r["E_static"] for r in rs if r["location"] == "none" and r["strategy"] == "static" and np.isfinite(r["E_static"])]
    thr = [r["E_threshold"] for r in rs if r["location"] == "none" and r["strategy"] != "static" and np.isfinite(r["E_threshold"])]
    base, base_from = (float(np.mean(stat)), "E_static at none") if stat else (
        (float(np.mean(thr)), "E_threshold of none palpation trials") if thr else (math.nan, "none"))
    trials, tp, fn, tn, fp = [], 0, 0, 0, 0
    for r in rs:
        if r["strategy"] != "combined":
            continue
        E = r["E"][np.isfinite(r["E"])]
        if not len(E) or not np.isfinite(base):
            continue
        pred = bool(E.mean() > NODULE_FACTOR * base)
        truth = r["location"] != "none"
        tp += pred and truth
        fn += (not pred) and truth
        tn += (not pred) and (not truth)
        fp += pred and (not truth)
        trials.append({"trial_id": r["trial_id"], "location": r["location"], "E_mean_kPa": float(E.mean() / 1e3),
                       "nodule_predicted": pred, "nodule_true": truth})
    sens = tp / (tp + fn) if tp + fn else math.nan
    spec = tn / (tn + fp) if tn + fp else math.nan
    loo = (math.nan, math.nan)
    if len({r["repetition"] for r in rs}) >= 2:
        _, pts = _stats(rs)
        if pts:
            loo = classify_loo(pts)
    return {"source": source, "baseline_kPa": base / 1e3 if np.isfinite(base) else math.nan, "baseline_from": base_from,
            "threshold_kPa": NODULE_FACTOR * base / 1e3 if np.isfinite(base) else math.nan,
            "sensitivity": sens, "specificity": spec, "n_nodule": tp + fn, "n_free": tn + fp,
            "loo_sensitivity": loo[0], "loo_specificity": loo[1], "trials": trials}


def _held(t_rel: np.ndarray, F: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Sample-and-hold of the released estimates on a time grid (0 before the first)."""
    i = np.searchsorted(t_rel, t_grid, side="right") - 1
    return np.where(i >= 0, F[np.clip(i, 0, None)], 0.0)


def _figure(r: dict, out: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = r["est_t"][0] if len(r["est_t"]) else 0.0
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(r["gt_t"] - t0, r["gt_F"] * 1e3, color="0.6", lw=0.8, label="FE |Fz| (truth)")
    ax.plot(r["ft_t"] - t0, r["ft_F"] * 1e3, color="C0", lw=0.6, alpha=0.8, label="Nano17 -Fz")
    order = np.argsort(r["est_release"])
    tg = np.linspace(r["est_t"][0], r["gt_t"][-1], 4000)
    ax.plot(tg - t0, _held(r["est_release"][order], r["est"][order], tg) * 1e3, color="C3", lw=1.0,
            label="OCT/GRNN (held, as released)")
    ax.plot(r["est_t"] - t0, r["est"] * 1e3, ".", color="C3", ms=2)
    s = r["summary"]
    ax.set_xlabel("time after touch [s]")
    ax.set_ylabel("normal force [mN]")
    ax.set_title(f"{r['location']} {r['strategy']} (controller on {r['force_source']}): RMSE OCT vs Nano17 "
                 f"{s.get('rmse_oct_vs_ft', math.nan) * 1e3:.1f} mN, vs FE {s.get('rmse_oct_vs_true', math.nan) * 1e3:.1f} mN",
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, out, f"force_{r['location']}_{r['strategy']}_{r['force_source']}_{r['trial_id']}.png",
                       dpi=120)


def _fmt(x, k=3):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{k}f}"


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None,
                 ft_campaigns: tuple[str | Path, ...] | list = ()) -> dict:
    """Figures, ``report.md`` and ``summary.json`` into ``out_dir`` (default DIR/report).

    ``ft_campaigns``: optional ``konstantinova2017_palpation`` campaign folders whose trials
    join the F/T side of the detection table."""
    d = Path(campaign_dir)
    out = Path(out_dir) if out_dir is not None else d / "report"
    out.mkdir(parents=True, exist_ok=True)
    rows = collect(d)
    for c in ft_campaigns:
        rows += collect(c, force_source="ft")
    figs, per = [], []
    for r in rows:
        if "est" not in r or not len(r["est"]):
            continue
        figs.append(_figure(r, out))
        s = r["summary"]
        per.append({k: s.get(k, math.nan) for k in ("rmse_oct_vs_ft", "rmse_oct_vs_true", "rmse_ft_vs_true", "corr_oct_vs_ft",
                                                    "estimate_rate_hz", "compute_ms_median", "emulate_ms_median",
                                                    "n_estimates", "run_wall_s", "E_mean", "E_static", "E_threshold")}
                   | {"trial_id": r["trial_id"], "location": r["location"], "strategy": r["strategy"],
                      "force_source": r["force_source"], "stop_reason": r["stop_reason"]})
    det = {src: detection(rows, src) for src in ("oct", "ft")}
    oct_closed = [p for p in per if p["force_source"] == "oct"]
    summary = {
        "campaign": str(d), "n_trials": len(rows), "trials": per, "detection": det,
        "rmse_oct_vs_ft_mean_N": float(np.mean([p["rmse_oct_vs_ft"] for p in oct_closed])) if oct_closed else math.nan,
        "rmse_oct_vs_true_mean_N": float(np.mean([p["rmse_oct_vs_true"] for p in oct_closed])) if oct_closed else math.nan,
        "figures": figs,
    }
    lines = ["# AR palpation on the OCT force estimate", "",
             f"Campaign `{d}`; {len(rows)} ok trials. Forces in mN; RMSE at the volume snapshots.", "",
             "## Estimate vs Nano17 vs FE", "",
             "| trial | location | strategy | controller on | stop | n est | rate Hz | RMSE OCT-Nano17 | RMSE OCT-FE | RMSE Nano17-FE | r(OCT, Nano17) | compute ms | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in per:
        lines.append(f"| {p['trial_id']} | {p['location']} | {p['strategy']} | {p['force_source']} | {p['stop_reason']} | "
                     f"{int(p['n_estimates'])} | {_fmt(p['estimate_rate_hz'], 1)} | {_fmt(p['rmse_oct_vs_ft'] * 1e3, 1)} | "
                     f"{_fmt(p['rmse_oct_vs_true'] * 1e3, 1)} | {_fmt(p['rmse_ft_vs_true'] * 1e3, 1)} | "
                     f"{_fmt(p['corr_oct_vs_ft'], 3)} | {_fmt(p['compute_ms_median'], 1)} | {_fmt(p['run_wall_s'], 0)} |")
    lines += ["", "## Nodule detection, OCT force vs F/T force", "",
              f"Threshold rule: combined trial = nodule when mean E > {NODULE_FACTOR} x the nodule-free baseline of the "
              "same force source. LOO: the seed 001 classifier (needs >= 2 repetitions).", "",
              "| | OCT force | F/T (Nano17) force |", "|---|---|---|"]
    o, f = det["oct"], det["ft"]
    for key, lab, k in (("baseline_kPa", "baseline E [kPa]", 1), ("threshold_kPa", "threshold E [kPa]", 1),
                        ("sensitivity", "sensitivity", 2), ("specificity", "specificity", 2),
                        ("n_nodule", "nodule trials", 0), ("n_free", "nodule-free trials", 0),
                        ("loo_sensitivity", "LOO sensitivity", 2), ("loo_specificity", "LOO specificity", 2)):
        lines.append(f"| {lab} | {_fmt(float(o[key]), k)} | {_fmt(float(f[key]), k)} |")
    lines.append(f"| baseline from | {o['baseline_from']} | {f['baseline_from']} |")
    lines += ["", "| trial | source | location | mean E kPa | predicted nodule |", "|---|---|---|---|---|"]
    for src in ("oct", "ft"):
        for t in det[src]["trials"]:
            lines.append(f"| {t['trial_id']} | {src} | {t['location']} | {t['E_mean_kPa']:.1f} | {t['nodule_predicted']} |")
    lines += [""] + [f"![{g}]({g})" for g in figs] + [""]
    (out / "report.md").write_text("\n".join(lines))
    jsonio.write_json(out / "summary.json", summary)
    return summary
