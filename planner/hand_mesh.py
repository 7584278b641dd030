"""Drawable hand meshes: a hand's URDF visuals posed at given joint values.

The grasp views of the annotator draw the hand's real geometry at each grasp
pose. This module reads the ``<visual>`` elements of a hand's URDF (meshes,
boxes, cylinders, spheres), runs the forward kinematics of the URDF's joint
tree (fixed joints included) and returns each visual as a ``trimesh.Trimesh``
in the hand's TCP frame, so ``T_obj_tcp`` alone places the whole hand.

Frames follow ``T_<to>_<from>``; joint vectors are in
``HandDescriptor.joint_names`` order (the URDF's movable joints in file order).
Nothing here touches pybullet: it is pure geometry and cheap to call per frame.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from planner.hands import HandDescriptor, HandDescriptorError, pose_from_xyz_rpy

DEFAULT_RGBA = (0.7, 0.7, 0.72, 1.0)
"""Colour of a visual whose URDF names no material colour."""

CYLINDER_SECTIONS = 24
"""Facets around a URDF cylinder (drawing only)."""


@dataclass(frozen=True)
class UrdfVisual:
    """One ``<visual>`` of a link.

    Attributes:
        link: link name.
        T_link_visual: (4, 4) float64, visual geometry frame in the link frame.
        vertices: (n, 3) float64 geometry vertices in the visual frame, metres.
        faces: (m, 3) int64 triangles.
        rgba: (4,) float colour in [0, 1].
    """

    link: str
    T_link_visual: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class UrdfJointFull:
    """A joint of the URDF tree, fixed joints included.

    Attributes:
        name: joint name; type: URDF joint type.
        parent, child: link names.
        T_parent_joint: (4, 4) float64, joint frame (``<origin>``) in the parent link frame.
        axis: (3,) float64 unit axis in the joint frame.
    """

    name: str
    type: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: np.ndarray


@dataclass(frozen=True)
class UrdfModel:
    """The drawable part of a URDF: its joint tree and visuals."""

    base_link: str
    joints: tuple[UrdfJointFull, ...]
    visuals: tuple[UrdfVisual, ...]


def _floats(text: str | None, n: int, default: float) -> np.ndarray:
    if not text:
        return np.full(n, default, dtype=np.float64)
    v = np.array([float(x) for x in text.split()], dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return v


def _origin(elem: ET.Element | None) -> np.ndarray:
    o = None if elem is None else elem.find("origin")
    if o is None:
        return np.eye(4)
    return pose_from_xyz_rpy(_floats(o.get("xyz"), 3, 0.0), _floats(o.get("rpy"), 3, 0.0))


def _geometry(geom: ET.Element, base_dir: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    if (e := geom.find("mesh")) is not None:
        filename = e.get("filename", "")
        if filename.startswith("package://"):
            filename = filename.split("/", 3)[-1]
        path = Path(filename) if Path(filename).is_absolute() else base_dir / filename
        mesh = trimesh.load(str(path), force="mesh", process=False)
        scale = _floats(e.get("scale"), 3, 1.0)
        return np.asarray(mesh.vertices, dtype=np.float64) * scale, np.asarray(mesh.faces)
    if (e := geom.find("box")) is not None:
        m = trimesh.creation.box(extents=_floats(e.get("size"), 3, 0.0))
    elif (e := geom.find("cylinder")) is not None:
        m = trimesh.creation.cylinder(radius=float(e.get("radius", 0.0)),
                                      height=float(e.get("length", 0.0)),
                                      sections=CYLINDER_SECTIONS)
    elif (e := geom.find("sphere")) is not None:
        m = trimesh.creation.icosphere(subdivisions=2, radius=float(e.get("radius", 0.0)))
    else:
        raise HandDescriptorError(f"{where}: unsupported visual geometry")
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


@cache
def load_urdf_model(urdf: Path) -> UrdfModel:
    """Parse the joint tree and the visuals of a URDF file (cached per path).

    Mesh file names resolve relative to the URDF's folder (``package://pkg/``
    prefixes are dropped). Materials are looked up by name among the URDF's
    top-level ``<material>`` elements when a visual does not give a colour.

    Raises:
        HandDescriptorError: unreadable XML or an unsupported geometry.
    """
    urdf = Path(urdf)
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as err:
        raise HandDescriptorError(f"{urdf}: cannot read URDF: {err}") from None
    named = {}
    for m in root.findall("material"):
        c = m.find("color")
        if c is not None:
            named[m.get("name", "")] = tuple(_floats(c.get("rgba"), 4, 1.0))
    visuals = []
    for link in root.findall("link"):
        lname = link.get("name", "")
        for vis in link.findall("visual"):
            geom = vis.find("geometry")
            if geom is None:
                continue
            v, f = _geometry(geom, urdf.parent, f"{urdf}: link {lname!r}")
            rgba = DEFAULT_RGBA
            mat = vis.find("material")
            if mat is not None:
                c = mat.find("color")
                rgba = tuple(_floats(c.get("rgba"), 4, 1.0)) if c is not None else named.get(
                    mat.get("name", ""), DEFAULT_RGBA)
            for a in (v, f):
                a.flags.writeable = False
            visuals.append(UrdfVisual(lname, _origin(vis), v, f.astype(np.int64),
                                      tuple(float(x) for x in rgba)))
    joints, children = [], set()
    for j in root.findall("joint"):
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise HandDescriptorError(f"{urdf}: joint {j.get('name')!r} lacks parent or child")
        axis_e = j.find("axis")
        axis = _floats(None if axis_e is None else axis_e.get("xyz"), 3, 0.0)
        if axis_e is None:
            axis = np.array([1.0, 0.0, 0.0])
        n = float(np.linalg.norm(axis))
        joints.append(UrdfJointFull(j.get("name", ""), j.get("type", "fixed"),
                                    parent.get("link", ""), child.get("link", ""), _origin(j),
                                    axis / n if n > 0 else axis))
        children.add(child.get("link", ""))
    links = [e.get("name", "") for e in root.findall("link")]
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise HandDescriptorError(f"{urdf}: expected one root link, found {roots}")
    return UrdfModel(roots[0], tuple(joints), tuple(visuals))


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
    return T


def link_poses(hand: HandDescriptor, joints: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Forward kinematics: every link frame in the hand's TCP frame.

    Args:
        hand: the hand.
        joints: (J,) float, joint values (rad or m) in ``hand.joint_names``
            order; mimic joints are applied; None = the preshape.

    Returns:
        ``{link name: T_tcp_link (4, 4) float64}`` for every link of the URDF.
    """
    q = hand.preshape if joints is None else np.asarray(joints, dtype=np.float64)
    if q.shape != (len(hand.joint_names),):
        raise ValueError(f"joints must have shape ({len(hand.joint_names)},), got {q.shape}")
    q = hand.apply_mimic(q)
    value = dict(zip(hand.joint_names, q, strict=True))
    model = load_urdf_model(hand.urdf)
    T_tcp_base = np.linalg.inv(hand.T_hand_tcp)
    poses = {model.base_link: T_tcp_base}
    by_parent: dict[str, list[UrdfJointFull]] = {}
    for j in model.joints:
        by_parent.setdefault(j.parent, []).append(j)
    stack = [model.base_link]
    while stack:
        parent = stack.pop()
        for j in by_parent.get(parent, ()):
            T = poses[parent] @ j.T_parent_joint
            qj = float(value.get(j.name, 0.0))
            if j.type in ("revolute", "continuous"):
                T = T @ _axis_angle(j.axis, qj)
            elif j.type == "prismatic":
                M = np.eye(4)
                M[:3, 3] = j.axis * qj
                T = T @ M
            poses[j.child] = T
            stack.append(j.child)
    return poses


