"""Executing a grasp in pybullet's dynamics and judging it: one protocol for every caller.

The leave-one-out evaluation (``evaluate --physics``, hand only) and the
simulated robot (``demo robot``, arm and hand in a table scene) execute grasps
the same way and give the same verdict (:data:`OUTCOMES`):

1. **Collision.** At the grasp pose, with the hand open, the hand is checked
   against the *true* object mesh (:meth:`planner.sim.GraspSim.penetration`):
   deeper than ``max_penetration`` is the outcome ``collision``, and nothing
   is simulated (a real hand cannot be there; a physics engine would push the
   object away and might still close on it).
2. **Close, lift, shake, hold.** The fingers close with ``finger_force``; the
   hand then follows :func:`hand_offset`: up by ``lift``, shaken across that
   along two axes in turn, held still. Up is against gravity: the table's up in
   the robot scene; for the hand alone, back along its approach, so that every
   transfer is lifted as a pick from above would be, whatever the object's frame.
3. **Verdict.** :func:`grasp_slip` measures how far the object point that
   was at the grasp centre after closing has moved in the hand frame by the
   end; within ``max_slip`` the object is ``held``, else it ``slipped``. The
   object may turn about the grasp point (a hammer held by its handle tips its
   head down) and still be held; the turn is reported as ``rotation``.

The object is a dynamic body whose collision shape is the compound of the
true mesh's convex surface patches, the shape the planner's collision checks
use (:func:`planner.sim.patch_file`): its outside is the true surface to within
``planner.sim.TOL.patch_concavity``, with no collision margin. Its mass comes
from ``density`` times the mesh's volume, and its centre of mass and inertia
from the mesh itself (pybullet would take the inertia of a compound's bounding
box). Friction between fingers and object is ``friction``, the quality
measure's mu, so that force closure and the dynamics assume the same contact;
fingertips are soft (a contact patch of ``pad_radius`` resists turning about
its normal), as Bullet's few contact points per pair barely resist it.

:class:`PhysicsWorld` is the one pybullet client wrapper for dynamics: it owns
its client id, and every query returns named values.

Frames: poses are (4, 4) ``T_to_from`` in metres. A :class:`PhysicsWorld`'s
gravity points along ``-z`` unless told otherwise (the robot's table scene);
the hand alone is lifted against its approach direction (:func:`hand_trial`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.geometry import invert_rigid, matrix_from_pose, pose_from_matrix
from planner.hands import HandDescriptor
from planner.quality import DEFAULT_MU
from planner.sim import TOL as SIM_TOL
from planner.sim import GraspSim, patch_file

log = logging.getLogger(__name__)

OUTCOMES = ("held", "collision", "slipped")
"""How a grasp execution ends (see the module docstring)."""


@dataclass(frozen=True)
class DynamicsSettings:
    """The protocol's settings: SI units (metres, seconds, kilograms, newtons)."""

    timestep: float = 1.0 / 240.0
    gravity: float = 9.81
    max_penetration: float = 0.001
    """The open hand may reach this deep into the true mesh at the grasp pose."""
    density: float = 700.0
    """kg/m^3 of the object (hard wood, filled plastic), clamped to ``mass_range``."""
    mass_range: tuple[float, float] = (0.05, 1.0)
    friction: float = DEFAULT_MU
    """Friction coefficient between fingers and object (the quality measure's mu)."""
    pad_radius: float = 0.004
    """Radius (m) of a fingertip's contact patch: a soft finger resists turning about
    the contact normal up to ``2/3 friction pad_radius`` times its normal force."""
    finger_force: float = 60.0
    """Largest force (N) of a prismatic finger joint's motor (the Panda: 70 N continuous)."""
    finger_torque: float = 2.0
    """Largest torque (N m) of a revolute finger joint's motor."""
    finger_speed: float = 0.1
    """Closing speed of a prismatic finger joint, m/s."""
    finger_angular_speed: float = 2.0
    """Closing speed of a revolute finger joint, rad/s."""
    close_time: float = 0.8
    lift: float = 0.10
    lift_time: float = 1.0
    shake_amplitude: float = 0.02
    shake_frequency: float = 2.0
    shake_time: float = 1.0
    """Half of it along x, then half along y."""
    hold_time: float = 1.0
    max_slip: float = 0.02
    """Largest displacement of the grasped point in the hand frame for a held object."""

    @property
    def torsional_friction(self) -> float:
        """Metres: torque about a contact normal per newton of normal force (soft finger)."""
        return 2.0 / 3.0 * self.friction * self.pad_radius

    @property
    def move_time(self) -> float:
        """Seconds from the end of closing to the verdict (lift, shake, hold)."""
        return self.lift_time + self.shake_time + self.hold_time


