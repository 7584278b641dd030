"""Verification of grasps on a novel object, adaptation and planning, on cups of known shape."""

from __future__ import annotations

import numpy as np
import pytest

from planner.hands import get_hand
from planner.surfaces import ObjectSurface
from planner.verify import (
    Candidate,
    PartGeometry,
    Verifier,
    adapt,
    hand_opening,
    part_width,
    select,
    too_wide,
)

PANDA = get_hand("panda")
HEIGHT, WALL = 0.09, 0.005
BAR = 0.012  # the handle's bars: square section, metres


def cup(radius: float) -> ObjectSurface:
    """A cup (body, part 0) of outer ``radius``, 9 cm tall, with a rectangular handle loop
    (part 1) in the ``xz`` plane at ``+x``: an outer bar at ``x = radius + 3 cm`` from
    ``z = 2`` to ``7.2`` cm and two bars joining it to the wall."""
    import manifold3d as mf

    from planner.shapes import to_arrays

    body = mf.Manifold.cylinder(HEIGHT, radius, circular_segments=48) - mf.Manifold.cylinder(
        HEIGHT, radius - WALL, circular_segments=48).translate((0.0, 0.0, WALL))
    x_out = radius + 0.03

    def box(x0, x1, z0, z1):
        return mf.Manifold.cube((x1 - x0, BAR, z1 - z0)).translate((x0, -BAR / 2, z0))

    bars = [box(x_out - BAR, x_out, 0.02, 0.072), box(radius - WALL, x_out, 0.02, 0.02 + BAR),
            box(radius - WALL, x_out, 0.072 - BAR, 0.072)]
    v, f, label = to_arrays([(0, body)] + [(1, b) for b in bars])
    return ObjectSurface(v, f, label, ("body", "handle"), "mesh")


def pose(approach, axis, tcp) -> np.ndarray:
    """Panda TCP pose: approach along ``approach`` (TCP z), its x along ``axis``."""
    a, x = np.asarray(approach, float), np.asarray(axis, float)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(a, x), a])
    T[:3, 3] = tcp
    return T


def handle_grasp(radius: float) -> np.ndarray:
    """From +x onto the handle's outer bar, fingers closing across its 1.2 cm (along y)."""
    return pose([-1, 0, 0], [0, 0, 1], [radius + 0.03 - BAR / 2, 0.0, 0.046])


def across_body(radius: float, z: float = 0.07) -> np.ndarray:
    """From above, fingers closing across the body along y (clear of the handle); with the
    TCP 2 cm under the rim the palm just clears it."""
    return pose([0, 0, -1], [1, 0, 0], [0.0, 0.0, z])


def geometry(surface: ObjectSurface, opening: float) -> dict[str, PartGeometry]:
    out = {}
    for k, p in enumerate(surface.part_names):
        m = surface.face_part == k
        w = part_width(surface.vertices, surface.faces, m)
        c = surface.vertices[np.unique(surface.faces[m])].mean(axis=0)
        out[p] = PartGeometry(p, c, np.array([0.0, 0.0, 1.0]), w, too_wide(w, opening, "panda"))
    return out


@pytest.fixture(scope="module")
def wide():
    s = cup(0.055)  # 11 cm across, 9 cm tall: wider than the Panda in every direction
    with Verifier(s, PANDA) as v:
        yield s, v


@pytest.fixture(scope="module")
def narrow():
    s = cup(0.03)  # 6 cm across: the Panda closes across it
    with Verifier(s, PANDA) as v:
        yield s, v


def test_panda_opens_8_cm_and_part_widths_are_the_narrowest_extent(wide):
    s, v = wide
    assert 0.078 < hand_opening(v.sim) <= 0.08
    assert v.opening == hand_opening(v.sim)
    # the body's narrowest direction is its height; the handle's its 1.2 cm thickness
    assert part_width(s.vertices, s.faces, s.face_part == 0) == pytest.approx(HEIGHT, abs=1e-3)
    assert part_width(s.vertices, s.faces, s.face_part == 1) == pytest.approx(BAR, abs=1e-3)
    assert "9.0 cm wide" in too_wide(HEIGHT, v.opening, "panda")
    assert too_wide(0.06, v.opening, "panda") == ""


def test_the_width_of_a_turned_box_is_its_shortest_edge():
    import trimesh

    for seed in range(4):
        box = trimesh.creation.box((0.02, 0.05, 0.2))
        box.apply_transform(trimesh.transformations.random_rotation_matrix(
            np.random.default_rng(seed).random(3)))
        w = part_width(box.vertices, box.faces, np.ones(len(box.faces), dtype=bool))
        assert w == pytest.approx(0.02, abs=1e-4)


