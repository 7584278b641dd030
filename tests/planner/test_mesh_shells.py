"""Meshes of several shells: united where they overlap or touch, kept apart otherwise, named."""

from __future__ import annotations

from pathlib import Path

import manifold3d as mf
import numpy as np
import pybullet_data
import pytest
import trimesh

from planner import mesh_shells
from planner.mesh_io import ImportLimits, MeshImportError, load_mesh, load_mesh_bytes
from planner.part_mapping import map_segments_to_parts
from planner.segmentation import segment_mesh

# a mug: a cup of outer radius R_OUT with a wall down to R_IN, and a handle, half a torus of
# tube radius R_TUBE bent towards +x, whose ends (discs in the plane x = X_END) lie in the wall
R_OUT, R_IN, HEIGHT, FLOOR = 0.04, 0.036, 0.1, 0.006
R_BEND, R_TUBE, X_END, Z_MID = 0.025, 0.005, 0.038, 0.05
PYBULLET_MUG = Path(pybullet_data.getDataPath()) / "objects" / "mug.obj"


def _trimesh(solid: mf.Manifold) -> trimesh.Trimesh:
    mesh = solid.to_mesh64()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts),
                           process=False)


def _cup() -> mf.Manifold:
    cavity = mf.Manifold.cylinder(HEIGHT, R_IN, R_IN, 48).translate((0, 0, FLOOR))
    return mf.Manifold.cylinder(HEIGHT, R_OUT, R_OUT, 48) - cavity


def _handle_solid() -> mf.Manifold:
    """The handle as revolved by manifold3d, about z, before it is turned into place."""
    return mf.Manifold.revolve(mf.CrossSection.circle(R_TUBE, 16).translate((R_BEND, 0)), 24,
                               180.0)


def _handle(*, open_ends: bool = False) -> trimesh.Trimesh:
    ring = _trimesh(_handle_solid())
    # (x, y, z) -> (y, z, x), a rotation: the half ring bulges to +x, its end discs at x = X_END
    vertices = ring.vertices[:, [1, 2, 0]] + [X_END, 0.0, Z_MID]
    faces = ring.faces
    if open_ends:  # drop the end discs: an open tube whose ends are sunk into the wall
        faces = faces[~np.all(np.abs(vertices[faces][:, :, 0] - X_END) < 1e-9, axis=1)]
    return trimesh.Trimesh(vertices, faces, process=False)


def _obj(*meshes: trimesh.Trimesh) -> bytes:
    return trimesh.util.concatenate(list(meshes)).export(file_type="obj").encode()


def _raw(m) -> trimesh.Trimesh:
    return trimesh.Trimesh(m.vertices, m.faces, process=False)


def _names(m) -> np.ndarray:
    """Part name of every face after SDF segmentation and part mapping (mug category)."""
    seg = segment_mesh(m.vertices, m.faces)
    mapping = map_segments_to_parts(m.vertices, m.faces, seg, "mug")
    return np.array([mapping[s] for s in seg.segment], dtype=object)


def test_cap_loops_closes_an_open_box():
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    top = np.all(box.vertices[box.faces][:, :, 2] > 0.1, axis=1)
    assert top.sum() == 2
    centres, caps = mesh_shells.cap_loops(box.vertices, box.faces[~top])
    np.testing.assert_allclose(centres, [[0.0, 0.0, 0.15]])
    assert caps.shape == (4, 3) and np.all(caps[:, 2] == 8)
    closed = trimesh.Trimesh(np.vstack([box.vertices, centres]),
                             np.vstack([box.faces[~top], caps]), process=False)
    assert closed.is_watertight and closed.is_winding_consistent
    assert closed.volume == pytest.approx(0.006)
    # a closed shell needs no caps
    centres, caps = mesh_shells.cap_loops(box.vertices, box.faces)
    assert centres.shape == (0, 3) and caps.shape == (0, 3)


@pytest.mark.parametrize("open_ends", [False, True], ids=["closed handle", "open handle"])
def test_two_shell_mug_keeps_its_handle_and_both_parts_are_named(open_ends):
    cup = _trimesh(_cup())
    m = load_mesh_bytes(_obj(cup, _handle(open_ends=open_ends)), "obj", name="mug.obj")

    closed = " (after closing the open ends of 1 shell inside the other shells)"
    assert m.report[-1] == "united 2 overlapping or touching shells into 1 body" + (
        closed if open_ends else "")
    assert m.watertight
    assert len(_raw(m).split(only_watertight=False)) == 1
    # the union's volume: the cup plus the handle less the part of it inside the wall
    handle = mf.Manifold(mf.Mesh64(vert_properties=np.ascontiguousarray(_handle().vertices),
                                   tri_verts=np.ascontiguousarray(_handle().faces, np.uint64)))
    assert _raw(m).volume == pytest.approx((_cup() + handle).volume(), rel=1e-6)  # OBJ text
    assert _raw(m).volume > cup.volume + 0.5 * handle.volume()

    names = _names(m)
    radius = np.hypot(*m.vertices[m.faces].mean(axis=1)[:, :2].T)
    assert np.all(names[radius > 1.02 * R_OUT] == "handle")  # the handle outside the wall
    assert np.all(names[radius < R_OUT - 1e-6] == "body")  # the cup's inside and bottom


