"""Known answers for the independent Panda grasp check (bench/grasp_check.py)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.optimize import minimize

from bench import grasp_check as gc

HAND_TIP = 0.0584 + 0.0538  # finger joint origin + finger length along the approach, hand frame


@pytest.fixture(scope="module")
def hand() -> gc.PandaHand:
    return gc.PandaHand.load()


def box_object(extents, parts=None, centre=(0.0, 0.0, 0.0)) -> gc.ObjectModel:
    """A box; ``parts(face_centres) -> names`` labels its faces (default all 'a')."""
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    if parts is not None:  # small faces, so that labels by face centre follow the geometry
        v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=0.004)
        m = trimesh.Trimesh(v, f)
    names = (np.full(len(m.faces), "a") if parts is None else parts(m.triangles_center))
    return gc.ObjectModel(m, names)


def test_the_hand_opens_8_cm_between_its_pads(hand):
    left = hand.T_hand_finger(0, hand.open_q)
    right = hand.T_hand_finger(1, hand.open_q)
    y_left = gc._transform(left, hand.fingers[0].points)[:, 1].min()
    y_right = gc._transform(right, hand.fingers[1].points)[:, 1].max()
    assert y_left - y_right == pytest.approx(0.08, abs=5e-4)
    assert hand.T_hand_tcp[2, 3] == pytest.approx(0.1034)


def test_a_4cm_box_across_its_faces_is_force_closure(hand):
    obj = box_object([0.04, 0.04, 0.04])
    r = gc.check_grasp(obj, hand, np.eye(4), "a")
    assert not r.collision and r.penetration_m == 0.0
    assert r.fingers_in_contact == 2
    # each finger closes from y = +-0.04 to the faces at +-0.02
    assert r.closing_m == pytest.approx([0.0199, 0.0199], abs=3e-4)
    assert np.abs(np.abs(r.contact_points[:, 1]) - 0.02).max() < 1e-6
    assert (r.contact_finger == 0).sum() == gc.TOL.contacts_per_pad
    assert r.force_closure and r.success
    # unit normal forces, mu 0.5, two 2 x 2 cm pads on a 4 cm cube (radius 3.46 cm):
    # epsilon is of order mu * pad / radius / 2 ~ 0.1-0.3
    assert 0.1 < r.epsilon < 0.35


def test_epsilon_agrees_with_the_planners_quality_on_the_same_contacts(hand):
    from planner.quality import grasp_quality

    obj = box_object([0.04, 0.04, 0.04])
    r = gc.check_grasp(obj, hand, np.eye(4), "a")
    q = grasp_quality(r.contact_points, r.contact_normals, center=obj.centre,
                      radius=obj.radius, mu=0.5, edges=8)
    # same definition, independent code; the cones' rotation about the normal differs
    assert q.force_closure
    assert r.epsilon == pytest.approx(q.epsilon, rel=0.15)


def test_epsilon_is_the_smallest_support_of_the_wrench_set():
    rng = np.random.default_rng(3)
    pts = np.array([[0.02, y, z] for y in (-0.005, 0.005) for z in (-0.005, 0.005)]
                   + [[-0.02, y, z] for y in (-0.005, 0.005) for z in (-0.005, 0.005)])
    nrm = np.sign(pts[:, [0]]) * np.array([[1.0, 0.0, 0.0]])
    centre, radius = np.zeros(3), 0.0346
    fc, eps = gc.ferrari_canny(pts, nrm, centre, radius)
    f = gc.cone_edges(nrm)
    w = np.concatenate([f, np.cross(pts[:, None, :], f) / radius], axis=2).reshape(-1, 6)
    u = rng.normal(size=(20_000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    support = (u @ w.T).max(axis=1)  # distance of the hull's supporting plane along u

    def h(v):
        return float((w @ (v / np.linalg.norm(v))).max())

    # epsilon = min over unit u of the support h(u): no direction is lower than the hull's
    # nearest facet, and a local search from the lowest samples finds that facet
    refined = min(minimize(h, v, method="Powell", options={"xtol": 1e-10, "ftol": 1e-12,
                                                           "maxiter": 20_000}).fun
                  for v in u[np.argsort(support)[:10]])
    assert fc
    assert eps <= support.min() + 1e-12
    assert eps == pytest.approx(refined, rel=1e-6)


def test_two_antipodal_point_contacts_are_not_force_closure():
    pts = np.array([[0.02, 0, 0], [-0.02, 0, 0]])
    nrm = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert gc.ferrari_canny(pts, nrm, np.zeros(3), 0.03) == (False, 0.0)


def test_a_box_wider_than_the_opening_collides(hand):
    r = gc.check_grasp(box_object([0.04, 0.085, 0.04]), hand, np.eye(4), "a")
    assert r.collision
    assert r.penetration_m == pytest.approx(0.0025, abs=4e-4)  # 4.25 cm half width - 4 cm
    assert not r.success


def test_a_grasp_on_the_wrong_part_is_off_part(hand):
    def halves(c):
        return np.where(c[:, 0] < 0, "handle", "head")

    obj = box_object([0.2, 0.03, 0.03], parts=halves)
    T = np.eye(4)
    T[0, 3] = 0.06  # the hand's 2 cm wide fingers well inside the x > 0 half
    on = gc.check_grasp(obj, hand, T, "head")
    off = gc.check_grasp(obj, hand, T, "handle")
    assert on.success and on.on_part_share == 1.0
    assert off.on_part_share == 0.0 and not off.success
    assert off.force_closure and not off.collision  # only the part makes it fail


@pytest.mark.parametrize("depth, collides", [(0.001, True), (0.0002, False)])
def test_fingertips_inside_a_wall(hand, depth, collides):
    """The hand approaches a table top (z = 0) from above; its fingertips end ``depth`` below."""
    obj = box_object([0.3, 0.3, 0.1], centre=(0.0, 0.0, -0.05))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (TCP z) pointing down
    T[2, 3] = (HAND_TIP - 0.1034) - depth
    r = gc.check_grasp(obj, hand, T, "a")
    assert r.collision is collides
    assert r.penetration_m == pytest.approx(depth, abs=1.5e-4)


def test_a_missed_object_touches_with_no_finger(hand):
    T = np.eye(4)
    T[0, 3] = 0.3
    r = gc.check_grasp(box_object([0.04, 0.04, 0.04]), hand, T, "a")
    assert r.fingers_in_contact == 0 and not r.collision and not r.success
    assert np.isinf(r.closing_m).all()


def test_a_bad_pose_is_refused(hand):
    with pytest.raises(ValueError, match="finite"):
        gc.check_grasp(box_object([0.04, 0.04, 0.04]), hand, np.full((4, 4), np.nan), "a")


def test_the_checker_imports_nothing_it_checks():
    tree = ast.parse(Path(gc.__file__).read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            mods.add((node.module or "").split(".")[0])
    assert not mods & {"planner", "server", "db", "annotator"}
    assert mods <= {"__future__", "json", "math", "xml", "dataclasses", "pathlib", "numpy",
                    "trimesh", "scipy", "pybullet_data"}
