"""Request and response models of the REST API, and their conversion to core types.

These pydantic models exist only at the HTTP edge. Storage rows (``db.rows``)
and core arrays are turned into them, and requests into core types, by the
``*_out`` / ``to_*`` functions at the bottom of this module and nowhere else.

Poses are ROS-style: ``position`` in metres and ``orientation`` a unit
quaternion ``x, y, z, w``; a pose in frame A of frame B is ``T_A_B`` (it maps
B coordinates to A coordinates). Quaternions are converted in
:mod:`planner.geometry` only.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictInt, field_validator, model_validator

from planner.categories import MAX_PARTS, NAME_MAX_LENGTH, NAME_PATTERN
from planner.geometry import GeometryTolerances, is_rotation, matrix_from_pose, normalize_quat
from server.limits import MAX_ID, MAX_KEY_LABEL

MAX_COORD_M = 100.0
"""Largest absolute coordinate accepted in a pose or a primitive, metres."""
MAX_PRIMITIVE_SIZE_M = 3.0
"""Largest primitive extent accepted, metres (the importer's largest object)."""
MAX_SIMULATED = 50
"""Most grasps a transfer request may have closed in simulation."""
_AXES_TOL = GeometryTolerances(rigid_atol=1e-3)
"""Primitive axes come from a fit or are typed by people: orthonormal to 1e-3, not 1e-6."""

Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M, allow_inf_nan=False)]
QuatComponent = Annotated[float, Field(ge=-1.01, le=1.01, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1, max_length=NAME_MAX_LENGTH, pattern=NAME_PATTERN)]
"""A category, part, task or hand name (the rule is ``planner.categories.check_name``'s)."""
MeshFormat = Literal["ply", "obj", "stl", "off", "glb"]
Units = Literal["m", "cm", "mm"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


# -- geometry -----------------------------------------------------------------


class Vector3(_Model):
    """A point or vector, metres (geometry_msgs/Point)."""

    x: Coord
    y: Coord
    z: Coord

    def array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=np.float64)


class Quaternion(_Model):
    """A unit quaternion ``x, y, z, w`` (geometry_msgs/Quaternion); normalised if within 1e-3."""

    x: QuatComponent
    y: QuatComponent
    z: QuatComponent
    w: QuatComponent

    @model_validator(mode="after")
    def _unit(self) -> Quaternion:
        normalize_quat(self.array())  # raises ValueError -> 422 with the norm found
        return self

    def array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z, self.w], dtype=np.float64)


class Pose(_Model):
    """A frame's pose: position (m) and orientation (quaternion x, y, z, w)."""

    position: Vector3
    orientation: Quaternion

    def matrix(self) -> np.ndarray:
        """(4, 4) float64 ``T_parent_frame``."""
        return matrix_from_pose(self.position.array(), self.orientation.array())


def poses_out(T: np.ndarray) -> list[Pose]:
    """The ``Pose`` of each of (N, 4, 4) rigid transforms (quaternions with ``w >= 0``).

    One vectorised conversion for the batch: the hot routes return pages of poses.
    """
    from planner.geometry import pose_from_matrix

    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    if not len(T):
        return []
    p, q = pose_from_matrix(T)
    return [
        Pose.model_construct(
            position=Vector3.model_construct(x=pi[0], y=pi[1], z=pi[2]),
            orientation=Quaternion.model_construct(x=qi[0], y=qi[1], z=qi[2], w=qi[3]))
        for pi, qi in zip(p.tolist(), q.tolist(), strict=True)
    ]


def pose_out(T: np.ndarray) -> Pose:
    """The ``Pose`` of one (4, 4) rigid transform."""
    return poses_out(T)[0]


# -- errors -------------------------------------------------------------------


class ErrorOut(BaseModel):
    """An error: what is wrong, in one line."""

    detail: Any


class ConflictOut(BaseModel):
    """409: someone saved in between (``current_version`` is the stored one), or a duplicate.

    For labels, ``current_segmentation_id`` is the object's current segmentation.
    """

    detail: str
    current_version: int | None = None
    current_segmentation_id: int | None = None


