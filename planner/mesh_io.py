"""Import a user's mesh: read, validate, repair and convert to metres.

``load_mesh`` / ``load_mesh_bytes`` turn an OBJ, STL (ascii or binary), PLY,
OFF or GLB file into one triangle mesh in metres that the rest of the
pipeline can trust: duplicate vertices merged, degenerate and duplicate
faces dropped, winding made consistent and facing outward, small (triangle
and quad) holes filled. Every repair is reported as one human-readable
line. Inputs that cannot be used raise :class:`MeshImportError` whose
``str`` is a one-line message meant to be shown to the user as is.

A mesh of several shells is one object: debris shells are dropped, shells
that overlap or touch are united and the others kept as separate bodies
(:mod:`planner.mesh_shells`); ``keep_largest`` keeps the largest shell alone.
Before any geometry is built, what the file declares (counts, GLB scene
graph) is checked against :class:`ImportLimits` and against its bytes
(:mod:`planner.mesh_limits`).

Refusals that a setting would cure carry it as a remedy: ``str(e)`` names the
keyword arguments below, and the CLI and REST API reword the error for their
own options and fields (:meth:`MeshImportError.reworded`).

``mesh_to_ply_bytes`` / ``mesh_from_ply_bytes`` are the storage format: a
binary PLY with float64 vertices whose faces keep their order, so that face
``i`` stays face ``i`` for the segmentation and the database.
"""

from __future__ import annotations

import hashlib
import io
import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planner import mesh_shells
from planner.mesh_limits import (
    PYTHON_WORDING,
    SUPPORTED_FORMATS,
    Advice,
    ImportLimits,
    MeshImportError,
    Remedy,
    Wording,
    binary_stl_count,
    check_claims,
    check_size,
    over_limit,
)

if TYPE_CHECKING:  # trimesh is imported lazily: it is slow to import
    import trimesh

__all__ = [
    "DEFAULT_LIMITS", "PYTHON_WORDING", "SUPPORTED_FORMATS", "UNIT_SCALE", "ImportLimits",
    "ImportedMesh", "MeshImportError", "Wording", "load_mesh", "load_mesh_bytes",
    "mesh_from_ply_bytes", "mesh_to_ply_bytes", "read_mesh",
]

logger = logging.getLogger(__name__)

UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
"""Metres per file unit for the ``units`` argument."""

DEFAULT_LIMITS = ImportLimits()
"""The limits of :func:`load_mesh` when none are given."""


@dataclass(frozen=True)
class MeshIOTolerances:
    """Numeric tolerances of the import, gathered in one place.

    ``degenerate_height_m``: a face whose smallest height is below this (in
    metres, after unit conversion) is degenerate; equal to trimesh's
    ``tol.merge``, which is also the distance below which vertices merge.
    ``open_inversion_fraction``: an open mesh is judged inside-out when its
    signed volume about its centroid is below minus this fraction of its
    convex-hull volume (a closed, outward mesh has a fraction of +1).
    ``extent_rtol``: relative slack on the extent limits, so that a mesh
    exactly at a limit is not rejected for rounding (float32 files: ~1e-7).
    ``sniff_bytes``: how much of the head of a file is inspected to detect
    its format; ``obj_sniff_bytes`` how far to look for an OBJ ``v`` line
    (OBJ files may open with long comments and material references).
    """

    degenerate_height_m: float = 1e-8
    open_inversion_fraction: float = 0.5
    extent_rtol: float = 1e-6
    sniff_bytes: int = 4096
    obj_sniff_bytes: int = 2**20


TOL = MeshIOTolerances()


@dataclass(frozen=True, eq=False)
class ImportedMesh:
    """A validated, repaired mesh in metres, in the frame of the input file.

    vertices : (V, 3) float64, metres, read-only
    faces : (F, 3) int64 vertex indices, counter-clockwise seen from outside
    report : what was repaired or noticed, one human-readable line each
    watertight : whether the repaired mesh is closed and manifold
    source_format : format detected from the content, one of ``SUPPORTED_FORMATS``
    sha256 : hex SHA-256 of the input file bytes (not of the repaired mesh)
    """

    vertices: np.ndarray
    faces: np.ndarray
    report: tuple[str, ...]
    watertight: bool
    source_format: str
    sha256: str


