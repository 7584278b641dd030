"""Draw a hand at a grasp on an object, with its contacts, to a PNG.

Uses pybullet's TinyRenderer (software, works in DIRECT mode without GL) in a
client of its own, and pillow to write the file. Contacts are drawn as small
red spheres with a short dark-red stub along the outward normal.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planner.hands import HandDescriptor, get_hand
from planner.sim import invert, pose_from_pb, pose_to_pb

if TYPE_CHECKING:  # pragma: no cover
    from planner.grasp_planner import Grasp

log = logging.getLogger(__name__)

DEFAULT_COLOUR = (0.62, 0.72, 0.86, 1.0)
"""RGBA of object faces that have no part colour."""


def render_grasp_png(vertices: np.ndarray, faces: np.ndarray, hand: HandDescriptor | str,
                     grasp: Grasp, path: str | Path, *, face_colours: np.ndarray | None = None,
                     size: tuple[int, int] = (800, 600), view_dir: np.ndarray | None = None,
                     contact_radius: float = 0.002) -> Path:
    """Render the hand closed at ``grasp`` on the object and save a PNG.

    Args:
        vertices: (V, 3) float, metres, object frame.
        faces: (F, 3) int.
        hand: the grasp's hand (descriptor or built-in name).
        grasp: a planned :class:`planner.grasp_planner.Grasp` (uses ``T_obj_tcp``,
            ``joints`` and ``contacts``, all in the object frame).
        path: output PNG path.
        face_colours: optional (F, 3) or (F, 4) float in [0, 1], e.g. part colours;
            faces are grouped by colour into one body each.
        size: image (width, height) in pixels.
        view_dir: (3,) direction from the scene centre towards the camera, object
            frame; default a three-quarter view from the side the hand approaches.
        contact_radius: radius of the contact markers, metres.

    Returns:
        The path written.
    """
    import pybullet as pb
    from PIL import Image

    hand = get_hand(hand) if isinstance(hand, str) else hand
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if face_colours is None:
        colours = np.tile(DEFAULT_COLOUR, (len(f), 1))
    else:
        colours = np.asarray(face_colours, dtype=np.float64)
        if colours.shape[1] == 3:
            colours = np.c_[colours, np.ones(len(colours))]
    cid = pb.connect(pb.DIRECT)
    try:
        for rgba in np.unique(colours, axis=0):
            sel = f[np.all(colours == rgba, axis=1)]
            used, inv = np.unique(sel, return_inverse=True)
            # Both windings, so faces show whatever side the camera is on.
            tris = np.concatenate([inv.reshape(-1, 3), inv.reshape(-1, 3)[:, ::-1]])
            vis = pb.createVisualShape(pb.GEOM_MESH, vertices=v[used].tolist(),
                                       indices=tris.ravel().tolist(), rgbaColor=rgba.tolist(),
                                       physicsClientId=cid)
            pb.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, physicsClientId=cid)

        hid = pb.loadURDF(str(hand.urdf), useFixedBase=True, physicsClientId=cid)
        dyn = pb.getDynamicsInfo(hid, -1, physicsClientId=cid)
        T_obj_base = grasp.T_obj_tcp @ invert(hand.T_hand_tcp)
        pos, quat = pose_to_pb(T_obj_base @ pose_from_pb(dyn[3], dyn[4]))
        pb.resetBasePositionAndOrientation(hid, pos, quat, physicsClientId=cid)
        index = {pb.getJointInfo(hid, i, physicsClientId=cid)[1].decode(): i
                 for i in range(pb.getNumJoints(hid, physicsClientId=cid))}
        for name, q in zip(hand.joint_names, hand.apply_mimic(grasp.joints), strict=True):
            pb.resetJointState(hid, index[name], float(q), physicsClientId=cid)

        dot = pb.createVisualShape(pb.GEOM_SPHERE, radius=contact_radius,
                                   rgbaColor=[0.9, 0.1, 0.1, 1], physicsClientId=cid)
        stub = pb.createVisualShape(pb.GEOM_CYLINDER, radius=0.35 * contact_radius,
                                    length=0.01, rgbaColor=[0.5, 0.0, 0.0, 1],
                                    physicsClientId=cid)
        for p, n in zip(grasp.contacts.points, grasp.contacts.normals, strict=True):
            pb.createMultiBody(baseMass=0, baseVisualShapeIndex=dot, basePosition=p.tolist(),
                               physicsClientId=cid)
            T = np.eye(4)
            z = n / np.linalg.norm(n)
            x = np.cross(z, np.eye(3)[int(np.argmin(np.abs(z)))])
            x /= np.linalg.norm(x)
            T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            T[:3, 3] = p + 0.005 * z
            sp, sq = pose_to_pb(T)
            pb.createMultiBody(baseMass=0, baseVisualShapeIndex=stub, basePosition=sp,
                               baseOrientation=sq, physicsClientId=cid)

        lo, hi = v.min(axis=0), v.max(axis=0)
        tcp = grasp.T_obj_tcp[:3, 3]
        lo, hi = np.minimum(lo, tcp - 0.1), np.maximum(hi, tcp + 0.1)
        centre = 0.5 * (lo + hi)
        if view_dir is None:
            back = -(grasp.T_obj_tcp[:3, :3] @ hand.approach_tcp)
            side = grasp.T_obj_tcp[:3, :3] @ hand.principal_axis_tcp
            # From the side the fingers close across, a little behind the palm.
            view_dir = np.cross(back, side) + 0.35 * back + 0.25 * side
        view_dir = np.asarray(view_dir, dtype=np.float64)
        view_dir /= np.linalg.norm(view_dir)
        up = np.array([0.0, 0.0, 1.0]) if abs(view_dir[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
        dist = 1.1 * float(np.linalg.norm(hi - lo))
        w, h = size
        view = pb.computeViewMatrix((centre + dist * view_dir).tolist(), centre.tolist(),
                                    up.tolist(), physicsClientId=cid)
        proj = pb.computeProjectionMatrixFOV(40, w / h, 0.01, 10 * dist, physicsClientId=cid)
        img = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER,
                                lightDirection=(view_dir + [0, 0, 1]).tolist(),
                                shadow=0, physicsClientId=cid)
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (h, w, 4))
    finally:
        pb.disconnect(cid)
    out = Path(path)
    Image.fromarray(rgba[:, :, :3]).save(out)
    log.info("wrote %s", out)
    return out
