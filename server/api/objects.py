"""Objects: upload a mesh, read it back with its segmentation and parts, update labels."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Path, Query, Response, UploadFile

from db import NotFound
from planner.categories import check_name
from server.api.deps import (
    AUTH_RESPONSES,
    Admin,
    Robot,
    SettingsDep,
    StoreDep,
    Tutor,
)
from server.api.meshes import OBJECT_FORM, load_upload
from server.api.models import (
    ConflictOut,
    ErrorOut,
    MeshFormat,
    ObjectOut,
    ObjectPage,
    PartsOut,
    PartsUpdate,
    SegmentationOut,
    Units,
    object_out,
    parts_out,
    segmentation_out,
)
from server.limits import MAX_ID, MAX_PAGE

router = APIRouter(prefix="/objects", tags=["objects"], responses=AUTH_RESPONSES)

ObjectId = Annotated[int, Path(ge=1, le=MAX_ID, description="object id")]
_NOT_FOUND = {404: {"model": ErrorOut}}


@router.get("", response_model=ObjectPage)
def list_objects(
    store: StoreDep,
    _: Robot,
    category: Annotated[str | None, Query(max_length=64)] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> ObjectPage:
    """Objects by id, optionally of one category, paginated."""
    if category is not None:
        store.get_category(category)  # 404 for an unknown category
    rows = store.list_objects(category=category)
    page = rows[offset:offset + limit]
    more = offset + limit < len(rows)
    return ObjectPage(items=[object_out(r) for r in page], limit=limit, offset=offset,
                      next_offset=offset + limit if more else None)


@router.post("", response_model=ObjectOut, status_code=201,
             responses={409: {"model": ConflictOut}, 413: {"model": ErrorOut},
                        422: {"model": ErrorOut}})
def upload_object(
    store: StoreDep,
    settings: SettingsDep,
    _: Tutor,
    file: Annotated[UploadFile, File(description="mesh file: OBJ, STL, PLY, OFF or GLB")],
    category: Annotated[str, Form(max_length=64)],
    name: Annotated[str | None, Form(max_length=64)] = None,
    units: Annotated[Units, Form()] = "m",
    file_format: Annotated[MeshFormat | None, Form(
        description="format (default: the file name's extension)")] = None,
    largest_body: Annotated[bool, Form(
        description="keep only the largest shell (default: unite the shells that overlap or "
                    "touch, keep the others as bodies of the one object)")] = False,
) -> ObjectOut:
    """Import a mesh (validated and repaired like ``partgrasp import``) as a new object."""
    from server import pipeline

    pipeline.ensure_categories(store)
    try:
        store.get_category(category)
    except NotFound:
        known = ", ".join(c.name for c in store.list_categories())
        raise ValueError(f"unknown category {category!r} (known: {known})") from None
    filename = file.filename or "upload"
    stem, _, ext = filename.rpartition(".")
    object_name = name if name is not None else (stem or filename)
    try:  # before the upload is read; pipeline.store_imported applies the same rule
        check_name(object_name, "object name")
    except ValueError as exc:
        raise ValueError(f"{exc} (give name=...)") from None
    data = file.file.read(settings.max_upload_bytes + 1)
    mesh = load_upload(data, file_format or ext or "", settings=settings,
                       max_faces=settings.max_faces, units=units, wording=OBJECT_FORM,
                       name=filename, keep_largest=largest_body)
    object_id = pipeline.store_imported(store, mesh, name=object_name, category=category)
    return object_out(store.get_object(object_id))


@router.get("/{object_id}", response_model=ObjectOut, responses=_NOT_FOUND)
async def get_object(object_id: ObjectId, store: StoreDep, _: Robot) -> ObjectOut:
    """One object."""
    return object_out(store.get_object(object_id))


@router.get(
    "/{object_id}/mesh", response_class=Response, responses={
        **_NOT_FOUND, 200: {"content": {"application/octet-stream": {}},
                            "description": "binary little-endian PLY, metres, canonical frame"}})
def get_mesh(object_id: ObjectId, store: StoreDep, _: Robot) -> Response:
    """The object's mesh as stored: a binary PLY (face i = face i of the segmentation)."""
    data = store.object_mesh_bytes(object_id)
    disposition = f'attachment; filename="object-{object_id}.ply"'
    return Response(content=data, media_type="application/octet-stream",
                    headers={"Content-Disposition": disposition})


@router.get("/{object_id}/segmentation", response_model=SegmentationOut, responses=_NOT_FOUND)
def get_segmentation(
    object_id: ObjectId, store: StoreDep, _: Robot,
    sdf: Annotated[bool, Query(description="include the shape diameter per face")] = False,
) -> SegmentationOut:
    """The object's current segmentation (segment id per face)."""
    seg = _current(store, object_id)
    return segmentation_out(seg, sdf=sdf)


@router.get("/{object_id}/parts", response_model=PartsOut, responses=_NOT_FOUND)
def get_parts(object_id: ObjectId, store: StoreDep, _: Robot) -> PartsOut:
    """The labelled parts of the current segmentation and their version."""
    seg = _current(store, object_id)
    return parts_out(object_id, seg, store.list_parts(seg.id))


@router.put("/{object_id}/parts", response_model=PartsOut,
            responses={**_NOT_FOUND, 409: {"model": ConflictOut}, 422: {"model": ErrorOut}})
def update_parts(object_id: ObjectId, body: PartsUpdate, store: StoreDep, _: Tutor) -> PartsOut:
    """Replace the labels; a stale ``version`` or another ``segmentation_id`` gets 409 with
    the current ones."""
    seg = store.update_current_parts(object_id, [p.to_store() for p in body.parts],
                                     expected_version=body.version,
                                     segmentation_id=body.segmentation_id)
    return parts_out(object_id, seg, store.list_parts(seg.id))


@router.delete("/{object_id}", status_code=204, response_class=Response, responses=_NOT_FOUND)
def delete_object(object_id: ObjectId, store: StoreDep, _: Admin) -> Response:
    """Delete an object with its segmentations, parts and grasps."""
    store.delete_object(object_id)
    return Response(status_code=204)


def _current(store, object_id: int):
    seg = store.current_segmentation(object_id)
    if seg is None:
        raise NotFound(f"object {object_id} is not segmented yet")
    return seg
