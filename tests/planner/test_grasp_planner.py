"""The part-based randomized grasp planner on shapes with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from planner.contacts import part_touch, touches_part
from planner.grasp_planner import (
    GraspProhibitedError,
    execute_grasp_at,
    hand_pose,
    part_frame,
    part_pca,
    plan_grasps,
    principal_axis,
)
from planner.hands import get_hand
from planner.sim import GraspSim
from tests.planner.bars import ringed_bar


@pytest.fixture(scope="module")
def handle():
    """A cylinder handle, 0.03 m diameter, 0.15 m long along z; its SDF is its diameter."""
    m = trimesh.creation.cylinder(radius=0.015, height=0.15, sections=48)
    return m, np.full(len(m.faces), 0.03)


@pytest.fixture(scope="module")
def panda_plan(handle):
    m, sdf = handle
    return plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, "panda",
                       n_grasps=6, seed=7, part="handle")


def test_panda_grasp_on_cylinder_is_force_closure_on_both_pads(panda_plan):
    assert len(panda_plan.grasps) == 6
    for g in panda_plan.grasps:
        assert g.force_closure and g.epsilon > 0
        assert g.fingers == 2
        # Link 0 = left finger, 1 = right finger; several points on each pad.
        assert (g.contacts.link == 0).sum() >= 2 and (g.contacts.link == 1).sum() >= 2
        # Contacts lie on the cylinder surface with outward normals.
        r = np.linalg.norm(g.contacts.points[:, :2], axis=1)
        side = np.abs(g.contacts.points[:, 2]) < 0.075 - 1e-6
        np.testing.assert_allclose(r[side], 0.015, atol=2e-4)
        assert np.all(np.einsum("ij,ij->i", g.contacts.normals[side],
                                np.c_[g.contacts.points[side, :2], 0 * r[side]]) > 0)
        assert g.part == "handle" and g.hand == "panda"


def test_stats_account_for_every_candidate(panda_plan):
    s = panda_plan.stats
    assert s.candidates == s.grasps + sum(s.rejections.values())
    assert s.queries > 0 and 0 < s.success_rate <= 1


def test_part_frame_and_relative_pose(panda_plan, handle):
    m, _ = handle
    T_obj_part = part_frame(m.vertices, m.faces, np.ones(len(m.faces), bool))
    np.testing.assert_allclose(T_obj_part[:3, :3], np.eye(3))
    np.testing.assert_allclose(T_obj_part[:3, 3], 0.0, atol=1e-9)
    # Upper half of the cylinder: centroid above the middle, same axes.
    upper = m.triangles_center[:, 2] > 0
    T_up = part_frame(m.vertices, m.faces, upper)
    assert T_up[2, 3] > 0.02
    for g in panda_plan.grasps:
        np.testing.assert_allclose(T_obj_part @ g.T_part_tcp, g.T_obj_tcp, atol=1e-12)


def _hand_surface_points(sim: GraspSim, n: int = 150) -> np.ndarray:
    """Points on every hand link's collision geometry, built with trimesh from the URDF's
    shapes and posed by pybullet's forward kinematics (not its collision queries)."""
    pts = []
    for verts in sim.link_vertices():
        hull = trimesh.convex.convex_hull(verts)
        pts.append(hull.sample(n, seed=0))
        pts.append(verts)
    return np.concatenate(pts)


@pytest.mark.parametrize("hand", ["panda", "barrett_bh8"])
def test_returned_grasps_never_penetrate(handle, hand):
    m, sdf = handle
    res = plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, hand,
                      n_grasps=3, seed=3)
    assert len(res.grasps) == 3
    h = get_hand(hand)
    with GraspSim(m.vertices, m.faces, h) as sim:
        for g in res.grasps:
            sim.set_hand(g.T_obj_tcp, g.joints)
            pts = _hand_surface_points(sim)
            depth = trimesh.proximity.signed_distance(m, pts)  # > 0 inside
            assert depth.max() < 2e-5
            # ... and the fingers do touch: some finger point within 1.5 mm.
            assert depth.max() > -0.0015


