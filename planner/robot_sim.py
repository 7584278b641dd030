"""A simulated robot at a table: depth camera, Panda arm, and a novel object to pick up.

The paper's use case (section IV-B) in pybullet: a table, a novel object of a
familiar category put on it with a random yaw (standing if it can stand, see
:func:`planner.matching.stands_upright`, else in one of its likelier stable
poses), a depth
camera giving a noisy partial point cloud, and the Panda arm of
``pybullet_data`` executing a chosen grasp: pre-grasp, approach, close, lift by
15 cm. A trial succeeds when the object is still held 2 s after the lift.

The object is a dynamic body whose collision shape is a convex decomposition
of its (concave) mesh, made by pybullet's V-HACD; its visual shape is the mesh.

Frames: the robot frame is the simulation's world frame, with the arm's base
at the origin and the table top at ``z = 0`` (``+z`` up). ``T_to_from`` as
everywhere.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.feasibility import PANDA_HOME, PANDA_URDF, ArmModel, Feasibility
from planner.geometry import matrix_from_pose, pose_from_matrix
from planner.matching import stands_upright

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotSimParams:
    """Scene, camera, physics and execution settings (metres, seconds, newtons)."""

    timestep: float = 1.0 / 240.0
    table_center: tuple[float, float, float] = (0.62, 0.0, -0.025)
    table_half_extents: tuple[float, float, float] = (0.36, 0.45, 0.025)
    object_region: tuple[float, float, float, float] = (0.48, 0.62, -0.12, 0.12)
    """``(x_min, x_max, y_min, y_max)`` where the object is dropped."""
    settle_time: float = 1.0
    density: float = 700.0
    """kg/m^3 of the object (clamped to ``mass_range``)."""
    mass_range: tuple[float, float] = (0.05, 0.6)
    friction: float = 1.0
    finger_friction: float = 1.5
    finger_force: float = 60.0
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
    approach_time: float = 1.0
    close_time: float = 0.6
    lift_height: float = 0.15
    lift_time: float = 1.5
    hold_time: float = 2.0
    held_height: float = 0.10
    """The object counts as held if it is this much above its rest height at the end."""
    vhacd_resolution: int = 50_000


PARAMS = RobotSimParams()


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


@dataclass(frozen=True)
class ExecutionResult:
    """What happened when the arm executed a grasp.

    ``held``: the object is in contact with the hand and at least
    ``held_height`` above its rest height 2 s after the lift; ``lift`` is the
    object's final height above its rest height, metres.
    """

    held: bool
    lift: float
    contacts: int


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (V-HACD prints its progress there)."""
    try:
        fd = os.dup(1)
    except OSError:  # pragma: no cover - no stdout
        yield
        return
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def convex_decomposition(vertices: np.ndarray, faces: np.ndarray, out_dir: Path, *,
                         resolution: int = 50_000, client: int | None = None) -> Path:
    """V-HACD decomposition of a mesh into convex pieces; returns the OBJ written.

    Args:
        vertices: (V, 3) float, metres. faces: (F, 3) int.
        out_dir: folder for the input and output OBJ files.
    """
    import pybullet as pb
    import trimesh

    src, dst = out_dir / "object.obj", out_dir / "object_vhacd.obj"
    trimesh.Trimesh(vertices, faces, process=False).export(src)
    kw = {} if client is None else {"physicsClientId": client}
    with _quiet_stdout():
        pb.vhacd(str(src), str(dst), str(out_dir / "vhacd.log"), resolution=resolution,
                 maxNumVerticesPerCH=32, **kw)
    return dst