# -- categories and hands -----------------------------------------------------


class PartSpecOut(BaseModel):
    """A part of a category's vocabulary with its default labels."""

    name: str
    functional_label: str
    grasp_prohibited: bool
    tasks: list[str]


class CategoryOut(BaseModel):
    """A category: its part vocabulary and the functional labels tutors may use."""

    name: str
    description: str
    length_m: tuple[float, float]
    parts: list[PartSpecOut]
    functional_labels: list[str]


def category_out(row) -> CategoryOut:
    from planner.categories import FUNCTIONAL_LABELS

    return CategoryOut(
        name=row.name, description=row.description, length_m=tuple(row.length_m),
        parts=[PartSpecOut(name=p.name, functional_label=p.functional_label,
                           grasp_prohibited=p.grasp_prohibited, tasks=list(p.tasks))
               for p in row.parts],
        functional_labels=list(FUNCTIONAL_LABELS),
    )


class HandOut(BaseModel):
    """A registered hand and its joints (the order of every ``joints`` list)."""

    name: str
    builtin: bool
    n_fingers: int
    joint_names: list[str]
    preshape: list[float]


def hand_out(hand, *, builtin: bool) -> HandOut:
    """From a ``planner.hands.HandDescriptor``."""
    return HandOut(
        name=hand.name, builtin=builtin, n_fingers=len(hand.fingers),
        joint_names=list(hand.joint_names), preshape=np.asarray(hand.preshape).tolist(),
    )


# -- objects ------------------------------------------------------------------


class ObjectOut(BaseModel):
    """An object in the store (mesh in its category's canonical frame, metres)."""

    id: int
    name: str
    category: str
    source: str
    n_vertices: int
    n_faces: int
    extents_m: tuple[float, float, float]
    status: str
    version: int
    current_segmentation_id: int | None
    mesh_sha256: str
    import_report: list[str] = []
    review: list[str] = Field(default_factory=list, description=(
        "why the object needs a tutor's review (status needs_review): a part of its category "
        "that no face is named with; empty otherwise"))


def object_out(row) -> ObjectOut:
    return ObjectOut(
        id=row.id, name=row.name, category=row.category, source=row.source,
        n_vertices=row.n_vertices, n_faces=row.n_faces,
        extents_m=tuple(float(e) for e in row.extents), status=row.status,
        version=row.version, current_segmentation_id=row.current_segmentation_id,
        mesh_sha256=row.mesh_sha256, import_report=list(row.params.get("repairs", [])),
        review=list(row.review),
    )


class ObjectPage(BaseModel):
    """A page of objects, by id."""

    items: list[ObjectOut]
    limit: int
    offset: int
    next_offset: int | None


class SegmentationOut(BaseModel):
    """An object's current segmentation: segment id per face (face order of the mesh)."""

    id: int
    object_id: int
    mode: str
    n_faces: int
    n_segments: int
    version: int
    face_segment: list[int]
    face_sdf_m: list[float] | None = None


def segmentation_out(row, *, sdf: bool) -> SegmentationOut:
    return SegmentationOut(
        id=row.id, object_id=row.object_id, mode=row.mode, n_faces=row.n_faces,
        n_segments=row.n_segments, version=row.version,
        face_segment=np.asarray(row.face_segment).tolist(),
        face_sdf_m=None if not sdf or row.face_sdf is None else np.asarray(row.face_sdf).tolist(),
    )


class PartOut(BaseModel):
    """A labelled part: the union of some segments, with its labels."""

    name: str
    segment_ids: list[int]
    functional_label: str
    grasp_prohibited: bool
    tasks: list[str]


class PartsOut(BaseModel):
    """The parts of an object's current segmentation; send ``version`` back to update them."""

    object_id: int
    segmentation_id: int
    version: int
    parts: list[PartOut]


