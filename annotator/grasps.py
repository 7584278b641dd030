"""Researcher views: the grasps of a part, and a template transferred to a category.

Grasp view
    The object (parts coloured) with the hand's real mesh
    (:mod:`planner.hand_mesh`) at each stored grasp, or at each template of the
    object's category applied to this object, coloured by epsilon (grasps) or
    by the transferability T (templates). Contacts and friction cones are
    drawn on demand. Clicking a hand shows its numbers (T, q0, q1, q2,
    epsilon, force closure, optimised or not).

Transfer view
    One template applied to every instance of its category that has the
    part labelled: the open hand is placed at ``T_obj_part @ T_part_tcp``
    (the instance's own part frame) and closed with
    ``planner.grasp_planner.execute_grasp_at``; each instance is drawn with
    the closed hand coloured by the outcome (success, collision, no force
    closure).

Poses are baked into the drawn vertices on the server: ``T_obj_tcp`` maps
the hand's TCP-frame mesh into the object frame, and the object sits at a
fixed world offset (no rotation), so no quaternion crosses to the browser.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from annotator.markup import escape
from annotator.scene import (
    SegmentedMesh,
    closed_outward,
    colorbar_html,
    frame_camera,
    segment_colors,
    value_colors,
)

log = logging.getLogger(__name__)

DEFAULT_MU = 0.5
"""Friction coefficient drawn as the cones' half angle (atan mu), as the planner's default."""
CONE_HEIGHT_M = 0.012
"""Height of a drawn friction cone."""
OUTCOME_COLORS = {"success": (40, 180, 60), "collision": (220, 40, 40),
                  "no force closure": (240, 150, 20)}
"""Colours of transfer outcomes."""
NO_VALUE_COLOR = (150, 150, 155)
"""Colour of a hand without the value chosen for colouring (e.g. T of a plain grasp)."""


@dataclass(frozen=True, eq=False)
class ShownGrasp:
    """A hand drawn in the grasp view, with the numbers its click shows.

    ``T_obj_tcp``: (4, 4) float64 TCP pose in the object frame; ``joints``:
    (J,) float64; ``contacts``: (k, 6) float64 points and outward normals in
    the object frame (may be empty).
    """

    kind: str  # "grasp" or "template"
    row_id: int
    T_obj_tcp: np.ndarray
    joints: np.ndarray
    contacts: np.ndarray
    numbers: dict


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(p) @ T[:3, :3].T + T[:3, 3]


def posed_hand(hand, T_obj_tcp: np.ndarray, joints: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The hand's visual mesh in the object frame: ``(vertices (n, 3) float32, faces uint32)``."""
    from planner.hand_mesh import hand_parts

    parts = hand_parts(hand, joints)
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
    v = np.concatenate([p.vertices for p in parts])
    f = np.concatenate([p.faces + o for p, o in zip(parts, offsets[:-1], strict=True)])
    return _apply(T_obj_tcp, v).astype(np.float32), f.astype(np.uint32)


