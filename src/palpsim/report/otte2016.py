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
from .. import jsonio

__all__ = ["write_report", "collect", "analyse", "PAPER", "FINDINGS"]

# Seed 000 results (docs/hardware.md, C) [mN]
PAPER = {
    "rmse_mN": {"A": 5.34, "B": 2.66, "C": 2.97},
    "rmse_per_modulus_mN": {"18.1": 1.92, "38.0": 2.26, "82.7": 2.69},
    "loto_mN": [1.66, 6.98],
    "lomo_mN": {"18.1": 6.54, "38.0": 5.04, "82.7": 6.77},
    "force_max_mN": 20.0,
    "best_spread": 1.6,
}
FINDINGS = {
    "normals_better_than_indentation": "B (normals) has a lower median RMSE than A (indentation)",
    "both_not_better_than_normals": "C (both) is not better than B (normals)",
    "error_grows_with_modulus": "per-modulus RRSV median RMSE increases with the modulus",
    "extrapolation_worse_than_interpolation":
        "leave-one-modulus-out: the outer moduli (18.1, 82.7 kPa) have a larger RMSE than the middle one",
}


def collect(campaign_dir: str | Path) -> dict:
    """Design matrices and labels from the ok trials: ``{"X": {A,B,C}, "y" [N], "modulus" [Pa],
    "trajectory", "pose", "set_id", "n_trials"}``."""
    from ..campaign.store import read_trial

    X = {"A": [], "B": [], "C": []}
    y, mod, traj, pose, sid = [], [], [], [], []
    n = 0
    for k, f in enumerate(sorted((Path(campaign_dir) / "trials").glob("*.h5"))):
        td = read_trial(f)
        if td.status != "ok" or "features/C" not in td.arrays:
            continue
        n += 1
        Fm = np.asarray(td.arrays["ft/nano43/force_magnitude"], float)[1:]  # P1..PN
        for fs in X:
            X[fs].append(np.asarray(td.arrays[f"features/{fs}"], float))
        m = len(Fm)
        y.append(Fm)
        mod.append(np.full(m, float(td.params["E_kpa"]) * 1e3))
        traj.append(np.full(m, str(td.params["trajectory"]), dtype=object))
        pose.append(np.arange(1, m + 1))
        sid.append(np.full(m, k))
    if not n:
        raise ValueError(f"{campaign_dir}: no ok otte2016_pose_set trials with features")
    return {"X": {fs: np.vstack(v) for fs, v in X.items()}, "y": np.concatenate(y), "modulus": np.concatenate(mod),
            "trajectory": np.concatenate(traj).astype(str), "pose": np.concatenate(pose),
            "set_id": np.concatenate(sid), "n_trials": n}


def analyse(ds: dict, rng: np.random.Generator, n_repeats: int = 1000, spreads=None) -> dict:
    """All protocols; RMSE values in N."""
    from ..estimation import (SPREADS, leave_one_group_out, leave_one_modulus_out, leave_one_trajectory_out,
                              rrsv, rrsv_per_modulus, spread_search)

    spreads = SPREADS if spreads is None else np.asarray(spreads, float)
    X, y = ds["X"], ds["y"]
    search = spread_search(X["C"], y, rng, spreads=spreads, n_repeats=n_repeats)
    s = float(search.best_spread)
    sets = {fs: rrsv(X[fs], y, s, rng, n_repeats) for fs in ("A", "B", "C")}
    per_mod = rrsv_per_modulus(X["C"], y, ds["modulus"], s, rng, n_repeats) if len(np.unique(ds["modulus"])) > 0 else {}
    out = {"search": search, "spread": s, "sets": sets, "per_modulus": per_mod}
    out["loto"] = leave_one_trajectory_out(X["C"], y, ds["trajectory"], s) if len(np.unique(ds["trajectory"])) > 1 else None
    out["lomo"] = leave_one_modulus_out(X["C"], y, ds["modulus"], s) if len(np.unique(ds["modulus"])) > 1 else None
    out["lopo"] = leave_one_group_out(X["C"], y, ds["pose"], s) if len(np.unique(ds["pose"])) > 1 else None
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
    from ..estimation import fit_grnn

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
    for ax, key, title in ((axs[0], "loto", "leave-one-trajectory-out"), (axs[1], "lomo", "leave-one-modulus-out")):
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
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name


