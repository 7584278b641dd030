"""Labelling handlers called directly (no browser): labels, merge, brush, undo, conflicts."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from annotator.app import AnnotatorApp
from annotator.labelling import LabellingView
from annotator.state import TUTOR_MODE, LabelSession
from db import Store
from server import pipeline
from tests.annotator.fakes import FakeClient, logged_in, ray_at


@pytest.fixture
def view(store_path):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    store = Store(store_path)
    app = AnnotatorApp(store, server, store_path)
    v = LabellingView(app, FakeClient(server), logged_in(store, "tutor"))
    yield v
    server.stop()
    store.close()


def _hammer(view, k):
    return view.store.list_objects("hammer")[k]


def test_click_casts_the_ray_and_selects_the_faces_segment(view, objects):
    obj = _hammer(view, 0)
    view.select_object(obj.id)
    gt = objects[0]
    head = int(np.flatnonzero(gt.face_part == gt.part_names.index("head"))[5])
    view._on_segment_click(0, ray_at(gt.vertices, gt.faces, head))
    assert view.selected == gt.part_names.index("head")
    assert view.session.part_of(view.selected).name == "head"
    assert view.last_timings["click_to_recolour_s"] < 1.0
    # The selected segment is drawn highlighted, the others in their part colours.
    assert tuple(view.mesh.handles[view.selected].color) == (255, 215, 0)


def test_assign_label_and_attributes_reach_the_store_and_survive_reload(view, store_path):
    obj = _hammer(view, 3)  # segmented, unlabelled
    view.select_object(obj.id)
    assert obj.status == "segmented"
    view.select_segment(0)
    assert view.assign_part("handle").ok
    assert view.set_functional_label("attention").ok
    assert view.set_grasp_prohibited(True).ok
    assert view.set_tasks("handover, pour").ok
    other = Store(store_path)  # what another process (or a restarted server) sees
    seg = other.current_segmentation(obj.id)
    (part,) = other.list_parts(seg.id)
    assert (part.name, part.segment_ids, part.functional_label, part.grasp_prohibited,
            part.tasks) == ("handle", (0,), "attention", True, ("handover", "pour"))
    # the head is not named yet: marked for review, in the dropdown and the status text
    assert other.get_object(obj.id).status == "needs_review"
    assert f"{obj.id}: {obj.name} [needs_review] ! no head" in view.object_dd.options
    assert "Needs review**: no face is named &#39;head&#39;" in view.status_md.content
    other.close()
    fresh = LabelSession(view.store, obj.id)  # a browser reload builds a new session
    assert fresh.segment_part_names() == ["handle", None]
    view.select_segment(1)
    assert view.assign_part("head").ok  # naming every part clears the mark
    assert view.store.get_object(obj.id).status == "labelled"
    assert f"{obj.id}: {obj.name} [labelled]" in view.object_dd.options
    assert "Needs review" not in view.status_md.content


def test_version_conflict_is_reported_and_nothing_is_overwritten(view, store_path):
    obj = _hammer(view, 1)
    view.select_object(obj.id)
    seg = view.session.segmentation
    other = Store(store_path)  # a second tutor saves the same object first
    other.update_parts(seg.id, [dict(name="head", segment_ids=[0, 1])],
                       expected_version=seg.version)
    view.select_segment(0)
    res = view.assign_part("handle")
    assert not res.ok and res.conflict
    assert "another tutor saved" in res.message
    assert view.client.notifications[-1][0] == "Not saved"
    parts = other.list_parts(seg.id)
    assert [(p.name, p.segment_ids) for p in parts] == [("head", (0, 1))]
    view.reload()
    assert view.session.segment_part_names() == ["head", "head"]
    assert view.assign_part("handle").ok  # after reloading, the edit goes through
    other.close()


def test_merge_brush_and_undo_store_versioned_tutor_segmentations(view, objects):
    obj = _hammer(view, 0)
    view.select_object(obj.id)
    gt = objects[0]
    first_seg = view.session.segmentation.id
    head, handle = gt.part_names.index("head"), gt.part_names.index("handle")

    # Brush: paint the handle faces near the head into the head segment.
    view.select_segment(head)
    view.set_mode("brush")
    view.radius_sl.value = 20
    boundary = np.flatnonzero(gt.face_part == handle)
    top = boundary[np.argmax(gt.vertices[gt.faces[boundary]][:, :, 2].mean(axis=1))]
    view.click_face(int(top))
    seg2 = view.session.segmentation
    assert seg2.mode == TUTOR_MODE and seg2.id != first_seg
    moved = (np.asarray(seg2.face_segment) == head) & (gt.face_part == handle)
    centres = gt.vertices[gt.faces].mean(axis=1)
    expect = (np.linalg.norm(centres - centres[top], axis=1) <= 0.02) & (gt.face_part == handle)
    np.testing.assert_array_equal(moved, expect)
    assert [p.name for p in view.session.parts] == ["head", "handle"]

    # Merge the handle into the head: one segment, labelled head.
    view.set_mode("merge")
    view.click_face(int(boundary[0]))
    seg3 = view.session.segmentation
    assert seg3.n_segments == 1 and seg3.id != seg2.id
    assert view.session.segment_part_names() == ["head"]

    # Undo twice: back to the brushed, then to the original segmentation and labels.
    assert view.undo().ok
    assert view.session.segmentation.id == seg2.id
    assert view.undo().ok
    assert view.session.segmentation.id == first_seg
    np.testing.assert_array_equal(view.session.face_segment,
                                  np.where(gt.face_part < 0, 0, gt.face_part))
    assert view.session.segment_part_names() == list(gt.part_names)
    assert not view.undo().ok


def test_segmentation_edit_conflicts_with_a_concurrent_label_save(view, store_path):
    obj = _hammer(view, 2)
    view.select_object(obj.id)
    seg = view.session.segmentation
    other = Store(store_path)
    other.update_parts(seg.id, [dict(name="handle", segment_ids=[0, 1])],
                       expected_version=seg.version)
    res = view.merge(0, 1)
    assert res.conflict
    assert other.current_segmentation(obj.id).id == seg.id  # no new current segmentation
    other.close()


def _saved(store, object_id):
    """What robots are served and what every stored segmentation holds: the current
    segmentation's id, then per segmentation its labels' version and parts."""
    current = store.current_segmentation(object_id).id
    return current, {s.id: (s.version, [(p.name, p.segment_ids) for p in store.list_parts(s.id)])
                     for s in store.list_segmentations(object_id)}


def test_a_label_save_after_a_resegmentation_elsewhere_is_refused_and_changes_nothing(
        view, store_path):
    obj = _hammer(view, 1)
    view.select_object(obj.id)  # tab A holds the ground-truth segmentation
    held = view.session.segmentation.id
    other = Store(store_path)  # the CLI's `segment --object` in another process
    new = pipeline.segment_object(other, obj.id).segmentation_id
    before = _saved(other, obj.id)
    assert before[0] == new != held
    view.select_segment(0)
    for res in (view.assign_part("handle"), view.set_functional_label("attention"),
                view.session.apply_parts({0: "head", 1: "handle"}, "proposal")):
        assert not res.ok and res.conflict
        assert f"was re-segmented since you opened it (now segmentation {new}, you see " \
               f"{held}); reload" in res.message
    assert view.client.notifications[-1][0] == "Not saved"
    assert _saved(other, obj.id) == before  # neither the old nor the new labels changed
    view.reload()
    assert view.session.segmentation.id == new
    assert view.assign_part("handle").ok  # after reloading, the save goes to the new one
    assert other.current_segmentation(obj.id).id == new
    assert view.session.part_of(0).name == "handle"
    other.close()


def test_undo_after_a_resegmentation_elsewhere_is_refused_and_changes_nothing(
        view, store_path):
    obj = _hammer(view, 1)
    view.select_object(obj.id)
    view.select_segment(0)
    assert view.assign_part("head").ok  # something to undo on segmentation 1
    other = Store(store_path)
    pipeline.segment_object(other, obj.id)
    before = _saved(other, obj.id)
    res = view.undo()
    assert not res.ok and res.conflict and "re-segmented" in res.message
    assert _saved(other, obj.id) == before


def test_undo_of_a_merge_is_refused_once_another_tab_labelled_the_merged_segmentation(
        view, store_path):
    obj = _hammer(view, 1)
    view.select_object(obj.id)
    assert view.merge(0, 1).ok  # tab A: a tutor segmentation, current
    merged = view.session.segmentation
    other = LabelSession(Store(store_path), obj.id)  # tab B labels the merged one
    assert other.assign(0, "handle").ok
    before = _saved(other.store, obj.id)
    res = view.undo()  # would make segmentation 1 current again, dropping B's labels
    assert not res.ok and res.conflict and "another tutor saved" in res.message
    assert _saved(other.store, obj.id) == before and before[0] == merged.id
    other.store.close()


def test_an_accepted_rerun_after_a_resegmentation_elsewhere_is_refused(view, store_path):
    obj = _hammer(view, 3)  # segmented, unlabelled
    view.select_object(obj.id)
    other = Store(store_path)
    pipeline.segment_object(other, obj.id)
    before = _saved(other, obj.id)
    n_faces = view.session.faces.shape[0]
    res = view.session.apply_segmentation(np.zeros(n_faces, np.int32), None, {0: "head"},
                                          {"clusters": 1, "smoothing": 0.5})
    assert not res.ok and res.conflict and "re-segmented" in res.message
    assert _saved(other, obj.id) == before  # no segmentation added, none made current
    other.close()


def test_new_part_name_and_proposal_for_an_unlabelled_instance(view, objects):
    obj = _hammer(view, 3)
    view.select_object(obj.id)
    proposal = view.propose()
    gt = objects[3]
    assert proposal == {i: n for i, n in enumerate(gt.part_names)}
    assert view.confirm_proposal().ok
    assert view.session.segment_part_names() == list(gt.part_names)
    assert view.add_part_name("claw").ok
    assert "claw" in view.store.get_category("hammer").part_names
    view.select_segment(0)
    assert view.assign_part("claw").ok
    assert view.session.part_of(0).name == "claw"


def test_click_drag_brush_paints_the_faces_under_the_pointer(view, objects):
    from types import SimpleNamespace

    obj = _hammer(view, 0)
    view.select_object(obj.id)
    gt = objects[0]
    head, handle = gt.part_names.index("head"), gt.part_names.index("handle")
    view.select_segment(head)
    view.set_mode("brush")
    view.radius_sl.value = 5
    centres = gt.vertices[gt.faces].mean(axis=1)
    normals = np.cross(*(gt.vertices[gt.faces][:, k] - gt.vertices[gt.faces][:, 0]
                         for k in (1, 2)))
    # Handle faces facing -y, low on the handle: drag the pointer over them from the front.
    cand = np.flatnonzero((gt.face_part == handle) & (normals[:, 1] < 0)
                          & (centres[:, 2] < 0.1))[:3]
    camera = SimpleNamespace(position=(0.0, -1.0, 0.05))
    client = SimpleNamespace(camera=camera)
    for phase, face in zip(("start", "update", "end"), cand, strict=True):
        # end_position: a point on the ray from the camera through the face centre.
        p = np.asarray(camera.position) + 0.5 * (centres[face] - camera.position)
        view._on_segment_drag(handle, SimpleNamespace(phase=phase, client=client,
                                                      end_position=tuple(p)))
    seg = np.asarray(view.session.face_segment)
    painted = (seg == view.selected) & (gt.face_part == handle)
    assert painted[cand].all()
    assert view.session.segmentation.mode == "tutor_edit"
    # Only faces within the radius of the three hit points moved.
    dist = np.min(np.linalg.norm(centres[:, None] - centres[cand][None], axis=2), axis=1)
    assert not painted[dist > 0.02].any()


def test_rerun_with_other_values_then_accept(view, store_path):
    obj = _hammer(view, 3)
    view.select_object(obj.id)
    before = view.session.segmentation.id
    view.rerun(2, 0.5)
    segment, sdf, proposal, params = view.candidate
    assert params == {"clusters": 2, "smoothing": 0.5}
    assert len(view.candidate_mesh.handles) == segment.max() + 1  # shown beside the current
    assert view.session.segmentation.id == before  # nothing stored before accepting
    assert set(proposal.values()) <= {"head", "handle", None}
    assert view.accept_rerun().ok
    seg = Store(store_path).current_segmentation(obj.id)
    assert seg.id != before and seg.mode == "tutor_edit"
    assert seg.params["clusters"] == 2 and seg.params["from_segmentation"] == before
    np.testing.assert_array_equal(seg.face_segment, segment)
    assert view.candidate is None and not view.candidate_mesh.handles


def test_proposal_falls_back_to_part_mapping_without_labelled_instances(view, objects):
    from annotator.proposal import propose_parts

    mug = view.store.list_objects("mug")[0]
    seg = view.store.current_segmentation(mug.id)
    proposal, source = propose_parts(view.store, mug.id)
    assert source == "part_mapping"
    assert set(proposal) == set(range(seg.n_segments))
    gt = objects[4]
    body = gt.part_names.index("body")
    assert proposal[body] == "body"  # the big container segment is recognised


def test_a_closed_object_is_drawn_front_faces_only_and_an_open_one_both(view):
    obj = _hammer(view, 0)
    view.select_object(obj.id)
    assert view.session.closed
    assert {h.side for h in view.mesh.handles} == {"front"}
    # The same object with a hole (as many scans are): both sides, in place.
    v, f = view.store.object_mesh(obj.id)
    view.session.faces = f[1:]
    view.session._closed = None
    view.session.face_segment = view.session.face_segment[1:]
    view.redraw(full=True)
    assert not view.session.closed
    assert {h.side for h in view.mesh.handles} == {"double"}