def friction_cones(contacts: np.ndarray, mu: float = DEFAULT_MU,
                   height: float = CONE_HEIGHT_M) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of friction cones: apex at each contact, opening along the outward normal.

    Args:
        contacts: (k, 6) float points and outward unit normals, object frame.

    Returns:
        ``(vertices (n, 3) float32, faces (m, 3) uint32)``.
    """
    import trimesh

    if len(contacts) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    cone = trimesh.creation.cone(radius=height * mu, height=height, sections=12)
    # trimesh's cone: base at z = 0, apex at z = height; flip so the apex is at the origin.
    cv = np.asarray(cone.vertices) * [1, 1, -1] + [0, 0, height]
    cf = np.asarray(cone.faces)[:, ::-1]
    vs, fs = [], []
    for i, (p, n) in enumerate(zip(contacts[:, :3], contacts[:, 3:], strict=True)):
        T = trimesh.geometry.align_vectors([0, 0, 1], n)
        vs.append(cv @ T[:3, :3].T + p)
        fs.append(cf + i * len(cv))
    return np.concatenate(vs).astype(np.float32), np.concatenate(fs).astype(np.uint32)


def _part_names(store, seg) -> list[str | None]:
    names: list[str | None] = [None] * seg.n_segments
    for p in store.list_parts(seg.id):
        for s in p.segment_ids:
            names[s] = p.name
    return names


class GraspView:
    """Grasps (or templates) of one part of one object, for one client (read-only)."""

    ROOT = "/grasps"

    def __init__(self, app, client, access) -> None:
        from server import pipeline

        self.app, self.client, self.store, self.access = app, client, app.store, access
        self.shown: list[ShownGrasp] = []
        self.hand_handles: list = []
        self.extra: list = []
        self.selected: ShownGrasp | None = None
        self.visible = False
        self.object_mesh = SegmentedMesh(app.server, client.scene, f"{self.ROOT}/object",
                                         opacity=None)
        gui = client.gui
        objs = [f"{o.id}: {o.name}" for o in self.store.list_objects()] or ["(none)"]
        hands = sorted((h.name for h in pipeline.list_hands(self.store)),
                       key=lambda n: (n != "panda", n))
        self.folder = gui.add_folder("Grasps", order=30)
        with self.folder:
            self.object_dd = gui.add_dropdown("Object", objs)
            self.part_dd = gui.add_dropdown("Part", ["(none)"])
            self.hand_dd = gui.add_dropdown("Hand", hands, initial_value=hands[0])
            self.source_bg = gui.add_button_group("Show", ("grasps", "templates"))
            self.color_dd = gui.add_dropdown("Colour by", ("epsilon", "T"),
                                             initial_value="epsilon")
            self.max_sl = gui.add_slider("Max shown", min=1, max=50, step=1, initial_value=12)
            self.contacts_cb = gui.add_checkbox("Contacts and friction cones",
                                                initial_value=False)
            self.colorbar = gui.add_html("")
            self.info_md = gui.add_markdown("Click a hand to see its numbers.")
        self.source = "grasps"
        self._syncing = False
        self.object_dd.on_update(lambda _: None if self._syncing else self._object_changed())
        for h in (self.part_dd, self.hand_dd, self.color_dd, self.max_sl):
            h.on_update(lambda _: self.show() if self.visible and not self._syncing else None)
        self.contacts_cb.on_update(lambda _: self._draw_contacts())
        self.source_bg.on_click(lambda e: self.set_source(e.target.value))

    # -- choices -----------------------------------------------------------------
    @property
    def object_id(self) -> int | None:
        t = self.object_dd.value
        return int(t.split(":", 1)[0]) if t and t[0].isdigit() else None

    def set_object(self, object_id: int, *, draw: bool = True) -> None:
        objs = self.store.list_objects()
        self._syncing = True
        try:
            self.object_dd.options = [f"{o.id}: {o.name}" for o in objs] or ["(none)"]
            for o in objs:
                if o.id == object_id:
                    self.object_dd.value = f"{o.id}: {o.name}"
        finally:
            self._syncing = False
        self._object_changed(draw=draw)

    def _object_changed(self, *, draw: bool = True) -> None:
        oid = self.object_id
        if oid is None:
            return
        seg = self.store.current_segmentation(oid)
        names = [p.name for p in self.store.list_parts(seg.id)] if seg else []
        with_grasps = [n for n in names if self.store.list_grasps(oid, n)]
        self._syncing = True
        try:
            self.part_dd.options = names or ["(none)"]
            self.part_dd.value = (with_grasps or names or ["(none)"])[0]
        finally:
            self._syncing = False
        if self.visible and draw:
            self.show()

    def set_source(self, source: str) -> None:
        """Show stored ``grasps`` or the category's ``templates`` on this object."""
        if source not in ("grasps", "templates"):
            raise ValueError("source must be 'grasps' or 'templates'")
        self.source = source
        self._syncing = True
        try:
            self.color_dd.value = "epsilon" if source == "grasps" else "T"
        finally:
            self._syncing = False
        self.show()

    # -- drawing ---------------------------------------------------------------------
    def collect(self) -> list[ShownGrasp]:
        """The grasps (or templates) to draw for the current choices."""
        from planner.grasp_planner import part_frame
        from server import pipeline

        oid, part, hand = self.object_id, self.part_dd.value, self.hand_dd.value
        if oid is None or part == "(none)":
            return []
        limit = int(self.max_sl.value)
        out = []
        if self.source == "grasps":
            tmpl_by_grasp = {}
            obj = self.store.get_object(oid)
            for t in self.store.query_templates(category=obj.category, part=part, hand=hand,
                                                limit=10_000):
                if t.source_grasp_id is not None:
                    tmpl_by_grasp[t.source_grasp_id] = t
            rows = self.store.list_grasps(oid, part, hand)
            rows = sorted(rows, key=lambda g: -g.epsilon)[:limit]
            for g in rows:
                T_op = g.T_object_part
                if T_op is None:
                    v, f = self.store.object_mesh(oid)
                    T_op = part_frame(v, f, pipeline.part_faces(self.store, oid, part)[0])
                c = np.concatenate([g.contact_points, g.contact_normals], axis=1)
                c = np.concatenate([_apply(T_op, c[:, :3]), c[:, 3:] @ T_op[:3, :3].T], axis=1)
                t = tmpl_by_grasp.get(g.id)
                nums = {"grasp": g.id, "epsilon": g.epsilon, "force closure": g.force_closure}
                if t is not None:
                    nums.update(_template_numbers(t))
                out.append(ShownGrasp("grasp", g.id, T_op @ g.T_part_tcp, g.joints, c, nums))
        else:
            obj = self.store.get_object(oid)
            v, f = self.store.object_mesh(oid)
            T_op = part_frame(v, f, pipeline.part_faces(self.store, oid, part)[0])
            hd = pipeline.load_hand(self.store, hand)
            for t in self.store.query_templates(category=obj.category, part=part, hand=hand,
                                                limit=limit):
                out.append(ShownGrasp("template", t.id, T_op @ t.T_part_tcp, hd.preshape,
                                      np.zeros((0, 6)), _template_numbers(t)))
        return out

    def show(self) -> list[ShownGrasp]:
        """Draw the object and the hands; return what was drawn."""
        from server import pipeline

        self.clear_hands()
        oid = self.object_id
        if oid is None:
            return []
        obj = self.store.get_object(oid)
        v, f = self.store.object_mesh(oid)
        seg = self.store.current_segmentation(oid)
        vocab = self.store.get_category(obj.category).part_names
        closed = closed_outward(v, f)
        if seg is None:
            self.object_mesh.show(v, f, np.zeros(len(f), np.int32), 1,
                                  segment_colors([None], vocab), closed=closed)
        else:
            self.object_mesh.show(v, f, seg.face_segment, seg.n_segments,
                                  segment_colors(_part_names(self.store, seg), vocab),
                                  closed=closed)
        self.object_mesh.set_visible(self.visible)
        if self.visible:
            frame_camera(self.client, v.min(axis=0) - 0.05, v.max(axis=0) + 0.05)
        self.shown = self.collect()
        if not self.shown:
            self.info_md.content = f"No {self.source} for this part and hand."
            self.colorbar.content = ""
            return []
        hand = pipeline.load_hand(self.store, self.hand_dd.value)
        key = self.color_dd.value
        # T exists for templates (and grasps a template was made from); others stay grey.
        values = np.array([s.numbers.get(key, np.nan) for s in self.shown], dtype=float)
        known = np.isfinite(values)
        lo, hi = (float(values[known].min()), float(values[known].max())) if known.any() \
            else (0.0, 0.0)
        colors = value_colors(np.where(known, values, lo), lo, hi)
        colors[~known] = NO_VALUE_COLOR
        with self.app.server.atomic():
            for i, (s, c) in enumerate(zip(self.shown, colors, strict=True)):
                hv, hf = posed_hand(hand, s.T_obj_tcp, s.joints)
                h = self.client.scene.add_mesh_simple(
                    f"{self.ROOT}/hands/{i}", hv, hf, color=tuple(int(x) for x in c),
                    visible=self.visible)
                h.on_click(lambda _e, s=s: self.select(s))
                self.hand_handles.append(h)
        self.colorbar.content = colorbar_html(key, lo, hi)
        self.info_md.content = (f"{len(self.shown)} {self.source} drawn. "
                                "Click a hand to see its numbers.")
        self._draw_contacts()
        self.app.fire("grasps_drawn", self, len(self.shown))
        return self.shown

    def select(self, shown: ShownGrasp) -> str:
        """Show a drawn grasp's numbers (the click handler of a hand)."""
        self.selected = shown
        lines = [f"**{shown.kind} {shown.row_id}**"]
        for k, val in shown.numbers.items():
            if isinstance(val, bool):
                val = "yes" if val else "no"
            elif isinstance(val, float):
                val = f"{val:.4g}"
            lines.append(f"- {k}: {val}")  # our keys, stored numbers: no user text
        self.info_md.content = "\n".join(lines)
        self._draw_contacts()
        return self.info_md.content

    def _draw_contacts(self) -> None:
        for h in self.extra:
            h.remove()
        self.extra = []
        if not self.contacts_cb.value or not self.shown:
            return
        chosen = ([self.selected] if any(self.selected is s for s in self.shown)
                  else self.shown)
        c = np.concatenate([s.contacts for s in chosen]) if chosen else np.zeros((0, 6))
        if len(c) == 0:
            return
        self.extra.append(self.client.scene.add_point_cloud(
            f"{self.ROOT}/contacts", c[:, :3].astype(np.float32),
            colors=(20, 20, 220), point_size=0.004, visible=self.visible))
        cv, cf = friction_cones(c)
        self.extra.append(self.client.scene.add_mesh_simple(
            f"{self.ROOT}/cones", cv, cf, color=(60, 120, 255), opacity=0.5,
            side="double", visible=self.visible))

    def clear_hands(self) -> None:
        for h in self.hand_handles + self.extra:
            h.remove()
        self.hand_handles, self.extra = [], []

    def set_visible(self, visible: bool) -> None:
        was = self.visible
        self.visible = visible
        self.folder.visible = visible
        if visible and not was:
            cur = self.app.current_object.get(self.client.client_id)
            if cur is not None and cur != self.object_id:
                self.set_object(cur, draw=False)
            elif self.part_dd.value == "(none)":
                self._object_changed(draw=False)
            self.show()
        self.object_mesh.set_visible(visible)
        for h in self.hand_handles + self.extra:
            h.visible = visible