@pytest.fixture(scope="module")
def mug():
    """A generated mug (concave cup, rim and handle) with its ground-truth parts."""
    from planner.dataset import generate_dataset

    o = generate_dataset({"mug": 1}, seed=0)[0]
    return trimesh.Trimesh(o.vertices, o.faces, process=False), o.face_part, o.part_names


@pytest.mark.parametrize(("hand", "part"), [("panda", "handle"), ("barrett_bh8", "body")])
def test_grasps_on_a_concave_mug_never_penetrate_the_true_mesh(mug, hand, part):
    """The planner collides against convex patches; the check here is the true mesh."""
    m, face_part, names = mug
    res = plan_grasps(m.vertices, m.faces, face_part == names.index(part),
                      np.full(len(m.faces), 0.01), hand, n_grasps=2, seed=1, max_candidates=40)
    assert len(res.grasps) == 2
    with GraspSim(m.vertices, m.faces, get_hand(hand)) as sim:
        for g in res.grasps:
            sim.set_hand(g.T_obj_tcp, g.joints)
            pts = _hand_surface_points(sim)
            # Every point inside the true mesh (ray parity) must be within 20 um of
            # its surface; points near the mesh's vertices show the fingers touch.
            near = cKDTree(m.vertices).query(pts, distance_upper_bound=0.01)[0] < 0.01
            check = m.contains(pts) | near
            depth = trimesh.proximity.signed_distance(m, pts[check])  # > 0 inside
            assert depth.max() < 2e-5
            assert depth.max() > -0.0015
            # Contacts lie on the true surface, normals outward.
            closest, dist, tri = trimesh.proximity.closest_point(m, g.contacts.points)
            assert dist.max() < 1e-9
            assert np.all(np.einsum("ij,ij->i", g.contacts.normals, m.face_normals[tri]) > 0.99)


def test_barrett_wraps_three_fingers_around_the_handle(handle):
    m, sdf = handle
    res = plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, "barrett_bh8",
                      n_grasps=3, seed=11)
    assert len(res.grasps) == 3
    assert all(g.force_closure and g.fingers >= 2 for g in res.grasps)
    assert any(g.fingers == 3 for g in res.grasps)


def test_barrett_holds_a_thin_shaft_in_force_closure():
    """A 7 mm screwdriver shaft: the three fingers must close around it, not past it.

    With the grasp centre too close to the palm the distal links close on one
    side of a thin shaft (no force closure in 20 candidates).
    """
    m = trimesh.creation.cylinder(radius=0.0035, height=0.12, sections=24)
    sdf = np.full(len(m.faces), 0.007)
    res = plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, "barrett_bh8",
                      n_grasps=10, max_candidates=10, seed=3)
    assert res.stats.grasps >= 5
    assert all(g.force_closure and g.fingers >= 2 for g in res.grasps)


def test_grasp_prohibited_part_is_refused(handle):
    m, sdf = handle
    with pytest.raises(GraspProhibitedError, match="grasp-prohibited"):
        plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, "panda",
                    n_grasps=1, seed=0, grasp_prohibited=True, part="head")


def test_pca_rule_aligns_hand_axis_with_long_part(handle, panda_plan):
    m, _ = handle
    w, v = part_pca(m.vertices, m.faces, np.ones(len(m.faces), bool))
    axis = principal_axis(w, v)
    assert axis is not None and abs(axis[2]) == pytest.approx(1.0)
    h = get_hand("panda")
    side = 0
    for g in panda_plan.grasps:
        approach = g.T_obj_tcp[:3, :3] @ h.approach_tcp
        if abs(approach[2]) < 0.5:  # approached through the side, normal ⟂ z
            side += 1
            hand_axis = g.T_obj_tcp[:3, :3] @ h.principal_axis_tcp
            assert abs(hand_axis[2]) > 0.999
    assert side >= 3
    # A cube has no significant axis: the wrist angle is random.
    cube = trimesh.creation.box((0.05, 0.05, 0.05)).subdivide()
    w, v = part_pca(cube.vertices, cube.faces, np.ones(len(cube.faces), bool))
    assert principal_axis(w, v) is None


