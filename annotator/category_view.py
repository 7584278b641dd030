"""Category view: every instance of a category side by side, coloured by part name.

The same part name has the same colour on every instance (unlabelled
segments are grey), so an instance labelled inconsistently stands out. The
table below lists each instance's parts with their height along the
canonical z axis (as a fraction of the object's length): a part whose height
differs much from the same part's median on the other instances is flagged.
"""

from __future__ import annotations

import numpy as np

from annotator.markup import escape
from annotator.proposal import segment_features
from annotator.scene import (
    SegmentedMesh,
    closed_outward,
    frame_camera,
    legend_html,
    segment_colors,
)

Z_OUTLIER = 0.25
"""Flag a part whose relative height differs from the category median by more."""


class CategoryView:
    """The category view of one client."""

    ROOT = "/category"

    def __init__(self, app, client, access) -> None:
        self.app, self.client, self.store, self.access = app, client, app.store, access
        self.meshes: list[SegmentedMesh] = []
        self.labels: list = []
        gui = client.gui
        cats = [c.name for c in self.store.list_categories()] or ["hammer"]
        self.folder = gui.add_folder("Category view", order=20)
        with self.folder:
            self.category_dd = gui.add_dropdown("Category", cats, initial_value=cats[0])
            self.refresh_btn = gui.add_button("Refresh")
            self.legend = gui.add_html("")
            self.table_md = gui.add_markdown("")
        self.category_dd.on_update(lambda _: self.show())
        self.refresh_btn.on_click(lambda _: self.show())
        self.visible = False

    def clear(self) -> None:
        for m in self.meshes:
            m.remove()
        for h in self.labels:
            h.remove()
        self.meshes, self.labels = [], []

    def show(self) -> list[dict]:
        """Draw all instances of the chosen category; return the table rows."""
        self.clear()
        cat = self.store.get_category(self.category_dd.value)
        vocab = cat.part_names
        rows, x = [], 0.0
        objs = self.store.list_objects(cat.name)
        for obj in objs:
            v, f = self.store.object_mesh(obj.id)
            seg = self.store.current_segmentation(obj.id)
            width = float(np.ptp(v[:, 0])) + 0.04
            pos = np.array([x - v[:, 0].min(), 0.0, 0.0])
            x += width
            mesh = SegmentedMesh(self.app.server, self.client.scene,
                                 f"{self.ROOT}/objects/{obj.id}", position=pos,
                                 on_click=lambda _k, _e, oid=obj.id: self.open_in_labelling(oid))
            if seg is None:
                mesh.show(v, f, np.zeros(len(f), dtype=np.int32), 1,
                          segment_colors([None], vocab), closed=closed_outward(v, f))
                rows.append({"object": obj.name, "status": obj.status, "parts": {}})
            else:
                parts = self.store.list_parts(seg.id)
                names: list[str | None] = [None] * seg.n_segments
                for p in parts:
                    for s in p.segment_ids:
                        names[s] = p.name
                mesh.show(v, f, seg.face_segment, seg.n_segments, segment_colors(names, vocab),
                          closed=closed_outward(v, f))
                part_seg = np.full(seg.n_segments, len(parts), dtype=np.int64)
                for i, p in enumerate(parts):
                    part_seg[list(p.segment_ids)] = i
                fe = segment_features(v, f, part_seg[seg.face_segment], seg.face_sdf,
                                      len(parts) + 1)
                rows.append({"object": obj.name, "status": obj.status,
                             "parts": {p.name: float(fe[i, 0]) for i, p in enumerate(parts)}})
            mesh.set_visible(self.visible)
            self.meshes.append(mesh)
            self.labels.append(self.client.scene.add_label(
                f"{self.ROOT}/labels/{obj.id}", obj.name,
                position=tuple(pos + [v[:, 0].mean(), 0.0, v[:, 2].max() + 0.02]),
                visible=self.visible))
        if objs and self.visible:
            frame_camera(self.client, (0.0, -0.1, 0.0), (x, 0.1, 0.3), direction=(0.0, -1.5, 0.5))
        flagged = flag_inconsistent(rows)
        self.legend.content = legend_html(vocab, vocab)
        lines = ["| object | status | parts (height) |", "|---|---|---|"]
        for r in rows:
            cells = ", ".join(
                (f"**{escape(n)} {z:.2f} (?)**" if (r["object"], n) in flagged
                 else f"{escape(n)} {z:.2f}")
                for n, z in r["parts"].items()) or "-"
            lines.append(f"| {escape(r['object'])} | {escape(r['status'])} | {cells} |")
        self.table_md.content = "\n".join(lines)
        self.rows, self.flagged = rows, flagged
        return rows

    def open_in_labelling(self, object_id: int) -> None:
        """A click on an instance opens it in the labelling view (to fix its labels)."""
        label = self.app.clients[self.client.client_id].views["Label"]
        self.app.show_view(self.client.client_id, "Label")
        label.select_object(object_id)

    def set_visible(self, visible: bool) -> None:
        first = visible and not self.visible and not self.meshes
        self.visible = visible
        self.folder.visible = visible
        if first:
            self.show()
        for m in self.meshes:
            m.set_visible(visible)
        for h in self.labels:
            h.visible = visible


def flag_inconsistent(rows: list[dict]) -> set[tuple[str, str]]:
    """``(object, part)`` pairs whose height is far from the part's median height."""
    heights: dict[str, list[float]] = {}
    for r in rows:
        for n, z in r["parts"].items():
            heights.setdefault(n, []).append(z)
    med = {n: float(np.median(z)) for n, z in heights.items() if len(z) >= 3}
    return {(r["object"], n) for r in rows for n, z in r["parts"].items()
            if n in med and abs(z - med[n]) > Z_OUTLIER}
