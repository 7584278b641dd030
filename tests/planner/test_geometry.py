"""Quaternion and pose conversions against known answers and the other libraries' conventions."""

import numpy as np
import pytest

from planner import geometry

S = np.sqrt(0.5)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "R, q",
    [
        (np.eye(3), [0.0, 0.0, 0.0, 1.0]),
        (_rot_z(np.pi / 2), [0.0, 0.0, S, S]),
        (np.diag([1.0, -1.0, -1.0]), [1.0, 0.0, 0.0, 0.0]),  # 180 deg about x
        (np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), [0.0, S, 0.0, S]),
    ],
)
def test_known_quaternions(R, q):
    np.testing.assert_allclose(geometry.quat_xyzw_from_matrix(R), q, atol=1e-12)
    np.testing.assert_allclose(geometry.matrix_from_quat_xyzw(q), R, atol=1e-12)


def test_scalar_part_is_non_negative_and_sign_is_irrelevant():
    R = _rot_z(3.0)  # 172 degrees: scipy may return either sign
    q = geometry.quat_xyzw_from_matrix(R)
    assert q[3] >= 0
    np.testing.assert_allclose(geometry.matrix_from_quat_xyzw(-q), R, atol=1e-12)


def test_batch_round_trip_and_shapes():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(2, 5, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p = rng.normal(size=(2, 5, 3))
    T = geometry.matrix_from_pose(p, q)
    assert T.shape == (2, 5, 4, 4)
    p2, q2 = geometry.pose_from_matrix(T)
    np.testing.assert_allclose(p2, p, atol=1e-12)
    # same rotation: q2 = +-q
    dots = np.abs((q2 * q).sum(axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    assert (q2[..., 3] >= 0).all()


def test_pose_maps_child_to_parent_coordinates():
    T = geometry.matrix_from_pose([1.0, 2.0, 3.0], [0.0, 0.0, S, S])
    # the child's x axis points along the parent's y axis
    np.testing.assert_allclose(T @ [1.0, 0.0, 0.0, 1.0], [1.0, 3.0, 3.0, 1.0], atol=1e-12)


def test_invert_rigid_and_composition():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(4, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    T = geometry.matrix_from_pose(rng.normal(size=(4, 3)), q)
    np.testing.assert_allclose(geometry.invert_rigid(T) @ T, np.broadcast_to(np.eye(4), T.shape),
                               atol=1e-12)
    np.testing.assert_allclose(geometry.invert_rigid(T), np.linalg.inv(T), atol=1e-12)


def test_order_conversions_match_trimesh_and_pybullet():
    import pybullet
    import trimesh

    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = geometry.matrix_from_quat_xyzw(q)
        # pybullet speaks xyzw
        R_pb = np.array(pybullet.getMatrixFromQuaternion(q.tolist())).reshape(3, 3)
        np.testing.assert_allclose(R, R_pb, atol=1e-7)
        # trimesh speaks wxyz
        wxyz = geometry.quat_wxyz_from_xyzw(q)
        R_tm = trimesh.transformations.quaternion_matrix(wxyz)[:3, :3]
        np.testing.assert_allclose(R, R_tm, atol=1e-12)
        np.testing.assert_allclose(geometry.quat_xyzw_from_wxyz(wxyz), q)


def test_nearly_unit_quaternion_is_normalised_others_refused():
    R = geometry.matrix_from_quat_xyzw([0.0, 0.0, 0.7071, 0.7071])  # 4 digits, |q| = 0.99999
    np.testing.assert_allclose(R, _rot_z(np.pi / 2), atol=1e-4)
    with pytest.raises(ValueError, match="unit length"):
        geometry.matrix_from_quat_xyzw([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unit length"):
        geometry.matrix_from_quat_xyzw([0.0, 0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        geometry.matrix_from_quat_xyzw([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        geometry.matrix_from_pose([0.0, np.inf, 0.0], [0.0, 0.0, 0.0, 1.0])


def test_non_rotation_is_refused():
    with pytest.raises(ValueError, match="not a rotation"):
        geometry.quat_xyzw_from_matrix(np.diag([1.0, 1.0, -1.0]))  # a reflection
    with pytest.raises(ValueError, match="not a rotation"):
        geometry.quat_xyzw_from_matrix(2 * np.eye(4))
    assert geometry.is_rotation(np.stack([np.eye(3), 2 * np.eye(3)])).tolist() == [True, False]