def test_same_seed_same_grasps_other_seed_other_grasps(handle, panda_plan):
    m, sdf = handle
    again = plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, "panda",
                        n_grasps=6, seed=7, part="handle")
    for a, b in zip(panda_plan.grasps, again.grasps, strict=True):
        np.testing.assert_array_equal(a.T_obj_tcp, b.T_obj_tcp)
        np.testing.assert_array_equal(a.joints, b.joints)
        np.testing.assert_array_equal(a.contacts.points, b.contacts.points)
        assert a.epsilon == b.epsilon and a.candidate == b.candidate
    other = plan_grasps(m.vertices, m.faces, np.ones(len(m.faces), bool), sdf, "panda",
                        n_grasps=1, seed=8)
    assert not np.allclose(other.grasps[0].T_obj_tcp, panda_plan.grasps[0].T_obj_tcp)


def test_execute_grasp_at_reproduces_planned_contacts(handle, panda_plan):
    m, _ = handle
    for g in panda_plan.grasps[:3]:
        out = execute_grasp_at((m.vertices, m.faces), "panda", g.T_obj_tcp)
        assert out.success and not out.collision
        np.testing.assert_allclose(out.joints, g.joints, atol=1e-12)
        np.testing.assert_allclose(out.contacts.points, g.contacts.points, atol=1e-9)
        assert out.quality.epsilon == pytest.approx(g.epsilon, rel=1e-9)


def test_part_larger_than_the_opening_cannot_be_grasped():
    # 0.2 m cube: three times the Panda's 0.08 m opening.
    box = trimesh.creation.box((0.2, 0.2, 0.2)).subdivide()
    sdf = np.full(len(box.faces), 0.2)
    h = get_hand("panda")
    res = plan_grasps(box.vertices, box.faces, np.ones(len(box.faces), bool), sdf, h,
                      n_grasps=1, seed=0, max_candidates=15)
    assert res.grasps == () and res.stats.candidates == 15
    # Placed at the GCP target (the cube's centre plane) the open hand collides.
    T = hand_pose(h, np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                  np.array([0.0, 0.0, 0.0]))
    out = execute_grasp_at((box.vertices, box.faces), h, T)
    assert out.collision and not out.success


def test_grasps_whose_contacts_lie_mostly_off_the_part_are_rejected():
    # The part is an 8 mm ring of a bar; the Panda's pads touch the bar over about
    # 17 mm along its axis, so most grasps centred on the ring touch mostly the rest.
    bar = ringed_bar()
    z = bar.triangles_center[:, 2]
    sdf = np.full(len(bar.faces), 0.03)
    ring = np.abs(z - 0.15) < 0.004
    res = plan_grasps(bar.vertices, bar.faces, ring, sdf, "panda", n_grasps=3, seed=1,
                      max_candidates=30, part="ring")
    assert res.stats.rejections["off_part"] >= 1
    assert res.stats.candidates == res.stats.grasps + sum(res.stats.rejections.values())
    for g in res.grasps:  # what is kept touches mostly the ring
        assert touches_part(part_touch(g.contacts.points, bar, ring))
    # The same bar and seeds with a 6 cm band as the part: nothing is off the part.
    band = np.abs(z - 0.15) < 0.03
    wide = plan_grasps(bar.vertices, bar.faces, band, sdf, "panda", n_grasps=3, seed=1,
                       max_candidates=30, part="band")
    assert wide.stats.rejections["off_part"] == 0 and len(wide.grasps) == 3
