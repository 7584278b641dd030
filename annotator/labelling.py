"""The tutor's labelling view: choose an object, click parts, label and correct them.

One :class:`LabellingView` per connected browser tab. The object is drawn
with one mesh node per segment (:class:`annotator.scene.SegmentedMesh`); a
click on the mesh carries only a ray, so the face is found by casting that ray
on the server (:meth:`annotator.state.LabelSession.pick_face`). What the click
does depends on the click mode: ``select`` a segment, ``merge`` the clicked
segment into the selected one, or ``brush`` the faces within the brush radius
into the selected segment (click, or click-drag). Every edit is stored at once
with the version the tutor read (see :mod:`annotator.state`).

What a client sees depends on its key (:mod:`annotator.access`): a robot key
gets the object, its labels and segment selection but no editing control; a
tutor key the editing controls, each handler re-checking the key when it
runs; an admin key also a control removing part names nothing uses. Every
user string placed in the view's markdown goes through
:func:`annotator.markup.escape`.

The handlers (``click_face``, ``assign_part``, ``merge`` ...) are plain
methods, so tests call them without a browser.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from annotator.access import Access, requires
from annotator.markup import escape
from annotator.proposal import propose_parts
from annotator.scene import SegmentedMesh, frame_camera, legend_html, segment_colors
from annotator.state import TOL, EditResult, LabelSession
from planner.categories import FUNCTIONAL_LABELS
from planner.part_naming import name_parts
from planner.segmentation import SegmentationParams, segment_mesh

log = logging.getLogger(__name__)

CLICK_MODES = ("select", "merge", "brush")
NO_PART = "(none)"
MAX_CLUSTERS = 10
"""Most clusters a re-run may ask for (the slider's end; a client may send any number)."""
MESSAGE_SHOWN = 400
"""Characters of an edit's message shown in the status line."""


def object_label(obj) -> str:
    """Dropdown text of an object: ``"<id>: <name> [<status>]"``, and the parts a
    ``needs_review`` object misses (``"... [needs_review] ! no handle"``)."""
    missing = "".join(f" ! no {p}" for p in obj.missing_parts)
    return f"{obj.id}: {obj.name} [{obj.status}]{missing}"


class LabellingView:
    """Labelling GUI and scene of one client (see the module docstring).

    Args:
        app: the :class:`annotator.app.AnnotatorApp` (store, server, shared state).
        client: the ``viser.ClientHandle``.
        access: the client's :class:`annotator.access.Access` (what it may do).
    """

    ROOT = "/label"

    def __init__(self, app, client, access: Access) -> None:
        self.app, self.client, self.access = app, client, access
        self.store = app.store
        self.editable = access.allows("tutor")  # which controls are built (handlers re-check)
        self.admin = access.allows("admin")
        self.session: LabelSession | None = None
        self.selected: int | None = None
        self.mode = "select"
        self.candidate = None  # (face_segment, sdf, proposal, params) of a re-run
        self.proposal: dict[int, str | None] | None = None
        self._lock = threading.RLock()
        self._syncing = False
        self._stroke: set[int] = set()
        self.last_timings: dict[str, float] = {}
        self.mesh = SegmentedMesh(app.server, client.scene, f"{self.ROOT}/object",
                                  on_click=self._on_segment_click,
                                  on_drag=self._on_segment_drag)
        self.candidate_mesh = SegmentedMesh(app.server, client.scene, f"{self.ROOT}/candidate")
        # The object goes out before the GUI: the browser handles everything queued in
        # one go, so a mesh sent after ~40 GUI messages waits for the panel to render.
        first = self._first_object()
        if first is not None:
            self._open(first)
        self._build_gui()

    # -- GUI -------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.client.gui
        cats = [c.name for c in self.store.list_categories()] or ["hammer"]
        with_objects = [c for c in cats if self.store.list_objects(c)] or cats
        initial = self.session.obj.category if self.session is not None else with_objects[0]
        self.folder = gui.add_folder("Label parts", order=10)
        with self.folder:
            self.category_dd = gui.add_dropdown("Category", cats, initial_value=initial)
            self.object_dd = gui.add_dropdown("Object", ["(none)"])
            self.reload_btn = gui.add_button("Reload")
            self.status_md = gui.add_markdown("Choose an object.")
            self.legend = gui.add_html("")
            self.selected_md = gui.add_markdown("No segment selected.")
            self.part_bg = None
            if self.editable:
                self._build_edit_gui()
            if self.admin:
                self._build_admin_gui()
        self.category_dd.on_update(lambda _: self._guarded(self.refresh_objects))
        self.object_dd.on_update(lambda _: self._guarded(self._object_from_dropdown))
        self.reload_btn.on_click(lambda _: self.reload())
        self.refresh_objects()
        if self.session is not None:
            self._rebuild_part_buttons()
            self._update_status()

    def _build_edit_gui(self) -> None:
        """The tutor's controls (only built for a key that may label)."""
        gui = self.client.gui
        self.mode_bg = gui.add_button_group("Click", CLICK_MODES)
        self.mode_md = gui.add_markdown("Click mode: **select**")
        self.radius_sl = gui.add_slider("Brush radius (mm)", min=1, max=50, step=1,
                                        initial_value=TOL.brush_radius_m * 1000)
        self.part_folder = gui.add_folder("Assign part")
        self.new_part_txt = gui.add_text("New part name", initial_value="",
                                         hint="letters, digits, _ . - (at most 64)")
        self.add_part_btn = gui.add_button("Add part name")
        self.label_bg = gui.add_button_group("Functional label", FUNCTIONAL_LABELS)
        self.prohibited_cb = gui.add_checkbox("Grasp prohibited", initial_value=False)
        self.tasks_txt = gui.add_text("Tasks", initial_value="",
                                      hint="comma separated, e.g. handover, use")
        self.undo_btn = gui.add_button("Undo")
        with gui.add_folder("Re-run segmentation", expand_by_default=False):
            self.clusters_sl = gui.add_slider("Clusters", min=1, max=MAX_CLUSTERS, step=1,
                                              initial_value=5)
            self.smoothing_sl = gui.add_slider("Smoothing", min=0.0, max=1.0, step=0.01,
                                               initial_value=0.26)
            self.rerun_btn = gui.add_button("Re-run")
            self.accept_btn = gui.add_button("Accept re-run", disabled=True)
            self.discard_btn = gui.add_button("Discard re-run", disabled=True)
        with gui.add_folder("Proposal", expand_by_default=False):
            self.propose_btn = gui.add_button("Propose parts")
            self.confirm_btn = gui.add_button("Confirm proposal", disabled=True)
            self.proposal_md = gui.add_markdown("")
        self.mode_bg.on_click(lambda e: self.set_mode(e.target.value))
        self.add_part_btn.on_click(lambda _: self.add_part_name(self.new_part_txt.value))
        self.label_bg.on_click(lambda e: self.set_functional_label(e.target.value))
        self.prohibited_cb.on_update(lambda _: self._guarded(
            lambda: self.set_grasp_prohibited(self.prohibited_cb.value)))
        self.tasks_txt.on_update(lambda _: self._guarded(
            lambda: self.set_tasks(self.tasks_txt.value)))
        self.undo_btn.on_click(lambda _: self.undo())
        self.rerun_btn.on_click(lambda _: self.rerun(int(self.clusters_sl.value),
                                                     float(self.smoothing_sl.value)))
        self.accept_btn.on_click(lambda _: self.accept_rerun())
        self.discard_btn.on_click(lambda _: self.discard_rerun())
        self.propose_btn.on_click(lambda _: self.propose())
        self.confirm_btn.on_click(lambda _: self.confirm_proposal())

    def _build_admin_gui(self) -> None:
        """The admin's control: remove a part name that nothing uses."""
        gui = self.client.gui
        with gui.add_folder("Part names (admin)", expand_by_default=False):
            self.remove_dd = gui.add_dropdown("Part name", [NO_PART])
            self.remove_btn = gui.add_button("Remove part name", color="red")
        self.remove_btn.on_click(lambda _: self.remove_part_name(self.remove_dd.value))

    def refuse(self, message: str) -> EditResult:
        """The answer of a handler the client's key may not run (see ``requires``)."""
        return self.notify(EditResult(False, message))

    def _guarded(self, fn) -> None:
        """Run a GUI callback unless the view itself is assigning widget values."""
        if not self._syncing:
            fn()

    def _rebuild_part_buttons(self) -> None:
        vocab = self.session.category.part_names if self.session else ()
        if self.admin:
            self._syncing = True
            try:
                self.remove_dd.options = [*vocab] or [NO_PART]
            finally:
                self._syncing = False
        if not self.editable:
            return
        if self.part_bg is not None:
            self.part_bg.remove()
        with self.part_folder:
            self.part_bg = self.client.gui.add_button_group("Part", (*vocab, NO_PART))
        self.part_bg.on_click(lambda e: self.assign_part(e.target.value))

    def notify(self, res: EditResult) -> EditResult:
        """Show an edit's outcome (a notification for failures, the status line always)."""
        if not res.ok:
            self.client.add_notification("Not saved" if res.conflict else "Cannot do that",
                                         res.message, color="red", auto_close_seconds=8.0)
        self._update_status(res.message)
        return res

    def _update_status(self, last: str = "") -> None:
        s = self.session
        if s is None:
            self.status_md.content = "Choose an object."
            return
        seg = s.segmentation
        segtxt = ("not segmented" if seg is None else
                  f"segmentation {seg.id} ({escape(seg.mode)}), {seg.n_segments} segments, "
                  f"labels v{seg.version}")
        tail = f"  \n_{escape(last, MESSAGE_SHOWN)}_" if last else ""
        review = "".join(f"  \n**Needs review**: {escape(r)} (label it to clear the mark)"
                         for r in s.obj.review)
        self.status_md.content = (
            f"**{escape(s.obj.name)}** ({escape(s.obj.category)}, {s.obj.n_faces} faces, "
            f"{escape(s.obj.status)})  \n{segtxt}{review}{tail}")
        present = [p.name for p in s.parts]
        self.legend.content = legend_html(s.category.part_names, present)
        if self.selected is None:
            self.selected_md.content = "No segment selected."
        else:
            p = s.part_of(self.selected)
            self.selected_md.content = (
                f"Selected segment **{self.selected}**: "
                + ("unlabelled" if p is None else
                   f"**{escape(p.name)}** ({escape(p.functional_label)}"
                   f"{', grasp prohibited' if p.grasp_prohibited else ''}; tasks: "
                   f"{', '.join(escape(t) for t in p.tasks) or '-'})"))
            if not self.editable:
                return
            self._syncing = True
            try:
                self.prohibited_cb.value = bool(p.grasp_prohibited) if p else False
                self.tasks_txt.value = ", ".join(p.tasks) if p else ""
            finally:
                self._syncing = False

    # -- objects -----------------------------------------------------------------
    def refresh_objects(self) -> None:
        """Fill the object dropdown with the category's objects and their status."""
        objs = self.store.list_objects(self.category_dd.value)
        labels = [object_label(o) for o in objs] or ["(none)"]
        self._syncing = True
        try:
            self.object_dd.options = labels
            current = None if self.session is None else self.session.object_id
            match = [lab for lab, o in zip(labels, objs, strict=False) if o.id == current]
            self.object_dd.value = match[0] if match else labels[0]
        finally:
            self._syncing = False
        if objs and (self.session is None or self.session.obj.category != self.category_dd.value):
            self.select_object(objs[0].id)

    def _object_from_dropdown(self) -> None:
        text = self.object_dd.value
        if text and text[0].isdigit():
            self.select_object(int(text.split(":", 1)[0]))

    def _first_object(self) -> int | None:
        """The object a new tab opens: the first of the first category that has objects."""
        for c in self.store.list_categories():
            objs = self.store.list_objects(c.name)
            if objs:
                return objs[0].id
        return None

    def _open(self, object_id: int) -> None:
        """The scene side of opening an object: session, drawing, camera (no GUI)."""
        self.session = LabelSession(self.store, int(object_id))
        self.selected = None
        self.proposal = None
        self.app.current_object[self.client.client_id] = int(object_id)
        self.redraw(full=True)
        self.look_at_object()
        self.app.fire("object_sent", self.client.client_id, int(object_id))

    def select_object(self, object_id: int) -> None:
        """Open object ``object_id``: load its session, draw it, reset selection."""
        with self._lock:
            if self.editable:
                self.discard_rerun()
            self._open(object_id)
            self._syncing = True
            try:
                if self.category_dd.value != self.session.obj.category:
                    self.category_dd.value = self.session.obj.category
            finally:
                self._syncing = False
            self._rebuild_part_buttons()
            self._update_status()

    def look_at_object(self) -> None:
        """Point the client's camera at the object from the front-right, above."""
        v = self.session.vertices
        frame_camera(self.client, v.min(axis=0) + self.mesh.position,
                     v.max(axis=0) + self.mesh.position)

    def reload(self) -> None:
        """Re-read the object from the store (e.g. after another tutor saved)."""
        if self.session is None:
            return
        with self._lock:
            self.session.reload()
            if self.selected is not None and self.selected >= self.session.n_segments:
                self.selected = None
            self.redraw(full=True)
            self._update_status("Reloaded from the store.")
            self._refresh_dropdown_label()

    def _refresh_dropdown_label(self) -> None:
        objs = self.store.list_objects(self.category_dd.value)
        self._syncing = True
        try:
            self.object_dd.options = [object_label(o) for o in objs] or ["(none)"]
            for o in objs:
                if self.session and o.id == self.session.object_id:
                    self.object_dd.value = object_label(o)
        finally:
            self._syncing = False

    # -- drawing -------------------------------------------------------------------
    def colors(self) -> np.ndarray:
        s = self.session
        names = s.segment_part_names()
        if self.proposal is not None:
            names = [self.proposal.get(k) for k in range(s.n_segments)]
        return segment_colors(names, s.category.part_names, self.selected)

    def redraw(self, *, full: bool = False) -> None:
        """Draw the object: geometry too when ``full`` (segmentation changed), else colours."""
        s = self.session
        if s is None:
            return
        if s.segmentation is None:
            seg, n = np.zeros(len(s.faces), dtype=np.int32), 1
            colors = segment_colors([None], s.category.part_names)
        else:
            seg, n, colors = s.face_segment, s.n_segments, self.colors()
        if full:
            self.mesh.show(s.vertices, s.faces, seg, n, colors, closed=s.closed)
        else:
            self.mesh.recolor(colors)

    # -- clicks ----------------------------------------------------------------------
    def _ray_in_object(self, event) -> tuple[np.ndarray, np.ndarray]:
        o = np.asarray(event.ray_origin, dtype=np.float64) - self.mesh.position
        return o, np.asarray(event.ray_direction, dtype=np.float64)

    def _on_segment_click(self, segment: int, event) -> None:
        if self.session is None:
            return
        t0 = time.perf_counter()
        o, d = self._ray_in_object(event)
        face = self.session.pick_face(o, d)
        if face is None:
            return
        point = self.session.hit_point(o, d) if self.mode == "brush" else None
        self.click_face(face, point=point)
        self.last_timings["click_to_recolour_s"] = time.perf_counter() - t0
        self.app.fire("label_click", self, face)

    def _on_segment_drag(self, segment: int, event) -> None:
        """Brush strokes: faces under the pointer join the selected segment at drag end."""
        s = self.session
        if s is None or self.mode != "brush" or self.selected is None:
            return
        if event.phase == "start":
            self._stroke = set()
        cam = np.asarray(event.client.camera.position, dtype=np.float64) - self.mesh.position
        end = np.asarray(event.end_position, dtype=np.float64) - self.mesh.position
        p = s.hit_point(cam, end - cam)
        if p is not None:
            self._stroke.update(s.faces_near(p, self.radius_sl.value / 1000.0).tolist())
        if event.phase == "end" and self._stroke:
            faces, self._stroke = np.fromiter(self._stroke, dtype=np.int64), set()
            self.brush(faces)

    def click_face(self, face: int, *, point: np.ndarray | None = None) -> None:
        """What a click on face ``face`` does in the current click mode."""
        s = self.session
        if s is None or s.segmentation is None:
            return
        segment = int(s.face_segment[face])
        with self._lock:
            if self.mode == "merge" and self.selected is not None and segment != self.selected:
                self.merge(self.selected, segment)
            elif self.mode == "brush" and self.selected is not None:
                if point is None:
                    point = s.mesh().triangles_center[face]
                self.brush(s.faces_near(point, self.radius_sl.value / 1000.0))
            else:
                self.select_segment(segment)

    def select_segment(self, segment: int | None) -> None:
        """Select a segment (highlighted) for labelling, merging or brushing."""
        self.selected = segment
        self.redraw()
        self._update_status()

    @requires("tutor")
    def set_mode(self, mode: str) -> None:
        """Click mode: one of :data:`CLICK_MODES`."""
        if mode not in CLICK_MODES:
            raise ValueError(f"mode must be one of {CLICK_MODES}")
        self.mode = mode
        hint = {"select": "click a segment to select it",
                "merge": "click another segment to merge it into the selected one",
                "brush": "click or drag to paint faces into the selected segment"}[mode]
        self.mode_md.content = f"Click mode: **{mode}** ({hint})"

    # -- edits -------------------------------------------------------------------------
    def _after_edit(self, res: EditResult) -> EditResult:
        if res.ok:
            if self.selected is not None and self.selected >= self.session.n_segments:
                self.selected = None
            self.redraw(full=res.segmentation_changed)
            self._refresh_dropdown_label()
        return self.notify(res)

    @requires("tutor")
    def assign_part(self, name: str) -> EditResult:
        """Label the selected segment with part ``name`` (``"(none)"`` unlabels it)."""
        if self.session is None or self.selected is None:
            return self.notify(EditResult(False, "Click a segment first."))
        with self._lock:
            self.proposal = None
            return self._after_edit(self.session.assign(self.selected,
                                                        None if name == NO_PART else name))

    def _selected_part(self):
        if self.session is None or self.selected is None:
            return None
        return self.session.part_of(self.selected)

    @requires("tutor")
    def set_functional_label(self, label: str) -> EditResult:
        """Functional label of the selected segment's part."""
        p = self._selected_part()
        if p is None:
            return self.notify(EditResult(False, "Select a labelled segment first."))
        with self._lock:
            return self._after_edit(self.session.set_labels(p.name, functional_label=label))

    @requires("tutor")
    def set_grasp_prohibited(self, value: bool) -> EditResult:
        p = self._selected_part()
        if p is None:
            return self.notify(EditResult(False, "Select a labelled segment first."))
        with self._lock:
            return self._after_edit(self.session.set_labels(p.name, grasp_prohibited=value))

    @requires("tutor")
    def set_tasks(self, text: str) -> EditResult:
        """Tasks of the selected segment's part from comma-separated text."""
        p = self._selected_part()
        if p is None:
            return self.notify(EditResult(False, "Select a labelled segment first."))
        tasks = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
        with self._lock:
            return self._after_edit(self.session.set_labels(p.name, tasks=tasks))

    @requires("tutor")
    def add_part_name(self, name: str) -> EditResult:
        """Add a name to the category's vocabulary and to the part buttons."""
        if self.session is None:
            return self.notify(EditResult(False, "Choose an object first."))
        return self._vocabulary_edited(self.session.add_part_name(name))

    def _vocabulary_edited(self, res: EditResult) -> EditResult:
        """After a part name was added or removed: new part buttons, colours, the message."""
        if res.ok:
            self._rebuild_part_buttons()
            self.redraw()  # a part's colour follows its place in the vocabulary
        return self.notify(res)

    @requires("tutor")
    def merge(self, keep: int, other: int) -> EditResult:
        with self._lock:
            res = self.session.merge(keep, other)
            if res.ok:
                self.selected = keep if keep < other else keep - 1  # ids compacted
            return self._after_edit(res)

    @requires("tutor")
    def brush(self, faces: np.ndarray) -> EditResult:
        """Move ``faces`` into the selected segment."""
        if self.session is None or self.selected is None:
            return self.notify(EditResult(False, "Select the segment to paint into first."))
        with self._lock:
            res = self.session.brush(faces, self.selected)
            if res.ok and res.segmentation_changed:
                # Ids are compacted after an edit: follow the target by one of its faces.
                self.selected = int(self.session.face_segment[faces[0]])
            return self._after_edit(res)

    @requires("tutor")
    def undo(self) -> EditResult:
        if self.session is None:
            return self.notify(EditResult(False, "Nothing to undo."))
        with self._lock:
            res = self.session.undo()
            if res.ok:
                self.selected = None
                res = EditResult(True, res.message, segmentation_changed=True)
            return self._after_edit(res)

    # -- re-run and proposal ---------------------------------------------------------
    @requires("tutor")
    def rerun(self, clusters: int, smoothing: float) -> EditResult:
        """Segment again with other values and show the result beside the current one."""
        if self.session is None:
            return self.notify(EditResult(False, "Choose an object first."))
        if not (1 <= clusters <= MAX_CLUSTERS and 0.0 <= smoothing <= 1.0):
            return self.notify(EditResult(
                False, f"Clusters must lie in 1..{MAX_CLUSTERS} and smoothing in 0..1."))
        s = self.session
        note = self.client.add_notification("Segmenting", f"{clusters} clusters, smoothing "
                                            f"{smoothing:.2f}", loading=True,
                                            with_close_button=False)
        try:
            params = SegmentationParams(clusters=int(clusters), smoothing=float(smoothing))
            seg = segment_mesh(s.vertices, s.faces, params)
            seg = name_parts(s.vertices, s.faces, seg, s.obj.category).apply(seg)
        finally:
            note.remove()
        proposal, _ = propose_parts(self.store, s.object_id, seg.segment, seg.sdf)
        self.candidate = (seg.segment.astype(np.int32), seg.sdf, proposal,
                          {"clusters": int(clusters), "smoothing": float(smoothing)})
        offset = np.array([0.0, 1.4 * float(np.ptp(s.vertices[:, 1]) + 0.05), 0.0])
        self.candidate_mesh.position = offset
        names = [proposal.get(k) for k in range(seg.n_segments)]
        self.candidate_mesh.show(s.vertices, s.faces, seg.segment, seg.n_segments,
                                 segment_colors(names, s.category.part_names), closed=s.closed)
        self.accept_btn.disabled = self.discard_btn.disabled = False
        message = (f"Re-run: {seg.n_segments} segments (shown beside the current one); "
                   "accept or discard.")
        self._update_status(message)
        return EditResult(True, message)

    @requires("tutor")
    def accept_rerun(self) -> EditResult:
        if self.candidate is None:
            return self.notify(EditResult(False, "Re-run the segmentation first."))
        segment, sdf, proposal, params = self.candidate
        with self._lock:
            res = self.session.apply_segmentation(segment, sdf, proposal, params)
            if res.ok:
                self.discard_rerun()
                self.selected = None
            return self._after_edit(res)

    def discard_rerun(self) -> None:
        self.candidate = None
        self.candidate_mesh.remove()
        self.accept_btn.disabled = self.discard_btn.disabled = True

    @requires("tutor")
    def propose(self) -> dict[int, str | None]:
        """Propose part names for the segments (from the other labelled instances)."""
        if self.session is None or self.session.segmentation is None:
            self.notify(EditResult(False, "Segment the object first."))
            return {}
        self.proposal, source = propose_parts(self.store, self.session.object_id)
        lines = [f"- segment {k}: **{escape(v or 'unlabelled')}**"
                 for k, v in sorted(self.proposal.items())]
        self.proposal_md.content = (f"Proposed from {escape(source)} (colours show it):  \n"
                                    + "\n".join(lines))
        self.confirm_btn.disabled = False
        self.redraw()
        return self.proposal

    @requires("tutor")
    def confirm_proposal(self) -> EditResult:
        if self.proposal is None:
            return self.notify(EditResult(False, "Propose parts first."))
        with self._lock:
            proposal, self.proposal = self.proposal, None
            self.confirm_btn.disabled = True
            self.proposal_md.content = ""
            return self._after_edit(self.session.apply_parts(proposal, "confirmed proposal"))

    @requires("admin")
    def remove_part_name(self, name: str) -> EditResult:
        """Remove a part name of the category that nothing uses (admin)."""
        if self.session is None:
            return self.notify(EditResult(False, "Choose an object first."))
        return self._vocabulary_edited(self.session.remove_part_name(name))

    def set_visible(self, visible: bool) -> None:
        self.folder.visible = visible
        self.mesh.set_visible(visible)
        self.candidate_mesh.set_visible(visible)
