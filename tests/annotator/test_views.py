"""Category, grasp, transfer, plot and job views called directly (no browser)."""

from __future__ import annotations

import numpy as np
import pytest

from annotator.category_view import CategoryView, flag_inconsistent
from annotator.grasps import (
    NO_VALUE_COLOR,
    GraspView,
    TransferView,
    friction_cones,
    posed_hand,
)
from annotator.jobs_view import JobsView
from annotator.plots import PlotsView, fig6, fig7
from annotator.scene import value_colors
from planner import hand_mesh, hands
from tests.annotator.fakes import logged_in, make_key


class _Label:
    opened = None

    def select_object(self, oid):
        self.opened = oid


def test_category_view_colours_parts_alike_and_flags_a_swapped_label(env):
    app, client = env
    view = CategoryView(app, client, logged_in(app.store, "robot"))
    view.category_dd.value = "hammer"
    rows = view.show()
    assert [r["object"] for r in rows] == [o.name for o in app.store.list_objects("hammer")]
    heads = [m.handles[0].color for m in view.meshes[:3]]
    assert len(set(map(tuple, heads))) == 1  # same colour for "head" on every instance
    assert view.flagged == set()
    # Swap head and handle on one instance: its parts' heights now disagree with the others.
    obj = app.store.list_objects("hammer")[1]
    seg = app.store.current_segmentation(obj.id)
    app.store.update_parts(seg.id, [dict(name="head", segment_ids=[1]),
                                    dict(name="handle", segment_ids=[0])],
                           expected_version=seg.version)
    view.show()
    assert view.flagged == {(obj.name, "head"), (obj.name, "handle")}
    assert "(?)" in view.table_md.content
    assert flag_inconsistent([]) == set()
    # Clicking an instance opens it in the labelling view.
    app.clients[client.client_id] = type("CV", (), {"views": {"Label": _Label()}})()
    app.show_view = lambda cid, name: None
    view.open_in_labelling(obj.id)
    assert app.clients[client.client_id].views["Label"].opened == obj.id


def test_grasp_view_draws_the_posed_hand_and_shows_numbers(env):
    app, client = env
    view = GraspView(app, client, logged_in(app.store, "robot"))
    obj = app.store.list_objects("hammer")[0]
    view.set_object(obj.id)
    assert view.part_dd.value == "handle"
    view.visible = True
    shown = view.show()
    grasps = app.store.list_grasps(obj.id, "handle", "panda")
    assert len(shown) == len(grasps) == len(view.hand_handles)
    g = max(grasps, key=lambda r: r.epsilon)
    T = g.T_object_part @ g.T_part_tcp
    np.testing.assert_allclose(shown[0].T_obj_tcp, T)
    # The drawn vertices are the URDF visuals posed at the grasp's joints, in the object frame.
    parts = hand_mesh.hand_parts(hands.get_hand("panda"), g.joints)
    v0 = parts[0].vertices[0] @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(view.hand_handles[0].vertices[0], v0, atol=1e-6)
    text = view.select(shown[0])
    assert f"grasp {g.id}" in text and "epsilon" in text and "T: 0.9" in text
    view.contacts_cb.value = True
    view._draw_contacts()
    assert len(view.extra) == 2  # contact points and friction cones
    view.color_dd.value = "T"  # only the grasps that became templates have a T
    view.show()
    with_t = [("T" in s.numbers) for s in view.shown]
    assert 0 < sum(with_t) < len(with_t)
    grey = [tuple(h.color) == NO_VALUE_COLOR for h in view.hand_handles]
    assert grey == [not t for t in with_t]
    view.set_source("templates")
    assert [s.kind for s in view.shown] == ["template", "template"]
    assert view.shown[0].numbers["T"] == pytest.approx(0.9)
    best, worst = value_colors(np.array([1.0, 0.0]), 0.0, 1.0)
    assert tuple(view.hand_handles[0].color) == tuple(best)  # highest T: green
    assert tuple(view.hand_handles[1].color) == tuple(worst)  # lowest T: red


def test_friction_cone_apex_at_contact_opening_along_the_normal():
    c = np.array([[0.1, 0.2, 0.3, 0.0, 0.0, 1.0]])
    v, f = friction_cones(c, mu=0.5, height=0.01)
    assert np.min(np.linalg.norm(v - c[0, :3], axis=1)) < 1e-7  # apex on the contact
    assert v[:, 2].max() == pytest.approx(0.31, abs=1e-6)
    assert np.abs(v[:, :2] - [0.1, 0.2]).max() == pytest.approx(0.005, abs=1e-6)
    hv, hf = posed_hand(hands.get_hand("panda"), np.eye(4), None)
    assert hf.max() < len(hv)


def test_transfer_view_applies_a_template_to_every_labelled_instance(env):
    app, client = env
    view = TransferView(app, client, logged_in(app.store, "robot"))
    view.category_dd.value = "hammer"
    view.refresh_templates()
    outcomes = view.apply()
    labelled = [o.id for o in app.store.list_objects("hammer") if o.status != "segmented"]
    assert [o.object_id for o in outcomes] == labelled
    assert {o.outcome for o in outcomes} <= {"success", "collision", "no force closure"}
    # On the object the grasp was planned on, the template's pose reproduces the grasp.
    assert outcomes[0].outcome == "success"
    assert "instances succeed" in view.table_md.content


