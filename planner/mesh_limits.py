"""What an imported mesh file may be, checked before any geometry is built.

A small file can describe a huge mesh: a GLB whose nodes place one mesh
40,000 times, a PLY or OFF header that declares 10^9 faces, an OBJ of a
million face lines. :func:`check_claims` reads only what a file declares (the
GLB's JSON chunk, the PLY and OFF headers, the binary STL triangle count, the
OBJ face and vertex lines), checks it against :class:`ImportLimits` and
against the bytes actually present, and refuses with
:class:`MeshImportError` before trimesh allocates anything. What passes costs
the parser memory in proportion to the accepted face count and file size.

Refusals say what the caller can do. Remedies that are settings of the import
(``units``, ``keep_largest``, ...) are kept as :class:`Remedy` values, not as
text, and each interface words them its own way
(:meth:`MeshImportError.reworded`): the CLI as its options, the REST API as its
request fields; ``str(e)`` words them as the Python keywords of
:func:`planner.mesh_io.load_mesh`.
"""

from __future__ import annotations

import base64
import binascii
import json
import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

SUPPORTED_FORMATS = ("obj", "stl", "ply", "off", "glb")
"""File formats accepted by :func:`planner.mesh_io.load_mesh`, by extension and content."""


@dataclass(frozen=True)
class ImportLimits:
    """What an imported mesh may be.

    ``max_faces``: triangles of the mesh as the file builds it: polygons
    triangulated and, in a GLB, every placement of a mesh by a node counted.
    A file may have at most three vertices per allowed face
    (:attr:`max_vertices`). ``min_extent_m`` / ``max_extent_m`` bound the
    largest axis-aligned extent after unit conversion, in metres (they catch
    unit mistakes). ``max_file_bytes`` is checked before anything is read.
    ``max_shells``: separate shells (edge-connected pieces) left after debris
    is dropped (:mod:`planner.mesh_shells`). GLB scenes: ``max_nodes`` bounds
    the nodes and the mesh primitives they place, ``max_depth`` how deeply
    nodes nest, ``max_accessors`` the accessors, buffer views and primitives of
    the file, ``max_json_bytes`` its JSON chunk.
    """

    max_faces: int = 500_000
    min_extent_m: float = 0.005
    max_extent_m: float = 3.0
    max_file_bytes: int = 200 * 2**20
    max_shells: int = 64
    max_nodes: int = 10_000
    max_depth: int = 32
    max_accessors: int = 10_000
    max_json_bytes: int = 4 * 2**20

    @property
    def max_vertices(self) -> int:
        """Most vertices a file may declare: a triangle soup's three per allowed face."""
        return 3 * self.max_faces


@dataclass(frozen=True)
class Remedy:
    """A setting of the import under which a refused file would pass.

    ``option`` is the keyword of :func:`planner.mesh_io.load_mesh` it sets
    (``"units"``, ``"keep_largest"``, ``"require_watertight"``, or an
    :class:`ImportLimits` field such as ``"max_faces"``); ``value`` the value
    to give it; ``effect`` what the mesh becomes with it, shown in brackets
    (e.g. ``"0.32 m"``), or empty.
    """

    option: str
    value: object
    effect: str = ""


@dataclass(frozen=True)
class Advice:
    """What the caller can do about a refusal.

    The message goes on with ``lead`` and the remedies its interface offers,
    joined by "or"; with ``otherwise`` when the interface offers none of them
    (nothing when that is empty too).
    """

    lead: str
    remedies: tuple[Remedy, ...] = ()
    otherwise: str = ""


Wording = Mapping[str, str]
"""How an interface words each remedy: ``option -> format string`` with
``{value}`` (e.g. the CLI's ``{"units": "--units {value}"}``). Options missing
from it are not offered."""