# ----------------------------------------------------------------------------
# public entry points
# ----------------------------------------------------------------------------


def load_mesh(
    path: str | Path,
    *,
    units: str = "m",
    limits: ImportLimits = DEFAULT_LIMITS,
    keep_largest: bool = False,
    require_watertight: bool = False,
) -> ImportedMesh:
    """Read, validate and repair the mesh file at ``path``.

    Parameters
    ----------
    path : the file; its extension names the expected format
    units : unit of the file's coordinates, a key of ``UNIT_SCALE``
    limits : accepted face count, extent (metres), file size, shells and
        GLB scene structure
    keep_largest : keep only the largest shell (by surface area) of a mesh
        with several, instead of making one object of all of them
    require_watertight : reject a mesh that is still open after repair
        instead of noting it in the report

    Returns
    -------
    The repaired mesh in metres.

    Raises
    ------
    MeshImportError : with a one-line message when the file cannot be used.
    """
    path = Path(path)
    name = path.name
    if not path.is_file():
        what = "is a directory, not a file" if path.is_dir() else "not found"
        raise MeshImportError(f"{path}: {what}")
    check_size(path.stat().st_size, limits, name)
    return _load(
        path.read_bytes(),
        path.suffix,
        name=name,
        units=units,
        limits=limits,
        keep_largest=keep_largest,
        require_watertight=require_watertight,
    )


def read_mesh(
    path: str | Path, *, units: str = "m", limits: ImportLimits = DEFAULT_LIMITS
) -> ImportedMesh:
    """Read and check a mesh file without repairing it: face i stays face i.

    For commands whose output is per face of the input file (``partgrasp
    segment MESH``). The same format, size, declared-count, NaN and
    face-limit checks as :func:`load_mesh` apply; duplicate vertices,
    degenerate faces, holes and several shells are left as they are (the SDF
    copes with them).

    Raises
    ------
    MeshImportError : with a one-line message when the file cannot be read.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a directory, not a file" if path.is_dir() else "not found"
        raise MeshImportError(f"{path}: {what}")
    check_size(path.stat().st_size, limits, path.name)
    data = path.read_bytes()
    report: list[str] = []
    vertices, faces, fmt = _read(data, path.suffix, name=path.name, units=units, limits=limits,
                                 report=report)
    import trimesh

    watertight = bool(trimesh.Trimesh(vertices, faces, process=False).is_watertight)
    return _imported(vertices, faces, report, watertight, fmt, data)


def load_mesh_bytes(
    data: bytes,
    file_type: str,
    *,
    units: str = "m",
    limits: ImportLimits = DEFAULT_LIMITS,
    keep_largest: bool = False,
    require_watertight: bool = False,
    name: str | None = None,
) -> ImportedMesh:
    """Like :func:`load_mesh` for the bytes of an uploaded file.

    ``file_type`` is the extension the upload claims (``"stl"`` or
    ``".stl"``); ``name`` (e.g. the upload's file name) only prefixes error
    messages.
    """
    label = name or "upload"
    check_size(len(data), limits, label)
    return _load(
        bytes(data),
        file_type,
        name=label,
        units=units,
        limits=limits,
        keep_largest=keep_largest,
        require_watertight=require_watertight,
    )


# ----------------------------------------------------------------------------
# storage format
# ----------------------------------------------------------------------------

_PLY_HEADER = (
    "ply\n"
    "format binary_little_endian 1.0\n"
    "comment partgrasp mesh store\n"
    "element vertex {v}\n"
    "property double x\n"
    "property double y\n"
    "property double z\n"
    "element face {f}\n"
    "property list uchar int vertex_indices\n"
    "end_header\n"
)
_PLY_HEADER_RE = re.compile(
    rb"\Aply\r?\nformat binary_little_endian 1\.0\r?\n(?:comment [^\n]*\n)*"
    rb"element vertex (\d+)\r?\n"
    rb"property double x\r?\nproperty double y\r?\nproperty double z\r?\n"
    rb"element face (\d+)\r?\n"
    rb"property list uchar (?:int|int32) vertex_indices\r?\n"
    rb"end_header\r?\n"
)
_PLY_FACE_DTYPE = np.dtype([("n", "u1"), ("i", "<i4", (3,))])


def mesh_to_ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Encode a triangle mesh as binary little-endian PLY, exactly.

    Parameters
    ----------
    vertices : (V, 3) float, stored as float64 without rounding
    faces : (F, 3) int vertex indices in ``[0, V)``, stored as int32 in order

    Returns
    -------
    The PLY file bytes; any PLY reader can open them, and
    :func:`mesh_from_ply_bytes` returns the same arrays.
    """
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3), got {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be integers, got {f.dtype}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"face indices must lie in [0, {len(v)})")
    if len(v) > np.iinfo(np.int32).max:
        raise ValueError("too many vertices for int32 PLY face indices")
    packed = np.empty(len(f), dtype=_PLY_FACE_DTYPE)
    packed["n"] = 3
    packed["i"] = f
    header = _PLY_HEADER.format(v=len(v), f=len(f)).encode("ascii")
    return header + v.tobytes() + packed.tobytes()


