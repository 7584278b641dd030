"""Forward kinematics of the drawable hand against pybullet and hand-computed poses."""

import numpy as np
import pytest
import trimesh

from planner import hand_mesh, hands
from planner.sim import GraspSim


def test_panda_fingers_slide_along_y_at_known_offsets():
    hand = hands.get_hand("panda")
    q = np.array([0.03, 0.01])
    poses = hand_mesh.link_poses(hand, q)
    # Joint origins at z = 0.0584 in the hand frame, TCP at z = 0.1034.
    np.testing.assert_allclose(poses["panda_leftfinger"][:3, 3], [0, 0.03, 0.0584 - 0.1034],
                               atol=1e-12)
    np.testing.assert_allclose(poses["panda_rightfinger"][:3, 3], [0, -0.01, 0.0584 - 0.1034],
                               atol=1e-12)
    np.testing.assert_allclose(poses["panda_hand"][:3, 3], [0, 0, -0.1034], atol=1e-12)


@pytest.mark.parametrize("name", sorted(hands.BUILTIN_HANDS))
def test_link_poses_match_pybullet(name):
    hand = hands.get_hand(name)
    rng = np.random.default_rng(3)
    q = hand.lower + rng.uniform(0.2, 0.8, len(hand.joints)) * (hand.upper - hand.lower)
    box = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    box.apply_translation((1.0, 0, 0))  # far from the hand: only kinematics matter
    with GraspSim(box.vertices, box.faces, hand) as sim:
        sim.set_hand(np.eye(4), q)
        expected = sim.link_poses()
        names = sim.link_names
        q_applied = sim.joints
    poses = hand_mesh.link_poses(hand, q_applied)
    for i, link in enumerate(names):
        np.testing.assert_allclose(poses[link], expected[i], atol=1e-6, err_msg=link)


def test_hand_mesh_bounds_follow_the_box_geometry():
    hand = hands.get_hand("barrett_bh8")
    parts = hand_mesh.hand_parts(hand)
    palm = [p for p in parts if p.link == "bh_palm"][0]
    # Palm cylinder r = 0.042 spans z 0 .. 0.06 in the hand frame, TCP at z = 0.06.
    np.testing.assert_allclose(palm.vertices[:, 2].min(), -0.06, atol=1e-9)
    np.testing.assert_allclose(palm.vertices[:, 2].max(), 0.0, atol=1e-9)
    assert np.abs(palm.vertices[:, :2]).max() == pytest.approx(0.042, abs=1e-9)
    mesh = hand_mesh.hand_mesh(hand)
    assert len(mesh.faces) == sum(len(p.faces) for p in parts)
    assert mesh.visual.face_colors.shape == (len(mesh.faces), 4)


def test_panda_mesh_is_the_shipped_obj_geometry():
    hand = hands.get_hand("panda")
    parts = hand_mesh.hand_parts(hand, hand.preshape)
    assert [p.link for p in parts] == ["panda_hand", "panda_leftfinger", "panda_rightfinger"]
    obj = trimesh.load(hand.urdf.parent / "meshes" / "hand.obj", force="mesh", process=False)
    np.testing.assert_allclose(parts[0].vertices, obj.vertices + [0, 0, -0.1034], atol=1e-12)
    with pytest.raises(ValueError):
        hand_mesh.link_poses(hand, np.zeros(3))
