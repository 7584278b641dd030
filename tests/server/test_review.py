"""Objects whose naming misses a category part: marked needs_review, skipped, cleared."""

from __future__ import annotations

import pytest

from db import Store
from planner import dataset
from server import pipeline
from server.cli import main
from server.templates import load_instances
from tests.planner import novel_shapes


@pytest.fixture()
def store(tmp_path):
    objs = [dataset.generate_object("hammer", i, 0, resolution=24) for i in range(3)]
    with Store(tmp_path / "partgrasp.sqlite") as s:
        pipeline.store_generated(s, objs)
        for row in s.list_objects():
            pipeline.segment_ground_truth(s, row.id)  # segment 0 = head, 1 = handle
        yield s


def _name_all_handle(store, name):
    """What the SDF did to hammer_015: one "handle" over head and handle."""
    obj = store.find_object(name)
    seg = store.current_segmentation(obj.id)
    return store.update_parts(seg.id, [{"name": "handle", "segment_ids": [0, 1]}],
                              expected_version=seg.version)


def test_missing_part_is_listed_skipped_by_template_builds_and_cleared_by_labelling(
        store, capsys):
    v = _name_all_handle(store, "hammer_001")
    obj = store.find_object("hammer_001")
    assert obj.status == "needs_review" and obj.review == ("no face is named 'head'",)

    assert main(["--home", str(store.path.parent), "objects", "list"]) == 0
    lines = {ln.split()[1]: ln for ln in capsys.readouterr().out.splitlines()[1:]}
    assert lines["hammer_001"].endswith("needs_review (no face is named 'head')")
    assert lines["hammer_000"].endswith("labelled")

    # a template build on the stored labels leaves it out entirely: its "handle" holds the head
    parts = load_instances(store, "hammer", labels="stored")
    assert [i.name for i in parts["handle"]] == ["hammer_000", "hammer_002"]
    assert [i.name for i in parts["head"]] == ["hammer_000", "hammer_002"]
    # the ground truth of a generated object is complete whatever its stored labels
    assert len(load_instances(store, "hammer")["handle"]) == 3
    assert pipeline.demo_summary(store, "panda")["hammer"]["needs_review"] == 1

    seg = store.current_segmentation(obj.id)
    store.update_parts(seg.id, [{"name": "head", "segment_ids": [0]},
                                {"name": "handle", "segment_ids": [1]}], expected_version=v)
    assert store.find_object("hammer_001").status == "labelled"
    assert len(load_instances(store, "hammer", labels="stored")["handle"]) == 3
    assert pipeline.demo_summary(store, "panda")["hammer"]["needs_review"] == 0


def test_segmenting_a_stored_barrel_mug_names_its_handle(tmp_path, capsys):
    with Store(tmp_path / "partgrasp.sqlite") as store:
        pipeline.store_generated(store, [novel_shapes.barrel_mug()])
        (row,) = store.list_objects()
        r = pipeline.segment_object(store, row.id)
        assert r.review == ()
        assert {"body", "handle"} <= set(r.part_of_segment.values())
        seg = store.current_segmentation(row.id)
        assert seg.n_segments == r.segmentation.n_segments
        assert (seg.face_segment == r.segmentation.segment).all()
        assert store.get_object(row.id).status == "labelled"


def test_matching_statistics_leave_out_an_imported_object_that_needs_review(tmp_path):
    from server.online import _labelled_meshes

    with Store(tmp_path / "partgrasp.sqlite") as store:
        pipeline.ensure_categories(store)
        for o in (novel_shapes.barrel_mug(), novel_shapes.wide_mug()):
            oid = store.add_object(name=o.name, category="mug", vertices=o.vertices,
                                   faces=o.faces, source="imported")
            store.add_segmentation(oid, segment=o.face_part, sdf=None, params={}, mode="test",
                                   parts=[{"name": "body", "segment": 0},
                                          {"name": "handle", "segment": 1}])
        assert len(_labelled_meshes(store, "mug")) == 2
        wide = store.find_object("wide_mug")
        seg = store.current_segmentation(wide.id)
        store.update_parts(seg.id, [{"name": "body", "segment_ids": [0, 1]}],
                           expected_version=seg.version)
        (kept,) = _labelled_meshes(store, "mug")
        assert len(kept[1]) == len(novel_shapes.barrel_mug().faces)