def mesh_from_ply_bytes(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Decode PLY bytes written by :func:`mesh_to_ply_bytes`.

    Returns
    -------
    vertices : (V, 3) float64, exactly as written
    faces : (F, 3) int64, in the order written

    Raises
    ------
    ValueError : if ``data`` is not in that layout (other PLY files are
        read with :func:`load_mesh_bytes`).
    """
    match = _PLY_HEADER_RE.match(data)
    if match is None:
        raise ValueError("not a partgrasp store PLY (binary little-endian, double xyz, int faces)")
    n_v, n_f = int(match.group(1)), int(match.group(2))
    start = match.end()
    v_end = start + 24 * n_v
    if len(data) != v_end + _PLY_FACE_DTYPE.itemsize * n_f:
        raise ValueError("store PLY is truncated or has trailing bytes")
    vertices = np.frombuffer(data, dtype="<f8", count=3 * n_v, offset=start).reshape(n_v, 3)
    packed = np.frombuffer(data, dtype=_PLY_FACE_DTYPE, count=n_f, offset=v_end)
    if n_f and np.any(packed["n"] != 3):
        raise ValueError("store PLY has non-triangle faces")
    return vertices.astype(np.float64), packed["i"].astype(np.int64)


# ----------------------------------------------------------------------------
# format detection
# ----------------------------------------------------------------------------

_NON_MESH_MAGIC = (
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"GIF8", "a GIF image"),
    (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive"),
    (b"\x1f\x8b", "a gzip archive"),
    (b"7z\xbc\xaf", "a 7-Zip archive"),
    (b"Rar!", "a RAR archive"),
)
_OBJ_VERTEX_RE = re.compile(rb"^[ \t]*v[ \t]", re.MULTILINE)


def _detect_format(data: bytes) -> tuple[str | None, str]:
    """Guess a file's format from its content.

    Returns ``(format, description)``: ``format`` is one of
    ``SUPPORTED_FORMATS`` or None; ``description`` says what the content
    looks like, for messages.
    """
    head = data[: TOL.sniff_bytes]
    if head.startswith(b"glTF"):
        return "glb", "GLB"
    if re.match(rb"ply\r?\n", head):
        return "ply", "PLY"
    if len(data) >= 84:
        n_tri = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        if len(data) == 84 + 50 * n_tri:
            return "stl", "binary STL"
    for magic, what in _NON_MESH_MAGIC:
        if head.startswith(magic):
            return None, what
    if b"\x00" in head:
        return None, "binary data"
    text = head.lstrip()
    if text.startswith(b"solid") and (b"facet" in head or b"endsolid" in data[-512:]):
        return "stl", "ascii STL"
    uncommented = re.sub(rb"#[^\n]*", b"", head).lstrip()
    if uncommented.startswith((b"OFF", b"COFF")):
        return "off", "OFF"
    if text.startswith((b"<?xml", b"<!DOCTYPE", b"<html", b"<HTML", b"<COLLADA")):
        return None, "XML/HTML text"
    if text.startswith(b"{"):
        return None, "JSON text (a .gltf needs its buffers; export a .glb)"
    if _OBJ_VERTEX_RE.search(data[: TOL.obj_sniff_bytes]):
        return "obj", "OBJ"
    return None, "text that is not a mesh format"


def _resolve_format(data: bytes, file_type: str, name: str, report: list[str]) -> str:
    """Pick the parser from the claimed extension and the content."""
    claimed = file_type.lower().lstrip(".")
    detected, what = _detect_format(data)
    if claimed not in SUPPORTED_FORMATS:
        hint = f" (its content looks like {what}; rename it to .{detected})" if detected else ""
        ext = f"'.{claimed}'" if claimed else "no extension"
        supported = " ".join("." + f for f in SUPPORTED_FORMATS)
        raise MeshImportError(f"{name}: unsupported file type {ext}; use one of {supported}{hint}")
    if detected is None:
        n_tri = binary_stl_count(data)
        if claimed == "stl" and what == "binary data" and n_tri is not None:
            raise MeshImportError(
                f"{name}: not a readable STL file: its binary header declares {n_tri} "
                f"triangles, which take {84 + 50 * n_tri} bytes, but the file has {len(data)} "
                "(truncated, or the count is wrong)"
            )
        raise MeshImportError(f"{name}: not a readable {claimed.upper()} file: content is {what}")
    if detected != claimed:
        report.append(f"file is named .{claimed} but its content is {what}; read it as {what}")
    return detected


# ----------------------------------------------------------------------------
# the import pipeline
# ----------------------------------------------------------------------------


def _count(n: int, noun: str) -> str:
    """``"1 hole"``, ``"3 holes"``; ``noun`` is the plural, ``vertices`` has its own singular."""
    if n != 1:
        return f"{n} {noun}"
    return f"1 {'vertex' if noun == 'vertices' else noun.removesuffix('s')}"


def _load(
    data: bytes,
    file_type: str,
    *,
    name: str,
    units: str,
    limits: ImportLimits,
    keep_largest: bool,
    require_watertight: bool,
) -> ImportedMesh:
    """Shared pipeline of :func:`load_mesh` and :func:`load_mesh_bytes`."""
    report: list[str] = []
    vertices, faces, fmt = _read(data, file_type, name=name, units=units, limits=limits,
                                 report=report)
    mesh = _clean(vertices, faces, name, report)
    if keep_largest:
        mesh = _keep_largest(mesh, report)
    else:
        mesh = _drop_debris(mesh, name, limits, report)
    _check_extent(float(mesh.extents.max()), units, limits, name)
    _orient_and_close(mesh, report)
    mesh = _unite_shells(mesh, report)
    if len(mesh.faces) > limits.max_faces:  # the union cuts faces where shells cross
        raise over_limit(
            f"{name}: mesh has {len(mesh.faces)} faces once its shells are united, more than "
            f"the limit of {limits.max_faces}", "max_faces", len(mesh.faces),
            "decimate it first")

    watertight = bool(mesh.is_watertight)
    if not watertight:
        detail = _openness(mesh)
        if require_watertight:
            raise MeshImportError(
                f"{name}: mesh is not watertight after repair ({detail})",
                Advice("close it in a mesh editor or import",
                       (Remedy("require_watertight", False),), "close it in a mesh editor"),
            )
        report.append(
            f"warning: mesh is not watertight after repair ({detail}); "
            "later stages treat it as an open surface"
        )
    for line in report:
        logger.info("%s: %s", name, line)
    return _imported(mesh.vertices, mesh.faces, report, watertight, fmt, data)


def _imported(vertices, faces, report, watertight, fmt, data) -> ImportedMesh:
    v_out = np.array(vertices, dtype=np.float64)
    f_out = np.array(faces, dtype=np.int64)
    v_out.flags.writeable = False
    f_out.flags.writeable = False
    return ImportedMesh(
        vertices=v_out,
        faces=f_out,
        report=tuple(report),
        watertight=watertight,
        source_format=fmt,
        sha256=hashlib.sha256(data).hexdigest(),
    )


def _read(
    data: bytes, file_type: str, *, name: str, units: str, limits: ImportLimits,
    report: list[str],
) -> tuple[np.ndarray, np.ndarray, str]:
    """Parse and check a file without changing its faces; coordinates in metres.

    Returns vertices (V, 3) float64, faces (F, 3) int64 in file order and the
    format read.
    """
    if units not in UNIT_SCALE:
        raise MeshImportError(f"unknown units {units!r}; use one of {', '.join(UNIT_SCALE)}")
    fmt = _resolve_format(data, file_type, name, report)
    vertices, faces = _parse(check_claims(data, fmt, limits, name), fmt, name, report)

    if not np.isfinite(vertices).all():
        bad = int(np.count_nonzero(~np.isfinite(vertices).all(axis=1)))
        raise MeshImportError(f"{name}: NaN or infinite coordinates in {_count(bad, 'vertices')}")
    if len(faces) > limits.max_faces:
        raise over_limit(
            f"{name}: mesh has {len(faces)} faces, more than the limit of {limits.max_faces}",
            "max_faces", len(faces), "decimate it first")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshImportError(f"{name}: faces refer to vertices that do not exist")

    scale = UNIT_SCALE[units]
    if scale != 1.0:
        vertices = vertices * scale
        report.append(f"scaled from {units} to metres (x{scale:g})")
    return vertices, faces, fmt


def _parse(data: bytes, fmt: str, name: str, report: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Parse with trimesh; bake and concatenate every mesh of a scene.

    Returns vertices (V, 3) float64 in file units and faces (F, 3) int64,
    as stored in the file (no merging).
    """
    import trimesh

    # materials and textures are never used: not decoding them also keeps image bombs out
    options = {"skip_materials": True} if fmt in ("glb", "obj") else {}
    try:
        scene = trimesh.load_scene(io.BytesIO(data), file_type=fmt, process=False, **options)
        parts = scene.dump()
    except Exception as exc:  # trimesh's parsers raise many types; all mean "unreadable"
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:120]
        raise MeshImportError(f"{name}: could not read {fmt.upper()} file: {reason}") from exc
    meshes = [g for g in parts if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0]
    if not meshes:
        points = sum(len(getattr(g, "vertices", ())) for g in parts)
        what = f"only {points} points (a point cloud?)" if points else "no geometry"
        raise MeshImportError(f"{name}: no faces: the file contains {what}")
    if len(meshes) > 1:
        report.append(f"concatenated {len(meshes)} meshes of the scene (transforms applied)")
    vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in meshes])
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    faces = np.concatenate(
        [np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(meshes, offsets, strict=True)]
    )
    return vertices, faces


