"""Transfer: ranked grasps for a perceived object, in the robot's frame.

For each wanted part found on the object, the part frame ``T_object_part``
comes from the perceived geometry (a mesh is segmented and its segments
mapped to the category's parts; a primitive gives its centre), and every
template of that part gives the TCP pose

    ``T_robot_tcp = T_robot_object @ T_object_part @ T_part_tcp``.

Grasps of all parts are ranked by the templates' transferability T. With
``simulate`` the open hand is placed at each pose on the perceived geometry
(the mesh, or the primitives as meshes) and closed in pybullet
(:func:`planner.grasp_planner.execute_grasp_at`): the answer then carries the
joints after closing and whether the grasp collides or holds in force closure.
"""

from __future__ import annotations

import heapq
import json
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, File, Form, Response, UploadFile
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from db import NotFound
from server.api.deps import (
    AUTH_RESPONSES,
    PayloadTooLarge,
    Robot,
    SettingsDep,
    StoreDep,
    Unavailable,
)
from server.api.meshes import TRANSFER_FORM, TRANSFER_JSON, load_upload
from server.api.models import (
    CloudObject,
    ErrorOut,
    FittedPrimitive,
    MeshFormat,
    MeshObject,
    PrimitivesObject,
    SimulatedGrasp,
    TransferGrasp,
    TransferPart,
    TransferRequest,
    TransferResponse,
    Units,
    Vector3,
    pose_out,
    poses_out,
)
from server.api.templates import allowed_parts, category_or_422

router = APIRouter(prefix="/transfer", tags=["transfer"], responses=AUTH_RESPONSES)

_RESPONSES = {413: {"model": ErrorOut}, 422: {"model": ErrorOut}}


def mesh_part_frames(vertices: np.ndarray, faces: np.ndarray, category: str,
                     wanted: list[str]) -> dict[str, tuple[np.ndarray, int]]:
    """Segment a mesh, map its segments to parts, and return each found part's frame.

    vertices : (V, 3) float metres, faces : (F, 3) int, object frame.
    Returns ``{part: (T_object_part (4, 4) float64, number of faces)}`` for the
    parts of ``wanted`` that the mapping found.
    """
    from planner.grasp_planner import part_frame
    from planner.segmentation import SegmentationParams, segment_mesh

    try:
        from planner.part_mapping import map_segments_to_parts
    except ImportError as exc:
        raise Unavailable(f"mesh transfer needs planner.part_mapping: {exc}") from None

    seg = segment_mesh(vertices, faces, SegmentationParams())
    mapping = map_segments_to_parts(vertices, faces, seg, category)
    out = {}
    for part in wanted:
        segs = [s for s, p in mapping.items() if p == part]
        idx = np.flatnonzero(np.isin(seg.segment, segs))
        if idx.size:
            out[part] = (part_frame(vertices, faces, idx), int(idx.size))
    return out


def primitive_part_frames(obj: PrimitivesObject, category, wanted: list[str]):
    """Part frames of fitted primitives: the centre, with the object's canonical axes."""
    names = [p.part for p in obj.parts]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ValueError(f"object.parts names part {sorted(dup)[0]!r} twice; fit one primitive "
                         "per part")
    unknown = [n for n in names if n not in category.part_names]
    if unknown:
        raise ValueError(f"{category.name!r} has no part {unknown[0]!r} (parts: "
                         f"{', '.join(category.part_names)})")
    out = {}
    for prim in obj.parts:
        if prim.part in wanted:
            T = np.eye(4)
            T[:3, 3] = prim.centre.array()
            out[prim.part] = (T, None)
    return out