def _findings(summary: dict) -> dict:
    r = summary["rmse_mN"]
    pm = summary["rmse_per_modulus_mN"]
    lomo = summary["lomo_mN"]
    out = {"normals_better_than_indentation": bool(r["B"] < r["A"]),
           "both_not_better_than_normals": bool(r["C"] >= r["B"])}
    ks = sorted(pm, key=float)
    out["error_grows_with_modulus"] = bool(len(ks) >= 2 and all(pm[a] < pm[b] for a, b in zip(ks, ks[1:])))
    if len(lomo) >= 3:
        ks = sorted(lomo, key=float)
        mid = lomo[ks[len(ks) // 2]]
        out["extrapolation_worse_than_interpolation"] = bool(lomo[ks[0]] > mid and lomo[ks[-1]] > mid)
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
    summary = {
        "rmse_mN": {fs: med(a["sets"][fs]) for fs in ("A", "B", "C")},
        "rmse_per_modulus_mN": {_kpa(m): med(v) for m, v in a["per_modulus"].items()},
        "best_spread": a["spread"],
        "loto_mN": [] if a["loto"] is None else [float(1e3 * v) for v in a["loto"].rmse],
        "loto_labels": [] if a["loto"] is None else [str(v) for v in a["loto"].labels],
        "lopo_mN": [] if a["lopo"] is None else [float(1e3 * v) for v in a["lopo"].rmse],
        "lomo_mN": {} if a["lomo"] is None else {_kpa(m): float(1e3 * v) for m, v in zip(a["lomo"].labels, a["lomo"].rmse)},
        "force_range_mN": [float(1e3 * y.min()), float(1e3 * y.max())],
        "n_samples": int(len(y)), "n_trials": int(ds["n_trials"]), "n_repeats": int(n_repeats), "seed": int(seed),
    }
    summary["findings"] = _findings(summary)
    files = _figures(ds, a, out)
    jsonio.write_json(out / "summary.json", summary)
    (out / "report.md").write_text(_markdown(summary, files, campaign_dir))
    return summary


def _fmt(v) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def _markdown(s: dict, files: list[str], campaign_dir) -> str:
    P = PAPER
    rows = [("RMSE set B (normals) [mN]", P["rmse_mN"]["B"], s["rmse_mN"]["B"]),
            ("RMSE set A (indentation) [mN]", P["rmse_mN"]["A"], s["rmse_mN"]["A"]),
            ("RMSE set C (both) [mN]", P["rmse_mN"]["C"], s["rmse_mN"]["C"])]
    for k in ("18.1", "38.0", "82.7"):
        rows.append((f"RRSV median RMSE, {k} kPa [mN]", P["rmse_per_modulus_mN"][k], s["rmse_per_modulus_mN"].get(k)))
    lo = s["loto_mN"]
    rows.append(("LOTO smallest RMSE [mN]", P["loto_mN"][0], min(lo) if lo else None))
    rows.append(("LOTO largest RMSE [mN]", P["loto_mN"][1], max(lo) if lo else None))
    for k in ("18.1", "38.0", "82.7"):
        rows.append((f"LOMO RMSE, {k} kPa held out [mN]", P["lomo_mN"][k], s["lomo_mN"].get(k)))
    rows.append(("largest force [mN]", P["force_max_mN"], s["force_range_mN"][1]))
    rows.append(("best spread", P["best_spread"], s["best_spread"]))
    lines = [f"# Otte et al. 2016 (seed 000) in simulation: {Path(campaign_dir).name}", "",
             f"{s['n_trials']} pose sets, {s['n_samples']} samples; RRSV {s['n_repeats']} repeats at 3:1, seed {s['seed']}. "
             "X = OCT features only, y = |F| of the Nano43 tared at P0. The paper's spread is in its own feature "
             "scale (docs/estimation.md); ours is σ on z-scored features.", "",
             "| quantity | paper | simulation |", "|---|---|---|"]
    lines += [f"| {n} | {_fmt(p)} | {_fmt(v)} |" for n, p, v in rows]
    if s["loto_mN"]:
        lines += ["", "LOTO per trajectory [mN]: " + ", ".join(f"{l} {v:.2f}" for l, v in zip(s["loto_labels"], s["loto_mN"]))]
    if s["lopo_mN"]:
        lines += ["", "Leave-one-pose-out (the Fig. 8 top reading with 10 validation sets) [mN]: "
                  + ", ".join(f"P{i + 1} {v:.2f}" for i, v in enumerate(s["lopo_mN"]))]
    lines += ["", "## Findings of the paper", "", "| finding | holds in simulation |", "|---|---|"]
    for k, text in FINDINGS.items():
        v = s["findings"].get(k)
        lines.append(f"| {text} | {'n/a (needs 3 moduli)' if v is None else ('yes' if v else 'no')} |")
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in files] + [""]
    return "\n".join(lines)
