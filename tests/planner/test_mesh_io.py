"""Tests for planner.mesh_io: import, repair, rejection and the store PLY."""

from __future__ import annotations

import hashlib
import struct

import numpy as np
import pytest
import trimesh

from planner.mesh_io import (
    UNIT_SCALE,
    ImportedMesh,
    ImportLimits,
    MeshImportError,
    load_mesh,
    load_mesh_bytes,
    mesh_from_ply_bytes,
    mesh_to_ply_bytes,
    read_mesh,
)

BOX_EXTENTS = (0.1, 0.2, 0.3)  # metres


def _box() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=BOX_EXTENTS)


def _sphere() -> trimesh.Trimesh:
    """Icosphere of radius 5 cm: 642 vertices, 1280 faces."""
    return trimesh.creation.icosphere(subdivisions=3, radius=0.05)


def _dirty_box() -> tuple[np.ndarray, np.ndarray]:
    """A box with one vertex per face corner (36), a zero-area face and a repeated face."""
    box = _box()
    corners = box.triangles.reshape(-1, 3)
    a, b = box.vertices[0], box.vertices[1]
    vertices = np.vstack([corners, [a, a, b]])
    faces = np.vstack([np.arange(36).reshape(12, 3), [[36, 37, 38]], [[0, 1, 2]]])
    return vertices, faces


def _raw(vertices, faces) -> trimesh.Trimesh:
    """A mesh exactly as given (trimesh must not merge or fix anything)."""
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _export(mesh: trimesh.Trimesh, file_type: str) -> bytes:
    data = mesh.export(file_type=file_type)
    return data.encode() if isinstance(data, str) else data


def _write(tmp_path, name: str, data: bytes):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _volume(m: ImportedMesh) -> float:
    return float(_raw(m.vertices, m.faces).volume)