def parts_out(object_id: int, seg, rows) -> PartsOut:
    return PartsOut(
        object_id=object_id, segmentation_id=seg.id, version=seg.version,
        parts=[PartOut(name=p.name, segment_ids=list(p.segment_ids),
                       functional_label=p.functional_label, grasp_prohibited=p.grasp_prohibited,
                       tasks=list(p.tasks)) for p in rows],
    )


FunctionalLabel = Literal["action", "attention", "handle", "container", "none"]


class PartIn(_Model):
    """A part as a tutor labels it; omitted labels take the category's defaults."""

    name: Name
    segment_ids: list[Annotated[int, Field(ge=0, le=1_000_000)]] = Field(min_length=1,
                                                                          max_length=10_000)
    functional_label: FunctionalLabel | None = None
    grasp_prohibited: bool | None = None
    tasks: list[Name] | None = Field(default=None, max_length=16)

    def to_store(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "segment_ids": list(self.segment_ids)}
        for key in ("functional_label", "grasp_prohibited", "tasks"):
            value = getattr(self, key)
            if value is not None:
                d[key] = value
        return d


class PartsUpdate(_Model):
    """New labels for an object's current segmentation, with the version they were read at.

    Send back ``segmentation_id`` and ``version`` as ``GET .../parts`` gave them:
    a save against another segmentation (the object was re-segmented) or an
    older version gets 409 with the current ones. ``segmentation_id`` may be
    left out (older clients): the version alone is then compared, and a new
    segmentation's versions start above those of the object's earlier ones, so
    a version read from an earlier segmentation still conflicts.
    """

    version: StrictInt = Field(ge=1, le=2**31)
    segmentation_id: StrictInt | None = Field(
        default=None, ge=1, le=MAX_ID, description="the segmentation the labels were read "
        "from (GET .../parts gives it); recommended")
    parts: list[PartIn] = Field(max_length=MAX_PARTS)


# -- templates ----------------------------------------------------------------


class TemplateOut(BaseModel):
    """A template grasp of a category part: TCP pose in the part frame and its scores."""

    id: int
    category: str
    part: str
    functional_label: str
    tasks: list[str]
    hand: str
    transferability: float
    q0_collision_rate: float
    q1_mean_epsilon: float
    q2_force_closure_rate: float
    sc_success_rate: float
    part_touch: float | None = Field(
        description="mean share of its transfers' contacts on the target instances' part "
                    "(null: built before it was measured)")
    optimised: bool
    pose_in_part: Pose
    source_grasp_id: int | None


def template_page_json(rows, *, limit: int, offset: int, next_offset: int | None,
                       excluded: list[ExcludedPart]) -> bytes:
    """The JSON of a ``TemplatePage`` of ``db.rows.TemplateRow`` s, built from plain dicts.

    The robot's hot path: poses are converted in one batch and no pydantic
    model is built per template (that cost more than the query); the tests
    validate the output against ``TemplatePage``.
    """
    import json

    from planner.geometry import pose_from_matrix

    rows = list(rows)
    items = []
    if rows:
        p, q = pose_from_matrix(np.stack([r.T_part_tcp for r in rows]))
        for r, pi, qi in zip(rows, p.tolist(), q.tolist(), strict=True):
            items.append({
                "id": r.id, "category": r.category, "part": r.part_name,
                "functional_label": r.functional_label, "tasks": list(r.tasks), "hand": r.hand,
                "transferability": r.transferability, "q0_collision_rate": r.q0,
                "q1_mean_epsilon": r.q1, "q2_force_closure_rate": r.q2,
                "sc_success_rate": r.sc, "part_touch": r.part_touch, "optimised": r.optimised,
                "pose_in_part": {"position": dict(zip("xyz", pi, strict=True)),
                                 "orientation": dict(zip("xyzw", qi, strict=True))},
                "source_grasp_id": r.source_grasp_id,
            })
    page = {"items": items, "limit": limit, "offset": offset, "next_offset": next_offset,
            "excluded_parts": [e.model_dump() for e in excluded]}
    return json.dumps(page, separators=(",", ":")).encode()


