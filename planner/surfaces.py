"""The surface of a novel object that grasps are verified on, with the part of every face.

Online, the object comes as a mesh (segmented and mapped to the category's
parts), as fitted primitives, or as one depth view's point cloud. Whatever it
came as, :mod:`planner.verify` checks grasps on an :class:`ObjectSurface`: a
closed triangle mesh in the object's frame whose faces carry part names.

- :func:`primitives_surface`: the union of the fitted primitives (cylinders,
  boxes, spheres) as solids, each face labelled with its primitive's part;
- :func:`hull_surface`: from a cloud, each matched segment's points completed by
  the category's symmetries (the mirror through the object's ``xz`` plane, and a
  half turn about the axis for a round part) and closed by their convex hull;
  the union of the segments' hulls.

Solids are united with manifold3d (:func:`planner.shapes.to_arrays`), so a
surface is a proper 2-manifold (inside tests by ray parity hold where solids
overlap) and face provenance gives every face its part.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.perception import Primitive

KINDS = ("mesh", "primitives", "hulls")
"""What a surface was built from: the object's own mesh, fitted primitives, or the
completed convex hulls of a cloud's segments (:func:`hull_surface`)."""

UNLABELLED = -1
"""``face_part`` of a face that belongs to no part."""


@dataclass(frozen=True, eq=False)
class ObjectSurface:
    """A closed triangle mesh of the object with the part of every face.

    Attributes:
        vertices: (V, 3) float64, metres, object frame.
        faces: (F, 3) int64, outward winding.
        face_part: (F,) int64 index into ``part_names`` (:data:`UNLABELLED`: none).
        part_names: the parts the indices name.
        kind: one of :data:`KINDS`.
        sdf: (F,) float64 local thickness (m) for the planner's grasp centre, or
            None (the planner then aims at the surface).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_names: tuple[str, ...]
    kind: str
    sdf: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"surface kind must be one of {KINDS}, not {self.kind!r}")
        if np.shape(self.face_part) != (len(self.faces),):
            raise ValueError(f"face_part must have shape ({len(self.faces)},), got "
                             f"{np.shape(self.face_part)}")

    def part_mask(self, part: str) -> np.ndarray:
        """(F,) bool: the faces of ``part`` (all False for a part the surface lacks)."""
        if part not in self.part_names:
            return np.zeros(len(self.faces), dtype=bool)
        return self.face_part == self.part_names.index(part)


def _primitive_solid(prim: Primitive):
    """A primitive as a manifold3d solid in its frame (``axes`` columns, ``center``)."""
    import manifold3d as mf

    ax = np.asarray(prim.axes, dtype=np.float64)
    size = np.asarray(prim.size, dtype=np.float64)
    if prim.kind == "box":
        solid, R = mf.Manifold.cube(tuple(size), center=True), ax
    elif prim.kind == "cylinder":  # built along z: map z to the cylinder axis (column 0)
        solid = mf.Manifold.cylinder(float(size[0]), float(size[1] / 2), circular_segments=32,
                                     center=True)
        R = np.column_stack([ax[:, 1], ax[:, 2], ax[:, 0]])
    elif prim.kind == "sphere":
        solid, R = mf.Manifold.sphere(float(size[0] / 2), circular_segments=32), np.eye(3)
    else:
        raise ValueError(f"unknown primitive kind {prim.kind!r}")
    return solid.transform(np.column_stack([R, np.asarray(prim.center, dtype=np.float64)]))


def _united(pieces: list[tuple[int, object]], part_names: Sequence[str], kind: str,
            ) -> ObjectSurface:
    from planner.shapes import to_arrays

    if not pieces:
        raise ValueError("a surface needs at least one solid")
    v, f, label = to_arrays(pieces)
    return ObjectSurface(v, f, label, tuple(part_names), kind)


def primitives_surface(primitives: Sequence[Primitive], parts: Sequence[str | None],
                       part_names: Sequence[str]) -> ObjectSurface:
    """The union of fitted primitives; each face gets its primitive's part.

    Args:
        primitives: the fitted primitives (frame of the surface, metres).
        parts: the part of each primitive (None: no part).
        part_names: the category's parts (the indices of ``face_part``).
    """
    names = list(part_names)
    pieces = [(names.index(p) if p in names else UNLABELLED, _primitive_solid(prim))
              for prim, p in zip(primitives, parts, strict=True)]
    return _united(pieces, names, "primitives")


def symmetric_copies(local: np.ndarray, round_part: bool) -> np.ndarray:
    """Points (N, 3) in the object's canonical frame with their images under the
    category's symmetries: the mirror ``y -> -y`` (every category is symmetric about
    its ``xz`` plane) and, for a part round about the axis, the half turn
    ``(x, y) -> (-x, -y)``. Returns (2N, 3) or (4N, 3)."""
    out = [local, local * [1.0, -1.0, 1.0]]
    if round_part:
        out += [local * [-1.0, -1.0, 1.0], local * [-1.0, 1.0, 1.0]]
    return np.concatenate(out)


def hull_surface(points: np.ndarray, segment: np.ndarray, segment_part: Sequence[str | None],
                 T_robot_obj: np.ndarray, part_names: Sequence[str],
                 round_parts: Sequence[str] = (), *, min_points: int = 8) -> ObjectSurface:
    """A closed surface from one view of an object: per segment, the convex hull of
    its points and their symmetric images (:func:`symmetric_copies`), united.

    One camera sees about half of an object; the hidden half of a part is, for the
    categories here, the mirror image of the seen one. Convex hulls suit the
    segments, which perception cut at concavities (locally convex patches).

    Args:
        points: (N, 3) float, the object's points, robot frame, metres.
        segment: (N,) int segment of each point.
        segment_part: part name of each segment (None: no part).
        T_robot_obj: (4, 4) the object's estimated canonical frame (matching).
        part_names: the category's parts.
        round_parts: parts that are nearly solids of revolution about the axis.
        min_points: segments with fewer points are left out.

    Returns:
        The :class:`ObjectSurface` (kind ``"hulls"``) in the robot frame.
    """
    from planner.shapes import hull

    pts = np.asarray(points, dtype=np.float64)
    R, t = T_robot_obj[:3, :3], T_robot_obj[:3, 3]
    local = (pts - t) @ R
    names = list(part_names)
    pieces = []
    for k in range(int(segment.max()) + 1 if len(segment) else 0):
        sel = segment == k
        if sel.sum() < min_points:
            continue
        p = segment_part[k]
        full = symmetric_copies(local[sel], p in round_parts) @ R.T + t
        solid = hull(full)
        if solid.is_empty() or solid.volume() <= 0.0:
            continue
        pieces.append((names.index(p) if p in names else UNLABELLED, solid))
    return _united(pieces, names, "hulls")


def cloud_surface(points: np.ndarray, segment: np.ndarray, segment_part: Sequence[str | None],
                  T_robot_obj: np.ndarray, part_names: Sequence[str],
                  round_parts: Sequence[str] = (), *, kind: str = "hulls",
                  min_points: int = 8) -> ObjectSurface:
    """The surface of a matched cloud object: :func:`hull_surface`, or (``kind =
    "primitives"``) the union of a primitive fitted to each segment
    (:func:`planner.perception.fit_primitive`). Robot frame; arguments as for
    :func:`hull_surface`."""
    from planner.perception import fit_primitive

    if kind == "hulls":
        return hull_surface(points, segment, segment_part, T_robot_obj, part_names,
                            round_parts, min_points=min_points)
    if kind != "primitives":
        raise ValueError(f"a cloud's surface is 'hulls' or 'primitives', not {kind!r}")
    pts = np.asarray(points, dtype=np.float64)
    keep = [k for k in range(int(segment.max()) + 1) if (segment == k).sum() >= min_points]
    prims = [fit_primitive(pts[segment == k]) for k in keep]
    good = [i for i, pr in enumerate(prims) if np.all(np.asarray(pr.size) > 1e-4)]
    return primitives_surface([prims[i] for i in good], [segment_part[keep[i]] for i in good],
                              part_names)
