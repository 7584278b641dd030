"""Frozen row types returned by ``db.store.Store`` and the store's exceptions.

Arrays in rows are decoded from BLOBs and read-only (copy before editing).
Times are float seconds since the Unix epoch (UTC). Transforms follow the
project rule ``T_<to>_<from>``: ``T_part_tcp`` maps TCP-frame coordinates to
part-frame coordinates, float64 ``(4, 4)``, metres.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.categories import Category
from planner.part_naming import missing_part_reason

OBJECT_SOURCES = ("generated", "imported")
OBJECT_STATUSES = ("unsegmented", "segmented", "labelled", "templates_built", "needs_review")
JOB_STATUSES = ("queued", "running", "done", "failed", "cancelled")
JOB_FINAL_STATUSES = ("done", "failed", "cancelled")
API_ROLES = ("robot", "tutor", "admin")


class NotFound(KeyError):
    """No row with the requested key."""


class VersionConflict(Exception):
    """Another tutor saved the row in between; ``current_version`` is the stored one.

    For labels, ``current_segmentation_id`` is the object's current
    segmentation (None when the conflict is about another row).
    """

    def __init__(self, message: str, *, current_version: int,
                 current_segmentation_id: int | None = None) -> None:
        super().__init__(message)
        self.current_version = current_version
        self.current_segmentation_id = current_segmentation_id


class _ArrayRowEq:
    """``==`` for rows holding arrays: equal when every field is (arrays by dtype and value).

    Rows with arrays are unhashable, like the arrays themselves.
    """

    __slots__ = ()
    __hash__ = None  # type: ignore[assignment]

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _field_eq(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        )


def _field_eq(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
            and a.dtype == b.dtype and np.array_equal(a, b)
        )
    return bool(a == b)


@dataclass(frozen=True)
class CategoryRow(Category):
    """A stored category and its part vocabulary (in vocabulary order).

    The same fields and helpers (``part_names``, ``part``) as
    ``planner.categories.Category``; the stored vocabulary may hold part names
    tutors added to the built-in one.
    """

    def to_category(self) -> Category:
        """The equivalent ``planner.categories.Category``."""
        return Category(self.name, self.parts, self.default_count, self.length_m, self.description)


@dataclass(frozen=True, eq=False)
class ObjectRow(_ArrayRowEq):
    """An object (mesh in the canonical category frame, metres).

    ``extents``: ``(3,)`` float64, axis-aligned size along x, y, z.
    ``gt_face_part``: ``(n_faces,)`` int32 index into ``gt_part_names``
    (-1 = no part), only for generated objects.
    ``version`` is bumped whenever ``current_segmentation_id`` changes.
    ``status``: one of ``OBJECT_STATUSES``: ``unsegmented`` (no current
    segmentation), ``segmented`` (current one has no labelled parts),
    ``labelled`` (it has parts), ``templates_built`` (labelled, and templates
    of its category were stored after its labels were last saved),
    ``needs_review`` (it has parts, but no face is named with one of the
    built-in category's parts: not a complete instance until a tutor names it).
    ``missing_parts``: those parts, in category order (empty otherwise).
    """

    id: int
    name: str
    category: str
    source: str
    mesh_sha256: str
    n_vertices: int
    n_faces: int
    extents: np.ndarray
    params: dict[str, Any]
    gt_face_part: np.ndarray | None
    gt_part_names: tuple[str, ...] | None
    current_segmentation_id: int | None
    version: int
    created_at: float
    status: str
    missing_parts: tuple[str, ...] = ()

    @property
    def review(self) -> tuple[str, ...]:
        """Why the object needs a tutor's review (empty when it does not)."""
        return tuple(missing_part_reason(p) for p in self.missing_parts)


@dataclass(frozen=True, eq=False)
class SegmentationRow(_ArrayRowEq):
    """A segmentation of one object.

    ``face_segment``: ``(n_faces,)`` int32 segment id per face, in
    ``0..n_segments-1``. ``face_sdf``: ``(n_faces,)`` float64 shape diameter
    per face in metres, or ``None``. ``version`` is the version of its parts
    (labels), for ``Store.update_parts``.
    """

    id: int
    object_id: int
    mode: str
    params: dict[str, Any]
    n_faces: int
    n_segments: int
    face_segment: np.ndarray
    face_sdf: np.ndarray | None
    version: int
    created_at: float
    updated_at: float


@dataclass(frozen=True)
class PartRow:
    """A labelled part: the union of ``segment_ids`` of one segmentation."""

    id: int
    segmentation_id: int
    object_id: int
    name: str
    segment_ids: tuple[int, ...]
    functional_label: str
    grasp_prohibited: bool
    tasks: tuple[str, ...]


@dataclass(frozen=True)
class HandRow:
    """A robot hand: URDF path and a JSON descriptor (joints, TCP, preshapes...)."""

    name: str
    urdf_path: str
    descriptor: dict[str, Any]
    created_at: float


@dataclass(frozen=True, eq=False)
class GraspRow(_ArrayRowEq):
    """A grasp planned on one object's part.

    ``T_part_tcp``: ``(4, 4)`` float64, TCP pose in the part frame.
    ``T_object_part``: ``(4, 4)`` float64 part frame in the object frame, or ``None``.
    ``joints``: ``(j,)`` float64 finger joint values of the closed hand.
    ``contact_points`` / ``contact_normals``: ``(k, 3)`` float64 in the part
    frame, metres / unit vectors.
    """

    id: int
    object_id: int
    segmentation_id: int | None
    part_name: str
    hand: str
    T_part_tcp: np.ndarray
    T_object_part: np.ndarray | None
    joints: np.ndarray
    contact_points: np.ndarray
    contact_normals: np.ndarray
    epsilon: float
    force_closure: bool
    seed: int | None
    created_at: float


@dataclass(frozen=True, eq=False)
class TemplateRow(_ArrayRowEq):
    """A template grasp of a category part (paper section III-B).

    ``T_part_tcp`` is the (optimised) pose R'_j, ``T_part_tcp_initial`` the pose
    R_j before the local optimisation; both ``(4, 4)`` float64 in the part frame.
    ``transferability`` is T(g_j) = sum_i w_i q_i; ``q0`` collision rate,
    ``q1`` mean epsilon, ``q2`` force-closure rate, ``sc`` transfer success rate,
    ``part_touch`` the mean share of its transfers' contacts on the target part
    (None for templates stored before it was measured).
    """

    id: int
    category: str
    part_name: str
    functional_label: str
    tasks: tuple[str, ...]
    hand: str
    T_part_tcp: np.ndarray
    T_part_tcp_initial: np.ndarray
    transferability: float
    q0: float
    q1: float
    q2: float
    sc: float
    part_touch: float | None
    optimised: bool
    seed: int | None
    source_grasp_id: int | None
    created_at: float


@dataclass(frozen=True, eq=False)
class WeightsRow(_ArrayRowEq):
    """Weights ``w`` ``(3,)`` float64 of eq. (3); ``category`` None = for all categories."""

    id: int
    category: str | None
    w: np.ndarray
    fit_quality: float
    n_samples: int
    data: dict[str, Any]
    created_at: float


@dataclass(frozen=True)
class EvaluationRow:
    """An evaluation result: ``metrics`` is a JSON object of numbers."""

    id: int
    kind: str
    category: str | None
    hand: str | None
    metrics: dict[str, Any]
    params: dict[str, Any]
    created_at: float


@dataclass(frozen=True)
class JobRow:
    """A background job; ``status`` in ``JOB_STATUSES``."""

    id: int
    kind: str
    params: dict[str, Any]
    status: str
    cancel_requested: bool
    progress_done: int
    progress_total: int | None
    worker: str | None
    heartbeat_at: float | None
    error: str | None
    result: Any
    created_at: float
    updated_at: float

    @property
    def finished(self) -> bool:
        return self.status in JOB_FINAL_STATUSES


@dataclass(frozen=True)
class ApiKeyRow:
    """An API key: only its hash is stored. ``role`` in ``API_ROLES``."""

    id: int
    key_hash: str
    role: str
    label: str
    created_at: float
    revoked_at: float | None

    @property
    def revoked(self) -> bool:
        return self.revoked_at is not None
