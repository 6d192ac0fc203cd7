"""Report for ``closed_loop_indentation`` campaigns: OCT-estimated vs true force over time.

Per ok trial: one figure with the OCT/GRNN estimate (the controller's input), the Nano43
(ground truth sensor) and the FE force on one time axis, the target, and the RMSE of the
estimate against the Nano43 and the FE; ``report.md`` and ``summary.json`` (forces in mN).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from ... import jsonio
from ..common import save_figure

__all__ = ["write_report", "collect"]


def collect(campaign_dir: str | Path) -> list[dict]:
    """One dict per ok trial: time series [s, N] and scalars."""
    from ...campaign.dataset import Dataset

    rows = []
    for td in Dataset.from_campaign(campaign_dir):
        if td.status != "ok" or "estimator/force" not in td.arrays:
            continue
        a = td.arrays
        rows.append({
            "trial_id": td.trial_id, "stop_reason": str(td.attrs.get("result.stop_reason", td.attrs.get("stop_reason", ""))),
            "t": np.asarray(a["estimator/time"], float), "oct": np.asarray(a["estimator/force"], float),
            "nano43": np.asarray(a["estimator/nano43_force"], float), "true": np.asarray(a["estimator/true_force"], float),
            "gt_t": np.asarray(a["ground_truth/time"], float), "gt_F": np.asarray(a["ground_truth/force_magnitude"], float),
            "depth": np.asarray(a["controller/depth"], float),
            "summary": {k: float(v[0] if isinstance(v, tuple) else v) for k, v in td.summary.items()},
        })
    return rows


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir) if out_dir is not None else Path(campaign_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    rows = collect(campaign_dir)
    trials, figs = [], []
    for k, r in enumerate(rows):
        s = r["summary"]
        tgt = s.get("target_force", math.nan)
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, height_ratios=(3, 1))
        ax.plot(r["gt_t"], 1e3 * r["gt_F"], color="0.7", lw=0.8, label="FE force (1 kHz)")
        ax.plot(r["t"], 1e3 * r["nano43"], "s-", ms=3, label=f"Nano43 (RMSE vs OCT {1e3 * s['rmse_oct_vs_nano43']:.2f} mN)")
        ax.plot(r["t"], 1e3 * r["oct"], "o-", ms=3, label=f"OCT/GRNN estimate (RMSE vs FE {1e3 * s['rmse_oct_vs_true']:.2f} mN)")
        ax.axhline(1e3 * tgt, color="k", ls="--", lw=0.8, label="target")
        ax.set_ylabel("force [mN]")
        ax.legend(fontsize=8)
        ax.set_title(f"closed-loop indentation {r['trial_id']} ({r['stop_reason']})")
        ax2.step(r["t"], 1e3 * r["depth"], where="post")
        ax2.set_ylabel("depth [mm]")
        ax2.set_xlabel("time since P0 [s]")
        figs.append(save_figure(fig, out, f"closed_loop_{k}.png", dpi=110))
        trials.append({"trial_id": r["trial_id"], "stop_reason": r["stop_reason"], "target_mN": 1e3 * tgt,
                       "rmse_oct_vs_nano43_mN": 1e3 * s["rmse_oct_vs_nano43"], "rmse_oct_vs_true_mN": 1e3 * s["rmse_oct_vs_true"],
                       "hold_mean_true_mN": 1e3 * s["hold_mean_true_force"], "hold_error_true_mN": 1e3 * s["hold_error_true"],
                       "max_true_mN": 1e3 * s["max_true_force"], "n_iterations": int(len(r["t"])),
                       "hold_mean_nano43_mN": 1e3 * s["hold_mean_nano43_force"] if "hold_mean_nano43_force" in s else None,
                       "estimate_at_p0_mN": 1e3 * s["estimate_at_p0"] if "estimate_at_p0" in s else None})
    summary = {"n_trials_ok": len(rows), "trials": trials,
               "rmse_oct_vs_nano43_mN": float(np.mean([t["rmse_oct_vs_nano43_mN"] for t in trials])) if trials else None,
               "rmse_oct_vs_true_mN": float(np.mean([t["rmse_oct_vs_true_mN"] for t in trials])) if trials else None}
    jsonio.write_json(out / "summary.json", summary)
    md = ["# Closed-loop indentation on the OCT force estimate", "",
          "The controller sees only the OCT/GRNN estimate; the Nano43 and the FE force are ground truth.", "",
          "| trial | stop | target [mN] | RMSE OCT vs Nano43 [mN] | RMSE OCT vs FE [mN] | hold mean FE [mN] | "
          "hold mean Nano43 [mN] | OCT estimate at P0 [mN] | max FE [mN] |",
          "|---|---|---|---|---|---|---|---|---|"]
    f2 = lambda v: "—" if v is None else f"{v:.2f}"  # noqa: E731
    for t in trials:
        md.append(f"| {t['trial_id']} | {t['stop_reason']} | {t['target_mN']:.1f} | {t['rmse_oct_vs_nano43_mN']:.2f} | "
                  f"{t['rmse_oct_vs_true_mN']:.2f} | {t['hold_mean_true_mN']:.2f} | {f2(t['hold_mean_nano43_mN'])} | "
                  f"{f2(t['estimate_at_p0_mN'])} | {t['max_true_mN']:.2f} |")
    md += [""] + [f"![{f}]({f})" for f in figs]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return summary