def template_out(row, pose: Pose | None = None) -> TemplateOut:
    return TemplateOut(
        id=row.id, category=row.category, part=row.part_name,
        functional_label=row.functional_label, tasks=list(row.tasks), hand=row.hand,
        transferability=float(row.transferability), q0_collision_rate=float(row.q0),
        q1_mean_epsilon=float(row.q1), q2_force_closure_rate=float(row.q2),
        sc_success_rate=float(row.sc),
        part_touch=None if row.part_touch is None else float(row.part_touch),
        optimised=row.optimised,
        pose_in_part=pose if pose is not None else pose_out(row.T_part_tcp),
        source_grasp_id=row.source_grasp_id,
    )


class ExcludedPart(BaseModel):
    """A part left out by the tutors' rules, and why."""

    part: str
    reason: str


class TemplatePage(BaseModel):
    """Templates best first (T descending, then id); ``next_offset`` is None on the last page."""

    items: list[TemplateOut]
    limit: int
    offset: int
    next_offset: int | None
    excluded_parts: list[ExcludedPart]


# -- transfer -----------------------------------------------------------------


class MeshObject(_Model):
    """The perceived object as a mesh file in the object's canonical frame, base64-encoded."""

    kind: Literal["mesh"]
    format: MeshFormat = "ply"
    units: Units = "m"
    data_base64: str = Field(min_length=4, description="the file's bytes, base64 (RFC 4648)")

    def data(self) -> bytes:
        import base64
        import binascii

        try:
            return base64.b64decode(self.data_base64, validate=True)
        except (binascii.Error, ValueError):
            raise ValueError("object.data_base64 is not valid base64") from None


class Primitive(_Model):
    """A part fitted with a primitive, in the object's canonical frame.

    ``axes`` are the primitive's three orthonormal, right-handed axes
    (default: the object's axes); ``size`` holds extents in metres along them:
    a box's edge lengths; a cylinder's ``(length, 2 r, 2 r)`` with its axis
    ``axes[0]``; a sphere's ``(2 r, 2 r, 2 r)`` (the conventions of
    ``planner.perception.Primitive``). The part frame is ``centre`` with the
    object's canonical axes, as :func:`planner.grasp_planner.part_frame` keeps them.
    """

    part: Name
    type: Literal["cylinder", "box", "sphere"]
    centre: Vector3
    axes: tuple[Vector3, Vector3, Vector3] = (
        Vector3(x=1, y=0, z=0), Vector3(x=0, y=1, z=0), Vector3(x=0, y=0, z=1))
    size: tuple[float, float, float]

    @field_validator("size")
    @classmethod
    def _size(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(s) and 0 < s <= MAX_PRIMITIVE_SIZE_M for s in v):
            raise ValueError(f"size entries must be in (0, {MAX_PRIMITIVE_SIZE_M}] metres")
        return v

    @model_validator(mode="after")
    def _axes(self) -> Primitive:
        R = np.stack([a.array() for a in self.axes])
        if not is_rotation(R, tol=_AXES_TOL):
            raise ValueError("axes must be three orthonormal, right-handed unit vectors")
        return self


class PrimitivesObject(_Model):
    """The perceived object as its parts, each fitted with a primitive."""

    kind: Literal["primitives"]
    parts: list[Primitive] = Field(min_length=1, max_length=32)


MAX_CLOUD_POINTS = 500_000
"""Most points a cloud may send as JSON arrays (upload larger ones as a PLY file)."""

CloudRows = Annotated[list[tuple[float, float, float]], Field(max_length=MAX_CLOUD_POINTS)]