DYNAMICS = DynamicsSettings()


# -- the protocol -------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspTrial:
    """What happened when a grasp was executed.

    Attributes:
        outcome: one of :data:`OUTCOMES`.
        penetration: metres the open hand reached into the true mesh at the grasp.
        slip: metres the grasped point moved in the hand frame (NaN for a collision).
        rotation: radians the object turned in the hand (NaN for a collision).
        lift: metres the object's centre of mass rose after the fingers closed.
        contacts: contact points between the fingers and the object at the end.
    """

    outcome: str
    penetration: float
    slip: float = float("nan")
    rotation: float = float("nan")
    lift: float = 0.0
    contacts: int = 0

    @property
    def held(self) -> bool:
        return self.outcome == "held"

    def to_json_dict(self) -> dict:
        def num(x: float) -> float | None:
            return None if not np.isfinite(x) else float(x)

        return {"outcome": self.outcome, "penetration": float(self.penetration),
                "slip": num(self.slip), "rotation": num(self.rotation),
                "lift": float(self.lift), "contacts": int(self.contacts)}


def hand_offset(t: float, settings: DynamicsSettings = DYNAMICS) -> np.ndarray:
    """(3,) displacement (metres) of the hand from its grasp pose, ``t`` seconds after
    the fingers closed, in a frame whose ``+z`` is up (against gravity): a smooth
    lift along z, a sine shake along x then y, then still. Constant after
    :attr:`DynamicsSettings.move_time`."""
    st = settings
    out = np.zeros(3)
    s = float(np.clip(t / st.lift_time, 0.0, 1.0))
    out[2] = st.lift * s * s * (3 - 2 * s)
    u = t - st.lift_time
    half = st.shake_time / 2
    if 0.0 <= u < st.shake_time:
        axis = 0 if u < half else 1
        # whole periods per half so that each axis ends where it started
        periods = max(1, round(st.shake_frequency * half))
        out[axis] = st.shake_amplitude * np.sin(2 * np.pi * periods * (u % half) / half)
    return out


def grasp_slip(T_hand_obj_closed: np.ndarray, T_hand_obj_end: np.ndarray,
               p_hand: np.ndarray) -> tuple[float, float]:
    """How far the grasped point slipped and how far the object turned in the hand.

    Args:
        T_hand_obj_closed: (4, 4) object frame in the hand frame when the fingers closed.
        T_hand_obj_end: (4, 4) the same at the end.
        p_hand: (3,) the grasp centre in the hand frame (the object point there at
            closing is the one followed).

    Returns:
        ``(slip in metres, rotation in radians)``.
    """
    p_obj = invert_rigid(T_hand_obj_closed) @ np.append(p_hand, 1.0)
    slip = float(np.linalg.norm((T_hand_obj_end @ p_obj)[:3] - p_hand))
    R = T_hand_obj_end[:3, :3] @ T_hand_obj_closed[:3, :3].T
    rotation = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    return slip, rotation


def verdict(slip: float, settings: DynamicsSettings = DYNAMICS) -> str:
    """``"held"`` if the grasped point stayed within ``max_slip`` of the hand, else
    ``"slipped"``."""
    return "held" if slip <= settings.max_slip else "slipped"