def _reject(match: str, path_or_data, file_type: str | None = None, **kwargs) -> str:
    """Assert that import fails with a one-line message matching ``match``."""
    with pytest.raises(MeshImportError, match=match) as info:
        if file_type is None:
            load_mesh(path_or_data, **kwargs)
        else:
            load_mesh_bytes(path_or_data, file_type, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    return message


# ----------------------------------------------------------------------------
# good inputs
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("file_type", ["obj", "stl", "stl_ascii", "ply", "off", "glb"])
def test_box_loads_in_every_format(tmp_path, file_type):
    box = _box()
    if file_type == "stl_ascii":
        data = trimesh.exchange.stl.export_stl_ascii(box).encode()
        assert data.startswith(b"solid")
        ext = "stl"
    else:
        data = _export(box, file_type)
        ext = file_type
    path = _write(tmp_path, f"box.{ext}", data)
    m = load_mesh(path)

    assert m.source_format == ext
    assert m.vertices.shape == (8, 3) and m.vertices.dtype == np.float64
    assert m.faces.shape == (12, 3) and m.faces.dtype == np.int64
    assert m.watertight
    np.testing.assert_allclose(np.ptp(m.vertices, axis=0), BOX_EXTENTS)
    assert _volume(m) == pytest.approx(0.1 * 0.2 * 0.3)
    assert m.sha256 == hashlib.sha256(data).hexdigest()
    # STL stores three vertices per triangle: 36 become 8
    assert ("merged 28 duplicate vertices" in m.report) == (ext == "stl")
    assert not any("warning" in line for line in m.report)


def test_icosphere_obj_is_unchanged(tmp_path):
    sphere = _sphere()
    m = load_mesh(_write(tmp_path, "ball.obj", _export(sphere, "obj")))
    assert m.report == ()
    assert m.watertight
    assert m.vertices.shape == (642, 3) and m.faces.shape == (1280, 3)
    np.testing.assert_allclose(m.vertices, sphere.vertices, atol=1e-7)  # OBJ text precision
    assert _volume(m) == pytest.approx(sphere.volume, rel=1e-5)


def test_result_arrays_are_read_only(tmp_path):
    m = load_mesh(_write(tmp_path, "box.ply", _export(_box(), "ply")))
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0
    with pytest.raises(ValueError):
        m.faces[0, 0] = 1


def test_duplicate_vertices_degenerate_and_duplicate_faces_are_repaired(tmp_path):
    vertices, faces = _dirty_box()
    path = _write(tmp_path, "dirty.ply", _export(_raw(vertices, faces), "ply"))
    m = load_mesh(path)

    assert m.report == (
        "merged 31 duplicate vertices",
        "removed 1 degenerate face",
        "removed 1 duplicate face",
    )
    assert m.vertices.shape == (8, 3) and m.faces.shape == (12, 3)
    assert m.watertight
    assert _volume(m) == pytest.approx(0.006)


def test_unreferenced_vertices_are_dropped(tmp_path):
    box = _box()
    vertices = np.vstack([box.vertices, [[5.0, 5.0, 5.0]]])  # a stray far-away point
    m = load_mesh(_write(tmp_path, "stray.off", _export(_raw(vertices, box.faces), "off")))
    assert m.report == ("removed 1 vertex not used by any face",)
    np.testing.assert_allclose(np.ptp(m.vertices, axis=0), BOX_EXTENTS)


def test_inconsistent_winding_is_fixed(tmp_path):
    sphere = _sphere()
    faces = sphere.faces.copy()
    faces[::5] = faces[::5, ::-1]  # 256 faces wound the wrong way
    m = load_mesh(_write(tmp_path, "patchy.ply", _export(_raw(sphere.vertices, faces), "ply")))
    assert m.report == ("flipped winding of 256 inconsistent faces to face outward",)
    np.testing.assert_array_equal(m.faces, sphere.faces)
    assert _volume(m) == pytest.approx(sphere.volume)


def test_inside_out_mesh_is_inverted(tmp_path):
    sphere = _sphere()
    inverted = _raw(sphere.vertices, sphere.faces[:, ::-1])
    assert inverted.volume < 0
    m = load_mesh(_write(tmp_path, "inside_out.stl", _export(inverted, "stl")))
    assert "flipped winding of all 1280 faces to face outward" in m.report
    assert _volume(m) == pytest.approx(sphere.volume, rel=1e-6)


def test_small_hole_is_filled(tmp_path):
    box = _box()
    path = _write(tmp_path, "holey.obj", _export(_raw(box.vertices, box.faces[1:]), "obj"))
    m = load_mesh(path)
    assert m.report == ("filled 1 hole (1 face added)",)
    assert m.watertight and m.faces.shape == (12, 3)
    assert _volume(m) == pytest.approx(0.006)


def _open_sphere() -> trimesh.Trimesh:
    """The icosphere without the fan around vertex 0: a pentagonal hole."""
    sphere = _sphere()
    keep = ~np.any(sphere.faces == 0, axis=1)
    assert np.count_nonzero(~keep) == 5
    mesh = _raw(sphere.vertices, sphere.faces[keep])
    mesh.remove_unreferenced_vertices()
    return mesh


def test_large_hole_stays_open_with_warning(tmp_path):
    m = load_mesh(_write(tmp_path, "open.ply", _export(_open_sphere(), "ply")))
    assert not m.watertight
    assert m.faces.shape == (1275, 3)
    assert m.report == (
        "warning: mesh is not watertight after repair (1 open hole larger than a quad); "
        "later stages treat it as an open surface",
    )


def test_inside_out_open_mesh_is_inverted(tmp_path):
    good = _open_sphere()
    flipped = _raw(good.vertices, good.faces[:, ::-1])
    m = load_mesh(_write(tmp_path, "open_inv.ply", _export(flipped, "ply")))
    assert m.report[0].startswith("flipped winding of all 1275 faces to face outward; open mesh")
    np.testing.assert_array_equal(m.faces, good.faces)
    # outward: every face normal points away from the sphere's centre
    normals = _raw(m.vertices, m.faces).face_normals
    centres = m.vertices[m.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", normals, centres) > 0)


@pytest.mark.parametrize("units", ["mm", "cm", "m"])
def test_units_are_converted_to_metres(tmp_path, units):
    box = _box()
    scaled = _raw(box.vertices / UNIT_SCALE[units], box.faces)  # file in `units`
    m = load_mesh(_write(tmp_path, f"box_{units}.stl", _export(scaled, "stl")), units=units)
    np.testing.assert_allclose(np.ptp(m.vertices, axis=0), BOX_EXTENTS, rtol=1e-6)
    assert ("scaled from mm to metres (x0.001)" in m.report) == (units == "mm")


def test_glb_scene_is_concatenated_with_transforms(tmp_path):
    box = _box()
    T_world_geom = trimesh.transformations.rotation_matrix(0.5, [0, 0, 1], point=[0.1, 0, 0])
    T_world_geom[:3, 3] += [1.0, 2.0, 0.5]
    local = trimesh.transform_points(box.vertices, np.linalg.inv(T_world_geom))
    scene = trimesh.Scene()
    # the two halves of the box's surface as separate geometries under one transform
    for k, half in enumerate((box.faces[:6], box.faces[6:])):
        scene.add_geometry(_raw(local, half), node_name=f"half{k}", transform=T_world_geom)
    m = load_mesh_bytes(_export(scene, "glb"), "glb")

    assert m.report[0] == "concatenated 2 meshes of the scene (transforms applied)"
    assert m.watertight and m.faces.shape == (12, 3)
    np.testing.assert_allclose(
        np.sort(m.vertices, axis=0), np.sort(box.vertices, axis=0), atol=1e-6
    )  # float32 in GLB


def test_keep_largest_body(tmp_path):
    big = _box()
    small = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    small.apply_translation([1.0, 0.0, 0.0])
    both = trimesh.util.concatenate([small, big])
    m = load_mesh(_write(tmp_path, "two.off", _export(both, "off")), keep_largest=True)
    assert m.report[0].startswith("kept the largest of 2 disconnected bodies")
    assert m.report[0].endswith("dropped 12 faces")
    assert m.faces.shape == (12, 3) and m.watertight
    np.testing.assert_allclose(m.vertices.min(axis=0), -np.array(BOX_EXTENTS) / 2)


def test_content_wins_over_a_wrong_extension(tmp_path):
    m = load_mesh(_write(tmp_path, "really_a_ply.stl", _export(_box(), "ply")))
    assert m.source_format == "ply"
    assert m.report == ("file is named .stl but its content is PLY; read it as PLY",)


def test_load_mesh_bytes_accepts_dotted_type():
    m = load_mesh_bytes(_export(_box(), "off"), ".OFF", name="box.off")
    assert m.source_format == "off" and m.watertight


# ----------------------------------------------------------------------------
# rejections: one line each, saying what is wrong
# ----------------------------------------------------------------------------


def test_missing_file(tmp_path):
    _reject("nope.obj: not found", tmp_path / "nope.obj")


def test_directory(tmp_path):
    _reject("is a directory", tmp_path)


def test_empty_file(tmp_path):
    _reject("empty file", _write(tmp_path, "empty.stl", b""))


def test_file_too_big(tmp_path):
    path = _write(tmp_path, "box.ply", _export(_box(), "ply"))
    _reject("more than the limit .*max_file_bytes", path, limits=ImportLimits(max_file_bytes=100))


def test_point_cloud_has_no_faces(tmp_path):
    cloud = trimesh.PointCloud(np.random.default_rng(0).random((50, 3)))
    _reject("no faces: .*50 points", _write(tmp_path, "cloud.ply", _export(cloud, "ply")))


def test_obj_without_faces(tmp_path):
    _reject("no faces", _write(tmp_path, "pts.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"))


def test_all_faces_degenerate(tmp_path):
    obj = b"v 0 0 0\nv 0.1 0 0\nv 0.2 0 0\nf 1 2 3\n"  # collinear
    _reject("all 1 faces are degenerate", _write(tmp_path, "line.obj", obj))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates(tmp_path, bad):
    box = _box()
    vertices = box.vertices.copy()
    vertices[3, 1] = bad
    data = mesh_to_ply_bytes(vertices, box.faces)  # binary PLY keeps NaN/inf exactly
    _reject("NaN or infinite coordinates in 1 vertex", _write(tmp_path, "nan.ply", data))


def test_nan_in_obj_text(tmp_path):
    obj = b"v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    _reject("NaN or infinite", _write(tmp_path, "nan.obj", obj))


def test_separate_shells_are_kept_as_bodies_of_one_object(tmp_path):
    a = _box()
    b = _box()
    b.apply_translation([0.5, 0.0, 0.0])
    c = _sphere()
    c.apply_translation([0.0, 0.5, 0.0])
    path = _write(tmp_path, "three.stl", _export(trimesh.util.concatenate([a, b, c]), "stl"))
    m = load_mesh(path)
    assert m.report[-1] == "kept 3 shells that touch no other as 3 separate bodies"
    assert m.faces.shape == (12 + 12 + 1280, 3) and m.watertight
    assert _volume(m) == pytest.approx(2 * 0.006 + _sphere().volume, rel=1e-6)
    assert len(_raw(m.vertices, m.faces).split(only_watertight=False)) == 3


def test_too_many_shells_names_keep_largest(tmp_path):
    balls = []
    for k in range(5):
        ball = trimesh.creation.icosphere(subdivisions=1, radius=0.02)
        ball.apply_translation([0.1 * k, 0.0, 0.0])
        balls.append(ball)
    path = _write(tmp_path, "balls.ply", _export(trimesh.util.concatenate(balls), "ply"))
    message = _reject("5 separate shells, more than the limit of 4", path,
                      limits=ImportLimits(max_shells=4))
    assert message.endswith("use keep_largest=True (keeps only the largest, 20.0% of the "
                            "surface area)")
    m = load_mesh(path, limits=ImportLimits(max_shells=4), keep_largest=True)
    assert m.faces.shape == (80, 3)


def test_too_big_suggests_mm(tmp_path):
    # a 320 mm hammer-sized box whose file is in mm, read as metres
    box = trimesh.creation.box(extents=(30.0, 40.0, 320.0))
    path = _write(tmp_path, "hammer.stl", _export(box, "stl"))
    message = _reject(r"320 m across read as m, more than the accepted 3 m", path)
    assert message.endswith("wrong units? try units='mm' (0.32 m)")


def test_too_small_suggests_m(tmp_path):
    # a 0.3 m object read as mm would be 0.3 mm
    box = trimesh.creation.box(extents=(0.03, 0.04, 0.3))
    path = _write(tmp_path, "tiny.obj", _export(box, "obj"))
    message = _reject(r"0\.3 mm across read as mm, less than the accepted 5 mm", path, units="mm")
    assert message.endswith("wrong units? try units='m' (0.3 m)")


def test_extent_bounds_are_configurable(tmp_path):
    path = _write(tmp_path, "box.ply", _export(_box(), "ply"))
    _reject("more than the accepted 0.2 m", path, limits=ImportLimits(max_extent_m=0.2))
    assert load_mesh(path, limits=ImportLimits(max_extent_m=0.3)).watertight


def test_too_many_faces(tmp_path):
    path = _write(tmp_path, "ball.ply", _export(_sphere(), "ply"))
    _reject("1280 faces, more than the limit of 1000", path, limits=ImportLimits(max_faces=1000))


def test_text_garbage_named_ply(tmp_path):
    path = _write(tmp_path, "garbage.ply", b"this is not a mesh\njust some notes\n")
    _reject("garbage.ply: not a readable PLY file: content is text", path)


def test_jpeg_named_stl(tmp_path):
    jpeg = b"\xff\xd8\xff\xe0\x00\x10JFIF\x00" + bytes(range(256)) * 4
    _reject(
        "photo.stl: not a readable STL file: content is a JPEG image",
        _write(tmp_path, "photo.stl", jpeg),
    )


def test_truncated_binary_stl(tmp_path):
    data = _export(_box(), "stl")
    assert len(data) == 84 + 50 * 12
    _reject("truncated", _write(tmp_path, "cut.stl", data[:-30]))


def test_corrupt_ply_body(tmp_path):
    data = _export(_sphere(), "ply")
    _reject("PLY header declares 642 vertex and 1280 face rows, which take 24344 bytes .*, but "
            "the file holds 12064 after its header",
            _write(tmp_path, "cut.ply", data[: len(data) // 2]))


def test_each_interface_words_the_remedies_its_own_way(tmp_path):
    box = trimesh.creation.box(extents=(30.0, 40.0, 320.0))  # millimetres, read as metres
    path = _write(tmp_path, "hammer.stl", _export(box, "stl"))
    with pytest.raises(MeshImportError) as info:
        load_mesh(path)
    problem = "hammer.stl: mesh is 320 m across read as m, more than the accepted 3 m"
    cli = info.value.reworded({"units": "--units {value}"})
    assert str(cli) == f"{problem}; wrong units? try --units mm (0.32 m)"
    assert isinstance(cli, MeshImportError) and cli.problem == problem
    # an interface that cannot set the units gets the advice without it
    assert str(info.value.reworded({})) == f"{problem}; check the file's units"


def test_unknown_extension(tmp_path):
    message = _reject(r"unsupported file type '\.xyz'", _write(tmp_path, "a.xyz", b"1 2 3\n"))
    assert ".obj .stl .ply .off .glb" in message


def test_unknown_extension_with_mesh_content_hints_rename(tmp_path):
    _reject("rename it to .ply", _write(tmp_path, "mesh.dat", _export(_box(), "ply")))


def test_require_watertight(tmp_path):
    path = _write(tmp_path, "open.ply", _export(_open_sphere(), "ply"))
    _reject("not watertight after repair .*1 open hole", path, require_watertight=True)


def test_unknown_units(tmp_path):
    path = _write(tmp_path, "box.ply", _export(_box(), "ply"))
    _reject("unknown units 'inch'", path, units="inch")


def test_bytes_rejections_name_the_upload():
    _reject("^upload: empty file", b"", "stl")
    _reject("^part.ply: not a readable PLY", b"hello\n", "ply", name="part.ply")


# ----------------------------------------------------------------------------
# store PLY
# ----------------------------------------------------------------------------


def test_ply_round_trip_is_exact():
    rng = np.random.default_rng(7)
    vertices = rng.normal(size=(500, 3)) * np.array([1e-3, 1.0, 1e3])  # full float64 mantissas
    faces = rng.integers(0, 500, size=(900, 3))  # arbitrary order, even repeats
    data = mesh_to_ply_bytes(vertices, faces)
    v, f = mesh_from_ply_bytes(data)
    assert v.dtype == np.float64 and f.dtype == np.int64
    np.testing.assert_array_equal(v, vertices)
    np.testing.assert_array_equal(f, faces)


def test_ply_store_is_readable_by_trimesh():
    sphere = _sphere()
    order = np.random.default_rng(1).permutation(len(sphere.faces))
    data = mesh_to_ply_bytes(sphere.vertices, sphere.faces[order])
    other = trimesh.load_mesh(trimesh.util.wrap_as_stream(data), file_type="ply", process=False)
    np.testing.assert_array_equal(other.vertices, sphere.vertices)
    np.testing.assert_array_equal(other.faces, sphere.faces[order])


def test_imported_mesh_survives_the_store(tmp_path):
    m = load_mesh(_write(tmp_path, "ball.stl", _export(_sphere(), "stl")))
    v, f = mesh_from_ply_bytes(mesh_to_ply_bytes(m.vertices, m.faces))
    np.testing.assert_array_equal(v, m.vertices)
    np.testing.assert_array_equal(f, m.faces)


def test_ply_empty_mesh_round_trip():
    v, f = mesh_from_ply_bytes(mesh_to_ply_bytes(np.zeros((0, 3)), np.zeros((0, 3), int)))
    assert v.shape == (0, 3) and f.shape == (0, 3)


def test_ply_store_rejects_other_layouts():
    with pytest.raises(ValueError, match="not a partgrasp store PLY"):
        mesh_from_ply_bytes(_export(_box(), "ply"))  # trimesh's own layout (float32)
    data = mesh_to_ply_bytes(_box().vertices, _box().faces)
    with pytest.raises(ValueError, match="truncated"):
        mesh_from_ply_bytes(data[:-1])
    with pytest.raises(ValueError, match="indices"):
        mesh_to_ply_bytes(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        mesh_to_ply_bytes(np.zeros((3, 2)), np.array([[0, 1, 2]]))


def test_store_header_counts_match():
    data = mesh_to_ply_bytes(_box().vertices, _box().faces)
    header, body = data.split(b"end_header\n", 1)
    assert b"element vertex 8\n" in header and b"element face 12\n" in header
    assert len(body) == 8 * 24 + 12 * 13
    assert struct.unpack_from("<B3i", body, 8 * 24) == (3, *_box().faces[0])


def test_read_mesh_keeps_every_face_in_file_order(tmp_path):
    """Per-face outputs (segment MESH --json) must index the file's own faces."""
    vertices, faces = _dirty_box()
    path = _write(tmp_path, "dirty.ply", _export(_raw(vertices, faces), "ply"))

    m = read_mesh(path, units="mm")

    np.testing.assert_array_equal(m.faces, faces)
    np.testing.assert_allclose(m.vertices, vertices * 1e-3)
    assert not m.watertight  # unmerged corners: open until repaired


def test_read_mesh_still_rejects_unreadable_files(tmp_path):
    path = _write(tmp_path, "bad.ply", b"this is not a mesh at all\n" * 10)
    with pytest.raises(MeshImportError):
        read_mesh(path)