def _template_numbers(t) -> dict:
    return {"template": t.id, "T": t.transferability, "q0 (collision rate)": t.q0,
            "q1 (mean epsilon)": t.q1, "q2 (force-closure rate)": t.q2,
            "sc (transfer success)": t.sc, "optimised": t.optimised}


@dataclass(frozen=True, eq=False)
class TransferOutcome:
    """One template applied to one instance."""

    object_id: int
    object_name: str
    outcome: str  # a key of OUTCOME_COLORS
    epsilon: float
    T_obj_tcp: np.ndarray
    joints: np.ndarray


def transfer_template(store, template_id: int) -> list[TransferOutcome]:
    """Apply a template to every instance of its category that has its part labelled.

    The hand is placed at ``T_obj_part @ T_part_tcp`` with the instance's own
    part frame (``planner.grasp_planner.part_frame``) and closed
    (``execute_grasp_at``). Instances without the part are skipped.
    """
    from db import NotFound
    from planner.grasp_planner import execute_grasp_at, part_frame
    from server import pipeline

    t = store.get_template(template_id)
    hand = pipeline.load_hand(store, t.hand)
    out = []
    for obj in store.list_objects(t.category):
        try:
            idx, _, _ = pipeline.part_faces(store, obj.id, t.part_name)
        except NotFound:
            continue
        v, f = store.object_mesh(obj.id)
        T = part_frame(v, f, idx) @ t.T_part_tcp
        res = execute_grasp_at((v, f), hand, T)
        kind = ("collision" if res.collision else
                "success" if res.success else "no force closure")
        out.append(TransferOutcome(obj.id, obj.name, kind, float(res.quality.epsilon), T,
                                   np.asarray(res.joints)))
    return out


