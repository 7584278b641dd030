"""Contact sets between a hand and an object: points, outward normals, touching links.

A :class:`Contacts` is what the grasp planner hands to :mod:`planner.quality`
and what a stored grasp keeps: one row per contact point, all in the object
frame unless said otherwise. A finger pad resting on a face contributes
several rows (see the planner), so ``len(contacts)`` counts points, not fingers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def _frozen(a: Any, dtype: type, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(a, dtype=dtype)  # a copy: the caller's buffer stays writable and ours doesn't
    if arr.size == 0:
        arr = arr.reshape((0, *shape[1:]))
    if arr.ndim != len(shape) or any(
        s != -1 and s != d for s, d in zip(shape, arr.shape, strict=True)
    ):
        raise ValueError(f"{name} must have shape {shape} (-1 = any), got {arr.shape}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Contacts:
    """Contact points of a grasp.

    Attributes:
        points: (N, 3) float64, metres, object frame.
        normals: (N, 3) float64, OUTWARD unit object surface normals at the
            points (the finger pushes along ``-normal``), object frame.
        link: (N,) int64, index of the hand link that touched (-1 unknown).

    The arrays are copied and made read-only on construction. Equality is
    identity (``eq=False``): numpy arrays have no single truth value.
    """

    points: np.ndarray
    normals: np.ndarray
    link: np.ndarray

    def __init__(self, points: Any, normals: Any, link: Any = None) -> None:
        p = _frozen(points, np.float64, (-1, 3), "points")
        n = _frozen(normals, np.float64, (-1, 3), "normals")
        if link is None:
            link = np.full(len(p), -1)
        k = _frozen(link, np.int64, (-1,), "link")
        if not (len(p) == len(n) == len(k)):
            raise ValueError(
                f"points, normals and link must have the same length, "
                f"got {len(p)}, {len(n)}, {len(k)}"
            )
        if not (np.isfinite(p).all() and np.isfinite(n).all()):
            raise ValueError("contact points and normals must be finite")
        length = np.linalg.norm(n, axis=1)
        if len(n) and np.abs(length - 1.0).max() > 1e-6:
            raise ValueError("contact normals must be unit vectors")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "normals", n)
        object.__setattr__(self, "link", k)

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def empty(cls) -> Contacts:
        """A set with no contacts."""
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64))

    @classmethod
    def concatenate(cls, sets: list[Contacts]) -> Contacts:
        """All rows of ``sets`` in order (e.g. the contacts of each finger)."""
        if not sets:
            return cls.empty()
        return cls(
            np.concatenate([s.points for s in sets]),
            np.concatenate([s.normals for s in sets]),
            np.concatenate([s.link for s in sets]),
        )

    def transformed(self, T_new_old: np.ndarray) -> Contacts:
        """The same contacts expressed in another frame.

        Args:
            T_new_old: (4, 4) float, rigid transform from this set's frame to
                the new one (``p_new = T_new_old @ p_old``).
        """
        T = np.asarray(T_new_old, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_new_old must be (4, 4), got {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        return Contacts(self.points @ R.T + t, self.normals @ R.T, self.link)

    def fingers(self) -> int:
        """Number of distinct known links that touch (unknown links ``-1`` not counted)."""
        return int(np.unique(self.link[self.link >= 0]).size)


MIN_PART_TOUCH = 0.5
"""A grasp is on a part when at least this share of its contacts lie on the part's faces.

The one rule for "which part does a grasp touch": the planner keeps only grasps
on the part they are planned for, a transfer off the target's part is no
success, and a template candidate whose transfers lie mostly off the part is
rejected (:func:`touches_part`).
"""


def touches_part(share: float | np.ndarray) -> bool | np.ndarray:
    """Whether a part-touch share (see :func:`part_touch`) means the grasp is on the part.

    Args:
        share: float or array of shares in [0, 1].

    Returns:
        bool, or a bool array of ``share``'s shape.
    """
    out = np.asarray(share, dtype=np.float64) >= MIN_PART_TOUCH
    return bool(out) if out.ndim == 0 else out


def part_touch(points: np.ndarray, mesh: Any, part_faces: np.ndarray) -> float:
    """Fraction of contact points that lie on a part of the object.

    Each point is assigned to the face of ``mesh`` nearest to it; the result is
    the share of points whose face belongs to the part. A grasp stored for a
    part should touch mostly that part: a template of a mug's body that closes
    on the handle of most instances is not a body grasp.

    Args:
        points: (N, 3) float, contact points, metres, object frame.
        mesh: the object as a ``trimesh.Trimesh`` (its face tree is built once
            and cached by trimesh, so pass the same mesh for repeated calls,
            e.g. :attr:`planner.sim.GraspSim.mesh`).
        part_faces: (F,) bool mask or (K,) int indices of the part's faces.

    Returns:
        float in [0, 1]; 0.0 when there are no points.
    """
    import trimesh

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return 0.0
    n_faces = len(mesh.faces)
    mask = np.asarray(part_faces)
    if mask.dtype != bool:
        idx = mask.astype(np.int64)
        mask = np.zeros(n_faces, dtype=bool)
        mask[idx] = True
    if mask.shape != (n_faces,):
        raise ValueError(f"part_faces mask must have shape ({n_faces},), got {mask.shape}")
    _, _, tri = trimesh.proximity.closest_point(mesh, pts)
    return float(mask[np.asarray(tri, dtype=np.int64)].mean())
