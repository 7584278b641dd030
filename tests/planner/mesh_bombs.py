"""Hostile mesh files ("mesh bombs", issue 14): small files that declare huge meshes.

Each builder returns ``(bytes, file type)``. They are shared by
``tests/planner/test_mesh_limits.py`` (small sizes) and ``bench/mesh_bombs.py``
(the sizes of the issue, with the peak memory of refusing them).
"""

from __future__ import annotations

import json
import struct

import numpy as np
import trimesh

_JSON, _BIN = 0x4E4F534A, 0x004E4942


def glb(doc: dict, binary: bytes = b"") -> bytes:
    """A GLB file of a glTF JSON document and one binary chunk (both padded to 4 bytes)."""
    return glb_raw(json.dumps(doc, separators=(",", ":")).encode(), binary)


def glb_raw(text: bytes, binary: bytes = b"") -> bytes:
    """A GLB file of JSON text (not checked) and one binary chunk."""
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(text), _JSON) + text
    if binary:
        body += struct.pack("<II", len(binary), _BIN) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def gltf_mesh(vertices: np.ndarray, faces: np.ndarray, nodes: list[dict], roots: list[int],
              **accessor_counts: int) -> bytes:
    """A GLB of one mesh (float32 positions, uint32 indices) placed by ``nodes``.

    ``accessor_counts`` may override the declared ``position`` or ``indices``
    count (a lie: the buffers hold the real arrays).
    """
    v = np.asarray(vertices, "<f4").tobytes()
    f = np.asarray(faces, "<u4").tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(v) + len(f)}],
        "bufferViews": [{"buffer": 0, "byteLength": len(v)},
                        {"buffer": 0, "byteOffset": len(v), "byteLength": len(f)}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "type": "VEC3",
             "count": accessor_counts.get("position", len(vertices)),
             "min": np.min(vertices, axis=0).tolist(), "max": np.max(vertices, axis=0).tolist()},
            {"bufferView": 1, "componentType": 5125, "type": "SCALAR",
             "count": accessor_counts.get("indices", np.size(faces))},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "nodes": nodes,
        "scenes": [{"nodes": roots}],
        "scene": 0,
    }
    return glb(doc, v + f)


def sphere() -> trimesh.Trimesh:
    """The issue's instanced mesh: an icosphere of 1,280 faces, radius 5 cm."""
    return trimesh.creation.icosphere(subdivisions=3, radius=0.05)


def glb_instancing(copies: int = 40_000) -> tuple[bytes, str]:
    """One 1,280-face mesh placed by ``copies`` nodes (the issue: 40,000 in 2 MB)."""
    s = sphere()
    nodes = [{"mesh": 0, "translation": [0.001 * (i % 100), 0.001 * (i // 100), 0.0]}
             for i in range(copies)]
    return gltf_mesh(s.vertices, s.faces, nodes, list(range(copies))), "glb"


def glb_accessor_lie(count: int = 100_000_000) -> tuple[bytes, str]:
    """A position accessor declaring ``count`` vertices over a buffer of 642."""
    s = sphere()
    return gltf_mesh(s.vertices, s.faces, [{"mesh": 0}], [0], position=count), "glb"


def glb_bufferless_accessor(count: int = 100_000_000) -> tuple[bytes, str]:
    """A position accessor of ``count`` vertices with no buffer view: trimesh zero-fills it."""
    data, _ = glb_accessor_lie(count)
    start = 20
    size = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[start:start + size])
    del doc["accessors"][0]["bufferView"]
    binary = data[start + size + 8:]
    return glb(doc, binary), "glb"


def glb_nested(depth: int = 100_000) -> tuple[bytes, str]:
    """A chain of ``depth`` nodes, each the only child of the one before, the mesh at the end."""
    s = sphere()
    nodes = [{"children": [i + 1]} for i in range(depth - 1)] + [{"mesh": 0}]
    return gltf_mesh(s.vertices, s.faces, nodes, [0]), "glb"


_PLY_HEAD = (
    "ply\nformat {encoding} 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
)
_TRIANGLE = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])


