"""Matching perceived segments to category parts on rendered clouds of generated objects."""

import numpy as np
import pytest

from planner import matching, perception
from planner.dataset import generate_object
from planner.grasp_planner import part_frame

EYE = np.array([1.0, 0.2, 0.55])
TRAIN = 5  # training meshes per category (data-set seed 0)
NOVEL_SEED = 424242  # objects of this data-set seed were never used for statistics


def rest_pose(obj, yaw: float, xy=(0.55, 0.0)) -> np.ndarray:
    """``T_world_obj``: standing if the object can stand, else its most stable side."""
    import trimesh

    if matching.stands_upright(obj.vertices, obj.faces):
        T = np.eye(4)
    else:
        poses, prob = trimesh.Trimesh(obj.vertices, obj.faces).compute_stable_poses(n_samples=1)
        T = poses[int(np.argmax(prob))]
    Rz = np.eye(4)
    Rz[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T = Rz @ T
    w = obj.vertices @ T[:3, :3].T + T[:3, 3]
    T[:2, 3] += np.asarray(xy) - (w[:, :2].max(axis=0) + w[:, :2].min(axis=0)) / 2
    T[2, 3] -= w[:, 2].min()
    return T


def render_cloud(vertices, faces, T_world_obj, *, eye=EYE, target=(0.55, 0.0, 0.0),
                 size=(320, 240), fov_deg=40.0, noise=0.0015, seed=0) -> np.ndarray:
    """A depth camera's cloud of one mesh on a table (z = 0), robot frame, by ray casting.

    Returns (N, 3) float64: the visible object points and the table points within
    0.4 m of the target, each moved by Gaussian noise along its ray.
    """
    import trimesh

    rng = np.random.default_rng(seed)
    w = np.asarray(vertices) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    mesh = trimesh.Trimesh(w, faces, process=False)
    fwd = np.asarray(target) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    W, H = size
    t = np.tan(np.radians(fov_deg) / 2)
    u, v = np.meshgrid(np.linspace(-t, t, W), np.linspace(-t * H / W, t * H / W, H))
    dirs = fwd + u.reshape(-1, 1) * right + v.reshape(-1, 1) * up
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.tile(eye, (len(dirs), 1))
    loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    miss = np.ones(len(dirs), dtype=bool)
    miss[ray] = False
    down = miss & (dirs[:, 2] < -1e-3)
    table = eye + dirs[down] * (-eye[2] / dirs[down, 2])[:, None]
    table = table[np.linalg.norm(table[:, :2] - np.asarray(target)[:2], axis=1) < 0.4]
    pts = np.concatenate([loc, table])
    ray_dir = pts - eye
    ray_dir /= np.linalg.norm(ray_dir, axis=1, keepdims=True)
    return pts + ray_dir * rng.normal(0, noise, (len(pts), 1))


def _stats(category: str) -> matching.CategoryStats:
    objs = [generate_object(category, i, 0, resolution=32) for i in range(TRAIN)]
    return matching.learn_statistics(
        category, [(o.vertices, o.faces, o.face_part, o.part_names) for o in objs])


@pytest.fixture(scope="module")
def hammer_stats():
    return _stats("hammer")


def _perceive(obj, T):
    cloud = render_cloud(obj.vertices, obj.faces, T)
    scene = perception.perceive(cloud, viewpoint=EYE, up_hint=np.array([0.0, 0.0, 1.0]))
    assert len(scene.objects) == 1
    return scene


def test_hammer_statistics_describe_head_and_handle(hammer_stats):
    s = hammer_stats
    assert s.n_objects == TRAIN and s.x_rule == "spread" and s.x_part == "head"
    head, handle = s.part("head"), s.part("handle")
    t, w = matching.FEATURES.index("t"), matching.FEATURES.index("w")
    assert head.mean[t] > 0.85 and handle.mean[t] < 0.6  # head at the top, handle below
    assert head.mean[w] > 2 * handle.mean[w]  # the head is the wide part
    assert handle.round and not head.round
    assert s.pose_prior["lying"] > 0.8  # a hammer cannot stand on its butt
    assert 0.25 <= s.length_mean <= 0.40
    back = matching.CategoryStats.from_json_dict(s.to_json_dict())
    assert back.part("head").mean.tolist() == head.mean.tolist() and back.x_part == "head"


@pytest.mark.parametrize("index, yaw", [(0, 0.4), (3, -1.9)])
def test_matching_a_novel_hammer_finds_head_and_handle_and_their_frames(hammer_stats, index,
                                                                          yaw):
    obj = generate_object("hammer", index, NOVEL_SEED, resolution=32)
    T = rest_pose(obj, yaw)
    scene = _perceive(obj, T)
    m = matching.match_parts(scene.objects[0], scene.plane, hammer_stats)
    assert m.hypothesis == "lying" and set(m.parts) == {"head", "handle"}
    # the canonical long axis (handle -> head) is found with its direction
    assert np.degrees(np.arccos(m.T_robot_obj[:3, 2] @ T[:3, 2])) < 8.0
    for k, name in enumerate(obj.part_names):
        T_true = T @ part_frame(obj.vertices, obj.faces, np.flatnonzero(obj.face_part == k))
        err = np.linalg.norm(m.parts[name].T_robot_part[:3, 3] - T_true[:3, 3])
        assert err < 0.025, (name, err)
        assert np.allclose(m.parts[name].T_robot_part[:3, :3], m.T_robot_obj[:3, :3])
    # most of the head's true points went to the head
    head_pts = m.parts["head"].points
    local = (head_pts - T[:3, 3]) @ T[:3, :3]
    assert np.mean(local[:, 2] > 0.75 * obj.extents[2]) > 0.8


def test_a_mug_is_not_taken_for_a_hammer(hammer_stats):
    mug = generate_object("mug", 0, NOVEL_SEED, resolution=32)
    scene = _perceive(mug, rest_pose(mug, 0.3))
    with pytest.raises(matching.MatchError, match="does not match category 'hammer'"):
        matching.match_parts(scene.objects[0], scene.plane, hammer_stats)


def test_a_standing_mug_is_matched_standing_with_its_body():
    stats = _stats("mug")
    assert stats.x_rule == "offset" and stats.x_part == "handle"
    assert stats.pose_prior["standing"] > 0.8
    mug = generate_object("mug", 1, NOVEL_SEED, resolution=32)
    T = rest_pose(mug, 2.0)
    scene = _perceive(mug, T)
    m = matching.match_parts(scene.objects[0], scene.plane, stats)
    assert m.hypothesis == "standing" and "body" in m.parts
    assert m.T_robot_obj[:3, 2] @ [0, 0, 1] > 0.99
    T_true = T @ part_frame(mug.vertices, mug.faces, np.flatnonzero(mug.face_part == 0))
    assert np.linalg.norm(m.parts["body"].T_robot_part[:3, 3] - T_true[:3, 3]) < 0.015


def test_learning_needs_two_meshes_with_every_part():
    o = generate_object("hammer", 0, 0, resolution=24)
    with pytest.raises(ValueError, match="two or more"):
        matching.learn_statistics("hammer", [(o.vertices, o.faces, o.face_part, o.part_names)])
    no_head = np.where(o.face_part == 0, 1, o.face_part)
    with pytest.raises(ValueError, match="has part 'head'"):
        matching.learn_statistics("hammer", [(o.vertices, o.faces, no_head, o.part_names)] * 2)


def test_a_flashlight_head_without_a_concavity_is_found_by_the_axis_cut():
    stats = _stats("flashlight")
    head, body = stats.part("head"), stats.part("body")
    assert body.span[1] < head.span[0] + 0.05  # the body ends where the head begins
    obj = generate_object("flashlight", 1, NOVEL_SEED, resolution=32)
    T = rest_pose(obj, -0.6)
    assert abs(T[2, 2]) < 0.1  # lying on its side (index 0 would stand on its lens)
    scene = _perceive(obj, T)
    m = matching.match_parts(scene.objects[0], scene.plane, stats)
    assert set(m.parts) == {"head", "body"}
    # perception saw one convex piece; matching cut it where head and body meet
    assert scene.objects[0].n_segments == 1 and m.segment.max() + 1 == 2
    for k, name in enumerate(obj.part_names):
        T_true = T @ part_frame(obj.vertices, obj.faces, np.flatnonzero(obj.face_part == k))
        assert np.linalg.norm(m.parts[name].T_robot_part[:3, 3] - T_true[:3, 3]) < 0.03
