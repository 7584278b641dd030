"""A simulated robot at a table: depth camera, Panda arm, and a novel object to pick up.

The paper's use case (section IV-B) in pybullet: a table, a novel object of a
familiar category put on it with a random yaw (standing if it can stand, see
:func:`planner.matching.stands_upright`, else in one of its likelier stable
poses), a depth camera giving a noisy partial point cloud, and the Panda arm of
``pybullet_data`` executing a chosen grasp by the protocol of
:mod:`planner.dynamics`: the open hand at the grasp is checked against the true
mesh (``collision``), then pre-grasp, approach, close, lift, shake and hold,
and the object is ``held`` if the grasped point stayed with the hand.

The object is a dynamic body of :meth:`planner.dynamics.PhysicsWorld.add_object`
(the true mesh's convex surface patches, mass and inertia from the mesh); its
visual shape is the mesh.

Frames: the robot frame is the simulation's world frame, with the arm's base
at the origin and the table top at ``z = 0`` (``+z`` up). ``T_to_from`` as
everywhere.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from planner.dynamics import (
    DYNAMICS,
    DynamicsSettings,
    GraspTrial,
    PhysicsWorld,
    RigidObject,
    grasp_slip,
    hand_offset,
    open_hand_penetration,
    verdict,
)
from planner.feasibility import PANDA_HOME, PANDA_URDF, ArmModel, Feasibility
from planner.geometry import invert_rigid
from planner.hands import get_hand
from planner.matching import stands_upright
from planner.sim import GraspSim

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotSimParams:
    """Scene, camera and arm-motion settings (metres, seconds); the grasp's execution
    and verdict follow ``dynamics`` (:mod:`planner.dynamics`)."""

    table_center: tuple[float, float, float] = (0.62, 0.0, -0.025)
    table_half_extents: tuple[float, float, float] = (0.36, 0.45, 0.025)
    table_friction: float = 1.0
    object_region: tuple[float, float, float, float] = (0.48, 0.62, -0.12, 0.12)
    """``(x_min, x_max, y_min, y_max)`` where the object is dropped."""
    settle_time: float = 1.0
    camera_eye: tuple[float, float, float] = (1.0, 0.2, 0.55)
    camera_target: tuple[float, float, float] = (0.55, 0.0, 0.0)
    camera_fov_deg: float = 50.0
    image_size: tuple[int, int] = (640, 480)
    near: float = 0.1
    far: float = 2.0
    depth_noise: float = 0.0015
    """Standard deviation of the depth noise along each ray, metres."""
    dropout: float = 0.01
    """Fraction of valid pixels that return no depth."""
    move_time: float = 1.5
    """Seconds from the home posture to the pre-grasp."""
    approach_time: float = 1.0
    """Seconds from the pre-grasp to the grasp."""
    arm_gain: float = 0.2
    """Position gain of the arm's joint motors."""
    dynamics: DynamicsSettings = field(default_factory=lambda: DYNAMICS)
    """Physics and the grasp protocol: friction, finger force, lift, shake, slip."""


PARAMS = RobotSimParams()

PANDA_OPEN = 0.04
"""Finger joint value of the open Panda hand (metres per finger)."""


@dataclass(frozen=True, eq=False)
class DepthCapture:
    """A simulated depth image as a point cloud.

    Attributes:
        points: (N, 3) float64, robot frame, metres (noisy; no robot pixels).
        viewpoint: (3,) camera position, robot frame.
        n_pixels: image pixels.
    """

    points: np.ndarray
    viewpoint: np.ndarray
    n_pixels: int