def primitives_mesh(obj: PrimitivesObject) -> tuple[np.ndarray, np.ndarray]:
    """One triangle mesh of all fitted primitives, object frame (for simulation).

    Returns ``(vertices (V, 3) float64 metres, faces (F, 3) int64)``.
    """
    import trimesh

    meshes = []
    for prim in obj.parts:
        a = np.stack([ax.array() for ax in prim.axes])  # rows: the primitive's axes
        size = np.asarray(prim.size, dtype=np.float64)
        T = np.eye(4)
        T[:3, 3] = prim.centre.array()
        if prim.type == "box":
            T[:3, :3] = a.T
            m = trimesh.creation.box(extents=size)
        elif prim.type == "cylinder":  # trimesh's cylinder runs along its z: map it to axes[0]
            T[:3, :3] = np.stack([a[1], a[2], a[0]], axis=1)
            m = trimesh.creation.cylinder(radius=size[1] / 2, height=size[0], sections=32)
        else:
            m = trimesh.creation.icosphere(subdivisions=2, radius=size[0] / 2)
        m.apply_transform(T)
        meshes.append(m)
    merged = trimesh.util.concatenate(meshes)
    return np.asarray(merged.vertices, dtype=np.float64), np.asarray(merged.faces, dtype=np.int64)


def simulate_grasps(vertices: np.ndarray, faces: np.ndarray, hand,
                    T_object_tcp: np.ndarray) -> list:
    """Close ``hand`` at each of (N, 4, 4) TCP poses on one object; the ``GraspOutcome`` s."""
    from planner.grasp_planner import execute_grasp_at
    from planner.sim import GraspSim

    sim = GraspSim(vertices, faces, hand)
    try:
        return [execute_grasp_at(sim, hand, T) for T in T_object_tcp]
    finally:
        sim.close()


def run_transfer(store, settings, req: TransferRequest, mesh_bytes: bytes | None = None,
                 ) -> TransferResponse:
    """Answer a transfer request; ``mesh_bytes`` overrides a mesh object's base64 data."""
    from server import pipeline

    cat = category_or_422(store, req.category)
    try:
        hand = pipeline.load_hand(store, req.hand)
    except NotFound:
        known = ", ".join(h.name for h in store.list_hands())
        raise ValueError(f"unknown hand {req.hand!r} (known: {known})") from None
    allowed, excluded = allowed_parts(cat, req.task)
    wanted = list(cat.part_names) if req.parts is None else list(dict.fromkeys(req.parts))
    unknown = [p for p in wanted if p not in cat.part_names]
    if unknown:
        raise ValueError(f"{cat.name!r} has no part {unknown[0]!r} (parts: "
                         f"{', '.join(cat.part_names)})")
    wanted = [p for p in wanted if p in allowed]
    if isinstance(req.object, CloudObject):
        return run_cloud_transfer(store, settings, req, hand, wanted, excluded, mesh_bytes)
    T_robot_object = req.pose.matrix()

    if isinstance(req.object, MeshObject):
        data = req.object.data() if mesh_bytes is None else mesh_bytes
        mesh = load_upload(data, req.object.format, settings=settings,
                           max_faces=settings.max_transfer_faces, units=req.object.units,
                           wording=TRANSFER_JSON if mesh_bytes is None else TRANSFER_FORM,
                           name="object")
        frames = mesh_part_frames(mesh.vertices, mesh.faces, cat.name, wanted) if wanted else {}
        source = "segmentation"
        geometry = (mesh.vertices, mesh.faces)
    else:
        frames = primitive_part_frames(req.object, cat, wanted)
        source = "primitive"
        geometry = None

    per_part = [
        store.query_templates(category=cat.name, part=part, task=req.task, hand=hand.name,
                              limit=req.max_grasps)
        for part in frames
    ]
    rows = list(heapq.merge(*per_part, key=lambda r: (-r.transferability, r.id)))
    rows = rows[:req.max_grasps]
    grasps = []
    if rows:
        T_object_part = np.stack([frames[r.part_name][0] for r in rows])
        T_part_tcp = np.stack([r.T_part_tcp for r in rows])
        T_object_tcp = T_object_part @ T_part_tcp  # (N, 4, 4)
        T_robot_tcp = T_robot_object @ T_object_tcp
        joint_names = list(hand.joint_names)
        joints_of: dict[int, np.ndarray | None] = {}
        poses = poses_out(T_robot_tcp)
        outcomes: list = [None] * len(rows)
        if req.simulate:
            if geometry is None:
                geometry = primitives_mesh(req.object)
            outcomes = simulate_grasps(*geometry, hand, T_object_tcp)
        for rank, (r, pose, out) in enumerate(zip(rows, poses, outcomes, strict=True), start=1):
            q = _source_joints(store, r.source_grasp_id, joints_of, len(joint_names))
            if out is not None:
                joints, joints_source = out.joints, "simulated"
            elif q is not None:
                joints, joints_source = q, "template_grasp"
            else:
                joints, joints_source = hand.preshape, "preshape"
            grasps.append(TransferGrasp(
                rank=rank, template_id=r.id, part=r.part_name,
                transferability=float(r.transferability), pose=pose,
                joints=np.asarray(joints, dtype=np.float64).tolist(), joint_names=joint_names,
                joints_source=joints_source,
                simulated=None if out is None else SimulatedGrasp(
                    collision=bool(out.collision), fingers_in_contact=int(out.fingers),
                    force_closure=bool(out.quality.force_closure),
                    epsilon=float(out.quality.epsilon)),
            ))
    parts = [TransferPart(part=p, source=source, pose=pose_out(T_robot_object @ T), n_faces=n)
             for p, (T, n) in frames.items()]
    return TransferResponse(
        category=cat.name, hand=hand.name, task=req.task, grasps=grasps, parts=parts,
        unmatched_parts=[p for p in wanted if p not in frames], excluded_parts=excluded,
    )