PYTHON_WORDING: Wording = {
    "units": "units={value!r}",
    "keep_largest": "keep_largest={value}",
    "require_watertight": "with require_watertight={value}",
    "max_faces": "ImportLimits(max_faces={value})",
    "max_file_bytes": "ImportLimits(max_file_bytes={value})",
    "max_shells": "ImportLimits(max_shells={value})",
    "max_nodes": "ImportLimits(max_nodes={value})",
    "max_depth": "ImportLimits(max_depth={value})",
    "max_accessors": "ImportLimits(max_accessors={value})",
    "max_json_bytes": "ImportLimits(max_json_bytes={value})",
}
"""The keywords of :func:`planner.mesh_io.load_mesh`: the wording of ``str(e)``."""


class MeshImportError(ValueError):
    """A mesh file cannot be imported; ``str(e)`` is a one-line message.

    ``problem`` says what is wrong, ``advice`` (optional) what can be done;
    :meth:`reworded` gives the same error worded for another interface.
    """

    def __init__(self, problem: str, advice: Advice | None = None,
                 wording: Wording = PYTHON_WORDING) -> None:
        self.problem = problem
        self.advice = advice
        self.wording = wording
        super().__init__(self.message(wording))

    def message(self, wording: Wording) -> str:
        """The one-line message with the remedies ``wording`` offers."""
        a = self.advice
        if a is None:
            return self.problem
        offered = [
            wording[r.option].format(value=r.value) + (f" ({r.effect})" if r.effect else "")
            for r in a.remedies
            if r.option in wording
        ]
        if offered:
            return f"{self.problem}; {a.lead} {' or '.join(offered)}"
        return f"{self.problem}; {a.otherwise}" if a.otherwise else self.problem

    def reworded(self, wording: Wording) -> MeshImportError:
        """This error with its remedies worded for another interface."""
        return MeshImportError(self.problem, self.advice, wording)


def over_limit(problem: str, option: str, value: int, otherwise: str) -> MeshImportError:
    """A refusal of a count above a limit: ``problem`` says so; the advice is
    ``otherwise`` or, where the interface can set it, the :class:`ImportLimits`
    field ``option`` raised to ``value``."""
    lead = f"{otherwise} or raise the limit with" if otherwise else "raise the limit with"
    return MeshImportError(problem, Advice(lead, (Remedy(option, value),), otherwise))


def check_size(size: int, limits: ImportLimits, name: str) -> None:
    """Refuse an empty file or one above ``limits.max_file_bytes`` (``size`` in bytes)."""
    if size == 0:
        raise MeshImportError(f"{name}: empty file")
    if size > limits.max_file_bytes:
        raise MeshImportError(
            f"{name}: file is {size / 2**20:.1f} MiB, more than the limit of "
            f"{limits.max_file_bytes / 2**20:.0f} MiB",
            Advice("raise the limit with", (Remedy("max_file_bytes", size),)),
        )


@dataclass(frozen=True)
class CensusTolerances:
    """Sizes the census reads, in one place.

    ``ply_header_bytes``: a PLY header must end within this many bytes.
    ``glb_max_chunks``: chunks a GLB may have (the format defines two).
    ``gltf_max_attributes``: attributes of one glTF primitive (position,
    normal, tangent, texture coordinates, colours, joints, weights).
    ``text_slack_lines``: lines an OFF file may have beyond one per declared
    vertex and face (its count line, comments, blank lines), plus as many
    again as it declares.
    """

    ply_header_bytes: int = 65_536
    glb_max_chunks: int = 16
    gltf_max_attributes: int = 32
    text_slack_lines: int = 64


TOL = CensusTolerances()


def check_claims(data: bytes, fmt: str, limits: ImportLimits, name: str) -> bytes:
    """Check what a file declares against ``limits`` and its own bytes.

    Parameters
    ----------
    data : the file's bytes
    fmt : its format, one of ``SUPPORTED_FORMATS`` (detected from the content)
    limits : what the mesh may be
    name : prefixes messages

    Returns
    -------
    The bytes to hand to the parser: ``data``, or for an ASCII PLY ``data``
    without trailing whitespace (which trimesh would split into empty rows).

    Raises
    ------
    MeshImportError : when a declared count is above a limit or more than the
        file's bytes can hold.
    """
    return _CENSUS[fmt](data, limits, name)


