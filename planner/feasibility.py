"""Reachability and collision of transferred grasps for a robot arm (paper, section IV-B).

A template grasp mapped into the robot's frame is *feasible* when the arm's
inverse kinematics reaches its TCP pose and its pre-grasp pose (backed off
along the approach), and neither the arm nor the hand collides with the scene
cloud or the support plane on the way. The hand itself may touch the target
object at the grasp: templates are contact poses, so a little overlap with the
(noisy) target cloud is allowed there, deeper overlap is not.

The arm is the Franka Panda of ``pybullet_data`` (``franka_panda/panda.urdf``)
in a pybullet DIRECT client owned by :class:`ArmModel`. Collision is tested
against each link's convex collision hull with the hulls' facet planes:
``max_k (a_k . p + b_k)`` is the signed distance of a point from a hull
(exact inside, a lower bound outside), computed for all points at once.

Frames: ``T_robot_base`` places the arm's base in the robot frame; every other
pose is in the robot frame, ``T_to_from``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from planner.geometry import matrix_from_pose, pose_from_matrix

log = logging.getLogger(__name__)

FAILURES = ("unreachable", "pregrasp_unreachable", "arm_collision", "hand_collision",
            "table_collision")
"""Reasons a grasp is not feasible, as reported in :class:`Feasibility`."""


@dataclass(frozen=True)
class FeasibilityParams:
    """Tolerances (metres, degrees) and counts of the feasibility check."""

    position_tolerance: float = 0.004
    """IK solutions whose TCP misses the target by more are refused."""
    orientation_tolerance_deg: float = 3.0
    """IK solutions whose TCP is rotated more than this from the target are refused."""
    ik_iterations: int = 100
    """pybullet IK iterations per attempt."""
    ik_attempts: int = 4
    """IK attempts from different seeds (the first from the given or home posture)."""
    pregrasp_distance: float = 0.10
    """The pre-grasp pose is backed off this far against the approach direction."""
    approach_checks: int = 3
    """Intermediate poses between pre-grasp and grasp whose collisions are checked."""
    arm_clearance: float = 0.01
    """Arm links must stay this far from scene points."""
    hand_clearance: float = 0.003
    """The hand must stay this far from scene points at the pre-grasp pose."""
    target_overlap: float = 0.006
    """At the grasp, the hand may overlap the target object's cloud this deep."""
    table_clearance: float = 0.003
    """Every link below the wrist and the hand stay this far above the support plane."""
    cloud_voxel: float = 0.006
    """Scene points are downsampled to this voxel for collision checks."""


PARAMS = FeasibilityParams()

PANDA_URDF = "franka_panda/panda.urdf"
"""The arm model, relative to ``pybullet_data``."""