def _clean(
    vertices: np.ndarray, faces: np.ndarray, name: str, report: list[str]
) -> trimesh.Trimesh:
    """Drop unused vertices, merge duplicates, drop degenerate/duplicate faces.

    vertices : (V, 3) float64 metres; faces : (F, 3) int64. Visual attributes
    are not carried over, so vertices merge by position alone.
    """
    import trimesh

    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    n_v = len(mesh.vertices)
    mesh.remove_unreferenced_vertices()
    if len(mesh.vertices) < n_v:
        report.append(
            f"removed {_count(n_v - len(mesh.vertices), 'vertices')} not used by any face"
        )
    n_v = len(mesh.vertices)
    mesh.merge_vertices()
    if len(mesh.vertices) < n_v:
        report.append(f"merged {_count(n_v - len(mesh.vertices), 'duplicate vertices')}")

    n_f = len(mesh.faces)
    mesh.update_faces(mesh.nondegenerate_faces(height=TOL.degenerate_height_m))
    if len(mesh.faces) == 0:
        raise MeshImportError(f"{name}: no faces: all {n_f} faces are degenerate")
    if len(mesh.faces) < n_f:
        report.append(f"removed {_count(n_f - len(mesh.faces), 'degenerate faces')}")
    n_f = len(mesh.faces)
    mesh.update_faces(mesh.unique_faces())
    if len(mesh.faces) < n_f:
        report.append(f"removed {_count(n_f - len(mesh.faces), 'duplicate faces')}")
    # dropping faces can orphan vertices (e.g. the far corner of a sliver)
    n_v = len(mesh.vertices)
    mesh.remove_unreferenced_vertices()
    if len(mesh.vertices) < n_v:
        report.append(f"removed {_count(n_v - len(mesh.vertices), 'vertices')} left unused")
    return mesh


