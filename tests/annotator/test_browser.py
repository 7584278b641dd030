"""The real app in headless Chromium: log in, the mesh renders, a click labels a part, hands draw.

The page is opened at the UI's address (its gate) and logged in through the
login form, as a user does.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from annotator.app import start_annotator
from annotator.browser import Browser, colour_fraction, wait_for
from annotator.scene import PART_PALETTE
from db import Store
from tests.annotator.fakes import make_key


@pytest.fixture
def running(store_path):
    """The app with a browser logged in with a tutor key."""
    handle = start_annotator(store_path, port=0)
    try:
        with Browser(handle) as browser:
            browser.open(make_key(handle.app.store, "tutor"))
            yield handle, browser
    finally:
        handle.stop()


def _visible_face(session, camera_position, faces):
    """A face of ``faces`` whose centroid the camera sees directly."""
    centres = session.mesh().triangles_center[faces]
    cam = np.asarray(camera_position)
    for f, c in zip(faces, centres, strict=True):
        if session.pick_face(cam, c - cam) == f:
            return int(f), c
    raise AssertionError("no visible face")


def test_label_a_part_by_clicking_it_in_the_browser(running, store_path, objects):
    handle, browser = running
    assert browser.views.access.role == "tutor"
    label = browser.views.views["Label"]
    vocab = label.session.category.part_names
    shot = browser.settle()
    assert shot.std() > 5  # not blank
    for name in ("head", "handle"):  # both part colours of the labelled hammer are drawn
        assert colour_fraction(shot, PART_PALETTE[vocab.index(name)]) > 0.002, name

    target = [o for o in handle.app.store.list_objects("hammer") if o.status == "segmented"][0]
    label.select_object(target.id)
    browser.settle()
    gt = objects[[o.id for o in handle.app.store.list_objects()].index(target.id)]
    head_faces = np.flatnonzero(gt.face_part == gt.part_names.index("head"))
    cam = handle.app.server.get_clients()[browser.client_id].camera
    face, centre = _visible_face(label.session, cam.position, head_faces)

    clicked = threading.Event()
    handle.app.listen("label_click", lambda view, f: clicked.set())
    browser.click_world(centre)
    assert clicked.wait(10), "the click did not reach the server"
    head_segment = int(label.session.face_segment[face])
    assert label.selected == head_segment

    browser.click_button("head")
    other = Store(store_path)
    seg = other.current_segmentation(target.id)
    wait_for(lambda: other.list_parts(seg.id), timeout_s=10)
    assert [(p.name, p.segment_ids) for p in other.list_parts(seg.id)] == [
        ("head", (head_segment,))]
    other.close()


def test_grasp_view_draws_the_hand(running):
    handle, browser = running
    drawn = threading.Event()
    handle.app.listen("grasps_drawn", lambda view, n: drawn.set())
    browser.click_button("Grasps")
    assert drawn.wait(20)
    view = browser.views.views["Grasps"]
    assert view.hand_handles
    with_hands = browser.settle()
    for h in view.hand_handles:
        h.visible = False
    without = browser.settle()
    changed = np.abs(with_hands.astype(int) - without.astype(int)).max(axis=2) > 30
    assert changed.mean() > 0.002  # the hands cover a visible part of the canvas


def test_a_robot_key_sees_the_object_but_no_labelling_controls(store_path):
    handle = start_annotator(store_path, port=0)
    try:
        with Browser(handle) as browser:
            browser.open(make_key(handle.app.store, "robot"))
            page = browser.page
            page.get_by_role("button", name="Reload", exact=True).wait_for()
            assert page.get_by_text("Logged in with a robot key", exact=False).count() == 1
            for name in ("Undo", "Add part name", "head", "handle", "merge", "Re-run",
                         "Jobs", "Remove part name"):
                assert page.get_by_role("button", name=name, exact=True).count() == 0, name
            assert page.get_by_role("button", name="Category", exact=True).count() == 1
            label = browser.views.views["Label"]
            vocab = label.session.category.part_names
            shot = browser.settle()  # the labelled object is drawn in its part colours
            for name in ("head", "handle"):
                assert colour_fraction(shot, PART_PALETTE[vocab.index(name)]) > 0.002, name
    finally:
        handle.stop()