class TransferView:
    """A template applied to every instance of its category, for one client (stores nothing)."""

    ROOT = "/transfer"

    def __init__(self, app, client, access) -> None:
        from server import pipeline

        self.app, self.client, self.store, self.access = app, client, app.store, access
        self.meshes: list = []
        self.handles: list = []
        self.visible = False
        self.outcomes: list[TransferOutcome] = []
        gui = client.gui
        cats = [c.name for c in self.store.list_categories()] or ["hammer"]
        hands = sorted((h.name for h in pipeline.list_hands(self.store)),
                       key=lambda n: (n != "panda", n))
        self.folder = gui.add_folder("Transfer results", order=40)
        with self.folder:
            self.category_dd = gui.add_dropdown("Category", cats, initial_value=cats[0])
            self.hand_dd = gui.add_dropdown("Hand", hands, initial_value=hands[0])
            self.template_dd = gui.add_dropdown("Template", ["(none)"])
            self.apply_btn = gui.add_button("Apply to all instances")
            self.legend = gui.add_html(
                '<div style="font-size:0.85em;padding:0.2em 0.5em">' + "".join(
                    f'<span style="display:inline-block;width:0.9em;height:0.9em;'
                    f'background:rgb{c};margin-right:0.3em"></span>{k} &nbsp;'
                    for k, c in OUTCOME_COLORS.items()) + "</div>")
            self.table_md = gui.add_markdown("")
        self.category_dd.on_update(lambda _: self.refresh_templates())
        self.hand_dd.on_update(lambda _: self.refresh_templates())
        self.apply_btn.on_click(lambda _: self.apply())

    def refresh_templates(self) -> None:
        rows = self.store.query_templates(category=self.category_dd.value,
                                          hand=self.hand_dd.value, limit=30)
        self.template_dd.options = [
            f"{t.id}: {t.part_name} T={t.transferability:.3f} sc={t.sc:.2f}" for t in rows
        ] or ["(none)"]

    def apply(self, template_id: int | None = None) -> list[TransferOutcome]:
        """Transfer the chosen template and draw every instance with its outcome."""
        from server import pipeline

        if template_id is None:
            text = self.template_dd.value
            if not text or not text[0].isdigit():
                self.table_md.content = "No template: build templates first (Jobs view)."
                return []
            template_id = int(text.split(":", 1)[0])
        self.clear()
        t = self.store.get_template(template_id)
        hand = pipeline.load_hand(self.store, t.hand)
        self.outcomes = transfer_template(self.store, template_id)
        x = 0.0
        lines = ["| object | outcome | epsilon |", "|---|---|---|"]
        for o in self.outcomes:
            v, f = self.store.object_mesh(o.object_id)
            pos = np.array([x - v[:, 0].min(), 0.0, 0.0])
            x += float(np.ptp(v[:, 0])) + 0.16
            m = self.client.scene.add_mesh_simple(
                f"{self.ROOT}/objects/{o.object_id}", v.astype(np.float32),
                f.astype(np.uint32), color=(180, 180, 185), position=tuple(pos),
                visible=self.visible)
            hv, hf = posed_hand(hand, o.T_obj_tcp, o.joints)
            h = self.client.scene.add_mesh_simple(
                f"{self.ROOT}/hands/{o.object_id}", hv, hf, color=OUTCOME_COLORS[o.outcome],
                position=tuple(pos), visible=self.visible)
            lab = self.client.scene.add_label(
                f"{self.ROOT}/labels/{o.object_id}", f"{o.object_name}: {o.outcome}",
                position=tuple(pos + [0.0, 0.0, v[:, 2].max() + 0.05]), visible=self.visible)
            self.meshes += [m, h, lab]
            lines.append(f"| {escape(o.object_name)} | {o.outcome} | {o.epsilon:.4f} |")
        if self.outcomes and self.visible:
            frame_camera(self.client, (0.0, -0.1, 0.0), (x, 0.1, 0.3), direction=(0.0, -1.5, 0.5))
        n_ok = sum(o.outcome == "success" for o in self.outcomes)
        lines.append(f"\n**{n_ok} / {len(self.outcomes)}** instances succeed "
                     f"(template {template_id}, {escape(t.part_name)}, "
                     f"T = {t.transferability:.3f}).")
        self.table_md.content = "\n".join(lines)
        return self.outcomes

    def clear(self) -> None:
        for h in self.meshes:
            h.remove()
        self.meshes = []

    def set_visible(self, visible: bool) -> None:
        if visible and not self.visible:
            self.refresh_templates()
        self.visible = visible
        self.folder.visible = visible
        for h in self.meshes:
            h.visible = visible
