"""Per-client labelling session: the object's working segmentation, its labels and undo.

A :class:`LabelSession` holds what one tutor sees of one object: the current
segmentation's per-face segment ids and the labelled parts. Every edit is
written to the store at once (so nothing is lost on a browser reload or a
server restart) and carries the version the tutor read:

- label edits replace the labels of the object's *current* segmentation with
  ``Store.update_current_parts(..., expected_version=..., segmentation_id=...)``,
  the call behind ``PUT /api/v1/objects/{id}/parts``;
- segmentation edits (merge, brush, an accepted re-run) store a new
  segmentation of mode ``"tutor_edit"`` with its parts and make it current, in
  one transaction that first checks with ``Store.require_current`` that the
  segmentation the tutor sees is still current with the labels' version read.

Both are the REST API's rule: when the object was re-segmented elsewhere (CLI,
REST, another tab) or another tutor saved its labels in between, the store
raises ``VersionConflict``; the session then changes nothing and returns an
:class:`EditResult` whose message says which of the two happened. ``undo``
restores the previous snapshot the same way (as a new versioned write under
the same check).

No viser here: the views call these methods from their handlers, and the
tests call them directly.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from db import NotFound, Store, VersionConflict
from planner.categories import FUNCTIONAL_LABELS, check_name
from server import vocabulary

log = logging.getLogger(__name__)

TUTOR_MODE = "tutor_edit"
"""Segmentation mode of segmentations made by tutor edits (merge, brush, re-run)."""


@dataclass(frozen=True)
class UiTolerances:
    """Numbers of the UI gathered in one place."""

    brush_radius_m: float = 0.01
    """Default brush radius (metres, distance from the hit point to face centroids)."""
    max_undo: int = 50
    """Snapshots kept per session."""


TOL = UiTolerances()


@dataclass(frozen=True)
class PartLabel:
    """A labelled part: a set of segments with its functional labels."""

    name: str
    segment_ids: tuple[int, ...]
    functional_label: str
    grasp_prohibited: bool
    tasks: tuple[str, ...]

    def as_row(self) -> dict:
        """The mapping ``Store.update_parts`` takes."""
        return dict(name=self.name, segment_ids=list(self.segment_ids),
                    functional_label=self.functional_label,
                    grasp_prohibited=self.grasp_prohibited, tasks=list(self.tasks))


@dataclass(frozen=True)
class Snapshot:
    """What undo restores: a segmentation and its labels as they were."""

    segmentation_id: int
    parts: tuple[PartLabel, ...]
    what: str


@dataclass(frozen=True)
class EditResult:
    """Outcome of an edit: ``ok`` False means nothing was stored; ``message`` says why."""

    ok: bool
    message: str
    conflict: bool = False
    segmentation_changed: bool = False


def parts_from_rows(rows) -> tuple[PartLabel, ...]:
    """``PartRow``s (or part mappings) as :class:`PartLabel`s."""
    out = []
    for r in rows:
        d = r if isinstance(r, dict) else r.__dict__
        out.append(PartLabel(d["name"], tuple(int(s) for s in d["segment_ids"]),
                             d["functional_label"], bool(d["grasp_prohibited"]),
                             tuple(d["tasks"])))
    return tuple(out)


def compact_segments(face_segment: np.ndarray, parts: tuple[PartLabel, ...]
                     ) -> tuple[np.ndarray, tuple[PartLabel, ...]]:
    """Renumber segment ids to ``0..n-1`` (order kept), dropping empty ones.

    Args:
        face_segment: (F,) int segment id per face (ids may have gaps).
        parts: labels referring to the old ids.

    Returns:
        ``(face_segment (F,) int32, parts)`` with parts' ids mapped; parts
        whose segments all vanished are dropped.
    """
    used, inverse = np.unique(face_segment, return_inverse=True)
    lut = {int(old): new for new, old in enumerate(used)}
    out = []
    for p in parts:
        ids = tuple(sorted(lut[s] for s in p.segment_ids if s in lut))
        if ids:
            out.append(replace(p, segment_ids=ids))
    return inverse.astype(np.int32).reshape(face_segment.shape), tuple(out)


@dataclass
class LabelSession:
    """One tutor's view of one object (see the module docstring).

    Attributes:
        store: the store.
        object_id: the object.
        obj: its ``ObjectRow`` as last read.
        category: its ``CategoryRow`` (vocabulary, tutor-added names included).
        vertices: (V, 3) float64 object frame, metres; faces: (F, 3) int64.
        segmentation: the current ``SegmentationRow`` (None = unsegmented).
        face_segment: (F,) int32 working segment ids (read-only view of the stored row).
        parts: the labels of the current segmentation.
        undo_stack: snapshots to go back to, newest last.
    """

    store: Store
    object_id: int
    obj: object = None
    category: object = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    segmentation: object = None
    face_segment: np.ndarray | None = None
    parts: tuple[PartLabel, ...] = ()
    undo_stack: list[Snapshot] = field(default_factory=list)
    _ray: object = None
    _closed: bool | None = None

    def __post_init__(self) -> None:
        self.vertices, self.faces = self.store.object_mesh(self.object_id)
        self.reload()

    # -- reading ---------------------------------------------------------------
    def reload(self) -> None:
        """Re-read the object, its current segmentation and labels from the store."""
        self.obj = self.store.get_object(self.object_id)
        self.category = self.store.get_category(self.obj.category)
        self.segmentation = self.store.current_segmentation(self.object_id)
        if self.segmentation is None:
            self.face_segment = None
            self.parts = ()
            return
        self.face_segment = self.segmentation.face_segment
        self.parts = parts_from_rows(self.store.list_parts(self.segmentation.id))

    @property
    def n_segments(self) -> int:
        return 0 if self.segmentation is None else int(self.segmentation.n_segments)

    def part_of(self, segment: int) -> PartLabel | None:
        """The part that segment ``segment`` belongs to, or None."""
        for p in self.parts:
            if segment in p.segment_ids:
                return p
        return None

    def segment_part_names(self) -> list[str | None]:
        """Part name per segment id (None = unlabelled)."""
        names: list[str | None] = [None] * self.n_segments
        for p in self.parts:
            for s in p.segment_ids:
                names[s] = p.name
        return names

    @property
    def closed(self) -> bool:
        """Whether the object is closed with outward normals (back faces never seen), cached."""
        if self._closed is None:
            from annotator.scene import closed_outward

            self._closed = closed_outward(self.vertices, self.faces)
        return self._closed

    def mesh(self):
        """The object as a ``trimesh.Trimesh`` (ray casting), built once."""
        if self._ray is None:
            import trimesh

            self._ray = trimesh.Trimesh(self.vertices, self.faces, process=False)
        return self._ray

    def pick_face(self, ray_origin, ray_direction) -> int | None:
        """The first face hit by a ray given in the object frame, or None."""
        o = np.asarray(ray_origin, dtype=np.float64).reshape(1, 3)
        d = np.asarray(ray_direction, dtype=np.float64).reshape(1, 3)
        hit = self.mesh().ray.intersects_first(o, d)
        return None if int(hit[0]) < 0 else int(hit[0])

    def faces_near(self, point, radius: float) -> np.ndarray:
        """(k,) int64 faces whose centroid lies within ``radius`` metres of ``point``."""
        c = self.mesh().triangles_center
        return np.flatnonzero(np.linalg.norm(c - np.asarray(point, dtype=np.float64),
                                             axis=1) <= radius)

    def hit_point(self, ray_origin, ray_direction) -> np.ndarray | None:
        """(3,) first intersection of a ray (object frame) with the mesh, or None."""
        o = np.asarray(ray_origin, dtype=np.float64).reshape(1, 3)
        d = np.asarray(ray_direction, dtype=np.float64).reshape(1, 3)
        loc, _, _ = self.mesh().ray.intersects_location(o, d, multiple_hits=False)
        if len(loc) == 0:
            return None
        return loc[np.argmin(np.linalg.norm(loc - o, axis=1))]

    # -- writing ---------------------------------------------------------------
    @property
    def _held(self) -> int | None:
        """The id of the segmentation this session shows (None: unsegmented)."""
        return None if self.segmentation is None else self.segmentation.id

    def _require_held(self):
        """The object row if what this session shows (segmentation and labels' version) is
        still current, else ``VersionConflict``; call it in the transaction of the write."""
        seg = self.segmentation
        return self.store.require_current(self.object_id, self._held,
                                          expected_version=None if seg is None else seg.version)

    def _conflict_message(self, err: VersionConflict) -> str:
        if err.current_segmentation_id != self._held:
            now = ("it has no segmentation now" if err.current_segmentation_id is None
                   else f"now segmentation {err.current_segmentation_id}")
            return (f"Not saved: {self.obj.name} was re-segmented since you opened it ({now}, "
                    f"you see {self._held}); reload. Nothing was changed.")
        return (f"Not saved: another tutor saved {self.obj.name} in between (labels now at "
                f"version {err.current_version}). Nothing was overwritten; press Reload to "
                "see their work and redo your change.")

    def _push(self, what: str) -> None:
        if self.segmentation is not None:
            self.undo_stack.append(Snapshot(self.segmentation.id, self.parts, what))
            del self.undo_stack[:-TOL.max_undo]

    def _save_parts(self, parts: tuple[PartLabel, ...], what: str, *,
                    push: bool = True) -> EditResult:
        if self.segmentation is None:
            return EditResult(False, "The object is not segmented yet.")
        try:
            self.store.update_current_parts(self.object_id, [p.as_row() for p in parts],
                                            expected_version=self.segmentation.version,
                                            segmentation_id=self.segmentation.id)
        except VersionConflict as err:
            return EditResult(False, self._conflict_message(err), conflict=True)
        except NotFound as err:  # unsegmented (or deleted) since it was opened
            return EditResult(False, f"Not saved: {err}; reload.", conflict=True)
        except ValueError as err:
            return EditResult(False, f"Not saved: {err}")
        if push:
            self._push(what)
        self.reload()
        return EditResult(True, f"Saved: {what}.")

    def _save_segmentation(self, face_segment: np.ndarray, parts: tuple[PartLabel, ...],
                           what: str, params: dict, *, sdf: np.ndarray | None = None,
                           mode: str = TUTOR_MODE) -> EditResult:
        """Store a new current segmentation with its labels, checking both versions."""
        seg = self.segmentation
        face_segment, parts = compact_segments(np.asarray(face_segment), parts)
        if sdf is None and seg is not None:
            sdf = seg.face_sdf
        try:
            with self.store.transaction():
                self._require_held()
                new_id = self.store.add_segmentation(
                    self.object_id, segment=face_segment, sdf=sdf,
                    params={**params, "from_segmentation": self._held},
                    mode=mode, parts=[p.as_row() for p in parts])
        except VersionConflict as err:
            return EditResult(False, self._conflict_message(err), conflict=True)
        except ValueError as err:
            return EditResult(False, f"Not saved: {err}")
        self._push(what)
        self.reload()
        return EditResult(True, f"Saved: {what} (segmentation {new_id}).",
                          segmentation_changed=True)

    # -- label edits -------------------------------------------------------------
    def assign(self, segment: int, name: str | None, *, functional_label: str | None = None,
               grasp_prohibited: bool | None = None,
               tasks: tuple[str, ...] | None = None) -> EditResult:
        """Make segment ``segment`` part of ``name`` (None = unlabel it).

        A part new to this object starts with the category's default labels;
        the optional arguments override the part's labels.
        """
        if not 0 <= segment < self.n_segments:
            return EditResult(False, f"No segment {segment}.")
        parts = []
        for p in self.parts:
            ids = tuple(s for s in p.segment_ids if s != segment)
            if p.name == name:
                ids = tuple(sorted((*ids, segment)))
            if ids:
                parts.append(replace(p, segment_ids=ids))
        if name is not None and all(p.name != name for p in parts):
            try:
                spec = self.category.part(name)
            except KeyError:
                return EditResult(False, f"{name!r} is not a part name of {self.category.name}; "
                                  "add it first.")
            parts.append(PartLabel(name, (segment,), spec.functional_label,
                                   spec.grasp_prohibited, tuple(spec.tasks)))
        parts = tuple(parts)
        if name is not None:
            parts = tuple(self._relabel(p, functional_label, grasp_prohibited, tasks)
                          if p.name == name else p for p in parts)
        what = f"segment {segment} -> {name}" if name else f"segment {segment} unlabelled"
        return self._save_parts(parts, what)

    @staticmethod
    def _relabel(p: PartLabel, functional_label, grasp_prohibited, tasks) -> PartLabel:
        return replace(
            p,
            functional_label=p.functional_label if functional_label is None else functional_label,
            grasp_prohibited=p.grasp_prohibited if grasp_prohibited is None
            else bool(grasp_prohibited),
            tasks=p.tasks if tasks is None else tuple(tasks))

    def set_labels(self, name: str, *, functional_label: str | None = None,
                   grasp_prohibited: bool | None = None,
                   tasks: tuple[str, ...] | None = None) -> EditResult:
        """Change the functional label, grasp-prohibited flag or tasks of part ``name``."""
        if functional_label is not None and functional_label not in FUNCTIONAL_LABELS:
            return EditResult(False, f"functional label must be one of {FUNCTIONAL_LABELS}")
        try:
            tasks = None if tasks is None else tuple(check_name(t, "task") for t in tasks)
        except ValueError as err:
            return EditResult(False, f"Not saved: {err}.")
        if all(p.name != name for p in self.parts):
            return EditResult(False, f"{self.obj.name} has no part {name!r} yet.")
        parts = tuple(self._relabel(p, functional_label, grasp_prohibited, tasks)
                      if p.name == name else p for p in self.parts)
        return self._save_parts(parts, f"labels of {name}")

    def add_part_name(self, name: str, functional_label: str = "none") -> EditResult:
        """Add a part name to the category's vocabulary (stored for every tutor).

        The name follows the API's rule (``planner.categories.check_name``).
        """
        name = name.strip()
        if name in self.category.part_names:
            return EditResult(True, f"{name!r} is already a part of {self.category.name}.")
        try:
            self.category = vocabulary.add_part_name(self.store, self.category.name, name,
                                                     functional_label)
        except ValueError as err:
            self.category = self.store.get_category(self.category.name)
            return EditResult(False, f"Not added: {err}.")
        return EditResult(True, f"Added part name {name!r} to {self.category.name}.")

    def remove_part_name(self, name: str) -> EditResult:
        """Remove a part name from the category's vocabulary if nothing uses it."""
        try:
            self.category = vocabulary.remove_part_name(self.store, self.category.name, name)
        except (vocabulary.PartNameInUse, NotFound) as err:
            self.category = self.store.get_category(self.category.name)
            why = err.args[0] if isinstance(err, NotFound) and err.args else str(err)
            return EditResult(False, f"Not removed: {why}.")
        return EditResult(True, f"Removed part name {name!r} from {self.category.name}.")

    def apply_parts(self, part_of_segment: dict[int, str | None], what: str) -> EditResult:
        """Replace all labels by a segment -> part-name mapping (e.g. a confirmed proposal).

        Parts keep their current functional labels when they exist, else the
        category's defaults.
        """
        current = {p.name: p for p in self.parts}
        by_name: dict[str, list[int]] = {}
        for s, n in sorted(part_of_segment.items()):
            if n is not None:
                by_name.setdefault(n, []).append(int(s))
        parts = []
        for n, ids in by_name.items():
            if n in current:
                parts.append(replace(current[n], segment_ids=tuple(ids)))
            else:
                spec = self.category.part(n)
                parts.append(PartLabel(n, tuple(ids), spec.functional_label,
                                       spec.grasp_prohibited, tuple(spec.tasks)))
        return self._save_parts(tuple(parts), what)

    # -- segmentation edits --------------------------------------------------------
    def merge(self, keep: int, other: int) -> EditResult:
        """Merge segment ``other`` into ``keep`` (``keep``'s label wins, else ``other``'s)."""
        if keep == other or not (0 <= keep < self.n_segments and 0 <= other < self.n_segments):
            return EditResult(False, f"Cannot merge segments {keep} and {other}.")
        seg = np.array(self.face_segment, dtype=np.int32)
        seg[seg == other] = keep
        p_keep, p_other = self.part_of(keep), self.part_of(other)
        parts = []
        for p in self.parts:
            ids = set(p.segment_ids) - {other}
            if p_keep is None and p is p_other:
                ids.add(keep)
            if ids:
                parts.append(replace(p, segment_ids=tuple(sorted(ids))))
        return self._save_segmentation(seg, tuple(parts), f"merged segment {other} into {keep}",
                                       {"edit": "merge", "keep": keep, "other": other})

    def brush(self, faces: np.ndarray, target: int) -> EditResult:
        """Move ``faces`` ((k,) int face indices) into segment ``target``."""
        faces = np.unique(np.asarray(faces, dtype=np.int64))
        if not 0 <= target < self.n_segments:
            return EditResult(False, f"No segment {target}.")
        seg = np.array(self.face_segment, dtype=np.int32)
        moved = faces[seg[faces] != target]
        if moved.size == 0:
            return EditResult(True, "Brush: no face changed.")
        seg[moved] = target
        return self._save_segmentation(seg, self.parts,
                                       f"brushed {moved.size} faces into segment {target}",
                                       {"edit": "brush", "target": target,
                                        "faces": int(moved.size)})

    def apply_segmentation(self, face_segment: np.ndarray, sdf: np.ndarray | None,
                           part_of_segment: dict[int, str | None], params: dict) -> EditResult:
        """Make a re-run segmentation current, labelled by ``part_of_segment``."""
        by_name: dict[str, list[int]] = {}
        for s, n in sorted(part_of_segment.items()):
            if n is not None:
                by_name.setdefault(n, []).append(int(s))
        parts = []
        for n, ids in by_name.items():
            spec = self.category.part(n)
            parts.append(PartLabel(n, tuple(ids), spec.functional_label, spec.grasp_prohibited,
                                   tuple(spec.tasks)))
        return self._save_segmentation(face_segment, tuple(parts), "re-run segmentation",
                                       {"edit": "rerun", **params}, sdf=sdf)

    def undo(self) -> EditResult:
        """Go back to the previous snapshot (stored as a new versioned write)."""
        if not self.undo_stack:
            return EditResult(False, "Nothing to undo.")
        snap = self.undo_stack[-1]
        if self.segmentation is not None and snap.segmentation_id == self.segmentation.id:
            res = self._save_parts(snap.parts, f"undo {snap.what}", push=False)
        else:
            try:
                with self.store.transaction():
                    obj = self._require_held()
                    self.store.set_current_segmentation(
                        self.object_id, snap.segmentation_id, expected_version=obj.version)
                    old = self.store.get_segmentation(snap.segmentation_id)
                    if parts_from_rows(self.store.list_parts(old.id)) != snap.parts:
                        self.store.update_parts(old.id, [p.as_row() for p in snap.parts],
                                                expected_version=old.version)
            except VersionConflict as err:
                return EditResult(False, self._conflict_message(err), conflict=True)
            except NotFound as err:
                return EditResult(False, f"Cannot undo: {err}")
            self.reload()
            res = EditResult(True, f"Undone: {snap.what}.", segmentation_changed=True)
        if res.ok:
            self.undo_stack.pop()
        return res