# ----------------------------------------------------------------------------
# PLY
# ----------------------------------------------------------------------------

_PLY_TYPES = {  # PLY scalar type: struct format character
    "char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h",
    "ushort": "H", "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I",
    "float": "f", "float32": "f", "double": "d", "float64": "d",
}
_PLY_FACE_LISTS = ("vertex_indices", "vertex_index")


@dataclass(frozen=True)
class PlyProperty:
    """One ``property`` of a PLY element: a scalar of struct format ``item``, or a list
    (``count`` is then the struct format of its length field)."""

    name: str
    item: str
    count: str = ""

    @property
    def corners(self) -> bool:
        """Whether this is a face's list of vertex indices."""
        return bool(self.count) and self.name in _PLY_FACE_LISTS


@dataclass(frozen=True)
class PlyElement:
    """One ``element`` of a PLY header: its ``count`` rows of ``properties``."""

    name: str
    count: int
    properties: tuple[PlyProperty, ...]


@dataclass(frozen=True)
class PlyHeader:
    """A parsed PLY header: ``encoding`` (``ascii``, ``binary_little_endian`` or
    ``binary_big_endian``), its elements in order and where the data starts."""

    encoding: str
    elements: tuple[PlyElement, ...]
    body_start: int

    def count(self, element: str) -> int:
        """Rows declared for ``element`` (0 if absent)."""
        return sum(e.count for e in self.elements if e.name == element)


def parse_ply_header(data: bytes, name: str) -> PlyHeader:
    """Parse the header of a PLY file; :class:`MeshImportError` if it is malformed."""
    end = data.find(b"end_header", 0, TOL.ply_header_bytes)
    if end < 0:
        raise MeshImportError(
            f"{name}: PLY header does not end (no end_header in its first "
            f"{TOL.ply_header_bytes // 1024} KiB)")
    newline = data.find(b"\n", end)
    body_start = len(data) if newline < 0 else newline + 1
    encoding = ""
    elements: list[tuple[str, int, list[PlyProperty]]] = []
    for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            encoding = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(_ply_property(words, name))
        else:
            raise MeshImportError(f"{name}: PLY header line {line.strip()[:60]!r} is not valid")
    if encoding not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshImportError(f"{name}: PLY format {encoding or 'missing'!r} is not ascii or "
                              "binary")
    return PlyHeader(encoding, tuple(PlyElement(n, c, tuple(p)) for n, c, p in elements),
                     body_start)


def _ply_property(words: list[str], name: str) -> PlyProperty:
    """``property TYPE NAME`` or ``property list COUNT_TYPE TYPE NAME``."""
    if len(words) == 3 and words[1] in _PLY_TYPES:
        return PlyProperty(words[2], _PLY_TYPES[words[1]])
    if len(words) == 5 and words[1] == "list" and words[2] in _PLY_TYPES \
            and words[3] in _PLY_TYPES and _PLY_TYPES[words[2]] not in "fd":
        return PlyProperty(words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]])
    raise MeshImportError(f"{name}: PLY property {' '.join(words[1:])[:60]!r} has an unknown "
                          "type")


def _ply_census(data: bytes, limits: ImportLimits, name: str) -> bytes:
    header = parse_ply_header(data, name)
    _check_counts(name, "PLY", header.count("vertex"), header.count("face"), limits)
    if header.encoding == "ascii":
        data, corners = _ply_ascii_corners(data, header, name)
    else:
        corners = _ply_binary_corners(data, header, name)
    _check_polygons(name, "PLY", corners, limits)
    return data


def _check_polygons(name: str, fmt: str, corners: np.ndarray, limits: ImportLimits) -> None:
    """Refuse faces of ``corners`` (F,) int corners each whose fans exceed the face limit."""
    triangles = int(np.maximum(corners - 2, 0).sum())
    if triangles > limits.max_faces:
        raise over_limit(
            f"{name}: {fmt} faces triangulate to {triangles} faces, more than the limit of "
            f"{limits.max_faces}", "max_faces", triangles, "decimate it first")