def read_cloud_ply(data: bytes) -> np.ndarray:
    """(N, 3) float64 vertices of a PLY file (a point cloud, or a mesh's vertices)."""
    import io

    import trimesh

    try:
        geom = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
        pts = np.asarray(geom.vertices, dtype=np.float64).reshape(-1, 3)
    except Exception as exc:  # noqa: BLE001 - any parse failure is the client's file
        raise ValueError(f"object.data_base64 is not a readable PLY point cloud: {exc}") from None
    return pts


def run_cloud_transfer(store, settings, req: TransferRequest, hand, wanted: list[str],
                       excluded: list, cloud_bytes: bytes | None) -> TransferResponse:
    """A cloud request: perceive, match, rank the templates and check them on the Panda arm
    (:func:`server.online.transfer_from_cloud`); the first feasible grasp is ``chosen``."""
    from server import online

    obj = req.object
    T_robot_cloud = np.eye(4) if req.pose is None else req.pose.matrix()
    if obj.points is not None:
        pts = np.asarray(obj.points, dtype=np.float64).reshape(-1, 3)
        nrm = None if obj.normals is None else np.asarray(obj.normals, np.float64).reshape(-1, 3)
    else:
        data = obj.data() if cloud_bytes is None else cloud_bytes
        if len(data) > settings.max_upload_bytes:
            raise PayloadTooLarge(f"cloud larger than {settings.max_upload_bytes} bytes")
        pts, nrm = read_cloud_ply(data), None
    R, t = T_robot_cloud[:3, :3], T_robot_cloud[:3, 3]
    pts = pts @ R.T + t
    nrm = None if nrm is None else nrm @ R.T
    view = None if obj.viewpoint is None else R @ obj.viewpoint.array() + t
    up = None if obj.up is None else R @ obj.up.array()
    if not wanted:
        raise ValueError("no part of the category may be grasped for this task")
    res = online.transfer_from_cloud(
        store, pts, nrm, category=req.category, task=req.task, hand=hand.name, parts=wanted,
        viewpoint=view, up=up, max_grasps=req.max_grasps, check=hand.name == "panda")
    joint_names = list(hand.joint_names)
    grasps = [TransferGrasp(
        rank=g.rank, template_id=g.template_id, part=g.part,
        transferability=g.transferability, pose=pose_out(g.T_robot_tcp),
        joints=hand.preshape.tolist(), joint_names=joint_names, joints_source="preshape",
        feasible=g.feasible, reason=g.reason or None,
        arm_joints=None if g.q_grasp is None else g.q_grasp.tolist(),
        pregrasp_arm_joints=None if g.q_pregrasp is None else g.q_pregrasp.tolist())
        for g in res.grasps[:max(req.max_grasps, res.chosen + 1)]]
    m = res.match
    parts = [] if m is None else [
        TransferPart(part=p.part, source="cloud", pose=pose_out(p.T_robot_part),
                     n_faces=None) for p in m.parts.values()]
    prims = None
    if res.scene is not None and res.object_index >= 0:
        perceived = res.scene.objects[res.object_index]
        names = [None] * perceived.n_segments
        if m is not None:  # matching may have cut segments: each one's main part
            for k in range(perceived.n_segments):
                sub = np.bincount(m.segment[perceived.segment == k]).argmax()
                names[k] = m.segment_part[sub]
        prims = [FittedPrimitive(
            segment=k, part=names[k], type=pr.kind,
            centre=Vector3(x=pr.center[0], y=pr.center[1], z=pr.center[2]),
            axes=[Vector3(x=a[0], y=a[1], z=a[2]) for a in pr.axes.T],
            size=pr.size.tolist(), residual=pr.residual)
            for k, pr in enumerate(res.scene.objects[res.object_index].primitives)]
    return TransferResponse(
        category=req.category, hand=hand.name, task=req.task, grasps=grasps, parts=parts,
        unmatched_parts=[p for p in wanted if m is None or p not in m.parts],
        excluded_parts=excluded, chosen=None if res.chosen < 0 else res.chosen + 1,
        failure=res.failure or None, message=res.message, primitives=prims)


