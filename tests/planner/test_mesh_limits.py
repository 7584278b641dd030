"""Mesh bombs (issue 14): what a file declares is checked before any geometry is built."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from planner.mesh_io import ImportLimits, MeshImportError, load_mesh_bytes, read_mesh
from planner.mesh_limits import check_claims, parse_ply_header
from tests.planner import mesh_bombs as mb


@pytest.fixture
def no_parser(monkeypatch):
    """Fail the test if trimesh is asked to build the file: refusals must come first."""

    def parser_reached(*args, **kwargs):
        raise AssertionError("the file reached trimesh's parser")

    monkeypatch.setattr(trimesh, "load_scene", parser_reached)


def _refuse(bomb: tuple[bytes, str], match: str, **limits) -> str:
    data, file_type = bomb
    with pytest.raises(MeshImportError, match=match) as info:
        load_mesh_bytes(data, file_type, name="bomb", limits=ImportLimits(**limits))
    message = str(info.value)
    assert "\n" not in message and message.startswith("bomb: ")
    return message


def test_glb_instancing_counts_every_placed_face(no_parser):
    # 400 nodes place the 1,280-face sphere 512,000 times over the default 500,000
    message = _refuse(mb.glb_instancing(400), "GLB scene places 512000 faces .*more than the "
                      "limit of 500000")
    assert message.endswith("or raise the limit with ImportLimits(max_faces=512000)")
    # the file: 40,000 nodes
    _refuse(mb.glb_instancing(40_000), "GLB has 40000 nodes, more than the limit of 10000")


def test_glb_instancing_under_the_limits_is_built():
    data, _ = mb.glb_instancing(3)  # three spheres 1 mm apart along x
    m = load_mesh_bytes(data, "glb")
    assert m.report[-1] == "united 3 overlapping or touching shells into 1 body"
    assert m.watertight
    np.testing.assert_allclose(np.ptp(m.vertices, axis=0), [0.102, 0.1, 0.1], rtol=1e-6)


def test_glb_meshes_count_when_built_and_for_each_placement(no_parser):
    s = mb.sphere()
    unplaced = mb.gltf_mesh(s.vertices, s.faces, [], [])  # built by trimesh all the same
    _refuse((unplaced, "glb"), "GLB scene places 1280 faces", max_faces=1000)
    # one face over all 642 vertices, placed 100 times: few faces, many vertices
    nodes = [{"mesh": 0, "translation": [0.2 * i, 0, 0]} for i in range(100)]
    lean = mb.gltf_mesh(s.vertices, s.faces[:1], nodes, list(range(100)))
    _refuse((lean, "glb"), "GLB scene places 64200 vertices, more than the 3000 that 1000 "
            "faces can use", max_faces=1000)


def test_gltf_accessor_count_lies_are_refused(no_parser):
    _refuse(mb.glb_accessor_lie(10**8), "accessor 0 declares 100000000 elements "
            r"\(1200000000 bytes\) but its bufferView 0 holds 7704 bytes")
    _refuse(mb.glb_bufferless_accessor(10**8), "accessor 0 declares 100000000 elements "
            "without data, more than the 1500000 vertices")
    # an index accessor one element longer than its view
    s = mb.sphere()
    bomb = mb.gltf_mesh(s.vertices, s.faces, [{"mesh": 0}], [0], indices=3 * 1280 + 1)
    _refuse((bomb, "glb"), "accessor 1 declares 3841 elements")


def test_deeply_nested_gltf_nodes_are_refused(no_parser):
    _refuse(mb.glb_nested(1000), "GLB nodes nest more than 32 levels deep, the limit")
    _refuse(mb.glb_nested(10), "GLB nodes nest more than 8 levels deep", max_depth=8)


def test_nested_gltf_nodes_within_the_limit_are_built():
    data, _ = mb.glb_nested(32)
    assert load_mesh_bytes(data, "glb").faces.shape == (1280, 3)


@pytest.mark.parametrize("children", [[[1], [0]], [[1], [], [1]]], ids=["cycle", "two parents"])
def test_gltf_nodes_that_are_not_a_tree_are_refused(no_parser, children):
    s = mb.sphere()
    nodes = [{"children": c, "mesh": 0} for c in children]
    _refuse((mb.gltf_mesh(s.vertices, s.faces, nodes, [0]), "glb"),
            r"GLB node 1 is not a child of node \d alone|lists a node twice or a child as a root")


def test_glb_chunks_and_buffers_must_fit_the_file(no_parser):
    data, _ = mb.glb_instancing(1)
    _refuse((data[:-100], "glb"), "GLB header declares")
    s = mb.sphere()
    doc_data = mb.gltf_mesh(s.vertices, s.faces, [{"mesh": 0}], [0])
    size = struct.unpack_from("<I", doc_data, 12)[0]
    doc = json.loads(doc_data[20:20 + size])
    doc["buffers"] = [{"byteLength": 10, "uri": "textures/../../etc/passwd"}]
    _refuse((mb.glb(doc), "glb"), "buffer 0 refers to an external file")
    doc["buffers"] = [{"byteLength": 100}]
    doc["bufferViews"][1]["byteOffset"] = 90
    _refuse((mb.glb(doc, b"\0" * 100), "glb"), "bufferView 0 reaches byte 7704 of buffer 0, "
            "which holds 100")
    _refuse(mb.glb_instancing(100), "JSON chunk", max_json_bytes=1000)


def test_ply_ascii_count_lie_is_refused(no_parser):
    _refuse(mb.ply_ascii_lie(10**9), "PLY declares 1000000000 faces, more than the limit")
    _refuse(mb.ply_ascii_lie(1000), r"declares 3 vertex and 1000 face rows \(1003 lines\) but "
            "the file holds only 4 lines")
    data, _ = mb.ply_ascii_lie(1)
    _refuse((data + b"0 0 0\n" * 10, "ply"), "holds 14, more than that, lines")


def test_ply_ascii_with_trailing_blank_lines_is_read():
    data, _ = mb.ply_ascii_lie(1)
    assert check_claims(data + b"\n \n" * 1000, "ply", ImportLimits(), "x") == data
    assert load_mesh_bytes(data + b"\n" * 1000, "ply").faces.shape == (1, 3)


def test_ply_binary_count_lie_is_refused(no_parser):
    _refuse(mb.ply_binary_lie(10**9), "PLY declares 1000000000 faces")
    _refuse(mb.ply_binary_lie(1000), "declares 3 vertex and 1000 face rows, which take 13036 "
            "bytes .*, but the file holds 49 after its header")


@pytest.mark.parametrize("encoding", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_polygons_count_their_triangles(no_parser, encoding):
    # two faces of 1,000 corners: 1,996 triangles over a limit of 1,000
    corners = np.arange(1000) % 3
    head = (f"ply\nformat {encoding} 1.0\nelement vertex 3\nproperty float x\nproperty float "
            "y\nproperty float z\nelement face 2\nproperty list ushort int vertex_indices\n"
            "end_header\n").encode()
    if encoding == "ascii":
        row = ("1000 " + " ".join(map(str, corners)) + "\n").encode()
        body = b"0 0 0\n1 0 0\n0 1 0\n" + 2 * row
    else:
        o = "<" if encoding == "binary_little_endian" else ">"
        row = struct.pack(f"{o}H", 1000) + corners.astype(f"{o}i4").tobytes()
        body = np.eye(3, dtype=f"{o}f4").tobytes() + 2 * row
    _refuse((head + body, "ply"), "PLY faces triangulate to 1996 faces, more than the limit of "
            "1000", max_faces=1000)


def test_ply_header_lists_elements_and_their_properties():
    data, _ = mb.ply_binary_lie(7)
    header = parse_ply_header(data, "x")
    assert header.encoding == "binary_little_endian"
    assert [(e.name, e.count) for e in header.elements] == [("vertex", 3), ("face", 7)]
    assert [(p.name, p.item, p.count) for e in header.elements for p in e.properties] == [
        ("x", "f", ""), ("y", "f", ""), ("z", "f", ""), ("vertex_indices", "i", "B")]
    assert data[header.body_start:header.body_start + 4] == np.float32(0).tobytes()


def test_stl_count_lie_is_refused(no_parser):
    _refuse(mb.stl_lie(10**9), "its binary header declares 1000000000 triangles, which take "
            "50000000084 bytes, but the file has 134")
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(file_type="stl")
    _refuse((box, "stl"), "binary STL declares 12 faces, more than the limit of 10", max_faces=10)
    ascii_box = trimesh.exchange.stl.export_stl_ascii(trimesh.creation.box()).encode()
    _refuse((ascii_box, "stl"), "ascii STL declares 12 faces", max_faces=10)


def test_obj_huge_face_count_is_refused(no_parser):
    _refuse(mb.obj_faces(600_000), "OBJ declares 600000 faces, more than the limit of 500000")
    message = _refuse(mb.obj_polygon(3000), "OBJ polygons triangulate to more than 1000 faces",
                      max_faces=1000)
    assert message.endswith("; decimate it first")


def test_obj_polygons_count_their_triangles():
    data, _ = mb.obj_polygon(6)  # f 1 2 3 1 2 3: four triangles
    m = load_mesh_bytes(data, "obj", limits=ImportLimits(max_faces=4))
    assert m.report[:2] == ("removed 2 degenerate faces", "removed 1 duplicate face")
    with pytest.raises(MeshImportError, match="triangulate to more than 3 faces"):
        load_mesh_bytes(data, "obj", limits=ImportLimits(max_faces=3))


def test_off_count_lie_is_refused(no_parser):
    _refuse(mb.off_lie(10**9), "OFF declares 1000000000 faces")
    data, _ = mb.off_lie(1)
    polygon = data.replace(b"3 0 1 2", b"5000" + b" 0 1 2" * 1667)
    _refuse((polygon, "off"), "OFF faces triangulate to 4998 faces", max_faces=1000)
    _refuse(mb.off_lie(1000), r"OFF header declares 3 vertices and 1000 faces \(1003 lines\) "
            "but the file holds only 6 lines")


def test_declared_vertices_are_bounded_by_the_face_limit(no_parser):
    data, _ = mb.ply_binary_lie(1)
    data = data.replace(b"element vertex 3", b"element vertex 31")
    _refuse((data, "ply"), "PLY declares 31 vertices, more than the 30 that 10 faces can use",
            max_faces=10)


def test_read_mesh_checks_the_claims_too(no_parser, tmp_path):
    path = tmp_path / "bomb.glb"
    path.write_bytes(mb.glb_instancing(400)[0])
    with pytest.raises(MeshImportError, match="places 512000 faces"):
        read_mesh(path)


def test_honest_files_pass_the_census_unchanged():
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    ascii_ply = box.export(file_type="ply", encoding="ascii")
    for file_type, data in [(t, box.export(file_type=t)) for t in ("ply", "stl", "obj", "off",
                                                                    "glb")] + [("ply", ascii_ply)]:
        data = data.encode() if isinstance(data, str) else data
        assert check_claims(data, file_type, ImportLimits(max_faces=12), "box") == data
