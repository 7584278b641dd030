"""Rigid transforms and quaternions: the one place where quaternion orders are converted.

Conventions
    Poses are float64 ``(4, 4)`` homogeneous matrices, batches ``(N, 4, 4)``,
    named ``T_<to>_<from>``: ``p_to = T_to_from @ p_from`` and
    ``T_a_c = T_a_b @ T_b_c``. Lengths are metres.

    Quaternions come in two orders in the libraries this project talks to:

    - ``xyzw`` (scalar last): ROS messages, pybullet, scipy, and the REST API;
    - ``wxyz`` (scalar first): trimesh and viser.

    Every conversion between a matrix and a quaternion, or between the two
    orders, goes through this module. Quaternions returned here are unit
    length with a non-negative scalar part (``q`` and ``-q`` are the same
    rotation; the sign is fixed so that outputs are reproducible).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GeometryTolerances:
    """Numeric tolerances of this module.

    ``quat_norm_rtol``: a quaternion given as input may deviate this much
    (relative) from unit length before it is refused; within it, it is
    normalised (clients round to a few digits, e.g. 0.7071).
    ``rigid_atol``: how far ``R^T R`` may be from the identity, and
    ``det(R)`` from 1, for a matrix to count as a rotation.
    """

    quat_norm_rtol: float = 1e-3
    rigid_atol: float = 1e-6


TOL = GeometryTolerances()


def _rotation():
    # scipy.spatial.transform is slowish to import; only pay for it when used.
    from scipy.spatial.transform import Rotation

    return Rotation


def normalize_quat(q: np.ndarray, *, tol: GeometryTolerances = TOL) -> np.ndarray:
    """Unit quaternions from nearly-unit ones (either order; the norm does not care).

    q : (..., 4) float
    Returns (..., 4) float64. Raises ``ValueError`` if any entry is not finite
    or a norm differs from 1 by more than ``tol.quat_norm_rtol``.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"a quaternion has 4 components, got shape {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError("quaternion components must be finite numbers")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if (np.abs(norm - 1.0) > tol.quat_norm_rtol).any():
        bad = norm[np.abs(norm - 1.0) > tol.quat_norm_rtol].ravel()[0]
        raise ValueError(
            f"quaternion must have unit length (|q| = {bad:.6g}, allowed 1 +- "
            f"{tol.quat_norm_rtol:g})"
        )
    return q / norm


def _canonical_sign(q: np.ndarray, scalar_index: int) -> np.ndarray:
    """Flip quaternions whose scalar part is negative (``q`` and ``-q`` are one rotation)."""
    sign = np.where(q[..., scalar_index:scalar_index + 1] < 0.0, -1.0, 1.0)
    return q * sign


def quat_wxyz_from_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder (..., 4) quaternions from ``x, y, z, w`` to ``w, x, y, z`` (trimesh, viser)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def quat_xyzw_from_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder (..., 4) quaternions from ``w, x, y, z`` to ``x, y, z, w`` (ROS, pybullet)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def is_rotation(R: np.ndarray, *, tol: GeometryTolerances = TOL) -> np.ndarray:
    """Whether each (..., 3, 3) matrix is a proper rotation; returns (...,) bool."""
    R = np.asarray(R, dtype=np.float64)
    eye = np.eye(3)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max(axis=(-1, -2)) <= tol.rigid_atol
    det = np.abs(np.linalg.det(R) - 1.0) <= tol.rigid_atol
    return ortho & det & np.isfinite(R).all(axis=(-1, -2))


def quat_xyzw_from_matrix(T: np.ndarray, *, tol: GeometryTolerances = TOL) -> np.ndarray:
    """Quaternions ``x, y, z, w`` of rotations or rigid transforms.

    T : (..., 3, 3) rotation or (..., 4, 4) rigid transform, float
    Returns (..., 4) float64, unit length, ``w >= 0``. Raises ``ValueError``
    if a rotation block is not a proper rotation.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] not in ((3, 3), (4, 4)):
        raise ValueError(f"expected (..., 3, 3) or (..., 4, 4) matrices, got shape {T.shape}")
    R = T[..., :3, :3]
    if not is_rotation(R, tol=tol).all():
        raise ValueError("matrix is not a rotation (orthonormal with determinant +1)")
    batch = R.shape[:-2]
    q = _rotation().from_matrix(R.reshape(-1, 3, 3)).as_quat()  # scipy: scalar last
    return _canonical_sign(q, 3).reshape(*batch, 4)


def matrix_from_quat_xyzw(q: np.ndarray, *, tol: GeometryTolerances = TOL) -> np.ndarray:
    """Rotation matrices of quaternions ``x, y, z, w``.

    q : (..., 4) float, unit length within ``tol.quat_norm_rtol``
    Returns (..., 3, 3) float64.
    """
    q = normalize_quat(q, tol=tol)
    batch = q.shape[:-1]
    return _rotation().from_quat(q.reshape(-1, 4)).as_matrix().reshape(*batch, 3, 3)


def matrix_from_pose(
    position: np.ndarray, quat_xyzw: np.ndarray, *, tol: GeometryTolerances = TOL
) -> np.ndarray:
    """Homogeneous transforms from positions and quaternions (the ROS ``Pose``).

    position : (..., 3) float, metres
    quat_xyzw : (..., 4) float, ``x, y, z, w``
    Returns (..., 4, 4) float64 ``T_frame_child``: the pose of a child frame
    given in a parent frame maps child coordinates to parent coordinates.
    Raises ``ValueError`` for non-finite values or a non-unit quaternion.
    """
    p = np.asarray(position, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"a position has 3 components, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("position components must be finite numbers")
    R = matrix_from_quat_xyzw(quat_xyzw, tol=tol)
    batch = np.broadcast_shapes(p.shape[:-1], R.shape[:-2])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def pose_from_matrix(
    T: np.ndarray, *, tol: GeometryTolerances = TOL
) -> tuple[np.ndarray, np.ndarray]:
    """Position and quaternion ``x, y, z, w`` of rigid transforms.

    T : (..., 4, 4) float, rigid
    Returns ``(position (..., 3) float64 metres, quat_xyzw (..., 4) float64)``.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"expected (..., 4, 4) transforms, got shape {T.shape}")
    return T[..., :3, 3].copy(), quat_xyzw_from_matrix(T, tol=tol)


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms: ``T_b_a`` from ``T_a_b``, (..., 4, 4) float64."""
    T = np.asarray(T, dtype=np.float64)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -(R_t @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out