def open_hand_penetration(sim: GraspSim, T_obj_tcp: np.ndarray) -> float:
    """Metres the open hand (its preshape) at ``T_obj_tcp`` (4, 4), object frame,
    reaches into ``sim``'s true mesh (:meth:`planner.sim.GraspSim.penetration`)."""
    sim.set_hand(T_obj_tcp, sim.hand.preshape)
    return sim.penetration()


# -- the pybullet world -------------------------------------------------------------------


@dataclass(frozen=True)
class JointInfo:
    """One joint of a loaded body (pybullet ``getJointInfo``, named).

    ``index`` is also the index of the joint's child link; ``kind`` is
    ``"revolute"``, ``"prismatic"``, ``"fixed"`` or another pybullet type name.
    """

    index: int
    name: str
    kind: str
    lower: float
    upper: float
    max_force: float
    link: str


@dataclass(frozen=True, eq=False)
class ContactPoints:
    """Contact points between two bodies (pybullet ``getContactPoints``, named).

    Attributes:
        link_a, link_b: (K,) int64 link index on each body (-1 = base).
        position_a, position_b: (K, 3) float64 world points on each body.
        normal: (K, 3) float64 unit, from body b towards body a.
        distance: (K,) float64, metres (negative = overlap).
        normal_force: (K,) float64, newtons.
    """

    link_a: np.ndarray
    link_b: np.ndarray
    position_a: np.ndarray
    position_b: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    normal_force: np.ndarray

    def __len__(self) -> int:
        return len(self.link_a)


@dataclass(frozen=True)
class RigidObject:
    """An object mesh added to a :class:`PhysicsWorld`.

    ``T_com_obj`` (4, 4) places the mesh (object) frame in the body frame, which
    pybullet puts at the centre of mass along the principal axes of inertia.
    """

    body: int
    mass: float
    T_com_obj: np.ndarray
    pieces: int


@dataclass(frozen=True, eq=False)
class DepthImage:
    """A rendered camera image: ``depth`` (H, W) float64 depth-buffer values in
    [0, 1], ``body`` (H, W) int64 body id per pixel (-1 = none), and the
    camera's ``view`` and ``projection`` (4, 4) matrices (column vectors)."""

    depth: np.ndarray
    body: np.ndarray
    view: np.ndarray
    projection: np.ndarray


@dataclass(frozen=True)
class _Hold:
    constraint: int
    body: int


_JOINT_KINDS = {0: "revolute", 1: "prismatic", 2: "spherical", 3: "planar", 4: "fixed"}