def ply_ascii_lie(faces: int = 10**9) -> tuple[bytes, str]:
    """An ASCII PLY declaring ``faces`` faces that holds one."""
    head = _PLY_HEAD.format(encoding="ascii", faces=faces).encode()
    rows = "".join(f"{x} {y} {z}\n" for x, y, z in _TRIANGLE) + "3 0 1 2\n"
    return head + rows.encode(), "ply"


def ply_binary_lie(faces: int = 10**9) -> tuple[bytes, str]:
    """A binary PLY declaring ``faces`` faces whose bytes hold one."""
    head = _PLY_HEAD.format(encoding="binary_little_endian", faces=faces).encode()
    return head + _TRIANGLE.astype("<f4").tobytes() + struct.pack("<B3i", 3, 0, 1, 2), "ply"


def ply_polygon(corners: int = 1_000_000) -> tuple[bytes, str]:
    """A binary PLY of one face with ``corners`` corners (``corners - 2`` triangles)."""
    head = _PLY_HEAD.format(encoding="binary_little_endian", faces=1).replace(
        "list uchar int", "list uint int").encode()
    face = struct.pack("<I", corners) + (np.arange(corners) % 3).astype("<i4").tobytes()
    return head + _TRIANGLE.astype("<f4").tobytes() + face, "ply"


def stl_lie(triangles: int = 10**9) -> tuple[bytes, str]:
    """A binary STL whose header declares ``triangles`` triangles and holds one."""
    facet = struct.pack("<12fH", 0, 0, 1, *_TRIANGLE.ravel(), 0)
    return b"\0" * 80 + struct.pack("<I", triangles) + facet, "stl"


def obj_faces(faces: int = 1_000_000) -> tuple[bytes, str]:
    """An OBJ of one triangle's vertices and ``faces`` face lines (8 bytes each)."""
    vertices = "".join(f"v {x} {y} {z}\n" for x, y, z in _TRIANGLE).encode()
    return vertices + b"f 1 2 3\n" * faces, "obj"


def obj_polygon(corners: int = 1_000_000) -> tuple[bytes, str]:
    """An OBJ of one face line with ``corners`` corners (``corners - 2`` triangles)."""
    vertices = "".join(f"v {x} {y} {z}\n" for x, y, z in _TRIANGLE).encode()
    return vertices + b"f" + b" 1 2 3" * (corners // 3) + b"\n", "obj"


def off_lie(faces: int = 10**9) -> tuple[bytes, str]:
    """An OFF declaring ``faces`` faces that holds one."""
    rows = "".join(f"{x} {y} {z}\n" for x, y, z in _TRIANGLE)
    return f"OFF\n3 {faces} 0\n{rows}3 0 1 2\n".encode(), "off"


def off_polygon(corners: int = 1_000_002) -> tuple[bytes, str]:
    """An OFF of one face with ``corners`` corners (a multiple of 3)."""
    rows = "".join(f"{x} {y} {z}\n" for x, y, z in _TRIANGLE)
    face = f"{corners}" + " 0 1 2" * (corners // 3)
    return f"OFF\n3 1 0\n{rows}{face}\n".encode(), "off"


BOMBS = {
    "GLB instancing": glb_instancing,
    "glTF accessor count lie": glb_accessor_lie,
    "glTF accessor without data": glb_bufferless_accessor,
    "glTF nested nodes": glb_nested,
    "PLY ASCII count lie": ply_ascii_lie,
    "PLY binary count lie": ply_binary_lie,
    "PLY huge polygon": ply_polygon,
    "STL count lie": stl_lie,
    "OBJ face lines": obj_faces,
    "OBJ huge polygon": obj_polygon,
    "OFF count lie": off_lie,
    "OFF huge polygon": off_polygon,
}
"""Every bomb kind at the size of the issue, by name."""