def test_a_grasp_across_a_mug_wider_than_the_hand_collides_and_is_not_first(wide):
    s, v = wide
    body = v.check(pose([1, 0, 0], [0, 0, 1], [0.0, 0.0, 0.045]), "body")  # from -x, across y
    assert not body.verified and body.reason == "collision" and body.collision
    handle = v.check(handle_grasp(0.055), "handle")
    assert handle.verified, handle.reason
    assert handle.part_touch == 1.0 and handle.fingers == 2 and handle.epsilon > 0
    cands = [Candidate(body.T_obj_tcp, "body", 1, 0.9),
             Candidate(handle.T_obj_tcp, "handle", 2, 0.5)]
    parts = geometry(s, v.opening)
    assert parts["body"].too_wide and not parts["handle"].too_wide
    sel = select(v, cands, parts, wanted=2)
    assert [c.candidate.template_id for c in sel.verified] == [2]
    assert [(c.candidate.template_id, c.verdict.reason) for c in sel.failed] == [(1, "collision")]


def test_a_body_template_closing_on_the_handle_is_off_part_and_not_first(narrow):
    s, v = narrow
    on_handle = v.check(handle_grasp(0.03), "body")
    assert on_handle.reason == "off_part" and on_handle.part_touch == 0.0
    assert on_handle.fingers == 2 and not on_handle.collision
    cands = [Candidate(handle_grasp(0.03), "body", 1, 0.9),
             Candidate(across_body(0.03), "body", 2, 0.6)]
    sel = select(v, cands, geometry(s, v.opening), wanted=1)
    assert sel.verified[0].candidate.template_id == 2 and sel.verified[0].source == "template"
    assert sel.verified[0].verdict.part_touch == 1.0


def test_a_template_above_the_cup_is_adapted_down_its_axis(narrow):
    s, v = narrow
    T = across_body(0.03, z=HEIGHT + 0.02)  # fingertips 2 cm above the rim: nothing between
    first = v.check(T, "body")
    assert first.reason == "fewer_than_two_fingers"
    a = adapt(v, T, "body", point=np.zeros(3), axis=np.array([0.0, 0.0, 1.0]), first=first)
    assert a.verdict.verified and a.shift < -0.005 and a.evaluations <= v.params.adapt_evaluations
    np.testing.assert_allclose(a.verdict.T_obj_tcp[2, 3], T[2, 3] + a.shift, atol=1e-9)
    sel = select(v, [Candidate(T, "body", 7, 0.8)], geometry(s, v.opening), wanted=1)
    assert [(c.source, c.candidate.template_id) for c in sel.verified] == [("adapted", 7)]
    assert sel.adapted == 1 and sel.planned == 0


def test_when_no_template_can_be_adapted_the_part_is_planned_on(narrow):
    s, v = narrow
    far = across_body(0.03, z=0.4)  # 30 cm above the cup: no shift within 3 cm helps
    sel = select(v, [Candidate(far, "body", 3, 0.8)], geometry(s, v.opening), wanted=1, seed=0)
    assert sel.adapted == 1 and sel.planned >= 1
    assert sel.verified and sel.verified[0].source == "planned"
    assert sel.verified[0].candidate.template_id is None
    assert sel.failed[0].verdict.reason == "fewer_than_two_fingers"


def block_under_a_shelf() -> ObjectSurface:
    """A 3 cm block (part ``block``) with a slab (part ``shelf``) 14-16 cm above its centre:
    a hand grasping the block from above fits under the slab, its way in does not."""
    import manifold3d as mf

    from planner.shapes import to_arrays

    block = mf.Manifold.cube((0.03, 0.03, 0.03), center=True)
    shelf = mf.Manifold.cube((0.3, 0.3, 0.02), center=True).translate((0.0, 0.0, 0.15))
    v, f, label = to_arrays([(0, block), (1, shelf)])
    return ObjectSurface(v, f, label, ("block", "shelf"), "mesh")


def test_an_approach_through_the_object_is_refused():
    s = block_under_a_shelf()
    T = pose([0, 0, -1], [1, 0, 0], [0.0, 0.0, 0.0])  # the hand reaches 12.9 cm up
    with Verifier(s, PANDA) as v:
        d = v.check(T, "block")
        assert d.reason == "approach_collision" and d.collision and d.clearance > 0.005
        assert d.fingers == 0  # stopped there: not closed
    with Verifier(s, PANDA, complete=True) as v:  # simulate: closed all the same
        d = v.check(T, "block")
    assert d.reason == "approach_collision" and d.fingers == 2 and d.force_closure
    np.testing.assert_allclose(d.joints, [0.015, 0.015], atol=5e-4)
