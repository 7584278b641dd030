"""The dynamics protocol on boxes with known outcomes, its object shape, and its two callers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from planner import dynamics
from planner.dynamics import DYNAMICS, PhysicsWorld, grasp_slip, hand_offset, hand_trial
from planner.hands import get_hand
from planner.sim import GraspSim

PANDA = get_hand("panda")

DOWN = np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]])
"""TCP axes of a grasp from above: approach along world -z, fingers closing along y."""


def _box(extents, z0: float = 0.0) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation([0.0, 0.0, z0 + extents[2] / 2])
    return m


def _from_above(tcp) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = DOWN
    T[:3, 3] = tcp
    return T


class _NoWorld:
    def __init__(self, *a, **k):
        raise AssertionError("a colliding grasp must not be simulated")


def test_a_grasp_5_mm_inside_the_object_is_a_collision_without_dynamics(monkeypatch):
    wide = _box([0.20, 0.12, 0.04])  # wider than the hand: the fingertips land on its top
    with GraspSim(wide.vertices, wide.faces, PANDA) as sim:
        reach = sim.hand_reach()
        T = _from_above([0.0, 0.0, 0.04 + reach - 0.005])
        assert dynamics.open_hand_penetration(sim, T) == pytest.approx(0.005, abs=3e-4)
    monkeypatch.setattr(dynamics, "PhysicsWorld", _NoWorld)
    r = hand_trial(wide.vertices, wide.faces, PANDA, T)
    assert r.outcome == "collision" and not r.held
    assert r.penetration == pytest.approx(0.005, abs=3e-4) and np.isnan(r.slip)


def test_a_firm_grasp_of_a_light_box_is_held():
    bar = _box([0.03, 0.03, 0.20])  # 0.126 kg at 700 kg/m^3, 3 cm between the jaws
    T = _from_above([0.0, 0.0, 0.17])  # fingers across the top 4 cm of the bar
    r = hand_trial(bar.vertices, bar.faces, PANDA, T)
    assert r.outcome == "held" and r.penetration == 0.0
    assert r.slip < 0.005 and r.contacts > 0
    assert r.lift == pytest.approx(DYNAMICS.lift, abs=0.01)  # it rose with the hand


def test_a_box_wider_than_the_hand_is_not_held():
    wide = _box([0.20, 0.12, 0.04])
    with GraspSim(wide.vertices, wide.faces, PANDA) as sim:
        reach = sim.hand_reach()
    T = _from_above([0.0, 0.0, 0.04 + reach + 0.002])  # fingertips 2 mm above its top
    r = hand_trial(wide.vertices, wide.faces, PANDA, T)
    assert r.outcome == "slipped" and r.penetration == 0.0
    assert r.slip > DYNAMICS.max_slip and r.lift < 0  # it fell away from the hand


def test_weak_fingers_drop_the_bar():
    from dataclasses import replace

    bar = _box([0.03, 0.03, 0.20])
    # 2 jaws x 0.3 N x mu 0.5 cannot carry the 0.126 kg bar (1.24 N)
    weak = replace(DYNAMICS, finger_force=0.3)
    r = hand_trial(bar.vertices, bar.faces, PANDA, _from_above([0.0, 0.0, 0.17]), settings=weak)
    assert r.outcome == "slipped"


def test_the_object_shape_is_the_true_surface_and_its_mass_the_mesh_s():
    """A cube dropped into the notch of a U rests on the notch floor: a convex hull
    (or a coarse decomposition) of the U would hold it up at the U's top."""
    base = _box([0.12, 0.06, 0.02])
    left, right = _box([0.03, 0.06, 0.05], 0.02), _box([0.03, 0.06, 0.05], 0.02)
    left.apply_translation([-0.045, 0, 0])
    right.apply_translation([0.045, 0, 0])
    u = trimesh.boolean.union([base, left, right], engine="manifold")
    cube = _box([0.02, 0.02, 0.02])
    with PhysicsWorld() as world:
        world.add_box([0.5, 0.5, 0.05], [0, 0, -0.05], friction=1.0)
        U = world.add_object(u.vertices, u.faces, np.eye(4))
        T = np.eye(4)
        T[2, 3] = 0.04  # its bottom 2 cm above the notch floor, 3 cm below the U's top
        c = world.add_object(cube.vertices, cube.faces, T)
        world.step(1.0)
        z_cube = world.object_pose(c)[2, 3]
        assert z_cube == pytest.approx(0.02, abs=0.002)  # on the notch floor (U top: 0.07)
        np.testing.assert_allclose(world.object_pose(U)[:3, 3], 0.0, atol=0.002)
        assert U.mass == pytest.approx(DYNAMICS.density * u.volume, rel=1e-6)
        assert U.pieces > 1


def test_hand_offset_lifts_shakes_and_comes_back():
    st = DYNAMICS
    np.testing.assert_allclose(hand_offset(0.0), 0.0)
    np.testing.assert_allclose(hand_offset(st.lift_time), [0, 0, st.lift], atol=1e-12)
    xs = [hand_offset(st.lift_time + t)[0] for t in np.linspace(0, st.shake_time / 2, 50)]
    assert max(xs) == pytest.approx(st.shake_amplitude, rel=0.01)
    np.testing.assert_allclose(hand_offset(st.move_time), [0, 0, st.lift], atol=1e-9)


def test_grasp_slip_follows_the_grasped_point():
    p = np.array([0.0, 0.0, 0.1])
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[:3, :3] = trimesh.transformations.rotation_matrix(0.5, [1, 0, 0], p)[:3, :3]
    T1[:3, 3] = trimesh.transformations.rotation_matrix(0.5, [1, 0, 0], p)[:3, 3]
    slip, rot = grasp_slip(T0, T1, p)  # turned about the grasped point: no slip
    assert slip == pytest.approx(0.0, abs=1e-12) and rot == pytest.approx(0.5)
    T1[1, 3] += 0.03
    assert grasp_slip(T0, T1, p)[0] == pytest.approx(0.03)