class PhysicsWorld:
    """A pybullet client for dynamics; world ``+z`` up, gravity on from the start.

    Args:
        settings: time step and gravity.
        gui: open pybullet's own window instead of a DIRECT client.

    Use as a context manager or call :meth:`close`.
    """

    def __init__(self, *, settings: DynamicsSettings = DYNAMICS, gui: bool = False) -> None:
        import pybullet as pb

        self._pb = pb
        self.settings = settings
        self.client: int | None = pb.connect(pb.GUI if gui else pb.DIRECT)
        pb.setPhysicsEngineParameter(enableFileCaching=0, physicsClientId=self.client)
        pb.setTimeStep(settings.timestep, physicsClientId=self.client)
        self.set_gravity(True)

    def close(self) -> None:
        """Disconnect (idempotent)."""
        if self.client is not None:
            self._pb.disconnect(self.client)
            self.client = None

    def __enter__(self) -> PhysicsWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- bodies -------------------------------------------------------------------------

    def set_gravity(self, on: bool, down=(0.0, 0.0, -1.0)) -> None:
        """Gravity along the unit vector ``down`` (3,), or none."""
        g = self.settings.gravity * np.asarray(down, dtype=np.float64) if on else np.zeros(3)
        self._pb.setGravity(*g.tolist(), physicsClientId=self.client)

    def add_box(self, half_extents, position, *, friction: float,
                rgba=(0.6, 0.45, 0.3, 1.0)) -> int:
        """A static box (the table); returns its body id."""
        pb, c = self._pb, self.client
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half_extents),
                                      physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=list(half_extents),
                                   rgbaColor=list(rgba), physicsClientId=c)
        body = pb.createMultiBody(0, col, vis, list(position), physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=c)
        return body

    def add_object(self, vertices: np.ndarray, faces: np.ndarray, T_world_obj: np.ndarray, *,
                   cache_dir: str | Path | None = None,
                   rgba=(0.2, 0.5, 0.8, 1.0)) -> RigidObject:
        """Add a mesh as a dynamic body (see the module docstring for its shape and mass).

        Args:
            vertices: (V, 3) float, metres, object frame. faces: (F, 3) int, outward.
            T_world_obj: (4, 4) the object's pose.
            cache_dir: folder of the patch decomposition (:func:`planner.sim.patch_file`).
        """
        import trimesh

        pb, c, st = self._pb, self.client, self.settings
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        mesh = trimesh.Trimesh(v, f, process=False)
        solid = mesh if mesh.is_volume else mesh.convex_hull
        volume = abs(float(solid.volume))
        mass = float(np.clip(volume * st.density, *st.mass_range))
        # the body frame: centre of mass, principal axes (right-handed)
        axes = np.array(solid.principal_inertia_vectors, dtype=np.float64).T
        if np.linalg.det(axes) < 0:
            axes[:, 2] *= -1
        T_obj_com = np.eye(4)
        T_obj_com[:3, :3] = axes
        T_obj_com[:3, 3] = solid.center_mass
        inertia = np.asarray(solid.principal_inertia_components, dtype=np.float64)
        inertia = np.maximum(inertia * mass / max(volume, 1e-12), 1e-9)
        T_com_obj = invert_rigid(T_obj_com)
        pos, quat = pose_from_matrix(T_com_obj)
        scale = [1.0 / SIM_TOL.world_scale] * 3
        path = patch_file(v, f, cache_dir=cache_dir)
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(path), meshScale=scale,
                                      collisionFramePosition=pos.tolist(),
                                      collisionFrameOrientation=quat.tolist(), physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, vertices=v.tolist(), indices=f.ravel().tolist(),
                                   visualFramePosition=pos.tolist(),
                                   visualFrameOrientation=quat.tolist(), rgbaColor=list(rgba),
                                   physicsClientId=c)
        T_world_com = np.asarray(T_world_obj, dtype=np.float64) @ T_obj_com
        p, q = pose_from_matrix(T_world_com)
        body = pb.createMultiBody(mass, col, vis, p.tolist(), q.tolist(), physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=1.0, collisionMargin=0.0,
                          localInertiaDiagonal=inertia.tolist(), physicsClientId=c)
        pieces = len(pb.getCollisionShapeData(body, -1, physicsClientId=c))
        return RigidObject(body, mass, T_com_obj, pieces)

    def remove(self, body: int) -> None:
        self._pb.removeBody(body, physicsClientId=self.client)

    def load_urdf(self, path: str | Path, T_world_base: np.ndarray | None = None, *,
                  fixed: bool) -> int:
        """Load a URDF with its base link frame at ``T_world_base`` (default identity)."""
        body = self._pb.loadURDF(str(path), useFixedBase=fixed, physicsClientId=self.client)
        if T_world_base is not None:
            self.set_base_pose(body, T_world_base)
        return body

    def joints(self, body: int) -> tuple[JointInfo, ...]:
        """Every joint of ``body``, in index order."""
        pb, c = self._pb, self.client
        out = []
        for j in range(pb.getNumJoints(body, physicsClientId=c)):
            i = pb.getJointInfo(body, j, physicsClientId=c)
            out.append(JointInfo(j, i[1].decode(), _JOINT_KINDS.get(i[2], str(i[2])),
                                 float(i[8]), float(i[9]), float(i[10]), i[12].decode()))
        return tuple(out)

    def set_contact(self, body: int, links, *, friction: float, torsion: float = 0.0,
                    anchor: bool = False) -> None:
        """Contact properties of links (-1 = base): lateral friction, torsional friction
        (metres: torque per newton; pybullet adds the two bodies' products of one's
        torsion and the other's friction), friction anchors, no collision margin."""
        for link in links:
            self._pb.changeDynamics(body, int(link), lateralFriction=friction,
                                    spinningFriction=torsion, frictionAnchor=bool(anchor),
                                    physicsClientId=self.client)
            # a call of its own: on a link, pybullet skips the other arguments after it
            self._pb.changeDynamics(body, int(link), collisionMargin=0.0,
                                    physicsClientId=self.client)

    # -- state --------------------------------------------------------------------------

    def _T_base_com(self, body: int) -> np.ndarray:
        d = self._pb.getDynamicsInfo(body, -1, physicsClientId=self.client)
        return matrix_from_pose(np.asarray(d[3]), np.asarray(d[4]))  # local inertial frame

    def set_base_pose(self, body: int, T_world_base: np.ndarray) -> None:
        """Put the base *link frame* (not pybullet's inertial frame) at ``T_world_base``."""
        pos, quat = pose_from_matrix(np.asarray(T_world_base) @ self._T_base_com(body))
        self._pb.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist(),
                                                 physicsClientId=self.client)

    def body_pose(self, body: int) -> np.ndarray:
        """(4, 4) pose of the body frame (pybullet's base frame: the base's inertial frame)."""
        pos, quat = self._pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return matrix_from_pose(np.asarray(pos), np.asarray(quat))

    def object_pose(self, obj: RigidObject) -> np.ndarray:
        """(4, 4) ``T_world_obj`` of an object added with :meth:`add_object`."""
        return self.body_pose(obj.body) @ obj.T_com_obj

    def link_pose(self, body: int, link: int) -> np.ndarray:
        """(4, 4) world pose of a link's URDF frame (-1 = the base link)."""
        if link < 0:
            return self.body_pose(body) @ invert_rigid(self._T_base_com(body))
        s = self._pb.getLinkState(body, link, computeForwardKinematics=True,
                                  physicsClientId=self.client)
        return matrix_from_pose(np.asarray(s[4]), np.asarray(s[5]))

    def reset_joints(self, body: int, joints, values) -> None:
        for j, v in zip(joints, values, strict=True):
            self._pb.resetJointState(body, int(j), float(v), physicsClientId=self.client)

    def joint_positions(self, body: int, joints) -> np.ndarray:
        states = self._pb.getJointStates(body, [int(j) for j in joints],
                                         physicsClientId=self.client)
        return np.array([s[0] for s in states], dtype=np.float64)

    def drive(self, body: int, joints, targets, *, forces, gains=None, speeds=None) -> None:
        """Position-control motors: per joint its target, largest force and, if
        given, position gain and largest speed."""
        pb = self._pb
        n = len(joints)
        gains = [None] * n if gains is None else list(gains)
        speeds = [None] * n if speeds is None else list(speeds)
        for j, q, f, g, s in zip(joints, targets, forces, gains, speeds, strict=True):
            kw = {}
            if g is not None:
                kw["positionGain"] = float(g)
            if s is not None:
                kw["maxVelocity"] = float(s)
            pb.setJointMotorControl2(body, int(j), pb.POSITION_CONTROL, targetPosition=float(q),
                                     force=float(f), physicsClientId=self.client, **kw)

    def couple(self, body: int, joint_a: int, joint_b: int) -> None:
        """Make two joints of a body move together (equal values), as one motor drives
        both jaws of a parallel gripper through a rack."""
        pb = self._pb
        cid = pb.createConstraint(body, int(joint_a), body, int(joint_b), pb.JOINT_GEAR,
                                  [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        # a stiff gear: at erp 0.1 a pinched bar left the jaws 9 mm apart, at 0.8 1 mm
        pb.changeConstraint(cid, gearRatio=-1, erp=0.8, maxForce=10 * self.settings.finger_force,
                            physicsClientId=self.client)

    def hold(self, body: int, T_world_base: np.ndarray) -> _Hold:
        """Hold a free body's base link frame at ``T_world_base`` with a fixed constraint."""
        pos, quat = pose_from_matrix(np.asarray(T_world_base) @ self._T_base_com(body))
        cid = self._pb.createConstraint(body, -1, -1, -1, self._pb.JOINT_FIXED, [0, 0, 0],
                                        [0, 0, 0], pos.tolist(),
                                        childFrameOrientation=quat.tolist(),
                                        physicsClientId=self.client)
        return _Hold(cid, body)

    def move_hold(self, hold: _Hold, T_world_base: np.ndarray, max_force: float) -> None:
        """Move a :meth:`hold` to a new pose, pulling with at most ``max_force`` newtons."""
        pos, quat = pose_from_matrix(np.asarray(T_world_base) @ self._T_base_com(hold.body))
        self._pb.changeConstraint(hold.constraint, pos.tolist(), quat.tolist(),
                                  maxForce=float(max_force), physicsClientId=self.client)

    def contacts(self, body_a: int, body_b: int) -> ContactPoints:
        """Current contact points between two bodies."""
        res = self._pb.getContactPoints(body_a, body_b, physicsClientId=self.client)
        if not res:
            z3, z = np.zeros((0, 3)), np.zeros(0)
            zi = np.zeros(0, dtype=np.int64)
            return ContactPoints(zi, zi, z3, z3, z3, z, z)
        # pybullet tuple layout: 3 linkIndexA, 4 linkIndexB, 5 positionOnA, 6 positionOnB,
        # 7 contactNormalOnB, 8 contactDistance, 9 normalForce
        return ContactPoints(
            np.array([r[3] for r in res], dtype=np.int64),
            np.array([r[4] for r in res], dtype=np.int64),
            np.array([r[5] for r in res], dtype=np.float64),
            np.array([r[6] for r in res], dtype=np.float64),
            np.array([r[7] for r in res], dtype=np.float64),
            np.array([r[8] for r in res], dtype=np.float64),
            np.array([r[9] for r in res], dtype=np.float64))

    def step(self, seconds: float | None = None) -> None:
        """Advance by ``seconds`` (one time step if None)."""
        n = 1 if seconds is None else max(1, int(round(seconds / self.settings.timestep)))
        for _ in range(n):
            self._pb.stepSimulation(physicsClientId=self.client)

    def render_depth(self, eye, target, *, fov_deg: float, size: tuple[int, int],
                     near: float, far: float) -> DepthImage:
        """Render a depth image from ``eye`` (3,) looking at ``target`` (3,), ``+z`` up."""
        pb, c = self._pb, self.client
        W, H = size
        view = pb.computeViewMatrix(list(eye), list(target), [0, 0, 1], physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(fov_deg, W / H, near, far, physicsClientId=c)
        img = pb.getCameraImage(W, H, view, proj, renderer=pb.ER_TINY_RENDERER,
                                flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
                                physicsClientId=c)
        _, _, _, depth, seg = img  # width, height, rgb, depth buffer, segmentation
        seg = np.reshape(seg, (H, W)).astype(np.int64)
        body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        return DepthImage(np.reshape(depth, (H, W)).astype(np.float64), body,
                          np.asarray(view, dtype=np.float64).reshape(4, 4).T,
                          np.asarray(proj, dtype=np.float64).reshape(4, 4).T)


# -- the hand alone -----------------------------------------------------------------------


def _lift_frame(approach: np.ndarray) -> np.ndarray:
    """(3, 3) right-handed axes whose ``z`` is ``-approach`` (3,): up for a pick from above."""
    z = -np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def hand_trial(vertices: np.ndarray, faces: np.ndarray, hand: HandDescriptor,
               T_obj_tcp: np.ndarray, *, settings: DynamicsSettings = DYNAMICS,
               sim: GraspSim | None = None, cache_dir: str | Path | None = None) -> GraspTrial:
    """Execute one grasp with the hand alone, held by a fixed constraint.

    The object floats where it is (gravity off) while the hand closes, as in the
    kinematic transfer; then gravity pulls along the hand's approach direction,
    as for a pick from above, while the hand follows :func:`hand_offset` with
    ``+z`` against the approach (lifted back the way it came, shaken across it).

    Args:
        vertices: (V, 3) float, metres, object frame (the world frame here).
        faces: (F, 3) int.
        hand: the hand.
        T_obj_tcp: (4, 4) the grasp's TCP in the object frame.
        sim: a :class:`planner.sim.GraspSim` of this mesh and hand to reuse for
            the collision check (made and closed here if None).
        cache_dir: folder of the patch decomposition.

    Returns:
        :class:`GraspTrial`.
    """
    st = settings
    T_obj_tcp = np.asarray(T_obj_tcp, dtype=np.float64)
    own = sim is None
    sim = GraspSim(vertices, faces, hand, cache_dir=cache_dir) if own else sim
    try:
        depth = open_hand_penetration(sim, T_obj_tcp)
    finally:
        if own:
            sim.close()
    if depth > st.max_penetration:
        return GraspTrial("collision", depth)
    with PhysicsWorld(settings=st) as world:
        world.set_gravity(False)
        obj = world.add_object(vertices, faces, np.eye(4), cache_dir=cache_dir)
        T_start = T_obj_tcp @ invert_rigid(hand.T_hand_tcp)
        hid = world.load_urdf(hand.urdf, T_start, fixed=False)
        joints = {j.name: j for j in world.joints(hid)}
        driven = [joints[name] for name in hand.joint_names]
        world.set_contact(hid, range(-1, len(joints)), friction=st.friction,
                          torsion=st.torsional_friction, anchor=True)
        world.reset_joints(hid, [j.index for j in driven], hand.apply_mimic(hand.preshape))
        prismatic = [j.kind == "prismatic" for j in driven]
        if len(hand.fingers) == 2 and len(driven) == 2 and all(prismatic):
            world.couple(hid, driven[0].index, driven[1].index)  # a parallel jaw
        hold = world.hold(hid, T_start)
        closed = hand.apply_mimic(hand.finger_joint_values(hand.finger_limits()))
        world.drive(hid, [j.index for j in driven], closed,
                    forces=[st.finger_force if p else st.finger_torque for p in prismatic],
                    speeds=[st.finger_speed if p else st.finger_angular_speed
                            for p in prismatic])
        world.step(st.close_time)

        def hand_obj() -> np.ndarray:
            return invert_rigid(world.link_pose(hid, -1)) @ world.object_pose(obj)

        T_closed = hand_obj()
        com_closed = world.body_pose(obj.body)[:3, 3]
        # the lift frame: z against the approach, x and y the TCP's (across it)
        R_lift = _lift_frame(T_obj_tcp[:3, :3] @ hand.approach_tcp)
        world.set_gravity(True, down=-R_lift[:, 2])
        T_hold = world.link_pose(hid, -1)  # where the constraint put the hand
        steps = int(round(st.move_time / st.timestep))
        for k in range(1, steps + 1):
            T = T_hold.copy()
            T[:3, 3] += R_lift @ hand_offset(k * st.timestep, st)
            world.move_hold(hold, T, max_force=2000.0)
            world.step()
        slip, rotation = grasp_slip(T_closed, hand_obj(), hand.T_hand_tcp[:3, 3])
        lift = float((world.body_pose(obj.body)[:3, 3] - com_closed) @ R_lift[:, 2])
        contacts = len(world.contacts(hid, obj.body))
    return GraspTrial(verdict(slip, st), depth, slip, rotation, lift, contacts)
