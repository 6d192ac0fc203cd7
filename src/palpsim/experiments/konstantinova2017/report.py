"""Report for ``konstantinova2017_palpation`` campaigns (seed 001 Figs 11, 12, 14, 15).

Readings. A campaign may run several readings of the AR controller side by side; a trial's
reading is named from its parameters: ``ar_mean`` (``zero`` -> ``literal``, ``initial`` ->
``operating_force``, ``running`` -> ``running_mean``), suffixed ``_project_init`` when its
``init`` is not the paper's static 5 mm indentation and ``_ma<span>`` when its force filter
is not the human study's MA-21. ``static`` trials (the separate indentation baseline) serve
every reading; ``lateral_only`` trials have no AR and serve every reading with their filter.

Per trial, from the iteration trace (E_k by eq. 2 [Pa], kinematic indentation, force):
depth median and 5-95 %, fraction of iterations at the floor / at the cap, fraction whose
desired force was reached, variance [kPa^2] and standard deviation [kPa] of E over the
whole trace (the paper's 55 s) and over the late window t > 15 s after the loop's start,
the same over the samples in resolved contact only (flagged ones are counted, never
dropped), and the difference of mean E from the trial's own threshold (its first
indentation) and from the separate static trials at the location (mean E_static; the
paper's Fig 12b). Per location: means over the trials (error bars: std over trials).

Claims (paper text; checked on what came out, never tuned):
- Fig 12b: the difference is negative only without a nodule;
- Fig 12a: the variance is larger for the 12 and 15 mm nodules than without one, with the
  paper's Wilcoxon rank-sum test on per-trial variances (no nodule vs 12 mm, vs 15 mm, and
  vs both pooled; paper: Z = -2.85, p < 0.05);
- Fig 14: on the 3 and 9 mm nodules the combined strategy gives a larger variance and
  difference than either ablation.
Each claim carries the numbers it rests on. The nodule classifier (nearest centroid on
standardised (variance, difference), leave one repetition out over the combined trials) is
a palpsim metric, not a claim of the paper. Every number says the contact model it ran on.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ... import jsonio
from ..common import save_figure

__all__ = ["write_report", "collect", "classify_loo", "CLAIMS", "PAPER", "reading_name", "trial_stats"]

CLAIMS = {
    "difference_negative_only_without_nodule":
        "difference from the indentation baseline is negative only without a nodule (Fig 12b)",
    "variance_larger_for_big_nodules":
        "variance is larger for the 12 and 15 mm nodules than for no nodule, Wilcoxon rank-sum p < 0.05 (Fig 12a)",
    "combined_beats_either_alone":
        "on 3 and 9 mm nodules the combined strategy gives a larger variance and difference than lateral-only "
        "and normal-only (Fig 14)",
}
PAPER = {
    "variance_combined_d3_d9": "0.15 and 0.24 (units printed as kPa; kPa^2 if a variance) for 3 and 9 mm (Fig 14 text)",
    "variance_ablations_max": "separate lateral or normal motions do not exceed 0.09 (Fig 14 text)",
    "wilcoxon_none_vs_d12_d15": "Z = -2.85, p < 0.05 (Fig 12a text)",
    "difference_sign": "negative only for no nodule (combined, Fig 12b); negative for both ablations (Fig 14)",
}
ORDER = ["none", "d3", "d6", "d9", "d12", "d15"]
READING_NAMES = {"zero": "literal", "initial": "operating_force", "running": "running_mean"}
LATE_S = 15.0
"""Start of the late window [s after the loop's start] (issue 18: the transient before it)."""
MA_SPAN = 21


def reading_name(params: dict) -> str:
    """The reading a trial belongs to, from its parameters (see module)."""
    name = READING_NAMES.get(str(params.get("ar_mean", "zero")), str(params.get("ar_mean")))
    if params.get("init", "project") != "paper":
        name += "_project_init"
    span = int(params.get("filter_span", MA_SPAN))
    if span != MA_SPAN:
        name += f"_ma{span}"
    return name


def _arr(a: dict, key: str):
    v = a.get(key)
    return None if v is None else np.asarray(v)


def collect(campaign_dir: str | Path) -> tuple[list[dict], list[dict]]:
    """(ok trials, failed trials). One dict per trial: location, strategy, repetition,
    reading, contact model and the iteration arrays (SI) or the failure reason."""
    from ...campaign.dataset import Dataset

    rows, failed = [], []
    for td in Dataset.from_campaign(campaign_dir):
        p = td.params
        base = {"trial_id": td.trial_id, "location": p.get("location"),
                "strategy": p.get("strategy", "combined"), "repetition": int(td.attrs.get("repetition", 0)),
                "reading": reading_name(p), "filter_span": int(p.get("filter_span", MA_SPAN)),
                "init": p.get("init", "project"), "ar_mean": p.get("ar_mean", "zero")}
        if td.status != "ok":
            failed.append({**base, "status": td.status, "reason": str(td.attrs.get("reason", ""))[:300]})
            continue
        a = td.arrays
        rows.append({
            **base, "stop_reason": td.attrs.get("result.stop_reason", ""),
            "contact_model": td.attrs.get("result.contact_model", "signorini_vertical_gap_small_strain (not recorded)"),
            "t": _arr(a, "controller/iterations/time") if "controller/iterations/time" in a else np.zeros(0),
            "E": _arr(a, "controller/iterations/E") if "controller/iterations/E" in a else np.zeros(0),
            "indentation": _arr(a, "controller/iterations/indentation"),
            "force": _arr(a, "controller/iterations/force"),
            "at_floor": _arr(a, "controller/iterations/at_floor"),
            "at_cap": _arr(a, "controller/iterations/at_cap"),
            "reached": _arr(a, "controller/iterations/reached"),
            "resolved": _arr(a, "controller/iterations/resolved"),
            "E_static": td.summary.get("E_static", (math.nan, ""))[0],
            "E_threshold": td.summary.get("E_threshold", (math.nan, ""))[0],
            "floor_hits": td.summary.get("floor_hits", (math.nan, ""))[0],
            "cap_hits": td.summary.get("cap_hits", (math.nan, ""))[0],
            "resolved_depth": td.summary.get("resolved_depth", (math.nan, ""))[0],
            "footprint_releases": td.summary.get("contact_footprint_releases", (math.nan, ""))[0],
        })
    return rows, failed


def _var(x: np.ndarray) -> float:
    return float(np.var(x)) if len(x) > 1 else math.nan


def trial_stats(r: dict, baseline_E: float) -> dict:
    """The per-trial numbers of the module docstring (kPa, mm, fractions)."""
    E = np.asarray(r["E"], float) / 1e3
    t = np.asarray(r["t"], float)
    fin = np.isfinite(E)
    late = fin & (t - (t[0] if len(t) else 0.0) > LATE_S)
    res = r.get("resolved")
    res = np.ones(len(E), bool) if res is None or len(res) != len(E) else np.asarray(res).astype(bool)
    d = r.get("indentation")
    out = {
        "n_iterations": int(len(E)),
        "variance_kPa2": _var(E[fin]), "std_kPa": math.sqrt(_var(E[fin])) if fin.sum() > 1 else math.nan,
        "variance_late_kPa2": _var(E[late]), "std_late_kPa": math.sqrt(_var(E[late])) if late.sum() > 1 else math.nan,
        "variance_resolved_kPa2": _var(E[fin & res]), "variance_unresolved_kPa2": _var(E[fin & ~res]),
        "n_unresolved": int(np.sum(~res)), "unresolved_fraction": float(np.mean(~res)) if len(E) else math.nan,
        "E_mean_kPa": float(E[fin].mean()) if fin.any() else math.nan,
        "E_negative_fraction": float(np.mean(E[fin] < 0)) if fin.any() else math.nan,
        "threshold_kPa": r["E_threshold"] / 1e3,
    }
    out["difference_kPa"] = out["E_mean_kPa"] - baseline_E / 1e3
    out["difference_threshold_kPa"] = out["E_mean_kPa"] - out["threshold_kPa"]
    if d is not None and len(d):
        dm = np.asarray(d, float) * 1e3
        out.update(depth_median_mm=float(np.median(dm)), depth_p5_mm=float(np.percentile(dm, 5)),
                   depth_p95_mm=float(np.percentile(dm, 95)))
    for k in ("at_floor", "at_cap"):
        v = r.get(k)
        out[k.replace("at_", "") + "_fraction"] = float(np.mean(v)) if v is not None and len(v) else math.nan
    v = r.get("reached")
    out["reached_fraction"] = (float(np.mean(v)) if v is not None and len(v) and r["strategy"] != "lateral_only"
                               else math.nan)
    out["floor_hits"], out["cap_hits"] = r["floor_hits"], r["cap_hits"]
    # nodes the vertical-gap contact model released at its limit (depth > R with sliding)
    out["footprint_releases"] = r.get("footprint_releases", math.nan)
    return out


def _baselines(rows: list[dict]) -> dict[str, float]:
    base = {}
    for loc in ORDER:
        v = [r["E_static"] for r in rows if r["location"] == loc and r["strategy"] == "static" and np.isfinite(r["E_static"])]
        if v:
            base[loc] = float(np.mean(v))
    return base


def _reading_rows(rows: list[dict], name: str) -> list[dict]:
    """The AR trials of reading ``name`` plus the lateral-only trials with its filter."""
    span = next((r["filter_span"] for r in rows if r["reading"] == name and r["strategy"] in ("combined", "normal_only")),
                MA_SPAN)
    return [r for r in rows if (r["strategy"] in ("combined", "normal_only") and r["reading"] == name)
            or (r["strategy"] == "lateral_only" and r["filter_span"] == span)]


def _pts(rows: list[dict], base: dict[str, float]) -> list[dict]:
    pts = []
    for r in rows:
        if r["strategy"] == "static" or r["location"] not in base or len(r["E"]) < 2:
            continue
        pts.append({**{k: r[k] for k in ("trial_id", "location", "strategy", "repetition", "reading")},
                    **trial_stats(r, base[r["location"]]), "t": r["t"], "E": r["E"], "indentation": r["indentation"]})
    return pts


def _stats(rows: list[dict]) -> tuple[dict[str, float], list[dict]]:
    """(static baseline per site [Pa], per-trial points with ``variance_kPa2`` and
    ``difference_kPa``) for rows with ``location``, ``strategy``, ``E``, ``E_static`` (the
    OCT-palpation report's rows too)."""
    base = _baselines(rows)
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
    """Sensitivity, specificity of nearest-centroid on (variance, difference), leave one
    repetition out (a palpsim metric, not the paper's)."""
    pts = [p for p in pts if p["strategy"] == "combined" and np.isfinite(p["variance_kPa2"]) and np.isfinite(p["difference_kPa"])]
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


def _vals(pts, loc, strat, key) -> list[float]:
    return [p[key] for p in pts if p["location"] == loc and p["strategy"] == strat and np.isfinite(p.get(key, math.nan))]


def _mean(pts, loc, strat, key):
    v = _vals(pts, loc, strat, key)
    return (float(np.mean(v)), float(np.std(v))) if v else (math.nan, math.nan)


def _ranksum(a: list[float], b: list[float]) -> dict:
    from scipy import stats

    if len(a) < 2 or len(b) < 2:
        return {"n": [len(a), len(b)], "Z": None, "p": None}
    z, p = stats.ranksums(a, b)
    return {"n": [len(a), len(b)], "Z": float(z), "p": float(p)}


def _claims(pts, failed: list[dict] | None = None) -> dict:
    """{claim: {holds, numbers..., why}} for one reading's trials (``failed``: its failed
    trials, named where they leave a claim without data)."""
    out: dict = {}

    def missing(locs, strategies=("combined",)) -> str:
        n = {}
        for f in failed or []:
            if f["location"] in locs and f["strategy"] in strategies:
                key = f"{f['location']} {f['strategy']}"
                n[key] = n.get(key, 0) + 1
        return ("; failed: " + ", ".join(f"{k} x{v}" for k, v in sorted(n.items()))) if n else ""

    diff = {loc: _mean(pts, loc, "combined", "difference_kPa")[0] for loc in ORDER}
    var = {loc: _mean(pts, loc, "combined", "variance_kPa2")[0] for loc in ORDER}
    nod = {loc: diff[loc] for loc in ORDER[1:] if np.isfinite(diff[loc])}
    c = {"difference_kPa": {k: v for k, v in diff.items() if np.isfinite(v)}}
    if np.isfinite(diff["none"]) and nod:
        c["holds"] = bool(diff["none"] < 0 and all(d > 0 for d in nod.values()))
        bad = ([] if diff["none"] < 0 else [f"none {diff['none']:+.3g} kPa (not negative)"]) + [
            f"{k} {v:+.3g} kPa (not positive)" for k, v in nod.items() if v <= 0]
        c["why"] = ("all signs as the paper" if c["holds"] else "; ".join(bad)) + missing(ORDER)
    else:
        c["holds"], c["why"] = None, "needs combined trials at none and at a nodule, and static baselines" + missing(ORDER)
    out["difference_negative_only_without_nodule"] = c

    v_none = _vals(pts, "none", "combined", "variance_kPa2")
    tests = {f"none_vs_{k}": _ranksum(v_none, _vals(pts, k, "combined", "variance_kPa2")) for k in ("d12", "d15")}
    tests["none_vs_d12_d15"] = _ranksum(v_none, _vals(pts, "d12", "combined", "variance_kPa2")
                                        + _vals(pts, "d15", "combined", "variance_kPa2"))
    c = {"variance_kPa2": {k: v for k, v in var.items() if np.isfinite(v)}, "wilcoxon_rank_sum": tests}
    big = [var[k] for k in ("d12", "d15") if np.isfinite(var[k])]
    pooled = tests["none_vs_d12_d15"]
    if big and np.isfinite(var["none"]) and pooled["p"] is not None:
        larger = all(v > var["none"] for v in big)
        c["holds"] = bool(larger and pooled["p"] < 0.05)
        c["why"] = (f"mean variance none {var['none']:.3g} vs d12 {var['d12']:.3g}, d15 {var['d15']:.3g} kPa^2; "
                    f"rank-sum none vs 12+15 mm Z = {pooled['Z']:.3g}, p = {pooled['p']:.3g}"
                    + missing(("none", "d12", "d15")))
    else:
        c["holds"], c["why"] = None, "needs >= 2 combined trials at none and at d12 / d15" + missing(("none", "d12", "d15"))
    out["variance_larger_for_big_nodules"] = c

    cmp, res = {}, []
    for loc in ("d3", "d9"):
        for key in ("variance_kPa2", "difference_kPa"):
            vc = _mean(pts, loc, "combined", key)[0]
            vo = {s: _mean(pts, loc, s, key)[0] for s in ("lateral_only", "normal_only")}
            cmp[f"{loc}.{key}"] = {"combined": vc, **vo}
            if np.isfinite(vc) and all(np.isfinite(list(vo.values()))):
                res.append((f"{loc} {key}", vc > max(vo.values())))
    c = {"numbers": {k: {s: x for s, x in v.items() if np.isfinite(x)} for k, v in cmp.items()}}
    if res:
        c["holds"] = bool(all(ok for _, ok in res))
        c["why"] = "combined larger everywhere" if c["holds"] else "combined not larger: " + ", ".join(k for k, ok in res if not ok)
    else:
        c["holds"], c["why"] = None, "needs combined, lateral_only and normal_only trials at d3 / d9" + missing(
            ("d3", "d9"), ("combined", "lateral_only", "normal_only"))
    out["combined_beats_either_alone"] = c
    return out


def _clean(v):
    """Strict JSON: NaN / inf -> None, numpy scalars -> Python."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


LOC_KEYS = ("variance_kPa2", "std_kPa", "variance_late_kPa2", "std_late_kPa", "difference_kPa", "difference_threshold_kPa",
            "floor_fraction", "cap_fraction", "reached_fraction", "depth_median_mm", "depth_p5_mm", "depth_p95_mm",
            "variance_resolved_kPa2", "variance_unresolved_kPa2", "n_unresolved", "unresolved_fraction",
            "E_mean_kPa", "threshold_kPa", "E_negative_fraction", "floor_hits", "cap_hits", "footprint_releases")


def _reading_summary(pts: list[dict], failed: list[dict]) -> dict:
    out = {}
    for strat in ("combined", "lateral_only", "normal_only"):
        locs = {}
        for loc in ORDER:
            q = [p for p in pts if p["location"] == loc and p["strategy"] == strat]
            nf = sum(1 for f in failed if f["location"] == loc and f["strategy"] == strat)
            if not q and not nf:
                continue  # not run: left out
            e = {k: _mean(pts, loc, strat, k)[0] for k in LOC_KEYS}
            e["variance_kPa2_std_over_trials"] = _mean(pts, loc, strat, "variance_kPa2")[1]
            e["difference_kPa_std_over_trials"] = _mean(pts, loc, strat, "difference_kPa")[1]
            e["n_trials"] = len(q)
            e["n_failed"] = nf
            locs[loc] = e
        if locs:
            out[strat] = locs
    return out


def _figures(rows, base, readings: dict[str, list[dict]], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for name, pts in readings.items():
        locs = [loc for loc in ORDER if any(p["location"] == loc and p["strategy"] == "combined" for p in pts)]
        if not locs:
            continue
        ncol = min(3, len(locs))
        nrow = int(np.ceil(len(locs) / ncol))
        fig, axs = plt.subplots(nrow, ncol, figsize=(4 * ncol, 3 * nrow), sharex=True, squeeze=False)
        for ax in axs.ravel()[len(locs):]:
            ax.set_visible(False)
        for ax, loc in zip(axs.ravel(), locs):
            for p in pts:
                if p["location"] == loc and p["strategy"] == "combined":
                    ax.plot(p["t"] - p["t"][0], p["E"] / 1e3, lw=0.6)
            if loc in base:
                ax.axhline(base[loc] / 1e3, color="r", ls=":", label="indentation")
            ax.set_title(loc)
            ax.set_ylabel("E [kPa]")
            ax.set_xlabel("time [s]")
        names.append(save_figure(fig, out, f"fig11_stiffness_traces_{name}.png",
                                 title=f"Fig 11 ({name}): AR palpation stiffness vs indentation baseline (red dotted)"))

        # E vs depth scatter, every iteration of every AR trial of the reading
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for s, mk in (("combined", "."), ("normal_only", "x"), ("lateral_only", "+")):
            q = [p for p in pts if p["strategy"] == s and p["indentation"] is not None]
            if q:
                ax.scatter(np.concatenate([p["indentation"] for p in q]) * 1e3, np.concatenate([p["E"] for p in q]) / 1e3,
                           s=2, marker=mk, alpha=0.4, label=s)
        dres = [r["resolved_depth"] for r in rows if np.isfinite(r.get("resolved_depth", math.nan))]
        if dres:
            ax.axvline(dres[0] * 1e3, color="k", ls=":", lw=0.8, label="resolved contact (h²/R)")
        ax.set_xlabel("kinematic indentation at the iteration's end [mm]")
        ax.set_ylabel("E (eq. 2) [kPa]")
        ax.legend(markerscale=5)
        ax.set_title(f"E vs depth ({name})")
        names.append(save_figure(fig, out, f"e_vs_depth_{name}.png"))

    for fname, title, strategies, locs in (
        ("fig12_variance_difference.png", "Fig 12: combined AR palpation", ("combined",), ORDER),
        ("fig14_ablations.png", "Fig 14: ablations", ("combined", "lateral_only", "normal_only"), ["d3", "d9"]),
    ):
        groups = [(n, s) for n in readings for s in strategies
                  if any(p["strategy"] == s for p in readings[n])]
        if not groups:
            continue
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        w = 0.8 / len(groups)
        for k, (n, s) in enumerate(groups):
            for j, key in enumerate(("variance_kPa2", "difference_kPa")):
                m = [_mean(readings[n], loc, s, key) for loc in locs]
                axs[j].bar(np.arange(len(locs)) + k * w, [v[0] for v in m], w, yerr=[v[1] for v in m], capsize=2,
                           label=f"{n} {s}")
        for ax, lab in zip(axs, ("variance [kPa²]", "difference from static baseline [kPa]")):
            ax.set_xticks(np.arange(len(locs)) + 0.4 - w / 2, locs)
            ax.set_ylabel(lab)
            ax.axhline(0, color="k", lw=0.5)
        axs[0].set_yscale("symlog", linthresh=0.1)
        axs[0].legend(fontsize=7)
        names.append(save_figure(fig, out, fname, title=title + " (error bars: std over trials)"))

    fig, ax = plt.subplots(figsize=(6, 5))
    for n, pts in readings.items():
        for s, mk in (("combined", "o"), ("lateral_only", "s"), ("normal_only", "^")):
            q = [p for p in pts if p["strategy"] == s]
            if q:
                ax.scatter([p["variance_kPa2"] for p in q], [p["difference_kPa"] for p in q], marker=mk, s=15,
                           label=f"{n} {s}")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xscale("log")
    ax.set_xlabel("variance [kPa²]")
    ax.set_ylabel("difference [kPa]")
    ax.legend(fontsize=7)
    ax.set_title("Fig 15: variance vs difference by reading and strategy")
    names.append(save_figure(fig, out, "fig15_scatter.png"))
    return names


def _f(v, fmt="{:.3g}"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def write_report(campaign_dir: str | Path, out_dir: str | Path) -> dict:
    """Write the figures, ``report.md`` and ``summary.json``; return the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, failed = collect(campaign_dir)
    base = _baselines(rows)
    names = sorted({r["reading"] for r in rows if r["strategy"] in ("combined", "normal_only")})
    if not names and any(r["strategy"] == "lateral_only" for r in rows):
        names = ["lateral_only"]
    readings, rsum, claims, classifier = {}, {}, {}, {}
    for n in names:
        rr = _reading_rows(rows, n) if n != "lateral_only" else [r for r in rows if r["strategy"] == "lateral_only"]
        ff = [f for f in failed if (f["strategy"] in ("combined", "normal_only") and f["reading"] == n)
              or f["strategy"] == "lateral_only"]
        pts = _pts(rr, base)
        readings[n] = pts
        rsum[n] = _reading_summary(pts, ff)
        cl = _claims(pts, ff)
        claims[n] = {"holds": {k: v["holds"] for k, v in cl.items()}, "evidence": cl}
        sens, spec = classify_loo(pts)
        classifier[n] = {"sensitivity": sens, "specificity": spec}
    models = sorted({r["contact_model"] for r in rows})
    summary = {
        "contact_model": models[0] if len(models) == 1 else models,
        "readings": {n: s.get("combined", {}) for n, s in rsum.items()},
        "ablations": {n: {k: v for k, v in s.items() if k != "combined"} for n, s in rsum.items()},
        "claims": claims,
        "palpsim_metric_nodule_classifier": {
            "what": "nearest centroid on standardised (variance, difference), leave one repetition out over the "
                    "combined trials; a palpsim metric, not a claim of the paper", **classifier},
        "baseline_kPa": {loc: base[loc] / 1e3 for loc in base},
        "static_trials": {loc: sum(1 for r in rows if r["location"] == loc and r["strategy"] == "static") for loc in base},
        "late_window_s": LATE_S,
        "paper": PAPER,
        "n_trials_ok": len(rows),
        "n_trials_failed": len(failed),
        "failed": [{k: f[k] for k in ("trial_id", "reading", "location", "strategy", "repetition", "reason")} for f in failed],
        "stop_reasons": sorted({r["stop_reason"] for r in rows}),
    }
    summary = _clean(summary)
    figs = _figures(rows, base, readings, out)
    jsonio.write_json(out / "summary.json", summary)
    (out / "report.md").write_text(_markdown(summary, figs) + "\n")
    return summary


def _markdown(s: dict, figs: list[str]) -> str:
    md = ["# Seed 001 robotic palpation: paper vs simulation", "",
          f"{s['n_trials_ok']} ok trials, {s['n_trials_failed']} failed; stop reasons: "
          f"{', '.join(s['stop_reasons']) or '-'}. Contact model: {s['contact_model']}: the small-strain "
          "vertical gap, exact for small vertical indentation (bench hertz); these trials work at 3-5.75 mm "
          "with a 4 mm sphere sliding 2 mm, beyond that regime (issue 13). 'model-limit releases' counts the "
          "contact nodes it dropped because the sliding sphere's footprint left them (depth > R).", "",
          "Paper (Konstantinova et al. 2017): " + "; ".join(f"{k}: {v}" for k, v in s["paper"].items()) + ".", "",
          "## Claims per reading", "", "| claim | paper | " + " | ".join(s["claims"]) + " |",
          "|---|---|" + "---|" * len(s["claims"])]
    for k, text in CLAIMS.items():
        cells = []
        for n in s["claims"]:
            e = s["claims"][n]["evidence"][k]
            h = e["holds"]
            cells.append(("n/a" if h is None else ("holds" if h else "does not hold")) + f": {e['why']}")
        md.append(f"| {k} | {text} | " + " | ".join(cells) + " |")
    md += ["", "Wilcoxon rank-sum on per-trial variance (combined; paper: Z = -2.85, p < 0.05 for no nodule vs 12 and 15 mm):", ""]
    md += ["| reading | test | n | Z | p |", "|---|---|---|---|---|"]
    for n in s["claims"]:
        for t, v in s["claims"][n]["evidence"]["variance_larger_for_big_nodules"]["wilcoxon_rank_sum"].items():
            md.append(f"| {n} | {t} | {v['n']} | {_f(v['Z'])} | {_f(v['p'])} |")
    cols = [("depth_median_mm", "depth med [mm]"), ("depth_p5_mm", "p5"), ("depth_p95_mm", "p95"),
            ("floor_fraction", "at floor"), ("cap_fraction", "at cap"), ("reached_fraction", "reached"),
            ("variance_kPa2", "var all [kPa²]"), ("std_kPa", "std [kPa]"), ("variance_late_kPa2", "var t>15 s"),
            ("std_late_kPa", "std t>15 s"), ("variance_resolved_kPa2", "var resolved"), ("unresolved_fraction", "unresolved"),
            ("E_mean_kPa", "E mean [kPa]"), ("threshold_kPa", "threshold"), ("difference_threshold_kPa", "diff vs threshold"),
            ("difference_kPa", "diff vs static"), ("footprint_releases", "model-limit releases"),
            ("n_trials", "n"), ("n_failed", "failed")]
    md += ["", "Static baseline E [kPa] (separate static trials, mean): "
           + ", ".join(f"{k} {v:.3g}" for k, v in s["baseline_kPa"].items()) + ".", ""]
    for n in s["readings"]:
        for strat, locs in [("combined", s["readings"][n])] + list(s["ablations"].get(n, {}).items()):
            if not locs:
                continue
            md += [f"### {n}: {strat}", "", "| site | " + " | ".join(c[1] for c in cols) + " |",
                   "|---|" + "---|" * len(cols)]
            for loc, e in locs.items():
                md.append(f"| {loc} | " + " | ".join(_f(e.get(c[0])) for c in cols) + " |")
            md.append("")
    cl = s["palpsim_metric_nodule_classifier"]
    md += ["## palpsim metric (not a paper claim)", "", cl["what"] + ":", ""]
    for n in s["claims"]:
        md.append(f"- {n}: sensitivity {_f(cl[n]['sensitivity'])}, specificity {_f(cl[n]['specificity'])}")
    if s["failed"]:
        md += ["", "## Failed trials", "", "| trial | reading | site | strategy | rep | reason |", "|---|---|---|---|---|---|"]
        for f in s["failed"]:
            md.append(f"| {f['trial_id']} | {f['reading']} | {f['location']} | {f['strategy']} | {f['repetition']} | "
                      f"{str(f['reason']).splitlines()[0][:120] if f['reason'] else ''} |")
    md += [""] + [f"![{f}]({f})" for f in figs]
    return "\n".join(md)