def _keep_largest(mesh: trimesh.Trimesh, report: list[str]) -> trimesh.Trimesh:
    """Keep only the largest shell (by surface area) of a mesh of several."""
    labels = mesh_shells.shell_labels(mesh.faces)
    n_shells = int(labels.max()) + 1
    if n_shells == 1:
        return mesh
    area = np.bincount(labels, weights=mesh.area_faces, minlength=n_shells)
    largest = int(np.argmax(area))
    keep = labels == largest
    mesh.update_faces(keep)
    mesh.remove_unreferenced_vertices()
    report.append(
        f"kept the largest of {n_shells} disconnected bodies "
        f"({100.0 * area[largest] / area.sum():.1f}% of the surface area); "
        f"dropped {int(np.count_nonzero(~keep))} faces"
    )
    return mesh


def _drop_debris(
    mesh: trimesh.Trimesh, name: str, limits: ImportLimits, report: list[str]
) -> trimesh.Trimesh:
    """Drop debris shells; refuse more shells than ``limits.max_shells`` remain."""
    keep, note = mesh_shells.drop_debris(mesh.vertices, mesh.faces)
    if note:
        mesh.update_faces(keep)
        mesh.remove_unreferenced_vertices()
        report.append(note)
    labels = mesh_shells.shell_labels(mesh.faces)
    n_shells = int(labels.max()) + 1
    if n_shells > limits.max_shells:
        area = np.bincount(labels, weights=mesh.area_faces, minlength=n_shells)
        share = 100.0 * area.max() / area.sum()
        raise MeshImportError(
            f"{name}: mesh has {n_shells} separate shells, more than the limit of "
            f"{limits.max_shells}",
            Advice("use", (Remedy("keep_largest", True, f"keeps only the largest, {share:.1f}% "
                                  "of the surface area"),),
                   "join the shells or delete the loose ones in a mesh editor"),
        )
    return mesh


