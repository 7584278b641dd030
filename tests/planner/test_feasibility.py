"""Panda IK and collision checks of grasp poses with known answers."""

import numpy as np
import pytest

from planner import feasibility
from planner.feasibility import ArmModel


def _top_down(x, y, z, yaw=0.0):
    """TCP pose looking straight down (approach -z) at (x, y, z), robot frame."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [x, y, z]
    return T


@pytest.fixture(scope="module")
def arm():
    with ArmModel() as a:
        yield a


DOWN = np.array([0.0, 0.0, -1.0])


def test_ik_reaches_a_reachable_pose(arm):
    T = _top_down(0.55, 0.1, 0.05, yaw=0.5)
    q, err = arm.ik(T)
    assert q is not None and err < 1e-3
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    T_fk = arm.fk(q)
    assert np.linalg.norm(T_fk[:3, 3] - T[:3, 3]) < 1e-3
    assert np.degrees(np.arccos(np.clip((np.trace(T_fk[:3, :3].T @ T[:3, :3]) - 1) / 2,
                                        -1, 1))) < 1.0


def test_ik_refuses_an_unreachable_pose(arm):
    q, err = arm.ik(_top_down(1.5, 0.0, 0.05))  # the Panda reaches about 0.85 m
    assert q is None and err > 0.3
    res = arm.check(_top_down(1.5, 0.0, 0.05), DOWN)
    assert not res.ok and res.reason == "unreachable" and np.isnan(res.q_grasp).all()


def test_a_free_grasp_is_feasible_and_its_pregrasp_is_backed_off(arm):
    arm.set_scene(np.zeros((0, 3)), None, (np.array([0.0, 0.0, 1.0]), 0.0))
    res = arm.check(_top_down(0.5, 0.0, 0.03), DOWN)
    assert res.ok and res.reason == ""
    T_pre = arm.fk(res.q_pregrasp)
    assert T_pre[2, 3] == pytest.approx(0.03 + arm.params.pregrasp_distance, abs=0.004)


def test_points_in_the_way_of_the_arm_or_hand_are_collisions(arm):
    plane = (np.array([0.0, 0.0, 1.0]), 0.0)
    # a column of points straight through the open hand's palm at the grasp
    g = np.linspace(-0.02, 0.02, 5)
    palm = np.array([[0.5 + a, b, 0.09] for a in g for b in g])
    arm.set_scene(palm, None, plane)
    assert arm.check(_top_down(0.5, 0.0, 0.03), DOWN).reason == "hand_collision"
    # the same points as the target object may touch the hand a little, not go through it
    arm.set_scene(palm, palm, plane)
    assert arm.check(_top_down(0.5, 0.0, 0.03), DOWN).reason == "hand_collision"
    shallow = palm.copy()
    shallow[:, 2] = 0.03 - 0.0095  # just under the fingertips (8.8 mm beyond the TCP)
    arm.set_scene(shallow, shallow, plane)
    assert arm.check(_top_down(0.5, 0.0, 0.03), DOWN).ok
    # a wall of points where the forearm passes
    wall = np.array([[0.3, y, z] for y in np.linspace(-0.2, 0.2, 30)
                     for z in np.linspace(0.3, 0.6, 30)])
    arm.set_scene(wall, None, plane)
    assert arm.check(_top_down(0.5, 0.0, 0.03), DOWN).reason == "arm_collision"


def test_grasps_into_the_table_are_refused_in_one_batch_before_ik(arm):
    arm.set_scene(np.zeros((0, 3)), None, (np.array([0.0, 0.0, 1.0]), 0.0))
    Ts = np.stack([_top_down(0.5, 0.0, 0.004), _top_down(0.5, 0.0, 0.05)])
    ok = arm.table_prefilter(Ts, np.tile(DOWN, (2, 1)))
    assert ok.tolist() == [False, True]
    first, out = feasibility.first_feasible(arm, Ts, np.tile(DOWN, (2, 1)))
    assert first == 1 and out[0].reason == "table_collision" and out[1].ok
    # backing off 8 mm along the approach lifts the fingertips clear of the table
    first, out = feasibility.first_feasible(arm, Ts[:1], DOWN[None], retreats=(0.0, 0.008))
    assert first == 0 and out[0].T_robot_tcp[2, 3] == pytest.approx(0.012)


def test_a_parallel_jaw_may_be_turned_half_way_to_reach(arm):
    arm.set_scene(np.zeros((0, 3)), None, (np.array([0.0, 0.0, 1.0]), 0.0))
    # yaw far beyond the last joint's range one way is fine the other way round
    T = _top_down(0.5, 0.0, 0.05, yaw=np.pi * 0.999 + 0.785)
    first, out = feasibility.first_feasible(arm, T[None], DOWN[None], flips=(0.0, np.pi))
    assert first == 0 and out[0].ok