METRICS = {
    "percentages": [5, 50, 100],
    "parts": [{"category": "hammer", "part": "head", "folds": 3, "success_all": 0.5,
               "success_top5": 0.8, "success_top5_optimised": 0.9},
              {"category": "hammer", "part": "handle", "folds": 3, "success_all": 0.6,
               "success_top5": 0.7, "success_top5_optimised": None}],
    "categories": {"hammer": {"folds": 6, "curve": [0.75, 0.6, 0.55]}},
    "overall": {"folds": 6, "success_all": 0.55, "success_top5": 0.75,
                "success_top5_optimised": 0.9, "curve": [0.75, 0.6, 0.55]},
}


def test_fig6_and_fig7_plot_the_stored_numbers(env):
    f6 = fig6(METRICS)
    assert [t.name for t in f6.data] == ["all grasps", "top 5 % by T", "top 5 % by T, optimised"]
    assert list(f6.data[1].y) == [80.0, 70.0] and list(f6.data[2].y) == [90.0, None]
    assert list(f6.data[0].x) == ["hammer/head", "hammer/handle"]
    f7 = fig7(METRICS)
    assert list(f7.data[0].x) == [5, 50, 100]
    np.testing.assert_allclose(list(f7.data[0].y), [75.0, 60.0, 55.0])
    app, client = env
    app.store.add_evaluation("leave_one_out", METRICS, category="hammer", hand="panda")
    view = PlotsView(app, client, logged_in(app.store, "robot"))
    view.set_visible(True)
    assert len(view.plot_handles) == 2
    assert "55.0 %" in view.info_md.content


def test_jobs_view_starts_lists_and_cancels(env, monkeypatch):
    from server import jobs

    app, client = env
    spawned = []
    monkeypatch.setattr(jobs, "spawn", lambda path, jid, **kw: spawned.append(jid))
    view = JobsView(app, client, logged_in(app.store, "tutor"))
    view.category_dd.value = "hammer"
    jid = view.start("templates_build")
    assert spawned == [jid]
    job = app.store.get_job(jid)
    assert (job.kind, job.status, job.params["category"], job.params["per_part"]) == (
        "templates_build", "queued", "hammer", 10)
    assert jid in view.job_widgets
    status = view.cancel(jid)
    assert status["status"] == "cancelled"
    assert jid not in view.job_widgets and "cancelled" in view.finished_md.content
    view.labels_dd.value = "bogus"  # refused by the job kind's check: a notification
    assert view.start("evaluate") is None
    assert client.notifications[-1][0] == "Cannot start"


def test_start_annotator_reports_the_real_port_and_keeps_tutor_part_names(store_path):
    from annotator.app import start_annotator
    from server.cli import build_parser, cmd_ui

    first = start_annotator(store_path, port=0)
    try:
        assert first.app.store.get_category("hammer").part_names == ("head", "handle")
        second = start_annotator(store_path, port=first.port)  # busy: viser moves on
        try:
            assert second.port != first.port
            assert second.url == f"http://127.0.0.1:{second.port}/"
        finally:
            second.stop()
        store = first.app.store
        from annotator.state import LabelSession

        session = LabelSession(store, store.list_objects("hammer")[0].id)
        assert session.add_part_name("claw").ok
        assert session.assign(0, "claw").ok
    finally:
        first.stop()
    again = start_annotator(store_path, port=0)  # a server restart
    try:
        assert "claw" in again.app.store.get_category("hammer").part_names
        session = LabelSession(again.app.store, again.app.store.list_objects("hammer")[0].id)
        assert session.part_of(0).name == "claw"
        assert session.set_labels("claw", functional_label="action").ok  # still saveable
    finally:
        again.stop()
    args = build_parser().parse_args(["ui", "--port", "0", "--host", "127.0.0.1"])
    assert args.func is cmd_ui and args.port == 0


def test_a_login_builds_only_the_labelling_view_and_sends_its_object_before_any_gui(env):
    app, client = env
    order = []

    class SpyGui:  # records the GUI calls, in order with the object being sent
        def __getattr__(self, name):
            attr = getattr(client.server_gui, name)
            if name.startswith(("add_", "configure_")):
                order.append(name)
            return attr

    client.server_gui, client.gui = client.gui, SpyGui()
    app.listen("object_sent", lambda cid, oid: order.append(("object", oid)))
    app._on_connect(client)
    cv = app.clients[client.client_id]
    assert cv.views == {} and ("object", 1) not in order  # the login form only
    order.clear()
    assert app.login(client.client_id, make_key(app.store, "tutor")).role == "tutor"
    first = next(o for c in app.store.list_categories() for o in app.store.list_objects(c.name))
    assert order[0] == ("object", first.id)
    assert len(order) > 10  # the GUI came after it
    assert list(cv.views) == ["Label"] and cv.views["Label"].folder.visible
    app.show_view(client.client_id, "Grasps")  # built when first shown
    assert list(cv.views) == ["Label", "Grasps"] and cv.active == "Grasps"
    assert not cv.views["Label"].folder.visible and cv.views["Grasps"].folder.visible