def _unite_shells(mesh: trimesh.Trimesh, report: list[str]) -> trimesh.Trimesh:
    """Unite shells that overlap or touch; keep the others as bodies of one object."""
    import trimesh

    united = mesh_shells.unite_shells(mesh.vertices, mesh.faces)
    if united.n_bodies <= 1 and not united.report:
        return mesh
    report.extend(united.report)
    return trimesh.Trimesh(vertices=united.vertices, faces=united.faces, process=False)


def _fmt_length(metres: float) -> str:
    return f"{metres:.3g} m" if metres >= 0.1 else f"{metres * 1e3:.3g} mm"


def _check_extent(extent_m: float, units: str, limits: ImportLimits, name: str) -> None:
    """Reject absurd sizes and suggest the ``units`` under which the mesh would fit.

    ``extent_m`` is the largest axis-aligned extent in metres, read as ``units``.
    """

    def accepted(extent: float) -> bool:
        slack = 1.0 + TOL.extent_rtol
        return limits.min_extent_m / slack <= extent <= limits.max_extent_m * slack

    if accepted(extent_m):
        return
    in_file_units = extent_m / UNIT_SCALE[units]
    fits = tuple(
        Remedy("units", u, _fmt_length(in_file_units * s))
        for u, s in UNIT_SCALE.items()
        if u != units and accepted(in_file_units * s)
    )
    if extent_m > limits.max_extent_m:
        bound = f"more than the accepted {_fmt_length(limits.max_extent_m)}"
    else:
        bound = f"less than the accepted {_fmt_length(limits.min_extent_m)}"
    raise MeshImportError(
        f"{name}: mesh is {_fmt_length(extent_m)} across read as {units}, {bound}",
        Advice("wrong units? try", fits, "check the file's units"),
    )


