"""Templates: order by T, pagination, and the tutors' rules (prohibited parts, handover)."""

import numpy as np

from planner.categories import Category, PartSpec
from server.api.models import TemplatePage
from tests.server.apiutil import template_row

KNIFE = Category(
    "knife",
    (PartSpec("blade", "action", grasp_prohibited=True, tasks=("use",)),
     PartSpec("handle", "handle", tasks=("use", "handover")),
     PartSpec("bolster", "none", tasks=("use", "handover"))),
    default_count=0, length_m=(0.15, 0.35), description="test category",
)


def _knife_templates(api):
    api.store.ensure_categories([KNIFE])
    rng = np.random.default_rng(0)
    rows = [template_row("knife", part, float(t))
            for part in ("blade", "handle", "bolster") for t in rng.random(7)]
    rows.append(template_row("knife", "handle", 0.5, hand="barrett_bh8"))
    ids = api.store.add_templates(rows)
    return {i: r for i, r in zip(ids, rows, strict=True)}


def _expected(rows, parts, hand="panda"):
    keep = [(-r["transferability"], i) for i, r in rows.items()
            if r["part_name"] in parts and r["hand"] == hand]
    return [i for _, i in sorted(keep)]


def _all_pages(api, limit, **params):
    ids, offset = [], 0
    while offset is not None:
        page = api.get("/api/v1/templates", params={**params, "limit": limit,
                                                    "offset": offset}).json()
        TemplatePage.model_validate(page)  # the hand-built JSON keeps to the schema
        ids += [t["id"] for t in page["items"]]
        assert len(page["items"]) <= limit
        offset = page["next_offset"]
    return ids, page


def test_prohibited_part_never_offered_and_pages_merge_in_order(api):
    rows = _knife_templates(api)
    ids, page = _all_pages(api, 3, category="knife", hand="panda")
    assert ids == _expected(rows, {"handle", "bolster"})  # 14 of 21 panda templates
    assert page["excluded_parts"] == [{"part": "blade", "reason": "grasp-prohibited"}]
    r = api.get("/api/v1/templates", params={"category": "knife", "part": "blade"}).json()
    assert r["items"] == [] and r["next_offset"] is None


def test_handover_leaves_the_handle_free(api):
    rows = _knife_templates(api)
    ids, page = _all_pages(api, 4, category="knife", task="handover", hand="panda")
    assert ids == _expected(rows, {"bolster"})
    assert {e["part"] for e in page["excluded_parts"]} == {"blade", "handle"}
    # the task list filters too: no part of the knife is tagged for "store"
    r = api.get("/api/v1/templates", params={"category": "knife", "task": "store"}).json()
    assert r["items"] == []


def test_template_fields_and_single_part_and_hand(api):
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [0.01, 0.02, 0.03]
    (tid,) = api.store.add_templates([{**template_row("mug", "handle", 0.7, T_part_tcp=T),
                                       "part_touch": 0.625}])
    api.store.add_templates([template_row("mug", "body", 0.9), template_row("mug", "body", 0.8)])
    page = api.get("/api/v1/templates", params={"category": "mug", "part": "handle"}).json()
    assert TemplatePage.model_validate(page).items[0].pose_in_part.position.x == 0.01
    (t,) = page["items"]
    assert t["id"] == tid and t["part"] == "handle" and t["hand"] == "panda"
    assert t["functional_label"] == "handle" and t["tasks"] == ["use", "pour"]
    assert t["transferability"] == 0.7 and t["sc_success_rate"] == 0.8
    assert t["part_touch"] == 0.625
    pose = t["pose_in_part"]
    assert pose["position"] == {"x": 0.01, "y": 0.02, "z": 0.03}
    s = np.sqrt(0.5)
    np.testing.assert_allclose([pose["orientation"][k] for k in "xyzw"], [0, 0, s, s])
    ts = [t["transferability"] for t in
          api.get("/api/v1/templates", params={"category": "mug"}).json()["items"]]
    assert ts == [0.9, 0.8, 0.7]
    body = api.get("/api/v1/templates", params={"category": "mug", "part": "body"}).json()
    assert [t["part_touch"] for t in body["items"]] == [None, None]  # not measured
    one = api.get("/api/v1/templates", params={"category": "mug", "limit": 1}).json()
    assert one["next_offset"] == 1 and one["items"][0]["transferability"] == 0.9
    assert api.get("/api/v1/templates", params={"category": "mug", "hand": "barrett_bh8"}
                   ).json()["items"] == []


def test_bad_queries(api):
    def status(**params):
        return api.get("/api/v1/templates", params=params).status_code

    r = api.get("/api/v1/templates", params={"category": "chair"})
    assert r.status_code == 422 and "unknown category 'chair'" in r.json()["detail"]
    assert status(category="mug", part="blade") == 422
    assert status(category="mug", hand="shadow") == 404
    assert status(category="mug", limit=0) == 422
    assert status(category="mug", limit=501) == 422
    assert status(category="mug", offset=-1) == 422
    assert status(category="mug", limit="ten") == 422
    assert status() == 422
    assert api.client.get("/api/v1/templates", params={"category": "mug"}).status_code == 401