def _ply_binary_corners(data: bytes, header: PlyHeader, name: str) -> np.ndarray:
    """Corners of the faces of a binary PLY, as trimesh reads them.

    trimesh takes every list of an element to be as long as its first row's
    and refuses a file whose length differs from what that layout takes; so
    does this, before anything is read.
    """
    order = "<" if header.encoding == "binary_little_endian" else ">"
    pos = header.body_start
    corners = np.zeros(0, dtype=np.int64)
    for e in header.elements:
        row = 0
        for p in e.properties:
            if not p.count:
                row += struct.calcsize(p.item)
                continue
            at = pos + row
            if e.count == 0 or at + struct.calcsize(p.count) > len(data):
                length = 0
            else:
                length = struct.unpack_from(order + p.count, data, at)[0]
            if length < 0:
                raise MeshImportError(f"{name}: PLY {e.name} {p.name} has a negative length")
            if p.corners:
                corners = np.full(e.count, length, dtype=np.int64)
            row += struct.calcsize(p.count) + length * struct.calcsize(p.item)
        pos += e.count * row
    if pos != len(data):
        raise MeshImportError(
            f"{name}: PLY header declares {_rows(header)}, which take {pos - header.body_start} "
            f"bytes (each list as long as its first row's), but the file holds "
            f"{len(data) - header.body_start} after its header (truncated, or the counts are "
            "wrong)")
    return corners


def _ply_ascii_corners(data: bytes, header: PlyHeader, name: str) -> tuple[bytes, np.ndarray]:
    """The data without trailing whitespace, and the corners of each face of an ASCII PLY.

    An ASCII PLY has one line per declared row; trimesh would split trailing
    whitespace into empty rows, so it is cut off.
    """
    rows = sum(e.count for e in header.elements)
    text = data[header.body_start:].rstrip()
    lines = text.count(b"\n") + 1 if text else 0
    if lines != rows:
        holds = f"only {lines}" if lines < rows else f"{lines}, more than that,"
        raise MeshImportError(
            f"{name}: PLY header declares {_rows(header)} ({rows} lines) but the file holds "
            f"{holds} lines after its header (truncated, or the counts are wrong)")
    corners = np.zeros(0, dtype=np.int64)
    first = 0
    for e in header.elements:
        if e.name == "face" and e.properties and e.properties[0].corners and e.count:
            corners = _leading_integers(text, first, e.count)
            if corners is None:
                raise MeshImportError(f"{name}: PLY face rows must start with their vertex count")
        first += e.count
    return data[:header.body_start] + text + b"\n", corners


def _leading_integers(text: bytes, first: int, rows: int) -> np.ndarray | None:
    """The integer that starts each of lines ``first .. first + rows - 1`` of ``text``.

    Read with numpy from the line starts (no Python loop over lines); None if
    one of them does not start with a digit. Values of more than eight digits
    read as 10^8.
    """
    width = 8
    arr = np.frombuffer(text + b" " * width, dtype=np.uint8)  # a window never runs off the end
    starts = np.concatenate([[0], np.flatnonzero(arr == 10) + 1])[first:first + rows]
    window = arr[starts[:, None] + np.arange(width)]
    digit = (window >= 48) & (window <= 57)
    if len(starts) < rows or not digit[:, 0].all():
        return None
    run = np.where(digit.all(axis=1), width, np.argmin(digit, axis=1))  # leading digits
    place = run[:, None] - 1 - np.arange(width)  # power of ten of each digit, < 0 past the run
    values = ((window - 48) * np.where(place >= 0, 10.0 ** np.maximum(place, 0), 0)).sum(axis=1)
    return np.where(run == width, 10**8, values).astype(np.int64)


def _rows(header: PlyHeader) -> str:
    """``"642 vertex and 1280 face rows"``."""
    counts = [f"{e.count} {e.name}" for e in header.elements]
    return (", ".join(counts[:-1]) + " and " if len(counts) > 1 else "") + counts[-1] + " rows"


