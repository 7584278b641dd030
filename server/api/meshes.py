"""Mesh files at the REST edge: limits from the settings, refusals worded for HTTP callers.

``POST /objects`` and the mesh objects of ``POST /transfer`` read their mesh
through :func:`load_upload`: the size check (413), the import
(:func:`planner.mesh_io.load_mesh_bytes`, which checks what the file declares
before building it) under the limits of :class:`server.settings.Settings`,
and refusals reworded so that they name the request's own fields, never an
option of the command line.
"""

from __future__ import annotations

from planner import mesh_io
from server.api.deps import PayloadTooLarge
from server.settings import Settings

OBJECT_FORM: mesh_io.Wording = {
    "units": "the form field units={value}",
    "keep_largest": "the form field largest_body=true",
}
"""Remedies of ``POST /objects`` (a multipart form)."""

TRANSFER_JSON: mesh_io.Wording = {"units": 'object.units "{value}"'}
"""Remedies of ``POST /transfer`` (a JSON body with the mesh in ``object``)."""

TRANSFER_FORM: mesh_io.Wording = {"units": "the form field units={value}"}
"""Remedies of ``POST /transfer/upload`` (the mesh as a multipart file)."""


def import_limits(settings: Settings, *, max_faces: int) -> mesh_io.ImportLimits:
    """The import limits of the server's settings, with ``max_faces`` faces at most."""
    return mesh_io.ImportLimits(
        max_faces=max_faces,
        max_file_bytes=settings.max_upload_bytes,
        max_shells=settings.max_mesh_shells,
        max_nodes=settings.max_mesh_nodes,
        max_depth=settings.max_mesh_depth,
        max_accessors=settings.max_mesh_accessors,
    )


def load_upload(
    data: bytes,
    file_type: str,
    *,
    settings: Settings,
    max_faces: int,
    units: str,
    wording: mesh_io.Wording,
    name: str,
    keep_largest: bool = False,
) -> mesh_io.ImportedMesh:
    """Import an uploaded mesh; 413 above ``max_upload_bytes``, 422 (a ``ValueError``)
    with a message in the request's own terms (``wording``) when it is refused."""
    if len(data) > settings.max_upload_bytes:
        raise PayloadTooLarge(f"{name}: larger than {settings.max_upload_bytes} bytes")
    try:
        return mesh_io.load_mesh_bytes(
            data, file_type, units=units, limits=import_limits(settings, max_faces=max_faces),
            keep_largest=keep_largest, name=name)
    except mesh_io.MeshImportError as exc:
        raise exc.reworded(wording) from None
