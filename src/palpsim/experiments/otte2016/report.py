"""Report for ``otte2016_pose_set`` campaigns (seed 000, Otte et al. 2016, Figs 5-9).

From the campaign dataset alone: X = the OCT features of poses P1..PN (sets A, B, C), y =
|F| of the Nano43 (tared at P0) [N, reported in mN], modulus and trajectory labels. Runs the
paper's protocols through :mod:`palpsim.estimation` (spread search by RRSV 3:1, feature sets,
per-modulus RRSV, leave-one-trajectory-out, leave-one-modulus-out), writes the figures,
``report.md`` (paper | simulation table, which findings hold) and ``summary.json``.
Nothing is tuned to match the paper; FE ground truth is never used by the estimator.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from ... import jsonio
from ..common import save_figure
from .trial import collect  # the one seed 000 design-matrix loader (re-exported)

__all__ = ["write_report", "collect", "analyse", "PAPER", "FINDINGS"]

# Seed 000 results (Otte et al. 2016) [mN]; where each comes from is in PAPER_SOURCE
PAPER = {
    "rmse_mN": {"A": 5.34, "B": 2.66, "C": 2.97},
    "rmse_per_modulus_mN": {"18.1": 1.92, "38.0": 2.26, "82.7": 2.69},
    "loto_mN": [1.66, 6.98],
    "lomo_mN": {"18.1": 6.54, "38.0": 5.04, "82.7": 6.77},
    "force_max_mN": 20.0,
    "best_spread": 1.6,
}
PAPER_SOURCE = {
    "rmse_mN": "text, Sec. III (also Fig. 7 legend)",
    "rmse_per_modulus_mN": "text, Sec. III (Fig. 9 legend gives 2.68 for 82.7 kPa)",
    "loto_mN": "text, Sec. III (Fig. 8 top: 10 validation sets on its x axis)",
    "lomo_mN": "text, Sec. III (Fig. 8 bottom)",
    "force_max_mN": "Fig. 5 axis (0 ... 20 mN; caption: fewer measurements at high force)",
    "best_spread": "text, Sec. III (Fig. 6)",
}
TOL_MN = 0.3  # mN: a difference of RRSV medians within +-TOL_MN counts as "no difference" (issue 14)
FINDINGS = {
    "normals_better_than_indentation":
        f"B (normals) better than A (indentation): paired median of RMSE_B - RMSE_A < -{TOL_MN} mN",
    "both_not_better_than_normals":
        f"C (both) not better than B (normals): paired median of RMSE_C - RMSE_B >= -{TOL_MN} mN",
    "error_grows_with_modulus":
        f"per-modulus RRSV median RMSE increases with the modulus, each step by > {TOL_MN} mN",
    "extrapolation_worse_than_interpolation":
        f"leave-one-modulus-out: the outer moduli (18.1, 82.7 kPa) have an RMSE > the middle one + {TOL_MN} mN",
}
FEATURE_BOUNDS = {"A": (0, 36), "B": (0, 72), "C": (0, 36, 108)}  # fields: dS (36 blocks), dn (72)


def analyse(ds: dict, rng: np.random.Generator, n_repeats: int = 1000, spreads=None) -> dict:
    """All protocols; RMSE values in N.

    Paper-faithful: spread search on C, RRSV of A/B/C (on the SAME splits: paired), RRSV per
    modulus, leave-one-trajectory-out, leave-one-pose-set-out (the set number 1..10 of
    Table I held out across trajectories and moduli: 10 validation sets, as Fig. 8 top's
    axis), leave-one-modulus-out, leave-one-pose-out. Diagnostics (each with its own spread
    search, on the same splits): C with whole-field scaling, A reduced to one scalar depth,
    and the GRNN on FE ground truth (true tip depth + commanded lateral displacement)."""
    from ...estimation import (SPREADS, leave_one_group_out, leave_one_modulus_out, leave_one_trajectory_out,
                              rrsv_per_modulus, scale_fields, spread_search)

    spreads = SPREADS if spreads is None else np.asarray(spreads, float)
    X, y = ds["X"], ds["y"]
    split_seed = int(rng.integers(2**31))
    paired = lambda: np.random.default_rng(split_seed)  # noqa: E731  (the same masks for every row)
    search = spread_search(X["C"], y, paired(), spreads=spreads, n_repeats=n_repeats)
    s = float(search.best_spread)
    sets = {fs: spread_search(X[fs], y, paired(), spreads=[s], n_repeats=n_repeats).rmse[0] for fs in ("A", "B", "C")}
    per_mod = rrsv_per_modulus(X["C"], y, ds["modulus"], s, rng, n_repeats) if len(np.unique(ds["modulus"])) > 0 else {}
    out = {"search": search, "spread": s, "sets": sets, "per_modulus": per_mod}
    out["loto"] = leave_one_trajectory_out(X["C"], y, ds["trajectory"], s) if len(np.unique(ds["trajectory"])) > 1 else None
    out["loso"] = leave_one_group_out(X["C"], y, ds["set_index"] + 1, s) if len(np.unique(ds["set_index"])) > 1 else None
    out["lomo"] = leave_one_modulus_out(X["C"], y, ds["modulus"], s) if len(np.unique(ds["modulus"])) > 1 else None
    out["lopo"] = leave_one_group_out(X["C"], y, ds["pose"], s) if len(np.unique(ds["pose"])) > 1 else None

    def diag(Xd, yd, normalisation="global"):
        sr = spread_search(Xd, yd, paired(), spreads=spreads, n_repeats=n_repeats, normalisation=normalisation)
        i = int(np.argmin(sr.median))
        return {"spread": float(sr.spreads[i]), "rmse": sr.rmse[i]}

    d = {"C_whole_field": diag(scale_fields(X["C"], FEATURE_BOUNDS["C"]), y, "none"),
         "A_scalar_depth": diag(-X["A"].min(axis=1, keepdims=True), y)}
    if np.all(np.isfinite(ds["tip_depth"])):
        fe = np.column_stack([ds["tip_depth"], ds["displacement"][:, :2]])
        d["fe_tip_depth_nano43"] = diag(fe, y)
        if np.all(np.isfinite(ds["force_true"])):
            d["fe_tip_depth_fe_force"] = diag(fe, ds["force_true"])
    out["diagnostics"] = d
    return out


def _kpa(m) -> str:
    return f"{float(m) / 1e3:.1f}"


def _figures(ds: dict, a: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    X, y = ds["X"], ds["y"]
    # Fig 5: predicted vs measured (RRSV-like: one 3:1 split's held-out predictions)
    from ...estimation import fit_grnn

    rng = np.random.default_rng(0)
    idx = rng.permutation(len(y))
    ntr = int(round(0.75 * len(y)))
    tr, te = idx[:ntr], idx[ntr:]
    pred = fit_grnn(X["C"][tr], y[tr], a["spread"]).predict(X["C"][te]) if len(te) else np.zeros(0)
    fig, ax = plt.subplots(figsize=(4.5, 4))
    lim = 1e3 * max(float(y.max()), 1e-6) * 1.05
    ax.plot([0, lim], [0, lim], "g-", label="ideal characteristic")
    ax.plot(1e3 * y[te], 1e3 * pred, "o", mfc="none", label="predicted force")
    ax.set(xlabel="Force in mN", ylabel="Force in mN", title="Fig 5: regression characteristic (set C)")
    ax.legend()
    files.append(_save(fig, out / "fig5_characteristic.png"))
    # Fig 6: spread search
    sr = a["search"]
    r = 1e3 * sr.rmse
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.fill_between(sr.spreads, r.min(axis=1), r.max(axis=1), color="g", alpha=0.3, label="min / max")
    ax.fill_between(sr.spreads, np.quantile(r, 0.25, axis=1), np.quantile(r, 0.75, axis=1), color="b", alpha=0.4,
                    label="25 / 75 %")
    ax.plot(sr.spreads, np.median(r, axis=1), "k-", label="median")
    ax.set(xlabel="spread", ylabel="Force RMSE in mN", title=f"Fig 6: spread search (best {a['spread']:.1f})")
    ax.legend()
    files.append(_save(fig, out / "fig6_spread_search.png"))
    # Fig 7: feature sets
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for fs, name in (("B", "Normals"), ("A", "Indentation"), ("C", "Both")):
        v = 1e3 * a["sets"][fs]
        ax.hist(v, bins=30, weights=np.full(len(v), 1 / len(v)), histtype="step", label=f"{name}: Median = {np.median(v):.2f}")
    ax.set(xlabel="Force RMSE in mN", ylabel="Relative Frequency", title="Fig 7: feature sets (RRSV)")
    ax.legend()
    files.append(_save(fig, out / "fig7_feature_sets.png"))
    # Fig 8: LOTO / LOPO (top), LOMO (bottom)
    fig, axs = plt.subplots(2, 1, figsize=(5, 5.5))
    for ax, key, title in ((axs[0], "loso", "leave-one-pose-set-out"), (axs[1], "lomo", "leave-one-modulus-out")):
        h = a.get(key)
        if h is None:
            ax.text(0.5, 0.5, "one group only", ha="center", transform=ax.transAxes)
        else:
            labels = [(_kpa(v) + " kPa") if key == "lomo" else str(v) for v in h.labels]
            ax.bar(range(len(labels)), 1e3 * h.rmse)
            ax.set_xticks(range(len(labels)), labels, fontsize=7)
        ax.set(ylabel="Force RMSE in mN", title=f"Fig 8: {title}")
    fig.tight_layout()
    files.append(_save(fig, out / "fig8_leave_one_out.png"))
    # Fig 9: per modulus
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for m, v in a["per_modulus"].items():
        v = 1e3 * v
        ax.hist(v, bins=30, weights=np.full(len(v), 1 / len(v)), histtype="step", label=f"{_kpa(m)} kPa: Median = {np.median(v):.2f}")
    ax.set(xlabel="Force RMSE in mN", ylabel="Relative Frequency", title="Fig 9: RRSV per modulus")
    ax.legend()
    files.append(_save(fig, out / "fig9_per_modulus.png"))
    return files


def _save(fig, path: Path) -> str:
    return save_figure(fig, path.parent, path.name, dpi=110, tight=False)


def _findings(summary: dict) -> dict:
    """Each finding with the tolerance TOL_MN [mN]; A/B/C compare paired per-repeat differences."""
    pm = summary["rmse_per_modulus_mN"]
    lomo = summary["lomo_mN"]
    dp = summary["paired_difference_mN"]
    out = {"normals_better_than_indentation": bool(dp["B-A"] < -TOL_MN),
           "both_not_better_than_normals": bool(dp["C-B"] >= -TOL_MN)}
    ks = sorted(pm, key=float)
    out["error_grows_with_modulus"] = (bool(all(pm[b] > pm[a] + TOL_MN for a, b in zip(ks, ks[1:])))
                                       if len(ks) >= 2 else None)
    if len(lomo) >= 3:
        ks = sorted(lomo, key=float)
        mid = lomo[ks[len(ks) // 2]]
        out["extrapolation_worse_than_interpolation"] = bool(lomo[ks[0]] > mid + TOL_MN and lomo[ks[-1]] > mid + TOL_MN)
    else:
        out["extrapolation_worse_than_interpolation"] = None
    return out


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None, *, n_repeats: int = 1000,
                 seed: int = 2016, spreads=None) -> dict:
    """Figures, ``report.md`` and ``summary.json`` in ``out_dir`` (default ``DIR/report``); returns the summary."""
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    ds = collect(campaign_dir)
    a = analyse(ds, np.random.default_rng(seed), n_repeats=n_repeats, spreads=spreads)
    med = lambda v: float(1e3 * np.median(v))  # noqa: E731
    y = ds["y"]
    sets = a["sets"]
    q = lambda v: [float(1e3 * np.quantile(v, 0.25)), float(1e3 * np.quantile(v, 0.75))]  # noqa: E731
    z = ds["zero"]
    zf = 1e3 * z["force"]
    summary = {
        "rmse_mN": {fs: med(sets[fs]) for fs in ("A", "B", "C")},
        "rmse_quartiles_mN": {fs: q(sets[fs]) for fs in ("A", "B", "C")},
        "paired_difference_mN": {"B-A": med(sets["B"] - sets["A"]), "C-B": med(sets["C"] - sets["B"]),
                                 "C-A": med(sets["C"] - sets["A"])},
        "tolerance_mN": TOL_MN,
        "rmse_per_modulus_mN": {_kpa(m): med(v) for m, v in a["per_modulus"].items()},
        "best_spread": a["spread"],
        "loto_mN": [] if a["loto"] is None else [float(1e3 * v) for v in a["loto"].rmse],
        "loto_labels": [] if a["loto"] is None else [str(v) for v in a["loto"].labels],
        "loso_mN": [] if a["loso"] is None else [float(1e3 * v) for v in a["loso"].rmse],
        "loso_labels": [] if a["loso"] is None else [int(v) for v in a["loso"].labels],
        "lopo_mN": [] if a["lopo"] is None else [float(1e3 * v) for v in a["lopo"].rmse],
        "lomo_mN": {} if a["lomo"] is None else {_kpa(m): float(1e3 * v) for m, v in zip(a["lomo"].labels, a["lomo"].rmse)},
        "diagnostics_mN": {k: med(v["rmse"]) for k, v in a["diagnostics"].items()},
        "diagnostics_spread": {k: v["spread"] for k, v in a["diagnostics"].items()},
        "force_range_mN": [float(1e3 * y.min()), float(1e3 * y.max())],
        "rms_force_mN": float(1e3 * np.sqrt(np.mean(y * y))),
        # label noise floor: per-axis scatter of the tared Nano43 mean at rest (the zero-force
        # samples); a perfect estimator of |F| (F >> noise) still has this RMSE against the labels
        "label_noise_floor_mN": float(np.sqrt(np.mean(zf * zf))) if len(zf) else None,
        "zero_label_mean_mN": float(np.mean(1e3 * z["y"])) if len(z["y"]) else None,
        "n_zero_samples": int(len(z["y"])),
        "n_samples": int(len(y)), "n_trials": int(ds["n_trials"]), "n_repeats": int(n_repeats), "seed": int(seed),
        "paper_source": PAPER_SOURCE,
    }
    summary["findings"] = _findings(summary)
    files = _figures(ds, a, out)
    jsonio.write_json(out / "summary.json", summary)
    md = _markdown(summary, files, campaign_dir)
    (out / "report.md").write_text(md)
    summary["table_md"] = md[md.index("| quantity |"):md.index("## Figures")].rstrip()  # table, diagnostics, findings
    return summary


def _fmt(v) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def _markdown(s: dict, files: list[str], campaign_dir) -> str:
    P, S = PAPER, PAPER_SOURCE
    d = s["diagnostics_mN"]
    rows = [("RMSE set B (normals) [mN]", P["rmse_mN"]["B"], S["rmse_mN"], s["rmse_mN"]["B"]),
            ("RMSE set A (indentation) [mN]", P["rmse_mN"]["A"], S["rmse_mN"], s["rmse_mN"]["A"]),
            ("RMSE set C (both) [mN]", P["rmse_mN"]["C"], S["rmse_mN"], s["rmse_mN"]["C"]),
            ("paired median RMSE_B - RMSE_A [mN]", P["rmse_mN"]["B"] - P["rmse_mN"]["A"],
             "difference of the text's medians (not paired)", s["paired_difference_mN"]["B-A"]),
            ("paired median RMSE_C - RMSE_B [mN]", P["rmse_mN"]["C"] - P["rmse_mN"]["B"],
             "difference of the text's medians (not paired)", s["paired_difference_mN"]["C-B"])]
    for k in ("18.1", "38.0", "82.7"):
        rows.append((f"RRSV median RMSE, {k} kPa [mN]", P["rmse_per_modulus_mN"][k], S["rmse_per_modulus_mN"],
                     s["rmse_per_modulus_mN"].get(k)))
    lo, ls = s["loto_mN"], s["loso_mN"]
    rows.append(("Fig. 8 top, smallest RMSE: leave-one-pose-set-out (10 sets) [mN]", P["loto_mN"][0], S["loto_mN"],
                 min(ls) if ls else None))
    rows.append(("Fig. 8 top, largest RMSE: leave-one-pose-set-out (10 sets) [mN]", P["loto_mN"][1], S["loto_mN"],
                 max(ls) if ls else None))
    rows.append(("leave-one-trajectory-out (6 trajectories), smallest [mN]", P["loto_mN"][0],
                 S["loto_mN"] + "; our 6 folds, not its 10", min(lo) if lo else None))
    rows.append(("leave-one-trajectory-out (6 trajectories), largest [mN]", P["loto_mN"][1],
                 S["loto_mN"] + "; our 6 folds, not its 10", max(lo) if lo else None))
    for k in ("18.1", "38.0", "82.7"):
        rows.append((f"LOMO RMSE, {k} kPa held out [mN]", P["lomo_mN"][k], S["lomo_mN"], s["lomo_mN"].get(k)))
    rows.append(("largest force [mN]", P["force_max_mN"], S["force_max_mN"], s["force_range_mN"][1]))
    rows.append(("best spread", P["best_spread"], S["best_spread"] + "; its feature scale, ours sigma on z-scores",
                 s["best_spread"]))
    diag_rows = [("C, whole-field scaling of dS and dn (not per block)", "C_whole_field"),
                 ("A as one scalar depth (deepest block)", "A_scalar_depth"),
                 ("GRNN on FE ground truth: true tip depth + lateral command, Nano43 label", "fe_tip_depth_nano43"),
                 ("GRNN on FE ground truth: true tip depth + lateral command, FE force label", "fe_tip_depth_fe_force")]
    lines = [f"# Otte et al. 2016 (seed 000) in simulation: {Path(campaign_dir).name}", "",
             f"{s['n_trials']} pose sets, {s['n_samples']} samples (P1..PN; {s['n_zero_samples']} zero-force samples at "
             f"P0 recorded, not used in the paper-faithful rows); RRSV {s['n_repeats']} repeats at 3:1, seed {s['seed']}, "
             "the same splits for A, B, C and every diagnostic (paired). X = OCT features only, y = |F| of the Nano43 "
             "tared at P0. Findings use a tolerance of "
             f"+-{s['tolerance_mN']} mN on differences of medians.", "",
             "| quantity | paper | source of the paper's number | simulation |", "|---|---|---|---|"]
    lines += [f"| {n} | {_fmt(p)} | {src} | {_fmt(v)} |" for n, p, src, v in rows]
    lines += ["", "## Diagnostics (pooled RRSV median RMSE [mN], same splits, own spread search; no paper value)", "",
              "| estimator | paper | simulation | spread |", "|---|---|---|---|",
              f"| paper-faithful: set C (per-feature z-score) | {_fmt(P['rmse_mN']['C'])} | {_fmt(s['rmse_mN']['C'])} | "
              f"{_fmt(s['best_spread'])} |"]
    for text, k in diag_rows:
        if k in d:
            lines.append(f"| {text} | — | {_fmt(d[k])} | {_fmt(s['diagnostics_spread'][k])} |")
    fl = s.get("label_noise_floor_mN")
    lines += ["", f"RMS force {_fmt(s['rms_force_mN'])} mN; forces {_fmt(s['force_range_mN'][0])} ... "
              f"{_fmt(s['force_range_mN'][1])} mN."]
    if fl is not None:
        lines += ["", f"Label noise floor: per-axis RMS of the tared Nano43 mean over one label window (the OCT "
                  f"volume's acquisition time) at rest, from the zero-force samples (window noise + tare error) = "
                  f"{_fmt(fl)} mN: the scale of error a perfect estimator would still show against labels from other "
                  f"sets (within a set the tare error is shared); |F| of that noise alone (the zero-force label) "
                  f"averages {_fmt(s['zero_label_mean_mN'])} mN."]
    if lo:
        lines += ["", "LOTO per trajectory [mN]: " + ", ".join(f"{l} {v:.2f}" for l, v in zip(s["loto_labels"], lo))]
    if ls:
        lines += ["", "Leave-one-pose-set-out (set number of Table I held out across trajectories and moduli) [mN]: "
                  + ", ".join(f"set {l} {v:.2f}" for l, v in zip(s["loso_labels"], ls))]
    if s["lopo_mN"]:
        lines += ["", "Leave-one-pose-out [mN]: " + ", ".join(f"P{i + 1} {v:.2f}" for i, v in enumerate(s["lopo_mN"]))]
    lines += ["", f"## Findings of the paper (tolerance +-{s['tolerance_mN']} mN)", "",
              "| finding | holds in simulation |", "|---|---|"]
    for k, text in FINDINGS.items():
        v = s["findings"].get(k)
        lines.append(f"| {text} | {'n/a (needs more moduli)' if v is None else ('yes' if v else 'no')} |")
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in files] + [""]
    return "\n".join(lines)