class RobotScene:
    """The pybullet scene: table, Panda arm, one object, a depth camera.

    One physics client per instance (``gui=True`` opens pybullet's own window;
    the browser view is done by the caller with viser).
    """

    def __init__(self, *, gui: bool = False, params: RobotSimParams = PARAMS) -> None:
        import pybullet as pb
        import pybullet_data

        self._pb = pb
        self.params = params
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        c = self.client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(params.timestep, physicsClientId=c)
        he = params.table_half_extents
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=he, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=he, rgbaColor=[0.6, 0.45, 0.3, 1],
                                   physicsClientId=c)
        self.table = pb.createMultiBody(0, col, vis, list(params.table_center),
                                        physicsClientId=c)
        pb.changeDynamics(self.table, -1, lateralFriction=params.friction, physicsClientId=c)
        self.robot = pb.loadURDF(f"{pybullet_data.getDataPath()}/{PANDA_URDF}", [0, 0, 0],
                                 useFixedBase=True, physicsClientId=c)
        n = pb.getNumJoints(self.robot, physicsClientId=c)
        info = [pb.getJointInfo(self.robot, j, physicsClientId=c) for j in range(n)]
        self.arm_joints = [j for j in range(n) if info[j][2] == pb.JOINT_REVOLUTE]
        self.finger_joints = [j for j in range(n) if info[j][2] == pb.JOINT_PRISMATIC]
        self.max_force = [info[j][10] for j in self.arm_joints]
        for j in self.finger_joints:
            pb.changeDynamics(self.robot, j, lateralFriction=params.finger_friction,
                              spinningFriction=0.01, frictionAnchor=True, physicsClientId=c)
        self.object: int | None = None
        self._T_com_mesh = np.eye(4)
        self._tmp = tempfile.TemporaryDirectory(prefix="partgrasp_robot_")
        self.reset_arm()

    def close(self) -> None:
        """Disconnect and remove temporary files (idempotent)."""
        if self.client is not None:
            self._pb.disconnect(self.client)
            self.client = None
            self._tmp.cleanup()

    def __enter__(self) -> RobotScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ------------------------------------------------------------------------

    def reset_arm(self, q: np.ndarray = PANDA_HOME, fingers: float = 0.04) -> None:
        pb, c = self._pb, self.client
        for j, v in zip(self.arm_joints, q, strict=True):
            pb.resetJointState(self.robot, j, float(v), physicsClientId=c)
        for j in self.finger_joints:
            pb.resetJointState(self.robot, j, fingers, physicsClientId=c)
        self._hold(q, fingers)

    def joints(self) -> np.ndarray:
        """(7,) current arm joint values, rad."""
        return np.array([s[0] for s in self._pb.getJointStates(
            self.robot, self.arm_joints, physicsClientId=self.client)])

    def _hold(self, q: np.ndarray, fingers: float | None, finger_force: float | None = None):
        pb, c = self._pb, self.client
        pb.setJointMotorControlArray(self.robot, self.arm_joints, pb.POSITION_CONTROL,
                                     targetPositions=list(map(float, q)), forces=self.max_force,
                                     positionGains=[0.2] * 7, physicsClientId=c)
        if fingers is not None:
            f = self.params.finger_force if finger_force is None else finger_force
            pb.setJointMotorControlArray(self.robot, self.finger_joints, pb.POSITION_CONTROL,
                                         targetPositions=[fingers] * 2, forces=[f] * 2,
                                         physicsClientId=c)

    def step(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds / self.params.timestep)))):
            self._pb.stepSimulation(physicsClientId=self.client)

    def T_world_obj(self) -> np.ndarray:
        """(4, 4) pose of the object's mesh (canonical) frame in the robot frame."""
        pos, quat = self._pb.getBasePositionAndOrientation(self.object,
                                                           physicsClientId=self.client)
        return matrix_from_pose(np.asarray(pos), np.asarray(quat)) @ self._T_com_mesh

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

        pb, c, p = self._pb, self.client, self.params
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
        vh = convex_decomposition(v, f, Path(self._tmp.name), resolution=p.vhacd_resolution,
                                  client=c)
        mesh_file = Path(self._tmp.name) / "object.obj"
        volume = abs(float(mesh.volume)) if mesh.is_volume else float(mesh.convex_hull.volume)
        mass = float(np.clip(volume * p.density, *p.mass_range))
        com = np.asarray(mesh.center_mass if mesh.is_volume else v.mean(axis=0))
        self._T_com_mesh = np.eye(4)
        self._T_com_mesh[:3, 3] = -com
        T_world_com = T.copy()
        T_world_com[:3, 3] = T[:3, :3] @ com + T[:3, 3]
        pos, quat = pose_from_matrix(T_world_com)
        # the shapes are in mesh coordinates and the body frame is the COM: offset by -com
        if self.object is not None:
            pb.removeBody(self.object, physicsClientId=c)
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(vh),
                                      collisionFramePosition=(-com).tolist(), physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(mesh_file),
                                   visualFramePosition=(-com).tolist(),
                                   rgbaColor=[0.2, 0.5, 0.8, 1], physicsClientId=c)
        self.object = pb.createMultiBody(mass, col, vis, pos.tolist(), quat.tolist(),
                                         physicsClientId=c)
        pb.changeDynamics(self.object, -1, lateralFriction=p.friction, spinningFriction=0.005,
                          rollingFriction=0.0005, physicsClientId=c)
        self.step(p.settle_time)
        return self.T_world_obj()

    # -- camera -----------------------------------------------------------------------

    def capture(self, rng: np.random.Generator) -> DepthCapture:
        """Render the depth camera and return its noisy cloud in the robot frame.

        Pixels of the robot are removed (robots filter themselves out of their
        clouds), as are pixels without a return and a ``dropout`` fraction.
        """
        pb, c, p = self._pb, self.client, self.params
        W, H = p.image_size
        view = pb.computeViewMatrix(list(p.camera_eye), list(p.camera_target), [0, 0, 1],
                                    physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(p.camera_fov_deg, W / H, p.near, p.far,
                                             physicsClientId=c)
        img = pb.getCameraImage(W, H, view, proj, renderer=pb.ER_TINY_RENDERER,
                                flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
                                physicsClientId=c)
        depth = np.reshape(img[3], (H, W))
        seg = np.reshape(img[4], (H, W)).astype(np.int64)
        body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        valid = (depth < 0.9999) & (body != self.robot)
        valid &= rng.random(valid.shape) > p.dropout
        v, u = np.nonzero(valid)
        d = depth[v, u]
        ndc = np.column_stack([(2 * u + 1) / W - 1, 1 - (2 * v + 1) / H, 2 * d - 1,
                               np.ones(len(d))])
        PV = np.asarray(proj).reshape(4, 4).T @ np.asarray(view).reshape(4, 4).T
        w = ndc @ np.linalg.inv(PV).T
        pts = w[:, :3] / w[:, 3:]
        eye = np.asarray(p.camera_eye, dtype=np.float64)
        ray = pts - eye
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        pts = pts + ray * rng.normal(0.0, p.depth_noise, size=(len(pts), 1))
        return DepthCapture(points=pts, viewpoint=eye, n_pixels=W * H)

    # -- execution --------------------------------------------------------------------

    def _move(self, q_to: np.ndarray, seconds: float, fingers: float | None) -> None:
        q_from = self.joints()
        n = max(1, int(round(seconds / self.params.timestep)))
        for k in range(1, n + 1):
            s = k / n
            s = s * s * (3 - 2 * s)
            self._hold(q_from + s * (q_to - q_from), fingers)
            self._pb.stepSimulation(physicsClientId=self.client)

    def object_contacts(self) -> int:
        """Contact points between the object and the robot's fingers."""
        pts = self._pb.getContactPoints(self.robot, self.object, physicsClientId=self.client)
        return sum(1 for cp in pts if cp[3] in self.finger_joints)

    def execute(self, feasibility: Feasibility, arm: ArmModel) -> ExecutionResult:
        """Pre-grasp, approach, close, lift by ``lift_height`` and hold; report if held.

        Args:
            feasibility: a feasible grasp (its pre-grasp and grasp joints).
            arm: the arm model, used for the IK of the lifted pose.
        """
        p = self.params
        if not feasibility.ok:
            raise ValueError("cannot execute an infeasible grasp")
        z_rest = self.T_world_obj()[2, 3]
        self._move(feasibility.q_pregrasp, p.move_time, 0.04)
        self._move(feasibility.q_grasp, p.approach_time, 0.04)
        self._hold(feasibility.q_grasp, 0.0)
        self.step(p.close_time)
        T_lift = arm.fk(feasibility.q_grasp)
        T_lift[2, 3] += p.lift_height
        q_lift, _ = arm.ik(T_lift, feasibility.q_grasp)
        if q_lift is None:  # straight up is out of reach: lift the shoulder instead
            q_lift = feasibility.q_grasp.copy()
            q_lift[1] -= 0.3
        self._move(q_lift, p.lift_time, 0.0)
        self.step(p.hold_time)
        lift = float(self.T_world_obj()[2, 3] - z_rest)
        contacts = self.object_contacts()
        return ExecutionResult(held=bool(lift > p.held_height and contacts > 0), lift=lift,
                               contacts=contacts)