def test_the_face_limit_applies_to_the_united_mesh():
    cup = _trimesh(_cup())
    data = _obj(cup, _handle())
    n_in = len(cup.faces) + len(_handle().faces)
    n_out = load_mesh_bytes(data, "obj").faces.shape[0]
    assert n_out > n_in  # the union cuts faces where the handle enters the wall
    with pytest.raises(MeshImportError, match=f"mesh has {n_out} faces once its shells are "
                       f"united, more than the limit of {n_in}"):
        load_mesh_bytes(data, "obj", limits=ImportLimits(max_faces=n_in))


def test_touching_boxes_are_united_into_one_body():
    a = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    b.apply_translation([0.075, 0.0, 0.0])  # b's -x face lies in a's +x face
    m = load_mesh_bytes(_obj(a, b), "obj")
    assert m.report[-1] == "united 2 overlapping or touching shells into 1 body"
    assert m.watertight and len(_raw(m).split(only_watertight=False)) == 1
    assert _raw(m).volume == pytest.approx(0.1**3 + 0.05**3)
    np.testing.assert_allclose(np.ptp(m.vertices, axis=0), [0.15, 0.1, 0.1])


def test_separate_shells_stay_one_object_face_for_face():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.2))
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    ball.apply_translation([0.3, 0.0, 0.0])
    m = load_mesh_bytes(_obj(box, ball), "obj")
    assert m.report == ("kept 2 shells that touch no other as 2 separate bodies",)
    assert m.faces.shape == (12 + 1280, 3) and m.watertight
    # face for face: the ball's faces are the file's, in its order
    np.testing.assert_allclose(m.vertices[m.faces[12:]], ball.vertices[ball.faces], atol=1e-7)
    # segmentation runs over both bodies and no segment spans the two
    seg = segment_mesh(m.vertices, m.faces)
    assert set(seg.segment[:12]).isdisjoint(seg.segment[12:])


def test_debris_shells_are_dropped_with_a_note():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.2))
    speck = trimesh.creation.box(extents=(0.002, 0.002, 0.002))  # 0.24 cm^2 of 1000 cm^2
    speck.apply_translation([0.3, 0.0, 0.0])
    m = load_mesh_bytes(_obj(box, speck), "obj")
    assert m.report == ("dropped 1 debris shell below 0.1% of the surface area each "
                        "(0.024% in all, 12 faces)",)
    assert m.faces.shape == (12, 3)
    np.testing.assert_allclose(np.ptp(m.vertices, axis=0), [0.1, 0.1, 0.2])


def test_a_shell_inside_another_is_removed():
    outer = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    inner = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    m = load_mesh_bytes(_obj(outer, inner), "obj")
    assert "removed 1 shell lying wholly inside another" in m.report
    assert _raw(m).volume == pytest.approx(0.008)


def test_an_open_shell_whose_caps_would_show_is_kept_as_it_is():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    bowl = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    bowl.update_faces(bowl.triangles_center[:, 2] < 0)  # the lower half: open at the top
    bowl.remove_unreferenced_vertices()
    bowl.apply_translation([0.0, 0.0, 0.07])  # its bottom dips into the box, its rim is above
    m = load_mesh_bytes(_obj(box, bowl), "obj")
    assert ("kept 1 open shell as it is: closing the open ends would add surface outside the "
            "other shells") in m.report
    assert m.faces.shape == (12 + len(bowl.faces), 3) and not m.watertight


def test_pybullet_mug_obj_imports_with_its_handle_and_both_parts_named():
    """The handle is an open tube whose ends lie in the cup's wall: closed, then united."""
    m = load_mesh(PYBULLET_MUG)
    assert m.report == ("united 2 overlapping or touching shells into 1 body (after closing "
                        "the open ends of 1 shell inside the other shells)",)
    assert m.watertight and len(_raw(m).split(only_watertight=False)) == 1
    assert _raw(m).euler_number == 0  # one hole, through the handle

    names = _names(m)
    centres = m.vertices[m.faces].mean(axis=1)
    assert set(names) == {"body", "handle"}
    assert np.all(names[centres[:, 1] > 0.045] == "handle")  # its handle points to +y
    assert np.all(names[np.hypot(centres[:, 0], centres[:, 1]) < 0.035] == "body")
