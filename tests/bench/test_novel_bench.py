"""Known answers for the held-out bench's own inputs (bench/novel.py): poses, primitives, clouds."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bench import novel
from bench.novel_objects import NovelObject


def as_object(mesh: trimesh.Trimesh, category: str, parts: np.ndarray) -> NovelObject:
    return NovelObject(name="t", category=category, vertices=np.asarray(mesh.vertices),
                       faces=np.asarray(mesh.faces), face_parts=parts, source="test", params={})


def test_pose_round_trip_through_the_api_quaternion():
    rng = np.random.default_rng(1)
    for _ in range(20):
        T = np.eye(4)
        T[:3, :3] = novel.random_rotation(rng)
        T[:3, 3] = rng.normal(size=3)
        pose = novel.pose_json(T)
        q = pose["orientation"]
        assert np.linalg.norm([q[k] for k in "xyzw"]) == pytest.approx(1.0)
        assert np.allclose(novel.pose_matrix(pose), T, atol=1e-9)
    # a quarter turn about z is (0, 0, sin 45, cos 45)
    Rz = np.eye(4)
    Rz[:2, :2] = [[0, -1], [1, 0]]
    q = novel.pose_json(Rz)["orientation"]
    assert [q["x"], q["y"], q["z"], q["w"]] == pytest.approx([0, 0, 2**-0.5, 2**-0.5])


def test_a_cylinder_part_is_fitted_as_a_cylinder_and_a_plate_as_a_box():
    cyl = trimesh.creation.cylinder(radius=0.015, height=0.2, sections=64)
    cyl.apply_translation([0.01, 0.0, 0.1])
    p = novel.fit_primitive(cyl.vertices, cyl.faces, np.arange(len(cyl.faces)), "handle")
    assert p["type"] == "cylinder" and p["part"] == "handle"
    assert p["size"][0] == pytest.approx(0.2, rel=0.06)  # 2-98 % span of the length
    assert p["size"][1] == pytest.approx(0.03, rel=0.03)
    assert abs(p["axes"][0]["z"]) == pytest.approx(1.0, abs=1e-3)
    assert [p["centre"][k] for k in "xyz"] == pytest.approx([0.01, 0.0, 0.1], abs=2e-3)
    axes = np.array([[a[k] for k in "xyz"] for a in p["axes"]])
    assert np.linalg.det(axes) == pytest.approx(1.0)  # right-handed, as the API demands
    plate = trimesh.creation.box(extents=[0.1, 0.06, 0.01])
    b = novel.fit_primitive(plate.vertices, plate.faces, np.arange(len(plate.faces)), "head")
    assert b["type"] == "box"
    assert sorted(b["size"]) == pytest.approx([0.01, 0.06, 0.1], rel=0.1)


def test_the_camera_sees_the_table_and_the_top_of_a_box_on_it():
    box = trimesh.creation.box(extents=[0.06, 0.06, 0.1])
    box.apply_translation([0, 0, 0.05])
    obj = as_object(box, "mug", np.full(len(box.faces), "body"))
    rng = np.random.default_rng(0)
    T = novel.rest_pose(obj, rng)
    scene = novel.Scene(depth_noise=0.0)
    pts, eye = novel.render_cloud(obj, T, rng, scene)
    W, H = scene.image_size
    assert len(pts) > 0.95 * W * H  # nearly every ray meets the table square or the box
    on_table = np.abs(pts[:, 2]) < 1e-9
    top = np.abs(pts[:, 2] - 0.1) < 1e-6
    assert on_table.sum() > 0.5 * len(pts) and top.sum() > 100
    assert T[2, 3] == pytest.approx(0.0)  # upright, standing on z = 0
    centre = T[:3, 3] + T[:3, :3] @ [0, 0, 0.05]
    assert np.abs(pts[top][:, :2] - centre[:2]).max() < 0.03 * np.sqrt(2) + 1e-6
    noisy, _ = novel.render_cloud(obj, T, np.random.default_rng(0))
    assert np.std(noisy[np.abs(noisy[:, 2]) < 0.01][:, 2]) == pytest.approx(0.001, rel=0.5)


def test_a_tool_lies_on_a_side_and_a_mug_stands():
    rod = trimesh.creation.box(extents=[0.03, 0.02, 0.25])
    rod.apply_translation([0, 0, 0.125])
    parts = np.full(len(rod.faces), "handle")
    lying = novel.rest_pose(as_object(rod, "hammer", parts), np.random.default_rng(0))
    standing = novel.rest_pose(as_object(rod, "mug", parts), np.random.default_rng(0))
    assert abs(lying[2, 2]) < 1e-6  # the long axis horizontal
    assert standing[2, 2] == pytest.approx(1.0)


def test_a_cloud_answer_is_taken_from_its_chosen_grasp_on():
    answer = {"grasps": [{"rank": 1, "feasible": False}, {"rank": 2, "feasible": True},
                         {"rank": 3, "feasible": True}, {"rank": 4, "feasible": None}],
              "chosen": 3}
    assert [g["rank"] for g in novel.first_grasps(answer, "cloud")] == [3, 2, 4]
    assert [g["rank"] for g in novel.first_grasps(answer, "mesh")] == [1, 2, 3, 4]
    assert novel.first_grasps({"grasps": [], "chosen": None}, "cloud") == []


def test_bad_modes_are_refused_with_exit_2(capsys):
    assert novel.main(["--modes", "mesh,voxels", "--home", "/nonexistent"]) == 2
    assert "--modes" in capsys.readouterr().err
