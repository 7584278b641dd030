"""Application services: the pipeline's steps over the store.

Each function here joins one step of the core (:mod:`planner`) to the store
(:mod:`db`): it reads what the step needs, runs it and writes the result in one
transaction. The CLI, the REST API and the annotator UI all call these, so a
step behaves the same whichever door it is started from.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from db import AlreadyExists, NotFound, Store, VersionConflict
from planner import categories

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


USER_ERRORS: tuple[type[BaseException], ...] = (NotFound, AlreadyExists, VersionConflict,
                                                ValueError, KeyError, FileNotFoundError)
"""Exceptions that mean bad input (shown to the user as one line), not a bug.

``planner.mesh_io.MeshImportError`` is a ``ValueError``, and so are the
validation errors of the core and the store.
"""


# -- objects ------------------------------------------------------------------


def ensure_categories(store: Store) -> None:
    """Make sure the built-in categories and their vocabularies are stored."""
    store.ensure_categories(categories.CATEGORIES.values())


def store_generated(store: Store, objects: Iterable) -> tuple[int, int]:
    """Store generated objects with their ground-truth parts, in one transaction.

    Objects whose name is already stored are skipped. Returns ``(added, skipped)``.
    """
    ensure_categories(store)
    existing = {o.name for o in store.list_objects()}
    items = []
    skipped = 0
    for obj in objects:
        if obj.name in existing:
            skipped += 1
            continue
        items.append(
            dict(
                name=obj.name, category=obj.category, vertices=obj.vertices, faces=obj.faces,
                source="generated", gt_face_part=obj.face_part, gt_part_names=obj.part_names,
                params={**obj.params, "seed": obj.seed},
            )
        )
    store.add_objects(items)
    return len(items), skipped


def store_imported(store: Store, mesh, *, name: str, category: str) -> int:
    """Store an imported mesh (``planner.mesh_io.ImportedMesh``); return the object id."""
    ensure_categories(store)
    return store.add_object(
        name=name, category=category, vertices=mesh.vertices, faces=mesh.faces,
        source="imported",
        params={"source_format": mesh.source_format, "file_sha256": mesh.sha256,
                "repairs": list(mesh.report), "watertight": mesh.watertight},
    )


def resolve_object(store: Store, ref: str | int):
    """The object with id ``ref`` (digits) or name ``ref``; ``NotFound`` otherwise."""
    text = str(ref)
    if text.isdigit():
        return store.get_object(int(text))
    return store.find_object(text)


# -- segmentation -------------------------------------------------------------


@dataclass(frozen=True)
class SegmentResult:
    """A stored segmentation and the part each segment was mapped to (None = tutor)."""

    segmentation_id: int
    segmentation: object  # planner.segmentation.Segmentation
    part_of_segment: dict[int, str | None]


def default_parts(category: str, part_of_segment: dict[int, str | None]) -> list[dict]:
    """Part rows for the store: each named part with the category's default labels."""
    cat = categories.get(category)
    by_name: dict[str, list[int]] = {}
    for seg_id, name in sorted(part_of_segment.items()):
        if name is not None:
            by_name.setdefault(name, []).append(int(seg_id))
    rows = []
    for spec in cat.parts:
        if spec.name in by_name:
            rows.append(
                dict(name=spec.name, segment_ids=by_name[spec.name],
                     functional_label=spec.functional_label,
                     grasp_prohibited=spec.grasp_prohibited, tasks=list(spec.tasks))
            )
    return rows


def segment_object(store: Store, object_id: int, params=None) -> SegmentResult:
    """Segment a stored object, map segments to part names, store both.

    The segmentation becomes the object's current one; parts that could be
    mapped get the category's default functional labels, the rest are left
    for the tutor.
    """
    from planner.part_mapping import map_segments_to_parts
    from planner.segmentation import SegmentationParams, segment_mesh

    params = params or SegmentationParams()
    obj = store.get_object(object_id)
    vertices, faces = store.object_mesh(object_id)
    seg = segment_mesh(vertices, faces, params)
    mapping = map_segments_to_parts(vertices, faces, seg, obj.category)
    seg_id = store.add_segmentation(
        object_id, segment=seg.segment, sdf=seg.sdf, params=params,
        mode="cgal_compatible" if params.cgal_compatible else "sdf_weighted",
        parts=default_parts(obj.category, mapping),
    )
    return SegmentResult(seg_id, seg, mapping)


def part_faces(store: Store, object_id: int, part: str) -> tuple[np.ndarray, object, object]:
    """Face indices of a labelled part of an object's current segmentation.

    Returns ``(faces (k,) int64, SegmentationRow, PartRow)``; ``NotFound``
    when the object is not segmented or has no part of that name.
    """
    seg = store.current_segmentation(object_id)
    if seg is None:
        raise NotFound(f"object {object_id} is not segmented (run: partgrasp segment --object "
                       f"{object_id})")
    for row in store.list_parts(seg.id):
        if row.name == part:
            idx = np.flatnonzero(np.isin(seg.face_segment, row.segment_ids))
            return idx, seg, row
    names = ", ".join(r.name for r in store.list_parts(seg.id)) or "none labelled"
    raise NotFound(f"object {object_id} has no part {part!r} (parts: {names})")
