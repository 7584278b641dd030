"""Transfer: verified grasps for a perceived object, in the robot's frame.

The router parses the request and formats the answer; the use case is
:mod:`server.transfer` (a mesh is segmented and its segments mapped to the
category's parts, primitives give their centres) and :mod:`server.online` (a
point cloud is perceived and matched). For each wanted part found on the object,
every template of that part gives the TCP pose

    ``T_robot_tcp = T_robot_object @ T_object_part @ T_part_tcp``,

checked in order of the templates' transferability T on the object's own
surface (the mesh, the primitives, or the cloud's completed segment hulls):
open hand and approach free of collision, fingers closed to contact, contacts
mostly on the part, force closure. Verified grasps come first (templates, then
templates adapted on the object, then grasps planned on it); the others only
with ``include_unverified``, each with its reason. With ``simulate`` the answer
also carries the joints after closing and the simulated outcome of every grasp.
"""

from __future__ import annotations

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
)
from server.api.meshes import TRANSFER_FORM, TRANSFER_JSON, load_upload
from server.api.models import (
    CloudObject,
    ErrorOut,
    ExcludedPart,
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
    Verification,
    pose_out,
    poses_out,
)
from server.api.templates import allowed_parts, category_or_422

router = APIRouter(prefix="/transfer", tags=["transfer"], responses=AUTH_RESPONSES)

_RESPONSES = {413: {"model": ErrorOut}, 422: {"model": ErrorOut}}


def to_primitives(obj: PrimitivesObject, category) -> list[tuple[str, object]]:
    """The request's primitives as ``(part, planner.perception.Primitive)`` (object frame);
    ``ValueError`` for a part named twice or unknown to the category."""
    from planner.perception import Primitive

    names = [p.part for p in obj.parts]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ValueError(f"object.parts names part {sorted(dup)[0]!r} twice; fit one primitive "
                         "per part")
    unknown = [n for n in names if n not in category.part_names]
    if unknown:
        raise ValueError(f"{category.name!r} has no part {unknown[0]!r} (parts: "
                         f"{', '.join(category.part_names)})")
    return [(p.part, Primitive(p.type, p.centre.array(),
                               np.stack([a.array() for a in p.axes], axis=1),
                               np.asarray(p.size, dtype=np.float64), 0.0)) for p in obj.parts]


def verification_out(v) -> Verification:
    """A ``planner.verify.Verdict`` as the response's verification."""
    return Verification(collision=bool(v.collision), force_closure=bool(v.force_closure),
                        epsilon=float(v.epsilon), part_touch=float(v.part_touch),
                        fingers_in_contact=int(v.fingers), reason=v.reason or None)


def run_transfer(store, settings, req: TransferRequest, mesh_bytes: bytes | None = None,
                 ) -> TransferResponse:
    """Answer a transfer request; ``mesh_bytes`` overrides a mesh object's base64 data."""
    from server import pipeline, transfer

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
    options = dict(category=cat.name, hand=hand, task=req.task, parts=wanted,
                   max_grasps=req.max_grasps, include_unverified=req.include_unverified,
                   complete=req.simulate)
    if isinstance(req.object, MeshObject):
        data = req.object.data() if mesh_bytes is None else mesh_bytes
        mesh = load_upload(data, req.object.format, settings=settings,
                           max_faces=settings.max_transfer_faces, units=req.object.units,
                           wording=TRANSFER_JSON if mesh_bytes is None else TRANSFER_FORM,
                           name="object")
        res = transfer.transfer_mesh(store, mesh.vertices, mesh.faces, **options) if wanted \
            else None
    else:
        prims = to_primitives(req.object, cat)
        res = transfer.transfer_primitives(store, prims, **options)
    joint_names = list(hand.joint_names)
    joints_of: dict[int, np.ndarray | None] = {}
    grasps = []
    ans = None if res is None else res.answer
    if ans is not None and ans.grasps:
        poses = poses_out(T_robot_object @ np.stack([g.T_obj_tcp for g in ans.grasps]))
        for g, pose in zip(ans.grasps, poses, strict=True):
            v = g.verdict
            q = _source_joints(store, g.source_grasp_id, joints_of, len(joint_names)) \
                if g.source == "template" else None
            if req.simulate and v is not None:
                joints, joints_source = v.joints, "simulated"
            elif q is not None:
                joints, joints_source = q, "template_grasp"
            else:
                joints, joints_source = hand.preshape, "preshape"
            grasps.append(TransferGrasp(
                rank=g.rank, template_id=g.template_id, part=g.part,
                transferability=g.transferability, pose=pose,
                joints=np.asarray(joints, dtype=np.float64).tolist(), joint_names=joint_names,
                joints_source=joints_source, source=g.source, verified=g.verified,
                verification=None if v is None else verification_out(v),
                simulated=None if not req.simulate or v is None else SimulatedGrasp(
                    collision=v.reason in ("collision", "penetration"),
                    fingers_in_contact=int(v.fingers), force_closure=bool(v.force_closure),
                    epsilon=float(v.epsilon)),
            ))
    frames = {} if res is None else res.frames
    parts = [TransferPart(part=p, source=res.frame_source, pose=pose_out(T_robot_object @ T),
                          n_faces=n) for p, (T, n) in frames.items()]
    return TransferResponse(
        category=cat.name, hand=hand.name, task=req.task, grasps=grasps, parts=parts,
        unmatched_parts=[p for p in wanted if p not in frames], excluded_parts=excluded,
        verification_surface=None if ans is None else ans.surface,
        too_wide_parts=[] if ans is None else [ExcludedPart(part=p, reason=why)
                                               for p, why in ans.too_wide.items()],
        message=None if ans is None or not frames else _message(ans),
    )


def _message(ans) -> str:
    """One line on what the answer holds."""
    return (f"{ans.n_verified} verified of {ans.checks} checked on the {ans.surface} surface"
            + (f" ({ans.adapted} templates adapted, {ans.planned} grasps planned)"
               if ans.adapted or ans.planned else "")) if ans.surface else "ranked by T"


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
        viewpoint=view, up=up, max_grasps=req.max_grasps, check=hand.name == "panda",
        include_unverified=req.include_unverified)
    joint_names = list(hand.joint_names)
    grasps = [TransferGrasp(
        rank=g.rank, template_id=g.template_id, part=g.part,
        transferability=g.transferability, pose=pose_out(g.T_robot_tcp),
        joints=hand.preshape.tolist(), joint_names=joint_names, joints_source="preshape",
        feasible=g.feasible, reason=g.reason or None,
        arm_joints=None if g.q_grasp is None else g.q_grasp.tolist(),
        pregrasp_arm_joints=None if g.q_pregrasp is None else g.q_pregrasp.tolist(),
        source=g.source, verified=g.verified,
        verification=None if g.verdict is None else verification_out(g.verdict))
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
        failure=res.failure or None, message=res.message, primitives=prims,
        verification_surface=res.surface,
        too_wide_parts=[ExcludedPart(part=p, reason=why) for p, why in res.too_wide.items()])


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
    """Grasps verified on the perceived object (mesh, primitives or cloud), best first."""
    # segmentation, perception and verification take a while: keep the event loop free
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
                    "pose, parts, max_grasps, simulate, include_unverified)")],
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