def _source_joints(store, grasp_id: int | None, cache: dict, n_joints: int) -> np.ndarray | None:
    """Closed-hand joints of the grasp a template was planned from (None if unknown)."""
    if grasp_id is None:
        return None
    if grasp_id not in cache:
        try:
            q = np.asarray(store.get_grasp(grasp_id).joints, dtype=np.float64)
        except NotFound:
            q = None
        cache[grasp_id] = q if q is not None and q.shape == (n_joints,) else None
    return cache[grasp_id]


@router.post("", response_model=TransferResponse, responses=_RESPONSES)
async def transfer(req: TransferRequest, store: StoreDep, settings: SettingsDep,
                   _: Robot) -> Response:
    """Ranked grasps (T descending) for a perceived object given as a mesh or primitives."""
    if isinstance(req.object, PrimitivesObject) and not req.simulate:
        # a few small matrix products and indexed queries: cheaper inline than a thread hop
        result = run_transfer(store, settings, req)
    else:  # segmentation, perception or simulation take seconds: keep the event loop free
        result = await run_in_threadpool(run_transfer, store, settings, req)
    # serialised here: FastAPI would validate the model it was just built from once more
    return Response(result.model_dump_json(), media_type="application/json")


@router.post("/upload", response_model=TransferResponse, responses=_RESPONSES)
def transfer_upload(
    store: StoreDep,
    settings: SettingsDep,
    _: Robot,
    file: Annotated[UploadFile, File(description="the perceived mesh, object frame")],
    request: Annotated[str, Form(
        max_length=100_000,
        description="JSON of the transfer request without 'object' (category, hand, task, "
                    "pose, parts, max_grasps)")],
    format: Annotated[MeshFormat, Form()] = "ply",
    units: Annotated[Units, Form()] = "m",
    kind: Annotated[Literal["mesh", "cloud"], Form(
        description="what the file is: a mesh (object frame) or a PLY point cloud")] = "mesh",
) -> TransferResponse:
    """As ``POST /transfer`` with the mesh or point cloud as a multipart file upload."""
    try:
        meta = json.loads(request)
    except json.JSONDecodeError as exc:
        raise ValueError(f"request is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError("request must be a JSON object")
    if kind == "cloud":
        meta["object"] = {**(meta.get("object") or {}), "kind": "cloud", "data_base64": "AAAA"}
        meta["object"].pop("points", None)
    else:
        meta["object"] = {"kind": "mesh", "format": format, "units": units,
                          "data_base64": "AAAA"}
    try:
        req = TransferRequest.model_validate(meta)
    except ValidationError as exc:
        raise RequestValidationError(exc.errors(include_url=False)) from None
    data = file.file.read(settings.max_upload_bytes + 1)
    return run_transfer(store, settings, req, mesh_bytes=data)