class CloudObject(_Model):
    """The perceived scene as one depth view's point cloud, in the frame ``pose`` places.

    Give ``points`` as ``[x, y, z]`` rows in metres (NaN rows are dropped) or a
    PLY file (vertices; binary or ASCII), base64-encoded, in ``data_base64``.
    ``normals`` (rows like ``points``), the sensor ``viewpoint`` and the ``up``
    direction are optional, in the cloud's frame. The object is found on its
    support surface, segmented, and matched to the category's parts.
    """

    kind: Literal["cloud"]
    points: CloudRows | None = None
    normals: CloudRows | None = None
    data_base64: str | None = Field(default=None, min_length=4)
    viewpoint: Vector3 | None = None
    up: Vector3 | None = None

    @model_validator(mode="after")
    def _one_source(self) -> CloudObject:
        if (self.points is None) == (self.data_base64 is None):
            raise ValueError("give the cloud as either points or data_base64 (a PLY file)")
        if self.normals is not None and (self.points is None
                                         or len(self.normals) != len(self.points)):
            raise ValueError("normals need one row per point")
        if self.points is not None:
            a = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
            if (np.abs(a[np.isfinite(a)]) > MAX_COORD_M).any():
                raise ValueError(f"point coordinates must be within +-{MAX_COORD_M} m")
        return self

    def data(self) -> bytes:
        return MeshObject.data(self)  # same base64 rules


PerceivedObject = Annotated[MeshObject | PrimitivesObject | CloudObject,
                            Field(discriminator="kind")]
"""What the robot saw; new kinds (e.g. point clouds) join this union with their own ``kind``."""


class TransferRequest(_Model):
    """Ask for grasps on a perceived object of a known category, in the robot's frame."""

    category: Name
    hand: Name
    task: Name | None = None
    object: PerceivedObject
    pose: Pose | None = Field(
        default=None, description="the object's canonical frame in the robot's frame (a "
        "cloud: the cloud's frame in the robot's frame, default the identity)")
    parts: list[Name] | None = Field(default=None, max_length=16,
                                     description="only these parts (default: all allowed)")
    max_grasps: int = Field(default=10, ge=1, le=200)
    simulate: bool = Field(
        default=False,
        description="mesh or primitives: close the hand on the perceived geometry in "
                    "simulation, giving the joints after closing, collision and force closure "
                    f"(at most {MAX_SIMULATED} grasps)")
    include_unverified: bool = Field(
        default=False,
        description="also return the grasps that fail verification on the object's surface "
                    "(after the verified ones, each with the reason it failed)")

    @model_validator(mode="after")
    def _simulated_count(self) -> TransferRequest:
        if self.simulate and self.max_grasps > MAX_SIMULATED:
            raise ValueError(f"simulate closes the hand per grasp: max_grasps must be <= "
                             f"{MAX_SIMULATED} with it")
        return self

    @model_validator(mode="after")
    def _pose_given(self) -> TransferRequest:
        if self.pose is None and not isinstance(self.object, CloudObject):
            raise ValueError("pose is required for a mesh or primitives object")
        return self


class SimulatedGrasp(BaseModel):
    """The grasp executed on the perceived geometry: open hand placed, fingers closed."""

    collision: bool
    fingers_in_contact: int
    force_closure: bool
    epsilon: float


class Verification(BaseModel):
    """The grasp checked on the object's own surface: open hand and approach free of
    collision, fingers closed to contact, contacts mostly on the part, force closure."""

    collision: bool = Field(description="the open hand, its approach or the closed hand "
                            "overlaps the object")
    force_closure: bool
    epsilon: float = Field(description="Ferrari-Canny epsilon of the contacts (0 unless in "
                           "force closure)")
    part_touch: float = Field(description="share of the contacts on the grasp's part")
    fingers_in_contact: int
    reason: str | None = Field(default=None, description="why it is not verified: collision, "
                               "approach_collision, penetration, fewer_than_two_fingers, "
                               "off_part or not_force_closure (None: verified)")