class RobotScene:
    """The pybullet scene: table, Panda arm, one object, a depth camera.

    One :class:`planner.dynamics.PhysicsWorld` per instance (``gui=True`` opens
    pybullet's own window; the browser view is done by the caller with viser).
    """

    def __init__(self, *, gui: bool = False, params: RobotSimParams = PARAMS) -> None:
        import pybullet_data

        self.params = params
        st = params.dynamics
        self.world = PhysicsWorld(settings=st, gui=gui)
        self.table = self.world.add_box(params.table_half_extents, params.table_center,
                                        friction=params.table_friction)
        self.robot = self.world.load_urdf(f"{pybullet_data.getDataPath()}/{PANDA_URDF}",
                                          fixed=True)
        joints = self.world.joints(self.robot)
        self.arm_joints = [j.index for j in joints if j.kind == "revolute"]
        self.finger_joints = [j.index for j in joints if j.kind == "prismatic"]
        self.hand_link = next(j.index for j in joints if j.link == "panda_hand")
        self.max_force = [joints[j].max_force for j in self.arm_joints]
        self.world.set_contact(self.robot, self.finger_joints, friction=st.friction,
                               torsion=st.torsional_friction, anchor=True)
        self.world.couple(self.robot, *self.finger_joints)
        self.hand = get_hand("panda")
        self.object: RigidObject | None = None
        self._mesh: tuple[np.ndarray, np.ndarray] | None = None
        self.reset_arm()

    @property
    def client(self) -> int | None:
        """The pybullet client id (None once closed)."""
        return self.world.client

    def close(self) -> None:
        """Disconnect (idempotent)."""
        self.world.close()

    def __enter__(self) -> RobotScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ------------------------------------------------------------------------

    def reset_arm(self, q: np.ndarray = PANDA_HOME, fingers: float = PANDA_OPEN) -> None:
        self.world.reset_joints(self.robot, self.arm_joints, q)
        self.world.reset_joints(self.robot, self.finger_joints, [fingers] * 2)
        self._hold(q, fingers)

    def joints(self) -> np.ndarray:
        """(7,) current arm joint values, rad."""
        return self.world.joint_positions(self.robot, self.arm_joints)

    def _hold(self, q: np.ndarray, fingers: float | None) -> None:
        st = self.params.dynamics
        self.world.drive(self.robot, self.arm_joints, q, forces=self.max_force,
                         gains=[self.params.arm_gain] * len(self.arm_joints))
        if fingers is not None:
            self.world.drive(self.robot, self.finger_joints, [fingers] * 2,
                             forces=[st.finger_force] * 2, speeds=[st.finger_speed] * 2)

    def step(self, seconds: float) -> None:
        self.world.step(seconds)

    def T_world_obj(self) -> np.ndarray:
        """(4, 4) pose of the object's mesh (canonical) frame in the robot frame."""
        return self.world.object_pose(self.object)

    def T_world_hand(self) -> np.ndarray:
        """(4, 4) pose of the ``panda_hand`` link frame in the robot frame."""
        return self.world.link_pose(self.robot, self.hand_link)

    # -- object -----------------------------------------------------------------------

    def add_object(self, vertices: np.ndarray, faces: np.ndarray, *,
                   rng: np.random.Generator) -> np.ndarray:
        """Drop the object on the table in a random stable pose; return its rest ``T_world_obj``.

        Args:
            vertices: (V, 3) float, metres, object (canonical) frame.
            faces: (F, 3) int.
            rng: draws the stable pose (by its probability), yaw and position.
        """
        import trimesh

        p = self.params
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        mesh = trimesh.Trimesh(v, f, process=False)
        if stands_upright(v, f):  # put down as meant to stand: a mug on its base
            T_rest = np.eye(4)
        else:  # one of the likelier stable poses: a tool on a side
            poses, prob = mesh.compute_stable_poses(n_samples=1, threshold=0.02)
            prob = np.where(prob >= 0.5 * prob.max(), prob, 0.0) if len(poses) else prob
            k = int(rng.choice(len(poses), p=prob / prob.sum())) if len(poses) else -1
            T_rest = poses[k] if k >= 0 else np.eye(4)
        yaw = rng.uniform(-np.pi, np.pi)
        Rz = np.eye(4)
        Rz[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T = Rz @ T_rest
        w = v @ T[:3, :3].T + T[:3, 3]
        x0, x1, y0, y1 = p.object_region
        centre = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        T[:2, 3] += centre - (w[:, :2].max(axis=0) + w[:, :2].min(axis=0)) / 2
        T[2, 3] += 0.003 - w[:, 2].min()
        if self.object is not None:
            self.world.remove(self.object.body)
        self.object = self.world.add_object(v, f, T)
        self._mesh = (v, f)
        self.world.set_contact(self.object.body, [-1], friction=1.0)
        self.step(p.settle_time)
        return self.T_world_obj()

    # -- camera -----------------------------------------------------------------------

    def capture(self, rng: np.random.Generator) -> DepthCapture:
        """Render the depth camera and return its noisy cloud in the robot frame.

        Pixels of the robot are removed (robots filter themselves out of their
        clouds), as are pixels without a return and a ``dropout`` fraction.
        """
        p = self.params
        W, H = p.image_size
        img = self.world.render_depth(p.camera_eye, p.camera_target, fov_deg=p.camera_fov_deg,
                                      size=p.image_size, near=p.near, far=p.far)
        valid = (img.depth < 0.9999) & (img.body != self.robot)
        valid &= rng.random(valid.shape) > p.dropout
        v, u = np.nonzero(valid)
        d = img.depth[v, u]
        ndc = np.column_stack([(2 * u + 1) / W - 1, 1 - (2 * v + 1) / H, 2 * d - 1,
                               np.ones(len(d))])
        w = ndc @ np.linalg.inv(img.projection @ img.view).T
        pts = w[:, :3] / w[:, 3:]
        eye = np.asarray(p.camera_eye, dtype=np.float64)
        ray = pts - eye
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        pts = pts + ray * rng.normal(0.0, p.depth_noise, size=(len(pts), 1))
        return DepthCapture(points=pts, viewpoint=eye, n_pixels=W * H)

    # -- execution --------------------------------------------------------------------

    def _move(self, q_to: np.ndarray, seconds: float, fingers: float | None) -> None:
        q_from = self.joints()
        n = max(1, int(round(seconds / self.params.dynamics.timestep)))
        for k in range(1, n + 1):
            s = k / n
            s = s * s * (3 - 2 * s)
            self._hold(q_from + s * (q_to - q_from), fingers)
            self.world.step()

    def object_contacts(self) -> int:
        """Contact points between the object and the robot's fingers."""
        c = self.world.contacts(self.robot, self.object.body)
        return int(np.isin(c.link_a, self.finger_joints).sum())

    def penetration(self, T_world_tcp: np.ndarray) -> float:
        """Metres the open Panda hand at ``T_world_tcp`` (4, 4) reaches into the object's
        true mesh where it rests now (:func:`planner.dynamics.open_hand_penetration`)."""
        v, f = self._mesh
        T_obj_tcp = invert_rigid(self.T_world_obj()) @ np.asarray(T_world_tcp, dtype=np.float64)
        with GraspSim(v, f, self.hand) as sim:
            return open_hand_penetration(sim, T_obj_tcp)

    def _motion_keys(self, q_grasp: np.ndarray, arm: ArmModel) -> dict[str, np.ndarray]:
        """Arm joints at the lifted pose and at the shake's extremes (IK from the grasp)."""
        st = self.params.dynamics
        T_up = arm.fk(q_grasp)
        T_up[2, 3] += st.lift
        q_up, _ = arm.ik(T_up, q_grasp)
        if q_up is None:  # straight up is out of reach: lift the shoulder instead
            log.debug("lift pose out of reach: lifting the shoulder")
            q_up = q_grasp.copy()
            q_up[1] -= 0.3
            T_up = arm.fk(q_up)
        keys = {"up": q_up}
        for name, axis, sign in (("x+", 0, 1), ("x-", 0, -1), ("y+", 1, 1), ("y-", 1, -1)):
            T = T_up.copy()
            T[axis, 3] += sign * st.shake_amplitude
            q, _ = arm.ik(T, q_up)
            if q is None:
                log.debug("shake pose %s out of reach: not shaken that way", name)
            keys[name] = q_up if q is None else q
        return keys

    def _joints_at(self, offset: np.ndarray, q_grasp: np.ndarray,
                   keys: dict[str, np.ndarray]) -> np.ndarray:
        """Arm joints for a hand offset of :func:`planner.dynamics.hand_offset`,
        interpolated between the IK keys (offsets of a few centimetres)."""
        st = self.params.dynamics
        q = q_grasp + offset[2] / st.lift * (keys["up"] - q_grasp)
        for axis, name in ((0, "x"), (1, "y")):
            s = offset[axis] / st.shake_amplitude
            key = keys[f"{name}+"] if s >= 0 else keys[f"{name}-"]
            q = q + abs(s) * (key - keys["up"])
        return q

    def execute(self, feasibility: Feasibility, arm: ArmModel) -> GraspTrial:
        """Execute a grasp by the protocol of :mod:`planner.dynamics`.

        The open hand at the grasp (forward kinematics of its joints) is checked
        against the true mesh; if it is clear: pre-grasp, approach, close, then
        lift, shake and hold along :func:`planner.dynamics.hand_offset`.

        Args:
            feasibility: a feasible grasp (its pre-grasp and grasp joints).
            arm: the arm model (forward kinematics, IK of the lift and shake poses).
        """
        p, st = self.params, self.params.dynamics
        if not feasibility.ok:
            raise ValueError("cannot execute an infeasible grasp")
        q_grasp = np.asarray(feasibility.q_grasp, dtype=np.float64)
        depth = self.penetration(arm.fk(q_grasp))
        if depth > st.max_penetration:
            return GraspTrial("collision", depth)
        self._move(feasibility.q_pregrasp, p.move_time, PANDA_OPEN)
        self._move(q_grasp, p.approach_time, PANDA_OPEN)
        self._hold(q_grasp, 0.0)
        self.step(st.close_time)
        T_closed = invert_rigid(self.T_world_hand()) @ self.T_world_obj()
        z_closed = self.world.body_pose(self.object.body)[2, 3]  # the centre of mass
        keys = self._motion_keys(q_grasp, arm)
        steps = int(round(st.move_time / st.timestep))
        for k in range(1, steps + 1):
            self._hold(self._joints_at(hand_offset(k * st.timestep, st), q_grasp, keys), 0.0)
            self.world.step()
        T_end = invert_rigid(self.T_world_hand()) @ self.T_world_obj()
        slip, rotation = grasp_slip(T_closed, T_end, self.hand.T_hand_tcp[:3, 3])
        lift = float(self.world.body_pose(self.object.body)[2, 3] - z_closed)
        return GraspTrial(verdict(slip, st), depth, slip, rotation, lift, self.object_contacts())
