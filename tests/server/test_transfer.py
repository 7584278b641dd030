"""The transfer service: stored templates verified on a novel object's surface, best first."""

from __future__ import annotations

import numpy as np
import pytest

from db import open_store
from planner.grasp_planner import part_frame
from planner.hands import get_hand
from planner.sim import invert
from server import pipeline, transfer
from tests.planner.test_verify import across_body, cup, handle_grasp, pose
from tests.server.apiutil import template_row

PANDA = get_hand("panda")


def _frames(surface):
    return {p: part_frame(surface.vertices, surface.faces, surface.part_mask(p))
            for p in surface.part_names}


@pytest.fixture
def store(tmp_path):
    s = open_store(tmp_path)
    pipeline.ensure_categories(s)
    pipeline.ensure_hands(s)
    yield s
    s.close()


def _store_templates(store, surface, grasps):
    """Templates ``(part, T, T_obj_tcp)`` stored relative to the surface's part frames."""
    frames = _frames(surface)
    return store.add_templates([template_row("mug", part, T, T_part_tcp=invert(frames[part])
                                             @ T_obj_tcp) for part, T, T_obj_tcp in grasps])


def test_a_wide_mug_gets_its_handle_first_and_the_body_only_on_request(store):
    wide = cup(0.055)
    across = pose([1, 0, 0], [0, 0, 1], [0.0, 0.0, 0.045])  # best T, through the wall
    body_id, handle_id = _store_templates(store, wide, [("body", 0.9, across),
                                                        ("handle", 0.5, handle_grasp(0.055))])
    opts = dict(category="mug", hand=PANDA, task=None, max_grasps=5)
    ans = transfer.answer_on_surface(store, wide, _frames(wide), **opts)
    assert [(g.template_id, g.source, g.verified) for g in ans.grasps] == [
        (handle_id, "template", True)]
    assert ans.surface == "mesh" and ans.n_verified == 1 and ans.n_failed == 1
    assert "wider than the panda hand's" in ans.too_wide["body"] and "handle" not in ans.too_wide
    every = transfer.answer_on_surface(store, wide, _frames(wide), include_unverified=True,
                                       **opts)
    assert [(g.rank, g.template_id, g.verified) for g in every.grasps] == [
        (1, handle_id, True), (2, body_id, False)]
    assert every.grasps[1].verdict.reason == "collision"
    # as before verification: T alone, the colliding body grasp first
    by_t = transfer.answer_on_surface(store, wide, _frames(wide), verify=False, **opts)
    assert [g.template_id for g in by_t.grasps] == [body_id, handle_id]
    assert by_t.surface is None and all(g.verdict is None for g in by_t.grasps)


def test_adapted_grasps_keep_their_template_and_planned_ones_have_none(store):
    narrow = cup(0.03)
    above = across_body(0.03, z=0.11)  # fingertips above the rim
    (tid,) = _store_templates(store, narrow, [("body", 0.7, above)])
    ans = transfer.answer_on_surface(store, narrow, _frames(narrow), category="mug", hand=PANDA,
                                     task=None, max_grasps=1)
    (g,) = ans.grasps
    assert (g.source, g.template_id, g.transferability, g.verified) == ("adapted", tid, 0.7, True)
    assert ans.adapted == 1 and ans.planned == 0
    away = np.eye(4)
    away[0, 3] = 0.3
    store.add_templates([template_row("mug", "handle", 0.9, T_part_tcp=away)])
    ans = transfer.answer_on_surface(store, narrow, {"handle": _frames(narrow)["handle"]},
                                     category="mug", hand=PANDA, task=None, max_grasps=1)
    (g,) = ans.grasps  # 30 cm off the handle: no move of 3 cm helps, the planner does
    assert g.source == "planned" and g.template_id is None and g.transferability is None
    assert g.verified and g.part == "handle" and ans.planned >= 1