@dataclass(frozen=True)
class HandPart:
    """One visual of the posed hand, ready to draw.

    Attributes:
        link: the link it belongs to.
        vertices: (n, 3) float64 in the TCP frame, metres.
        faces: (m, 3) int64.
        rgba: (4,) float colour in [0, 1].
    """

    link: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


def hand_parts(hand: HandDescriptor, joints: np.ndarray | None = None) -> list[HandPart]:
    """The hand's visuals posed at ``joints``, each in the TCP frame.

    Place the hand at a grasp by drawing these under a frame with pose
    ``T_obj_tcp`` (object frame <- TCP frame).
    """
    poses = link_poses(hand, joints)
    out = []
    for vis in load_urdf_model(hand.urdf).visuals:
        T = poses[vis.link] @ vis.T_link_visual
        out.append(HandPart(vis.link, vis.vertices @ T[:3, :3].T + T[:3, 3], vis.faces,
                            vis.rgba))
    return out


def hand_mesh(hand: HandDescriptor, joints: np.ndarray | None = None):
    """The whole posed hand as one ``trimesh.Trimesh`` in the TCP frame, face colours set."""
    import trimesh

    parts = hand_parts(hand, joints)
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
    vertices = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets[:-1], strict=True)])
    colors = np.concatenate([np.tile(np.round(np.array(p.rgba) * 255), (len(p.faces), 1))
                             for p in parts]).astype(np.uint8)
    return trimesh.Trimesh(vertices, faces, face_colors=colors, process=False)