PANDA_ARM_JOINTS = 7
PANDA_HAND_LINK = "panda_hand"
PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_HOME = np.array([0.0, -0.6, 0.0, -2.2, 0.0, 1.7, 0.785])
"""A posture with the hand above the table, clear of a camera facing the robot."""


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Result of checking one grasp pose.

    Attributes:
        ok: reachable and collision-free.
        reason: ``""`` if ok, else one of :data:`FAILURES`.
        q_grasp: (7,) arm joints at the grasp (NaN if unreachable).
        q_pregrasp: (7,) arm joints at the pre-grasp (NaN if unreachable).
        T_robot_tcp: (4, 4) the (possibly flipped) TCP pose that was checked.
        position_error: IK TCP position error at the grasp, metres.
    """

    ok: bool
    reason: str
    q_grasp: np.ndarray
    q_pregrasp: np.ndarray
    T_robot_tcp: np.ndarray
    position_error: float


def _voxel(points: np.ndarray, size: float) -> np.ndarray:
    if len(points) == 0:
        return points.reshape(0, 3)
    from planner.perception import voxel_index

    inv, _ = voxel_index(points, size)
    first = np.full(inv.max() + 1, len(points))
    np.minimum.at(first, inv, np.arange(len(points)))
    return points[np.sort(first)]


class ArmModel:
    """The Panda arm (with hand) for IK and collision checks, in its own DIRECT client.

    Args:
        T_robot_base: (4, 4) pose of the arm's base in the robot frame.
        T_hand_tcp: (4, 4) TCP in the ``panda_hand`` link frame (the hand
            descriptor's, :attr:`planner.hands.HandDescriptor.T_hand_tcp`).
        params: tolerances.
    """

    def __init__(self, T_robot_base: np.ndarray | None = None,
                 T_hand_tcp: np.ndarray | None = None, *,
                 params: FeasibilityParams = PARAMS) -> None:
        import pybullet as pb
        import pybullet_data

        self.params = params
        self.T_robot_base = np.eye(4) if T_robot_base is None else np.asarray(T_robot_base, float)
        if T_hand_tcp is None:
            T_hand_tcp = np.eye(4)
            T_hand_tcp[2, 3] = 0.1034
        self.T_hand_tcp = np.asarray(T_hand_tcp, dtype=np.float64)
        self._pb = pb
        self.client = pb.connect(pb.DIRECT)
        pos, quat = pose_from_matrix(self.T_robot_base)
        self.robot = pb.loadURDF(f"{pybullet_data.getDataPath()}/{PANDA_URDF}", pos.tolist(),
                                 quat.tolist(), useFixedBase=True, physicsClientId=self.client)
        n = pb.getNumJoints(self.robot, physicsClientId=self.client)
        info = [pb.getJointInfo(self.robot, j, physicsClientId=self.client) for j in range(n)]
        self.link_names = tuple(i[12].decode() for i in info)
        self.hand_link = self.link_names.index(PANDA_HAND_LINK)
        names = [i[1].decode() for i in info]
        self.finger_joints = tuple(names.index(j) for j in PANDA_FINGER_JOINTS)
        self.arm_joints = tuple(j for j in range(n) if info[j][2] == pb.JOINT_REVOLUTE)
        assert len(self.arm_joints) == PANDA_ARM_JOINTS
        self.lower = np.array([info[j][8] for j in self.arm_joints])
        self.upper = np.array([info[j][9] for j in self.arm_joints])
        self._hulls = self._collision_hulls()
        self._hand_vertices_tcp = self._hand_vertices()
        self.scene_points = np.zeros((0, 3))
        self.target_points = np.zeros((0, 3))
        self.plane: tuple[np.ndarray, float] | None = None

    # -- model ------------------------------------------------------------------------

    def _collision_hulls(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """``(link, facet equations (K, 4) in the link's COM frame, hull vertices)``."""
        import trimesh
        from scipy.spatial import ConvexHull

        pb = self._pb
        out = []
        for link in range(-1, len(self.link_names)):
            for shape in pb.getCollisionShapeData(self.robot, link, physicsClientId=self.client):
                geom, dims, fname = shape[2], shape[3], shape[4]
                T = matrix_from_pose(np.asarray(shape[5]), np.asarray(shape[6]))
                if geom == pb.GEOM_MESH:
                    m = trimesh.load(fname.decode(), force="mesh")
                    v = np.asarray(m.vertices) * np.asarray(dims)
                elif geom == pb.GEOM_BOX:
                    v = trimesh.creation.box(extents=dims).vertices
                elif geom == pb.GEOM_SPHERE:
                    v = trimesh.creation.icosphere(subdivisions=1, radius=dims[0]).vertices
                elif geom in (pb.GEOM_CYLINDER, pb.GEOM_CAPSULE):
                    v = trimesh.creation.cylinder(radius=dims[1], height=dims[0]).vertices
                else:
                    continue
                v = v @ T[:3, :3].T + T[:3, 3]
                hull = ConvexHull(v)
                out.append((link, hull.equations, v[hull.vertices]))
        # bounding spheres (centre, radius) in each link's COM frame, for culling
        self._spheres = [(v.mean(axis=0), float(np.linalg.norm(v - v.mean(axis=0), axis=1).max()))
                         for _, _, v in out]
        return out

    def _hand_vertices(self) -> np.ndarray:
        """(K, 3) hull vertices of the open hand and fingers in the TCP frame."""
        self.set_joints(PANDA_HOME)
        poses = self._link_com_poses()
        T_tcp_robot = np.linalg.inv(self.fk(PANDA_HOME))
        hand = {self.hand_link, *self.finger_joints}
        out = [v @ (T_tcp_robot @ poses[link])[:3, :3].T + (T_tcp_robot @ poses[link])[:3, 3]
               for link, _, v in self._hulls if link in hand]
        return np.concatenate(out)

    def table_prefilter(self, T_robot_tcp: np.ndarray, approach_robot: np.ndarray) -> np.ndarray:
        """(N,) bool: the open hand clears the support plane at the grasp and pre-grasp.

        A batch test on the hand alone (no IK), so that most poses under or
        into the table are refused before the costly checks.

        Args:
            T_robot_tcp: (N, 4, 4) grasp TCP poses. approach_robot: (N, 3) unit.
        """
        if self.plane is None:
            return np.ones(len(T_robot_tcp), dtype=bool)
        n, off = self.plane
        v = self._hand_vertices_tcp
        w = np.einsum("nij,kj->nki", T_robot_tcp[:, :3, :3], v) + T_robot_tcp[:, None, :3, 3]
        h = w @ n + off  # (N, K)
        lift = -self.params.pregrasp_distance * (approach_robot @ n)  # pre-grasp height change
        low = np.minimum(h.min(axis=1), h.min(axis=1) + lift)
        return low >= self.params.table_clearance

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self.client is not None:
            self._pb.disconnect(self.client)
            self.client = None

    def __enter__(self) -> ArmModel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_joints(self, q: np.ndarray, fingers: float = 0.04) -> None:
        """Put the arm at joints ``q`` (7,) rad and the fingers at ``fingers`` m each."""
        pb = self._pb
        for j, v in zip(self.arm_joints, q, strict=True):
            pb.resetJointState(self.robot, j, float(v), physicsClientId=self.client)
        for j in self.finger_joints:
            pb.resetJointState(self.robot, j, float(fingers), physicsClientId=self.client)

    def _link_com_poses(self) -> dict[int, np.ndarray]:
        pb = self._pb
        out = {}
        base = pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        out[-1] = matrix_from_pose(np.asarray(base[0]), np.asarray(base[1]))
        states = pb.getLinkStates(self.robot, list(range(len(self.link_names))),
                                  computeForwardKinematics=True, physicsClientId=self.client)
        for link, s in enumerate(states):
            out[link] = matrix_from_pose(np.asarray(s[0]), np.asarray(s[1]))
        return out

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) ``T_robot_tcp`` at arm joints ``q`` (7,)."""
        self.set_joints(q)
        s = self._pb.getLinkState(self.robot, self.hand_link, computeForwardKinematics=True,
                                  physicsClientId=self.client)
        return matrix_from_pose(np.asarray(s[4]), np.asarray(s[5])) @ self.T_hand_tcp

    def ik(self, T_robot_tcp: np.ndarray, q_seed: np.ndarray | None = None, *,
           rng: np.random.Generator | None = None) -> tuple[np.ndarray | None, float]:
        """Arm joints that put the TCP at ``T_robot_tcp``, or None.

        Returns:
            ``(q (7,) or None, position error of the best attempt in metres)``.
        """
        pb = self._pb
        p = self.params
        rng = rng or np.random.default_rng(0)
        T_robot_hand = T_robot_tcp @ np.linalg.inv(self.T_hand_tcp)
        pos, quat = pose_from_matrix(T_robot_hand)
        seeds = [PANDA_HOME if q_seed is None else np.asarray(q_seed, float)]
        seeds += [rng.uniform(self.lower, self.upper) for _ in range(p.ik_attempts - 1)]
        best_err = np.inf
        ranges = (self.upper - self.lower).tolist()
        for seed in seeds:
            self.set_joints(seed)
            sol = pb.calculateInverseKinematics(
                self.robot, self.hand_link, pos.tolist(), quat.tolist(),
                lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
                jointRanges=ranges, restPoses=PANDA_HOME.tolist(),
                maxNumIterations=p.ik_iterations, residualThreshold=1e-5,
                physicsClientId=self.client)
            q = np.clip(np.asarray(sol[:PANDA_ARM_JOINTS]), self.lower, self.upper)
            T = self.fk(q)
            err = float(np.linalg.norm(T[:3, 3] - T_robot_tcp[:3, 3]))
            cos = (np.trace(T[:3, :3].T @ T_robot_tcp[:3, :3]) - 1) / 2
            ang = float(np.degrees(np.arccos(np.clip(cos, -1, 1))))
            best_err = min(best_err, err)
            if err < p.position_tolerance and ang < p.orientation_tolerance_deg:
                return q, err
        return None, best_err

    # -- scene ------------------------------------------------------------------------

    def set_scene(self, scene_points: np.ndarray, target_points: np.ndarray | None = None,
                  plane: tuple[np.ndarray, float] | None = None) -> None:
        """Obstacles: scene points (N, 3) (including the target), the target object's
        points (M, 3) and the support plane ``(normal (3,), offset)``, robot frame."""
        self.scene_points = _voxel(np.asarray(scene_points, float).reshape(-1, 3),
                                   self.params.cloud_voxel)
        tp = np.zeros((0, 3)) if target_points is None else np.asarray(target_points, float)
        self.target_points = _voxel(tp.reshape(-1, 3), self.params.cloud_voxel)
        if len(self.target_points):
            from scipy.spatial import cKDTree

            d, _ = cKDTree(self.target_points).query(self.scene_points, k=1)
            self._others = self.scene_points[d > self.params.cloud_voxel]
        else:
            self._others = self.scene_points
        self.plane = plane

    def _depths(self, points: np.ndarray, links: set[int], poses, margin: float) -> float:
        """Largest penetration (metres, > 0 = inside) of ``points`` into the given links;
        only points within ``margin`` of a link's bounding sphere are looked at."""
        if len(points) == 0:
            return -np.inf
        worst = -np.inf
        for (link, eq, _), (c, r) in zip(self._hulls, self._spheres, strict=True):
            if link not in links:
                continue
            T = poses[link]
            centre = T[:3, :3] @ c + T[:3, 3]
            near = ((points - centre) ** 2).sum(axis=1) < (r + margin) ** 2
            if not near.any():
                continue
            local = (points[near] - T[:3, 3]) @ T[:3, :3]
            d = (local @ eq[:, :3].T + eq[:, 3]).max(axis=1)  # signed distance bound
            worst = max(worst, float(-d.min()))
        return worst

    def _table_height(self, links: set[int], poses) -> float:
        if self.plane is None:
            return np.inf
        n, off = self.plane
        low = np.inf
        for link, _, v in self._hulls:
            if link in links:
                T = poses[link]
                w = v @ T[:3, :3].T + T[:3, 3]
                low = min(low, float((w @ n + off).min()))
        return low

    def collision(self, q: np.ndarray, *, at_grasp: bool, fingers: float = 0.04) -> str:
        """``""`` if the posture ``q`` (7,) is collision-free, else a reason of :data:`FAILURES`.

        ``at_grasp``: the hand may overlap the target cloud by ``target_overlap``.
        """
        p = self.params
        self.set_joints(q, fingers)
        poses = self._link_com_poses()
        all_links = {link for link, _, _ in self._hulls}
        hand = {self.hand_link, *self.finger_joints}
        arm = all_links - hand
        low_arm = {link for link in arm if link >= 3}
        if self._depths(self.scene_points, arm, poses, p.arm_clearance) > -p.arm_clearance:
            return "arm_collision"
        if self._table_height(low_arm | hand, poses) < p.table_clearance:
            return "table_collision"
        hc = p.hand_clearance
        if at_grasp:
            if self._depths(self._others, hand, poses, hc) > -hc:
                return "hand_collision"
            if self._depths(self.target_points, hand, poses, 0.0) > p.target_overlap:
                return "hand_collision"
        elif self._depths(self.scene_points, hand, poses, hc) > -hc:
            return "hand_collision"
        return ""

    # -- grasps -----------------------------------------------------------------------

    def check(self, T_robot_tcp: np.ndarray, approach_robot: np.ndarray, *,
              q_seed: np.ndarray | None = None, seed: int = 0) -> Feasibility:
        """Check one grasp: IK of grasp and pre-grasp, collisions along the approach.

        Args:
            T_robot_tcp: (4, 4) TCP pose at the grasp, robot frame.
            approach_robot: (3,) unit approach direction, robot frame.
            q_seed: IK seed posture (default :data:`PANDA_HOME`).
        """
        p = self.params
        rng = np.random.default_rng(seed)
        nan = np.full(PANDA_ARM_JOINTS, np.nan)
        T = np.asarray(T_robot_tcp, dtype=np.float64)
        q_g, err = self.ik(T, q_seed, rng=rng)
        if q_g is None:
            return Feasibility(False, "unreachable", nan, nan, T, err)
        reason = self.collision(q_g, at_grasp=True)
        if reason:
            return Feasibility(False, reason, q_g, nan, T, err)
        a = np.asarray(approach_robot, float) / np.linalg.norm(approach_robot)
        T_pre = T.copy()
        T_pre[:3, 3] -= p.pregrasp_distance * a
        q_p, _ = self.ik(T_pre, q_g, rng=rng)
        if q_p is None:
            return Feasibility(False, "pregrasp_unreachable", q_g, nan, T, err)
        reason = self.collision(q_p, at_grasp=False)
        if reason:
            return Feasibility(False, reason, q_g, q_p, T, err)
        for s in np.linspace(0, 1, p.approach_checks + 2)[1:-1]:
            reason = self.collision(q_p + s * (q_g - q_p), at_grasp=True)
            if reason:
                return Feasibility(False, reason, q_g, q_p, T, err)
        return Feasibility(True, "", q_g, q_p, T, err)


def first_feasible(arm: ArmModel, T_robot_tcp: np.ndarray, approach_robot: np.ndarray, *,
                   flips: tuple[float, ...] = (0.0,), retreats: tuple[float, ...] = (0.0,),
                   limit: int | None = None, seed: int = 0) -> tuple[int, list[Feasibility]]:
    """Check grasps in order and stop at the first feasible one.

    Poses whose open hand would be under the support plane (at the grasp or
    the pre-grasp) are refused in one batch first (:meth:`ArmModel.table_prefilter`).

    Args:
        arm: the arm with its scene set (:meth:`ArmModel.set_scene`).
        T_robot_tcp: (N, 4, 4) candidate TCP poses, best first.
        approach_robot: (N, 3) their approach directions.
        flips: rotations (rad) about the approach axis under which the hand is
            symmetric (a parallel jaw: ``(0, pi)``); each is tried in turn.
        retreats: distances (m) the TCP may be backed off along the approach when
            the grasp itself does not fit (fingertips in the table under a flat
            part); each is tried in turn, after the flips.
        limit: run the full check (IK, collisions) on at most this many poses.

    Returns:
        ``(index of the first feasible candidate or -1, one Feasibility per
        candidate looked at)`` (for flips, the best one tried).
    """
    T_robot_tcp = np.asarray(T_robot_tcp, dtype=np.float64)
    approach_robot = np.asarray(approach_robot, dtype=np.float64)
    n = len(T_robot_tcp)
    nan = np.full(PANDA_ARM_JOINTS, np.nan)
    Rz, back = [], []
    for d in retreats:
        for phi in flips:
            R = np.eye(4)
            R[:2, :2] = [[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]]
            Rz.append(R)
            back.append(d)
    poses = T_robot_tcp[:, None] @ np.stack(Rz)[None]  # (N, variants, 4, 4)
    poses[:, :, :3, 3] -= np.asarray(back)[None, :, None] * approach_robot[:, None, :]
    nv = len(Rz)
    clear = arm.table_prefilter(poses.reshape(-1, 4, 4),
                                np.repeat(approach_robot, nv, axis=0)).reshape(n, -1)
    # a retreat is only for clearing the table: try the smallest one that does
    nf = len(flips)
    c3 = clear.reshape(n, len(retreats), nf)
    first_clear = np.cumsum(c3, axis=1) == 1
    clear = (c3 & first_clear).reshape(n, -1)
    out: list[Feasibility] = []
    budget = n * len(flips) if limit is None else int(limit)
    for i in range(n):
        res = None
        for k in range(nv):
            if not clear[i, k]:
                if res is None:
                    res = Feasibility(False, "table_collision", nan, nan, poses[i, k], np.nan)
                continue
            if budget <= 0:
                break
            budget -= 1
            res = arm.check(poses[i, k], approach_robot[i], seed=seed + i)
            if res.ok:
                break
        if res is None:
            break
        out.append(res)
        if res.ok:
            return i, out
        if budget <= 0:
            break
    return -1, out