def _orient_and_close(mesh: trimesh.Trimesh, report: list[str]) -> None:
    """Make winding consistent, fill triangle/quad holes, face outward.

    Modifies ``mesh`` in place; faces keep their order and filled holes
    append new faces at the end.
    """
    from trimesh import repair

    original = mesh.faces.copy()
    repair.fix_winding(mesh)
    holes_before = _count_holes(mesh)
    if holes_before:
        n_faces = len(mesh.faces)
        repair.fill_holes(mesh)
        filled = holes_before - _count_holes(mesh)
        if filled > 0:
            added = len(mesh.faces) - n_faces
            report.append(f"filled {_count(filled, 'holes')} ({_count(added, 'faces')} added)")
        repair.fix_winding(mesh)  # the fill follows the boundary; make sure it agrees

    labels = mesh_shells.shell_labels(mesh.faces)
    how = _face_outward(mesh, labels)

    flipped = np.any(mesh.faces[: len(original)] != original, axis=1)
    whole = np.zeros(len(flipped), dtype=bool)  # faces of shells flipped as a whole
    n_shells = int(labels.max()) + 1
    if n_shells > 1:
        own = labels[: len(original)]
        per_shell = np.bincount(own, weights=flipped, minlength=n_shells)
        turned = per_shell == np.bincount(own, minlength=n_shells)
        whole = turned[own]
    n_flipped = int(np.count_nonzero(flipped))
    if n_flipped == len(original):
        report.append(f"flipped winding of all {n_flipped} faces to face outward{how}")
        n_flipped = 0
    elif np.any(whole):
        report.append(f"flipped winding of all faces of {_count(int(turned.sum()), 'shells')} "
                      "to face outward")
        n_flipped = int(np.count_nonzero(flipped & ~whole))
    if n_flipped:
        report.append(
            f"flipped winding of {_count(n_flipped, 'inconsistent faces')} to face outward"
        )
    if not mesh.is_winding_consistent:
        report.append("warning: winding could not be made consistent (non-manifold edges)")


def _face_outward(mesh: trimesh.Trimesh, labels: np.ndarray) -> str:
    """Invert each consistently wound shell that faces inward, in place.

    A closed shell faces inward when its volume is negative, an open one as
    judged by :func:`_open_mesh_inverted`. Returns how an open mesh of one
    shell was judged (for the report), else "".
    """
    import trimesh

    how = ""
    n_shells = int(labels.max()) + 1
    faces = mesh.faces.copy()
    for k in range(n_shells):
        idx = np.flatnonzero(labels == k)
        shell = mesh if n_shells == 1 else trimesh.Trimesh(mesh.vertices, faces[idx],
                                                            process=False)
        if shell.is_watertight:
            inward = shell.volume < 0
        else:
            inward = shell.is_winding_consistent and _open_mesh_inverted(shell)
            if inward and n_shells == 1:
                how = "; open mesh, judged by its signed volume about its centroid"
        if inward:
            faces[idx] = faces[idx, ::-1]
    if np.any(faces != mesh.faces):
        mesh.faces = faces
    return how


def _boundary_edges(mesh: trimesh.Trimesh) -> np.ndarray:
    """(B, 2) int64 edges that belong to exactly one face."""
    from trimesh.grouping import group_rows

    return mesh.edges_sorted[group_rows(mesh.edges_sorted, require_count=1)]


def _count_holes(mesh: trimesh.Trimesh) -> int:
    """Number of boundary loops (connected groups of boundary edges)."""
    from trimesh.graph import connected_components

    edges = _boundary_edges(mesh)
    if len(edges) == 0:
        return 0
    return len(connected_components(edges, min_len=1))


def _openness(mesh: trimesh.Trimesh) -> str:
    """Why a mesh is not watertight, as a short phrase."""
    holes = _count_holes(mesh)
    counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)[1]
    non_manifold = int(np.count_nonzero(counts > 2))
    parts = [
        p
        for p in (
            f"{_count(holes, 'open holes')} larger than a quad" if holes else "",
            _count(non_manifold, "non-manifold edges") if non_manifold else "",
        )
        if p
    ]
    return ", ".join(parts) or "not closed"


def _open_mesh_inverted(mesh: trimesh.Trimesh) -> bool:
    """Whether an open but consistently wound mesh faces inward.

    The signed volume of the cones from the centroid to each face is close
    to the enclosed volume for a mostly closed surface and negative when the
    faces point inward; it is compared with the convex hull's volume so that
    thin open sheets, whose signed volume is near zero, are left alone.
    """
    tri = mesh.triangles - mesh.vertices.mean(axis=0)  # (F, 3, 3) metres
    signed = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
    try:
        hull = float(mesh.convex_hull.volume)
    except Exception:  # flat or degenerate point sets have no hull
        return False
    return hull > 0 and signed < -TOL.open_inversion_fraction * hull
