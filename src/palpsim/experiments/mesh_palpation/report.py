"""Report of a ``mesh_palpation`` campaign: one row per trial (site, strategy, nodule, the
site normal's tilt, stop reason and the palpation summary scalars), as ``summary.json``
(strict JSON) and ``report.md``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["write_report"]


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None) -> dict:
    from ... import jsonio
    from ...campaign.dataset import Dataset

    out = Path(out_dir) if out_dir is not None else Path(campaign_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    ds = Dataset.from_campaign(campaign_dir, kind="mesh_palpation")
    rows = []
    for t in ds.ok():
        p, a = t.params, t.attrs
        rows.append({"trial_id": t.trial_id, "strategy": p.get("strategy"), "nodule": p.get("nodule"),
                     "site_mm": [p.get("site_x_mm"), p.get("site_y_mm")],
                     "stop_reason": a.get("result.stop_reason", a.get("stop_reason")),
                     "summary": {k: v for k, (v, _unit) in t.summary.items()}})
    summary = {"kind": "mesh_palpation", "trials": rows, "failed": len(ds) - len(rows)}
    jsonio.write_json(out / "summary.json", summary)
    keys = sorted({k for r in rows for k in r["summary"] if k != "normal_tilt_deg"})[:6]
    lines = ["# mesh_palpation campaign", "",
             "| trial | strategy | nodule | site (x, y) mm | normal tilt deg | stop | " + " | ".join(keys) + " |",
             "|" + "---|" * (6 + len(keys))]
    for r in rows:
        s = r["summary"]
        vals = " | ".join(f"{s[k]:.4g}" if isinstance(s.get(k), float) else str(s.get(k, "")) for k in keys)
        lines.append(f"| {r['trial_id']} | {r['strategy']} | {r['nodule']} | {r['site_mm'][0]}, {r['site_mm'][1]} | "
                     f"{s.get('normal_tilt_deg', float('nan')):.3g} | {r['stop_reason']} | {vals} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return summary