class TransferGrasp(BaseModel):
    """A grasp for the robot: TCP pose in the robot's frame, verified ones first."""

    rank: int
    template_id: int | None = Field(description="the template it came from (None for a "
                                    "grasp planned on the object)")
    part: str
    transferability: float | None = Field(description="the template's T (None for a "
                                          "planned grasp)")
    pose: Pose
    joints: list[float]
    joint_names: list[str]
    joints_source: Literal["template_grasp", "preshape", "simulated"]
    simulated: SimulatedGrasp | None = None
    feasible: bool | None = Field(default=None, description="cloud: the arm reaches it "
                                  "without collision (None: not checked)")
    reason: str | None = Field(default=None, description="cloud: why it is not feasible")
    arm_joints: list[float] | None = Field(default=None, description="cloud: Panda arm "
                                           "joints at the grasp (rad), if feasible")
    pregrasp_arm_joints: list[float] | None = None
    source: Literal["template", "adapted", "planned"] = Field(
        default="template", description="a template as stored, a template moved along and "
        "turned about its part's axis on the object, or a grasp planned on the object")
    verified: bool | None = Field(default=None, description="it holds the object's surface "
                                  "(None: not verified)")
    verification: Verification | None = None


class TransferPart(BaseModel):
    """A part found on the perceived object and its frame in the robot's frame."""

    part: str
    source: str
    pose: Pose
    n_faces: int | None = None


class TransferResponse(BaseModel):
    """Ranked grasps (T descending) for the perceived object, in the robot's frame."""

    category: str
    hand: str
    task: str | None
    frame: Literal["robot"] = "robot"
    grasps: list[TransferGrasp]
    parts: list[TransferPart]
    unmatched_parts: list[str]
    excluded_parts: list[ExcludedPart]
    chosen: int | None = Field(default=None, description="cloud: rank of the first "
                               "feasible grasp (None: none)")
    failure: str | None = Field(default=None, description="cloud: perception, matching, "
                                "no_templates or no_feasible_grasp when no grasp is chosen")
    message: str | None = None
    primitives: list[FittedPrimitive] | None = Field(default=None, description="cloud: the "
                                                     "primitive fitted to each segment")
    verification_surface: Literal["mesh", "primitives", "hulls"] | None = Field(
        default=None, description="what the grasps were verified on: the mesh sent, the "
        "primitives sent or (cloud) fitted to the matched segments, or the convex hulls of "
        "the matched segments completed by the category's symmetries")
    too_wide_parts: list[ExcludedPart] = Field(
        default_factory=list, description="parts wider than the hand's opening in every "
        "direction, and why: they are not grasped across")


class FittedPrimitive(BaseModel):
    """A primitive fitted to a segment of the perceived cloud, robot frame."""

    segment: int
    part: str | None
    type: Literal["cylinder", "box", "sphere"]
    centre: Vector3
    axes: list[Vector3]
    size: list[float]
    residual: float


# -- jobs ---------------------------------------------------------------------


JobKind = Literal["templates_build", "evaluate"]


class JobIn(_Model):
    """Start a background job."""

    kind: JobKind
    params: dict[str, Any] = Field(default_factory=dict)


class JobOut(BaseModel):
    """A background job and its progress; ``result`` once it is done."""

    id: int
    kind: str
    status: str
    cancel_requested: bool
    progress_done: int
    progress_total: int | None
    error: str | None
    result: Any = None
    params: dict[str, Any]
    created_at: float
    updated_at: float


def job_out(row) -> JobOut:
    return JobOut(
        id=row.id, kind=row.kind, status=row.status, cancel_requested=row.cancel_requested,
        progress_done=row.progress_done, progress_total=row.progress_total, error=row.error,
        result=row.result if row.status == "done" else None, params=row.params,
        created_at=row.created_at, updated_at=row.updated_at,
    )


# -- keys ---------------------------------------------------------------------


Role = Literal["robot", "tutor", "admin"]


class KeyIn(_Model):
    """Make an API key."""

    role: Role
    label: str = Field(default="", max_length=MAX_KEY_LABEL)


class KeyOut(BaseModel):
    """An API key's record (the key itself is never shown again)."""

    id: int
    role: str
    label: str
    created_at: float
    revoked: bool


class NewKeyOut(KeyOut):
    """A new key: ``key`` is shown only in this response; store it now."""

    key: str


def key_out(row) -> KeyOut:
    return KeyOut(id=row.id, role=row.role, label=row.label, created_at=row.created_at,
                  revoked=row.revoked)
