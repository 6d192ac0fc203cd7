"""Report for ``konstantinova2017_palpation`` campaigns (seed 001 Figs 11, 12, 14, 15).

Per trial: the iteration stiffness trace E_k [Pa] (palpation) or E_static (baseline).
Per location: baseline = mean E_static over its static trials; for each palpation trial
``variance`` = var(E_k) [kPa^2] and ``difference`` = mean(E_k) - baseline [kPa] (paper:
Fig 12 a/b). Nodule classifier: nearest class centroid on standardised (variance,
difference), trained and tested leave-one-repetition-out over the combined-strategy
trials (the repetitions are independent seeds), so every prediction is on a held-out
seed. Claims are checked on what came out, never tuned.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from .. import jsonio

__all__ = ["write_report", "collect", "classify_loo", "CLAIMS"]

CLAIMS = {
    "difference_negative_only_without_nodule":
        "difference from the indentation baseline is negative only without a nodule (Fig 12b)",
    "variance_larger_for_big_nodules": "variance is larger for the 12 and 15 mm nodules than for no nodule (Fig 12a)",
    "combined_beats_either_alone":
        "on 3 and 9 mm nodules the combined strategy gives a larger variance and difference than lateral-only "
        "and normal-only (Fig 14)",
}
ORDER = ["none", "d3", "d6", "d9", "d12", "d15"]


def collect(campaign_dir: str | Path) -> list[dict]:
    """One dict per ok trial: location, strategy, repetition, E trace [Pa], E_static [Pa]."""
    from ..campaign.store import read_trial

    rows = []
    for f in sorted((Path(campaign_dir) / "trials").glob("*.h5")):
        td = read_trial(f)
        if td.status != "ok":
            continue
        p = td.params
        rows.append({
            "location": p["location"], "strategy": p.get("strategy", "combined"),
            "repetition": int(td.attrs.get("repetition", 0)), "stop_reason": td.attrs.get("result.stop_reason", ""),
            "t": td.arrays.get("controller/iterations/time", np.zeros(0)),
            "E": td.arrays.get("controller/iterations/E", np.zeros(0)),
            "E_static": td.summary.get("E_static", (math.nan, ""))[0],
        })
    return rows


def _stats(rows: list[dict]) -> tuple[dict, list[dict]]:
    base = {}
    for loc in ORDER:
        v = [r["E_static"] for r in rows if r["location"] == loc and r["strategy"] == "static" and np.isfinite(r["E_static"])]
        if v:
            base[loc] = float(np.mean(v))
    pts = []
    for r in rows:
        if r["strategy"] == "static" or r["location"] not in base:
            continue
        E = np.asarray(r["E"], float)
        E = E[np.isfinite(E)]
        if len(E) < 2:
            continue
        pts.append({**r, "variance_kPa2": float(np.var(E / 1e3)), "difference_kPa": float(E.mean() / 1e3 - base[r["location"]] / 1e3)})
    return base, pts


def classify_loo(pts: list[dict]) -> tuple[float, float]:
    """Sensitivity, specificity of nearest-centroid on (variance, difference), leave one repetition out."""
    pts = [p for p in pts if p["strategy"] == "combined"]
    X = np.array([[p["variance_kPa2"], p["difference_kPa"]] for p in pts], float).reshape(-1, 2)
    y = np.array([p["location"] != "none" for p in pts], bool)
    reps = np.array([p["repetition"] for p in pts])
    tp = fn = tn = fp = 0
    for r in np.unique(reps):
        tr, te = reps != r, reps == r
        if not (y[tr].any() and (~y[tr]).any()):
            continue
        mu, sd = X[tr].mean(0), X[tr].std(0) + 1e-12
        Z = (X - mu) / sd
        c1, c0 = Z[tr & y].mean(0), Z[tr & ~y].mean(0)
        pred = np.linalg.norm(Z - c1, axis=1) < np.linalg.norm(Z - c0, axis=1)
        tp += int(np.sum(pred[te] & y[te]))
        fn += int(np.sum(~pred[te] & y[te]))
        tn += int(np.sum(~pred[te] & ~y[te]))
        fp += int(np.sum(pred[te] & ~y[te]))
    sens = tp / (tp + fn) if tp + fn else math.nan
    spec = tn / (tn + fp) if tn + fp else math.nan
    return sens, spec


def _mean(pts, loc, strat, key):
    v = [p[key] for p in pts if p["location"] == loc and p["strategy"] == strat]
    return (float(np.mean(v)), float(np.std(v))) if v else (math.nan, math.nan)


def _claims(pts) -> dict[str, bool | None]:
    diff = {loc: _mean(pts, loc, "combined", "difference_kPa")[0] for loc in ORDER}
    var = {loc: _mean(pts, loc, "combined", "variance_kPa2")[0] for loc in ORDER}
    out: dict[str, bool | None] = {}
    nod = [diff[loc] for loc in ORDER[1:] if np.isfinite(diff[loc])]
    out["difference_negative_only_without_nodule"] = (
        bool(diff["none"] < 0 and all(d > 0 for d in nod)) if np.isfinite(diff["none"]) and nod else None)
    big = [var[loc] for loc in ("d12", "d15") if np.isfinite(var[loc])]
    out["variance_larger_for_big_nodules"] = bool(all(v > var["none"] for v in big)) if big and np.isfinite(var["none"]) else None
    res = []
    for loc in ("d3", "d9"):
        for key in ("variance_kPa2", "difference_kPa"):
            c = _mean(pts, loc, "combined", key)[0]
            o = [_mean(pts, loc, s, key)[0] for s in ("lateral_only", "normal_only")]
            if np.isfinite(c) and all(np.isfinite(o)):
                res.append(c > max(o))
    out["combined_beats_either_alone"] = bool(all(res)) if res else None
    return out


def _figures(rows, base, pts, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    locs = [loc for loc in ORDER if any(r["location"] == loc for r in rows)] or list(ORDER)
    ncol = min(3, len(locs))
    nrow = int(np.ceil(len(locs) / ncol))
    fig, axs = plt.subplots(nrow, ncol, figsize=(4 * ncol, 3 * nrow), sharex=True, squeeze=False)
    for ax in axs.ravel()[len(locs):]:
        ax.set_visible(False)
    for ax, loc in zip(axs.ravel(), locs):
        for r in rows:
            if r["location"] == loc and r["strategy"] == "combined" and len(r["E"]):
                ax.plot(r["t"] - r["t"][0], r["E"] / 1e3, lw=0.8)
        if loc in base:
            ax.axhline(base[loc] / 1e3, color="r", ls=":", label="indentation")
        ax.set_title(loc)
        ax.set_ylabel("E [kPa]")
    for ax in axs.ravel():
        ax.set_xlabel("time [s]")
    fig.suptitle("Fig 11: AR palpation stiffness (solid) vs indentation baseline (red dotted)")
    fig.tight_layout()
    fig.savefig(out / "fig11_stiffness_traces.png", dpi=100)
    plt.close(fig)
    names.append("fig11_stiffness_traces.png")

    for fname, title, strategies, locs in (
        ("fig12_variance_difference.png", "Fig 12: combined AR palpation", ("combined",), ORDER),
        ("fig14_ablations.png", "Fig 14: ablations", ("combined", "lateral_only", "normal_only"), ["d3", "d9"]),
    ):
        locs = [loc for loc in locs if any(p["location"] == loc and p["strategy"] in strategies for p in pts)]
        if not locs:
            continue  # this campaign ran none of the figure's locations
        fig, axs = plt.subplots(1, 2, figsize=(10, 4))
        w = 0.8 / len(strategies)
        for k, s in enumerate(strategies):
            for j, key in enumerate(("variance_kPa2", "difference_kPa")):
                m = [_mean(pts, loc, s, key) for loc in locs]
                axs[j].bar(np.arange(len(locs)) + k * w, [v[0] for v in m], w, yerr=[v[1] for v in m], capsize=3, label=s)
        for ax, lab in zip(axs, ("variance [kPa²]", "difference from baseline [kPa]")):
            ax.set_xticks(np.arange(len(locs)) + 0.4 - w / 2, locs)
            ax.set_ylabel(lab)
            ax.axhline(0, color="k", lw=0.5)
        axs[0].legend()
        fig.suptitle(title + " (error bars: std over trials)")
        fig.tight_layout()
        fig.savefig(out / fname, dpi=100)
        plt.close(fig)
        names.append(fname)

    fig, ax = plt.subplots(figsize=(6, 5))
    for s, c in (("combined", "r"), ("lateral_only", "b"), ("normal_only", "k")):
        q = [p for p in pts if p["strategy"] == s]
        ax.scatter([p["variance_kPa2"] for p in q], [p["difference_kPa"] for p in q], c=c, label=s, s=15)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("variance [kPa²]")
    ax.set_ylabel("difference [kPa]")
    ax.legend()
    ax.set_title("Fig 15: variance vs difference by strategy")
    fig.tight_layout()
    fig.savefig(out / "fig15_scatter.png", dpi=100)
    plt.close(fig)
    names.append("fig15_scatter.png")
    return names


def write_report(campaign_dir: str | Path, out_dir: str | Path) -> dict:
    """Write the figures, ``report.md`` and ``summary.json``; return the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = collect(campaign_dir)
    base, pts = _stats(rows)
    sens, spec = classify_loo(pts)
    claims = _claims(pts)
    ran = [loc for loc in ORDER if any(p["location"] == loc and p["strategy"] == "combined" for p in pts)]
    summary = {  # only the locations the campaign ran (a missing one is left out, never NaN)
        "difference_kPa": {loc: _mean(pts, loc, "combined", "difference_kPa")[0] for loc in ran},
        "variance_kPa2": {loc: _mean(pts, loc, "combined", "variance_kPa2")[0] for loc in ran},
        "baseline_kPa": {loc: base[loc] / 1e3 for loc in base},
        "sensitivity": sens,
        "specificity": spec,
        "claims": claims,
        "n_trials_ok": len(rows),
        "stop_reasons": sorted({r["stop_reason"] for r in rows}),
    }
    figs = _figures(rows, base, pts, out)
    jsonio.write_json(out / "summary.json", summary)
    md = ["# Seed 001 robotic palpation: paper vs simulation", "",
          f"{len(rows)} ok trials; stop reasons: {', '.join(summary['stop_reasons']) or '-'}.", "",
          "| claim | paper | simulation | holds |", "|---|---|---|---|"]
    for k, text in CLAIMS.items():
        v = claims[k]
        md.append(f"| {k} | {text} | " + ("not enough data" if v is None else ("holds" if v else "does not hold"))
                  + f" | {'-' if v is None else ('yes' if v else 'no')} |")
    md += ["", "| location | baseline [kPa] | difference [kPa] | variance [kPa²] |", "|---|---|---|---|"]
    for loc in ran:
        d, v = summary["difference_kPa"][loc], summary["variance_kPa2"][loc]
        b = summary["baseline_kPa"].get(loc)
        md.append(f"| {loc} | {'-' if b is None else f'{b:.3g}'} | {d:.3g} | {v:.3g} |")
    def _rate(x: float) -> str:
        return f"{x:.3g}" if math.isfinite(x) else "n/a (needs nodule and nodule-free trials, >= 2 repetitions)"

    md += ["", f"Nodule classifier (nearest centroid, leave one repetition out): sensitivity {_rate(sens)}, "
           f"specificity {_rate(spec)}.", ""] + [f"![{f}]({f})" for f in figs]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return summary
