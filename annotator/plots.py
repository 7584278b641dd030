"""The evaluation figures (the paper's Fig. 6 and Fig. 7) as interactive plotly plots.

Both read an evaluation stored by the ``evaluate`` job (kind
``"leave_one_out"``, metrics from ``planner.evaluation.summarise``):

- Fig. 6: grasp transfer success rate per category part, for all template
  grasps (blue), the 5 % best by T without the local optimisation (yellow)
  and with it (red);
- Fig. 7: average success rate when applying the top p % of templates by T,
  over the whole data set (and per category).
"""

from __future__ import annotations

from annotator.markup import escape

EVALUATION_KIND = "leave_one_out"
"""Evaluation kind written by the ``evaluate`` job."""

FIG6_SERIES = (("success_all", "all grasps", "#1f77b4"),
               ("success_top5", "top 5 % by T", "#e6c619"),
               ("success_top5_optimised", "top 5 % by T, optimised", "#d62728"))


def fig6(metrics: dict):
    """Fig. 6: a grouped bar chart of success rates per category/part (``go.Figure``)."""
    import plotly.graph_objects as go

    parts = [p for p in metrics.get("parts", []) if p.get("folds", 0)]
    x = [f"{escape(p['category'])}/{escape(p['part'])}" for p in parts]  # plotly reads tags
    fig = go.Figure()
    for key, name, color in FIG6_SERIES:
        y = [None if p.get(key) is None else 100.0 * p[key] for p in parts]
        fig.add_bar(x=x, y=y, name=name, marker_color=color,
                    hovertemplate="%{x}<br>%{y:.1f} %<extra>" + name + "</extra>")
    fig.update_layout(barmode="group", title="Fig. 6: grasp transfer success rate",
                      yaxis_title="success rate (%)", yaxis_range=[0, 100],
                      margin=dict(l=40, r=10, t=40, b=80), legend=dict(orientation="h"))
    return fig


def fig7(metrics: dict):
    """Fig. 7: success rate of the top p % templates by T (``go.Figure``)."""
    import plotly.graph_objects as go

    pct = list(metrics.get("percentages", []))
    fig = go.Figure()
    overall = metrics.get("overall", {}).get("curve")
    if overall:
        fig.add_scatter(x=pct, y=[None if v is None else 100.0 * v for v in overall],
                        mode="lines+markers", name="all categories", line=dict(width=3))
    for cat, group in sorted(metrics.get("categories", {}).items()):
        if group.get("curve"):
            fig.add_scatter(x=pct, y=[None if v is None else 100.0 * v for v in group["curve"]],
                            mode="lines+markers", name=escape(cat), line=dict(dash="dot"))
    fig.update_layout(title="Fig. 7: average success rate of the top-ranked templates",
                      xaxis_title="top templates by T (%)", yaxis_title="success rate (%)",
                      yaxis_range=[0, 100], margin=dict(l=40, r=10, t=40, b=40),
                      legend=dict(orientation="h"))
    return fig


class PlotsView:
    """The evaluation figures of a chosen stored evaluation, for one client."""

    def __init__(self, app, client, access) -> None:
        self.app, self.client, self.store, self.access = app, client, app.store, access
        self.visible = False
        self.plot_handles: list = []
        gui = client.gui
        self.folder = gui.add_folder("Evaluation figures", order=50)
        with self.folder:
            self.eval_dd = gui.add_dropdown("Evaluation", ["(none)"])
            self.refresh_btn = gui.add_button("Refresh")
            self.info_md = gui.add_markdown("")
            self.plot_folder = gui.add_folder("Figures")
        self.eval_dd.on_update(lambda _: self.show())
        self.refresh_btn.on_click(lambda _: self.refresh())

    def refresh(self) -> None:
        """List the stored evaluations (newest first) and draw the chosen one."""
        rows = self.store.list_evaluations(kind=EVALUATION_KIND)[::-1]
        self.rows = {r.id: r for r in rows}
        self.eval_dd.options = [
            f"{r.id}: {r.category or 'all'} / {r.hand or '-'}" for r in rows] or ["(none)"]
        self.show()

    def show(self) -> list:
        for h in self.plot_handles:
            h.remove()
        self.plot_handles = []
        text = self.eval_dd.value
        if not text or not text[0].isdigit():
            self.info_md.content = ("No evaluation stored yet: start one in the Jobs view "
                                    "(or `partgrasp` evaluate).")
            return []
        row = self.store.list_evaluations(kind=EVALUATION_KIND)
        row = {r.id: r for r in row}[int(text.split(":", 1)[0])]
        m = row.metrics
        ov = m.get("overall", {})
        self.info_md.content = (
            f"Evaluation {row.id}: {len(m.get('parts', []))} parts, "
            f"{ov.get('folds', 0)} folds; overall success {_pct(ov.get('success_all'))} "
            f"(top 5 %: {_pct(ov.get('success_top5'))}, optimised "
            f"{_pct(ov.get('success_top5_optimised'))}).")
        with self.plot_folder:
            self.plot_handles = [self.client.gui.add_plotly(fig6(m), aspect=1.2),
                                 self.client.gui.add_plotly(fig7(m), aspect=1.2)]
        return self.plot_handles

    def set_visible(self, visible: bool) -> None:
        if visible and not self.visible:
            self.visible = True
            self.refresh()
        self.visible = visible
        self.folder.visible = visible


def _pct(v) -> str:
    return "-" if v is None else f"{100.0 * v:.1f} %"