def _check_counts(name: str, fmt: str, n_vertices: int, n_faces: int,
                  limits: ImportLimits) -> None:
    """Refuse declared vertex or face counts above the limits."""
    if n_faces > limits.max_faces:
        raise over_limit(
            f"{name}: {fmt} declares {n_faces} faces, more than the limit of {limits.max_faces}",
            "max_faces", n_faces, "decimate it first")
    if n_vertices > limits.max_vertices:
        raise MeshImportError(
            f"{name}: {fmt} declares {n_vertices} vertices, more than the "
            f"{limits.max_vertices} that {limits.max_faces} faces can use (3 per face)",
            Advice("decimate it first or raise the limit with",
                   (Remedy("max_faces", -(-n_vertices // 3)),), "decimate it first"))


# ----------------------------------------------------------------------------
# STL, OBJ, OFF
# ----------------------------------------------------------------------------


def binary_stl_count(data: bytes) -> int | None:
    """Triangles a binary STL header declares (None if the file is shorter than a header)."""
    if len(data) < 84:
        return None
    return struct.unpack_from("<I", data, 80)[0]


def _stl_census(data: bytes, limits: ImportLimits, name: str) -> bytes:
    n = binary_stl_count(data)
    if n is not None and len(data) == 84 + 50 * n:
        _check_counts(name, "binary STL", 0, n, limits)
        return data
    facets = data.count(b"endfacet") + data.count(b"ENDFACET")
    _check_counts(name, "ascii STL", 0, facets, limits)
    return data


_OBJ_POLYGON = re.compile(rb"^f[ \t]+(?:\S+[ \t]+){3}\S[^\n]*", re.MULTILINE)


def _obj_census(data: bytes, limits: ImportLimits, name: str) -> bytes:
    # trimesh reads face lines that start with "f" and vertex lines with "v "
    lines = data.count(b"\nf ") + data.count(b"\nf\t") + data.startswith((b"f ", b"f\t"))
    vertices = data.count(b"\nv ") + data.count(b"\nv\t") + data.startswith((b"v ", b"v\t"))
    _check_counts(name, "OBJ", vertices, lines, limits)
    faces = lines
    for polygon in _OBJ_POLYGON.finditer(data):  # n corners: n - 2 triangles
        faces += len(polygon.group().split()) - 4
        if faces > limits.max_faces:
            raise MeshImportError(
                f"{name}: OBJ polygons triangulate to more than {limits.max_faces} faces, the "
                "limit", Advice("", (), "decimate it first"))
    return data


_OFF_COUNTS = re.compile(rb"\A(?:\s*#[^\n]*\n|\s)*C?OFF\s*?(?:\s*#[^\n]*)?\s+(\d+)\s+(\d+)")


def _off_census(data: bytes, limits: ImportLimits, name: str) -> bytes:
    match = _OFF_COUNTS.match(data[:4096])
    if match is None:
        raise MeshImportError(f"{name}: OFF file has no vertex and face counts after 'OFF'")
    n_vertices, n_faces = int(match.group(1)), int(match.group(2))
    _check_counts(name, "OFF", n_vertices, n_faces, limits)
    text = data.rstrip()
    lines = text.count(b"\n") + 1
    rows = n_vertices + n_faces
    if lines < rows + 1:
        raise MeshImportError(
            f"{name}: OFF header declares {n_vertices} vertices and {n_faces} faces ({rows} "
            f"lines) but the file holds only {lines} lines (truncated, or the counts are wrong)")
    if lines > 2 * rows + TOL.text_slack_lines:
        raise MeshImportError(
            f"{name}: OFF file has {lines} lines, far more than the {rows} vertices and faces "
            "its header declares")
    if n_faces:
        corners = _leading_integers(text, lines - n_faces, n_faces)
        if corners is None:
            raise MeshImportError(f"{name}: the last {n_faces} lines of an OFF file must be its "
                                  "faces, each starting with its vertex count")
        _check_polygons(name, "OFF", corners, limits)
    return data


# ----------------------------------------------------------------------------
# GLB
# ----------------------------------------------------------------------------

_GLB_JSON, _GLB_BIN = 0x4E4F534A, 0x004E4942
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _TRIANGLE_STRIP = 4, 5
_SAFE_EXTENSIONS = ("KHR_materials_", "KHR_texture_transform", "KHR_lights_punctual")
"""Required extensions that only change looks: materials are not read."""


@dataclass
class _Glb:
    """A GLB's JSON document and the byte length of each of its buffers."""

    doc: dict
    buffers: list[int] = field(default_factory=list)


def _glb_census(data: bytes, limits: ImportLimits, name: str) -> bytes:
    glb = _read_glb(data, limits, name)
    try:
        _gltf_census(glb, limits, name)
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as exc:
        if isinstance(exc, MeshImportError):
            raise
        raise MeshImportError(f"{name}: GLB scene description is malformed "
                              f"({type(exc).__name__}: {str(exc)[:80]})") from None
    return data


def _read_glb(data: bytes, limits: ImportLimits, name: str) -> _Glb:
    """The JSON chunk and buffer sizes of a GLB, checked against the file's length."""
    if len(data) < 20:
        raise MeshImportError(f"{name}: GLB is shorter than its 20-byte header")
    _, version, length = struct.unpack_from("<4sII", data)
    if version != 2:
        raise MeshImportError(f"{name}: GLB version {version}; only glTF 2.0 is supported")
    if length > len(data):
        raise MeshImportError(f"{name}: GLB header declares {length} bytes but the file has "
                              f"{len(data)} (truncated?)")
    chunks: list[tuple[int, int, int]] = []  # (type, start, length)
    pos = 12
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<II", data, pos)
        if pos + 8 + size > length:
            raise MeshImportError(f"{name}: GLB chunk at byte {pos} declares {size} bytes but "
                                  f"the file ends {length - pos - 8} bytes later")
        chunks.append((kind, pos + 8, size))
        pos += 8 + size
        if len(chunks) > TOL.glb_max_chunks:
            raise MeshImportError(f"{name}: GLB has more than {TOL.glb_max_chunks} chunks")
    if not chunks or chunks[0][0] != _GLB_JSON:
        raise MeshImportError(f"{name}: GLB does not start with a JSON chunk")
    _, start, size = chunks[0]
    if size > limits.max_json_bytes:
        raise over_limit(
            f"{name}: GLB scene description (JSON chunk) is {size} bytes, more than the limit "
            f"of {limits.max_json_bytes}", "max_json_bytes", size, "simplify the scene")
    try:
        doc = json.loads(bytes(data[start:start + size]))
    except (ValueError, RecursionError) as exc:
        raise MeshImportError(f"{name}: GLB scene description is not valid JSON "
                              f"({str(exc)[:80]})") from None
    if not isinstance(doc, dict):
        raise MeshImportError(f"{name}: GLB scene description is not a JSON object")
    bins = [size for kind, _, size in chunks[1:] if kind == _GLB_BIN]
    buffers = []
    for i, info in enumerate(_list(doc, "buffers")):
        uri = info.get("uri") if isinstance(info, dict) else None
        if uri is None:
            buffers.append(bins.pop(0) if bins else 0)  # trimesh: the next binary chunk
        elif isinstance(uri, str) and uri.startswith("data:") and "," in uri:
            try:
                buffers.append(len(base64.b64decode(uri.split(",", 1)[1], validate=True)))
            except (binascii.Error, ValueError):
                raise MeshImportError(f"{name}: GLB buffer {i} has a data URI that is not "
                                      "base64") from None
        else:
            raise MeshImportError(f"{name}: GLB buffer {i} refers to an external file "
                                  f"{str(uri)[:60]!r}; export a self-contained .glb")
    return _Glb(doc, buffers)


def _list(doc: dict, key: str) -> list:
    value = doc.get(key, [])
    if not isinstance(value, list):
        raise TypeError(f"'{key}' is not a list")
    return value


def _gltf_census(glb: _Glb, limits: ImportLimits, name: str) -> None:
    """Counts, byte ranges and the scene graph's instanced face count of a glTF document."""
    doc = glb.doc
    unsupported = [e for e in _list(doc, "extensionsRequired")
                   if not str(e).startswith(_SAFE_EXTENSIONS)]
    if unsupported:
        raise MeshImportError(f"{name}: GLB requires the extension {unsupported[0]!r}, which "
                              "is not supported; export it without")
    nodes, meshes = _list(doc, "nodes"), _list(doc, "meshes")
    if len(nodes) > limits.max_nodes:
        raise over_limit(
            f"{name}: GLB has {len(nodes)} nodes, more than the limit of {limits.max_nodes}",
            "max_nodes", len(nodes), "flatten the scene")
    for key in ("accessors", "bufferViews", "meshes"):
        if len(_list(doc, key)) > limits.max_accessors:
            n = len(_list(doc, key))
            raise over_limit(
                f"{name}: GLB has {n} {key}, more than the limit of {limits.max_accessors}",
                "max_accessors", n, "merge its meshes")
    views = [_view_bytes(v, i, glb.buffers, name) for i, v in enumerate(_list(doc, "bufferViews"))]
    counts = [_accessor_count(a, i, views, _list(doc, "bufferViews"), limits, name)
              for i, a in enumerate(_list(doc, "accessors"))]
    sizes = [_mesh_size(m, counts, name) for m in meshes]  # (faces, vertices, primitives)
    if sum(z[2] for z in sizes) > limits.max_accessors:
        n = sum(z[2] for z in sizes)
        raise over_limit(
            f"{name}: GLB has {n} mesh primitives, more than the limit of "
            f"{limits.max_accessors}", "max_accessors", n, "merge its meshes")
    # trimesh builds every mesh once, then copies it for each node that places it
    placements = _placements(doc, nodes, len(meshes), limits, name)
    built = [sum(z[k] for z in sizes) for k in range(3)]
    placed = [sum(n * z[k] for n, z in zip(placements, sizes, strict=True)) for k in range(3)]
    faces, vertices, primitives = (max(b, p) for b, p in zip(built, placed, strict=True))
    if primitives > limits.max_nodes:
        raise over_limit(
            f"{name}: GLB nodes place {primitives} mesh primitives, more than the limit of "
            f"{limits.max_nodes}", "max_nodes", primitives, "place fewer copies of its meshes")
    if faces > limits.max_faces:
        raise over_limit(
            f"{name}: GLB scene places {faces} faces (each mesh counted once per node that "
            f"places it), more than the limit of {limits.max_faces}", "max_faces", faces,
            "decimate it or place fewer copies of its meshes")
    if vertices > limits.max_vertices:
        raise over_limit(
            f"{name}: GLB scene places {vertices} vertices, more than the {limits.max_vertices} "
            f"that {limits.max_faces} faces can use", "max_faces", -(-vertices // 3),
            "remove unused vertices or place fewer copies of its meshes")


def _mesh_size(mesh: dict, counts: list[int], name: str) -> tuple[int, int, int]:
    """``(faces, vertices, primitives)`` of a glTF mesh, from its accessors' counts."""
    faces = vertices = 0
    for p in mesh["primitives"]:
        attributes = p["attributes"]
        if len(attributes) > TOL.gltf_max_attributes:
            raise MeshImportError(f"{name}: GLB primitive has {len(attributes)} attributes, "
                                  f"more than {TOL.gltf_max_attributes}")
        n = counts[int(attributes["POSITION"])]
        if any(counts[int(a)] != n for a in attributes.values()):
            raise MeshImportError(f"{name}: GLB primitive has attributes of different lengths "
                                  "(glTF requires one count)")
        faces += _primitive_faces(p, counts)
        vertices += n
    return faces, vertices, len(mesh["primitives"])


def _view_bytes(view: dict, i: int, buffers: list[int], name: str) -> int:
    """Byte length of buffer view ``i``, refused if it reaches past its buffer."""
    b, offset, size = int(view["buffer"]), int(view.get("byteOffset", 0)), int(view["byteLength"])
    if not 0 <= b < len(buffers):
        raise MeshImportError(f"{name}: GLB bufferView {i} names buffer {b}, which does not "
                              "exist")
    if offset < 0 or size < 0 or offset + size > buffers[b]:
        raise MeshImportError(f"{name}: GLB bufferView {i} reaches byte {offset + size} of "
                              f"buffer {b}, which holds {buffers[b]}")
    return size


def _accessor_count(a: dict, i: int, views: list[int], view_docs: list, limits: ImportLimits,
                    name: str) -> int:
    """Elements of accessor ``i``, refused if more than its buffer view holds."""
    count = int(a["count"])
    width = _COMPONENT_BYTES[int(a["componentType"])] * _TYPE_WIDTH[a["type"]]
    if count < 0:
        raise MeshImportError(f"{name}: GLB accessor {i} has a negative count")
    if "bufferView" not in a:  # zero-filled (or sparse): trimesh allocates count elements
        if count > limits.max_vertices:
            raise MeshImportError(
                f"{name}: GLB accessor {i} declares {count} elements without data, more than "
                f"the {limits.max_vertices} vertices a mesh may have")
        return count
    v = int(a["bufferView"])
    stride = int(view_docs[v].get("byteStride", 0)) or width
    need = int(a.get("byteOffset", 0)) + (count - 1) * stride + width if count else 0
    if need > views[v]:
        raise MeshImportError(
            f"{name}: GLB accessor {i} declares {count} elements ({need} bytes) but its "
            f"bufferView {v} holds {views[v]} bytes")
    return count


def _primitive_faces(p: dict, counts: list[int]) -> int:
    """Triangles a mesh primitive makes (0 for points and lines, which give no faces)."""
    mode = int(p.get("mode", _TRIANGLES))
    if mode not in (_TRIANGLES, _TRIANGLE_STRIP):
        return 0
    n = counts[int(p["indices"])] if "indices" in p else counts[int(p["attributes"]["POSITION"])]
    return n // 3 if mode == _TRIANGLES else max(n - 2, 0)


def _placements(doc: dict, nodes: list, n_meshes: int, limits: ImportLimits,
                name: str) -> list[int]:
    """How many nodes of the scene place each mesh, walking the node tree from its roots.

    Refuses a node with two parents or a root that is also a child (glTF nodes
    form a tree; a shared child would be placed once per path, a cycle
    forever) and nesting deeper than ``limits.max_depth``.
    """
    parent = [-1] * len(nodes)
    for i, node in enumerate(nodes):
        for c in node.get("children", []):
            c = int(c)
            if not 0 <= c < len(nodes) or c == i or parent[c] >= 0:
                raise MeshImportError(f"{name}: GLB node {c} is not a child of node {i} alone "
                                      "(glTF nodes form a tree)")
            parent[c] = i
    scenes = _list(doc, "scenes")
    if not scenes:  # no scene graph: trimesh places each mesh once
        return [1] * n_meshes
    roots = [int(r) for r in scenes[int(doc.get("scene", 0))].get("nodes", [])]
    if len(set(roots)) < len(roots) or any(parent[r] >= 0 for r in roots):
        raise MeshImportError(f"{name}: GLB scene lists a node twice or a child as a root")
    placements = [0] * n_meshes
    stack = [(r, 1) for r in roots]
    while stack:
        i, depth = stack.pop()
        if depth > limits.max_depth:
            raise over_limit(
                f"{name}: GLB nodes nest more than {limits.max_depth} levels deep, the limit",
                "max_depth", len(nodes), "flatten the scene")
        node = nodes[i]
        if "mesh" in node:
            placements[int(node["mesh"])] += 1
        stack.extend((int(c), depth + 1) for c in node.get("children", []))
    return placements


_CENSUS = {"ply": _ply_census, "stl": _stl_census, "obj": _obj_census, "off": _off_census,
           "glb": _glb_census}
