"""PNG plots and an HTML page of a leave-one-out evaluation (the paper's Fig. 6 and Fig. 7).

Input is the dict of :func:`planner.evaluation.summarise`. matplotlib is
imported lazily and drawn with the non-interactive Agg backend.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

FIG6 = "fig6_success_by_part.png"
FIG7 = "fig7_success_vs_top_percentage.png"
PAGE = "index.html"


def _pct(x) -> str:
    return "n/a" if x is None else f"{100.0 * x:.1f} %"


def plot_fig6(summary: dict, path: Path) -> Path:
    """Bar chart: per category part, success over all / top 5 % / top 5 % optimised."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    parts = summary["parts"]
    labels = [f"{p['category']}\n{p['part']}" for p in parts]
    keys = (("success_all", "all templates", "#4c72b0"),
            ("success_top5", "5 % best by T", "#dd8452"),
            ("success_top5_optimised", "5 % best, optimised", "#c44e52"))
    x = np.arange(len(parts))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(parts) + 2), 4.4), dpi=110)
    for i, (k, name, colour) in enumerate(keys):
        vals = [100.0 * (p.get(k) or 0.0) for p in parts]
        ax.bar(x + (i - 1) * 0.27, vals, 0.27, label=name, color=colour)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("transfer success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_title("Grasp transfer success per category part (leave-one-out)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_fig7(summary: dict, path: Path) -> Path:
    """Line plot: success rate of the top p % templates by T, overall and per category."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pct = summary["percentages"]
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=110)
    for cat, d in summary["categories"].items():
        if d.get("curve"):
            ax.plot(pct, [100.0 * (v or 0.0) for v in d["curve"]], marker=".", lw=1,
                    alpha=0.7, label=cat)
    if summary["overall"].get("curve"):
        ax.plot(pct, [100.0 * (v or 0.0) for v in summary["overall"]["curve"]], marker="o",
                lw=2.5, color="black", label="all")
    ax.set_xlabel("top templates by T [%]")
    ax.set_ylabel("transfer success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_title("Success rate of the best-ranked templates")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_report(summary: dict, folder: str | Path, *, title: str = "PartGrasp evaluation",
                 info: dict | None = None) -> Path:
    """Write both PNGs, ``summary.json`` and ``index.html`` into ``folder``; return the page."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    plot_fig6(summary, out / FIG6)
    plot_fig7(summary, out / FIG7)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    rows = []
    for p in summary["parts"]:
        rows.append(
            "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in (
                p["category"], p["part"], p["instances"], f"{p.get('templates_per_fold', 0):.1f}",
                _pct(p.get("success_all")), _pct(p.get("success_top5")),
                _pct(p.get("success_top5_optimised")),
                "n/a" if p.get("spearman_T_success") is None
                else f"{p['spearman_T_success']:.3f}",
                _pct(p.get("part_touch")), _pct(p.get("part_touch_top5")),
                _pct(p.get("part_touch_top5_optimised")),
                "n/a" if p.get("rejected_off_part") is None
                else f"{p['rejected_off_part']:.1f}",
                _pct(p.get("physics_all")), _pct(p.get("physics_top5")),
                _pct(p.get("physics_top5_optimised")))) + "</tr>")
    curve = summary["overall"].get("curve") or []
    curve_rows = "".join(f"<tr><td>{p} %</td><td>{_pct(v)}</td></tr>"
                         for p, v in zip(summary["percentages"], curve, strict=False))
    meta = "".join(f"<li>{html.escape(str(k))}: {html.escape(json.dumps(v))}</li>"
                   for k, v in (info or {}).items())
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}
</style></head><body>
<h1>{html.escape(title)}</h1>
<ul>{meta}</ul>
<h2>Fig. 6: transfer success per category part</h2>
<img src="{FIG6}" alt="Fig. 6">
<table><tr><th>category</th><th>part</th><th>instances</th><th>templates / fold</th>
<th>all</th><th>top 5 %</th><th>top 5 % optimised</th><th>Spearman(T, success)</th>
<th>part touch: all</th><th>part touch: top 5 %</th><th>part touch: top 5 % opt.</th>
<th>rejected off the part / fold</th>
<th>physics: all</th><th>physics: top 5 %</th><th>physics: top 5 % opt.</th></tr>
{''.join(rows)}</table>
<h2>Fig. 7: success of the top p % by T (whole data set)</h2>
<img src="{FIG7}" alt="Fig. 7">
<table><tr><th>top</th><th>success</th></tr>{curve_rows}</table>
<p>Overall Spearman rank correlation between T and observed success:
{summary['overall'].get('spearman_T_success')}</p>
</body></html>
"""
    path = out / PAGE
    path.write_text(page)
    return path
