"""Removing a part name over REST: admin only, refused (409) while anything uses it."""

import numpy as np

from planner.dataset import generate_object
from server import pipeline, vocabulary

URL = "/api/v1/categories/hammer/parts"


def test_an_admin_removes_an_unused_part_name(api):
    vocabulary.add_part_name(api.store, "hammer", "claw", "action")
    assert api.delete(f"{URL}/claw", "robot").status_code == 403
    assert api.delete(f"{URL}/claw", "tutor").status_code == 403
    assert api.client.delete(f"{URL}/claw").status_code == 401
    r = api.delete(f"{URL}/claw", "admin")
    assert r.status_code == 204
    parts = [p["name"] for p in api.get("/api/v1/categories/hammer").json()["parts"]]
    assert parts == ["head", "handle"]
    assert api.delete(f"{URL}/claw", "admin").status_code == 404
    assert api.delete("/api/v1/categories/anvil/parts/claw", "admin").status_code == 404


def test_a_used_or_built_in_part_name_is_refused_with_409_and_kept(api):
    store = api.store
    obj = generate_object("hammer", 0, 0, resolution=24)
    pipeline.store_generated(store, [obj])
    oid = store.list_objects()[0].id
    vocabulary.add_part_name(store, "hammer", "claw")
    seg = np.where(obj.face_part < 0, 0, obj.face_part)
    sid = store.add_segmentation(oid, segment=seg, sdf=None, params={}, mode="ground_truth",
                                 parts=[dict(name="claw", segment_ids=[0])])
    r = api.delete(f"{URL}/claw", "admin")
    assert r.status_code == 409 and "still used" in r.json()["detail"]
    assert "claw" in store.get_category("hammer").part_names
    # Relabelled, then removed; the ground truth keeps the built-in names in use.
    store.update_parts(sid, [dict(name="handle", segment_ids=[0])],
                       expected_version=store.get_segmentation(sid).version)
    assert api.delete(f"{URL}/claw", "admin").status_code == 204
    r = api.delete(f"{URL}/head", "admin")
    assert r.status_code == 409 and "built-in" in r.json()["detail"]
    assert store.part_name_uses("hammer", "head") == {"ground_truth": 1}
    assert store.check() == []


def test_part_names_follow_the_name_rule_and_the_vocabulary_limit(api):
    import pytest

    from planner.categories import MAX_PARTS

    for bad in ("x" * 65, "<b>", "two words", ""):
        with pytest.raises(ValueError):
            vocabulary.add_part_name(api.store, "hammer", bad)
    for k in range(MAX_PARTS - 2):
        vocabulary.add_part_name(api.store, "hammer", f"p{k}")
    with pytest.raises(ValueError, match="the most allowed"):
        vocabulary.add_part_name(api.store, "hammer", "one_more")
    assert len(api.store.get_category("hammer").part_names) == MAX_PARTS
