"""The simulated Panda executes grasps by the dynamics protocol: a collision and a firm pick."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from planner.dynamics import DYNAMICS
from planner.feasibility import PANDA_HOME, ArmModel, Feasibility
from planner.hands import get_hand
from planner.robot_sim import RobotScene
from planner.sim import GraspSim

PANDA = get_hand("panda")


def _box(extents) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation([0.0, 0.0, extents[2] / 2])
    return m


def _plan(arm: ArmModel, T_world_obj: np.ndarray, tcp_obj) -> Feasibility:
    """A grasp from above at ``tcp_obj`` (object frame), fingers closing along the
    object's y, and its pre-grasp 10 cm higher."""
    T = np.eye(4)
    T[:3, :3] = T_world_obj[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = T_world_obj[:3, :3] @ np.asarray(tcp_obj) + T_world_obj[:3, 3]
    q, _ = arm.ik(T)
    pre = T.copy()
    pre[2, 3] += 0.10
    q_pre, _ = arm.ik(pre, q)
    assert q is not None and q_pre is not None
    return Feasibility(True, "", q, q_pre, T, 0.0)


def test_a_grasp_whose_open_hand_is_5_mm_in_the_object_is_a_collision_and_not_executed():
    wide = _box([0.20, 0.12, 0.04])  # wider than the hand: the fingertips land on its top
    with RobotScene() as scene, ArmModel(T_hand_tcp=PANDA.T_hand_tcp) as arm:
        T_rest = scene.add_object(wide.vertices, wide.faces, rng=np.random.default_rng(0))
        with GraspSim(wide.vertices, wide.faces, PANDA) as sim:
            reach = sim.hand_reach()
        plan = _plan(arm, T_rest, [0.0, 0.0, 0.04 + reach - 0.005])
        r = scene.execute(plan, arm)
        assert r.outcome == "collision" and not r.held
        assert r.penetration == pytest.approx(0.005, abs=1e-3)  # as far as the IK reaches it
        np.testing.assert_allclose(scene.T_world_obj(), T_rest, atol=1e-6)  # nothing moved
        np.testing.assert_allclose(scene.joints(), PANDA_HOME, atol=1e-4)  # still at home


def test_the_arm_picks_a_standing_bar_by_its_top():
    bar = _box([0.03, 0.03, 0.12])  # stands: 14 degrees to tip over
    with RobotScene() as scene, ArmModel(T_hand_tcp=PANDA.T_hand_tcp) as arm:
        T_rest = scene.add_object(bar.vertices, bar.faces, rng=np.random.default_rng(1))
        assert T_rest[2, 2] == pytest.approx(1.0, abs=1e-3)
        r = scene.execute(_plan(arm, T_rest, [0.0, 0.0, 0.09]), arm)
        assert r.outcome == "held" and r.penetration == 0.0, r
        assert r.slip < 0.005 and r.contacts > 0
        assert r.lift == pytest.approx(DYNAMICS.lift, abs=0.015)
        assert scene.T_world_obj()[2, 3] - T_rest[2, 3] > 0.08
