"""Roles, login, name rules and escaping, with the views' handlers called directly (no browser).

Each view is built for a client logged in with a real key made in the test's
store (``tests.annotator.fakes.logged_in``), the check the login form runs.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from annotator.category_view import CategoryView
from annotator.jobs_view import JobsView
from annotator.labelling import LabellingView
from annotator.markup import escape
from annotator.scene import legend_html
from planner.categories import check_name
from server.api.models import Name
from server.auth import hash_key
from tests.annotator.fakes import logged_in, make_key

EVIL = '<img src=x onerror="alert(1)">{alert(2)}*x*|`y`'
"""A string that runs script if placed unescaped in viser HTML (onerror) or MDX ({...})."""


def _snapshot(store) -> tuple:
    """Everything a labelling handler could change: vocabularies, segmentations, parts, jobs."""
    segs = [(s.id, s.version) for o in store.list_objects() for s in store.list_segmentations(o.id)]
    parts = [(p.segmentation_id, p.name, p.segment_ids, p.functional_label, p.grasp_prohibited,
              p.tasks) for sid, _ in segs for p in store.list_parts(sid)]
    return ([c.parts for c in store.list_categories()], segs, parts,
            [o.current_segmentation_id for o in store.list_objects()], store.list_jobs())


def _guarded(cls) -> dict[str, str]:
    return {name: fn.required_role for name, fn in inspect.getmembers(cls, inspect.isfunction)
            if hasattr(fn, "required_role")}


def test_every_labelling_handler_that_changes_something_checks_the_role():
    assert _guarded(LabellingView) == {
        "set_mode": "tutor", "assign_part": "tutor", "set_functional_label": "tutor",
        "set_grasp_prohibited": "tutor", "set_tasks": "tutor", "add_part_name": "tutor",
        "merge": "tutor", "brush": "tutor", "undo": "tutor", "rerun": "tutor",
        "accept_rerun": "tutor", "propose": "tutor", "confirm_proposal": "tutor",
        "remove_part_name": "admin"}
    assert _guarded(JobsView) == {"start": "tutor", "cancel": "tutor"}


def test_a_robot_label_view_has_no_editing_controls_and_every_edit_is_refused(env):
    app, client = env
    view = LabellingView(app, client, logged_in(app.store, "robot"))
    assert not view.editable and view.part_bg is None
    for widget in ("mode_bg", "undo_btn", "add_part_btn", "label_bg", "rerun_btn", "remove_btn"):
        assert not hasattr(view, widget)
    obj = app.store.list_objects("hammer")[3]  # segmented, unlabelled: every edit would work
    view.select_object(obj.id)
    view.select_segment(0)  # selecting changes nothing stored: allowed
    assert view.selected == 0
    before = _snapshot(app.store)
    calls = [("set_mode", "merge"), ("assign_part", "handle"),
             ("set_functional_label", "action"), ("set_grasp_prohibited", True),
             ("set_tasks", "use"), ("add_part_name", "claw"), ("merge", 0, 1),
             ("brush", np.arange(20)), ("undo",), ("rerun", 3, 0.2), ("accept_rerun",),
             ("propose",), ("confirm_proposal",), ("remove_part_name", "handle")]
    assert {c[0] for c in calls} == set(_guarded(LabellingView))
    for name, *args in calls:
        res = getattr(view, name)(*args)
        assert not res.ok and "you logged in with a robot key" in res.message, name
    assert _snapshot(app.store) == before
    assert view.mode == "select" and view.candidate is None and view.proposal is None
    assert client.notifications[-1][0] == "Cannot do that"


def test_a_revoked_tutor_key_stops_working_at_its_next_edit(env):
    app, client = env
    access = logged_in(app.store, "tutor")
    view = LabellingView(app, client, access)
    view.select_object(app.store.list_objects("hammer")[3].id)
    view.select_segment(0)
    assert view.assign_part("handle").ok
    app.store.revoke_api_key(access.key_id)
    before = _snapshot(app.store)
    res = view.assign_part("head")
    assert not res.ok and "revoked" in res.message
    assert _snapshot(app.store) == before


def test_only_an_admin_removes_a_part_name_and_only_one_nothing_uses(env):
    app, client = env
    tutor = LabellingView(app, client, logged_in(app.store, "tutor"))
    assert not hasattr(tutor, "remove_btn")
    assert tutor.add_part_name("claw").ok
    assert not tutor.remove_part_name("claw").ok  # a tutor may add, not remove
    admin = LabellingView(app, client, logged_in(app.store, "admin"))
    assert "claw" in admin.remove_dd.options
    obj = app.store.list_objects("hammer")[3]
    admin.select_object(obj.id)
    admin.select_segment(0)
    assert admin.assign_part("claw").ok
    res = admin.remove_part_name("claw")
    assert not res.ok and "still used" in res.message and "1 parts" in res.message
    assert "claw" in app.store.get_category("hammer").part_names
    assert admin.assign_part("handle").ok  # relabelled: nothing uses "claw" any more
    assert admin.remove_part_name("claw").ok
    assert app.store.get_category("hammer").part_names == ("head", "handle")
    assert "claw" not in admin.remove_dd.options
    res = admin.remove_part_name("head")
    assert not res.ok and "built-in" in res.message
    assert app.store.check() == []


def test_jobs_and_tutor_views_need_a_tutor_key(env, monkeypatch):
    from server import jobs

    app, client = env
    monkeypatch.setattr(jobs, "spawn", lambda *a, **k: None)
    robot_jobs = JobsView(app, client, logged_in(app.store, "robot"))
    assert robot_jobs.start("templates_build") is None
    assert app.store.list_jobs() == [] and client.notifications[-1][0] == "Not allowed"
    tutor_jobs = JobsView(app, client, logged_in(app.store, "tutor"))
    jid = tutor_jobs.start("templates_build")
    assert robot_jobs.cancel(jid) is None
    assert not app.store.get_job(jid).cancel_requested
    robot_jobs.per_part.value = 10**9  # a client may send any number: refused, not started
    assert tutor_jobs.start("templates_build") is not None
    tutor_jobs.per_part.value = 10**9
    assert tutor_jobs.start("templates_build") is None
    assert len(app.store.list_jobs()) == 2


def test_jobs_started_in_the_ui_get_the_rest_apis_size_bounds_and_running_jobs_limit(
        env, monkeypatch):
    from annotator.app import AnnotatorApp
    from server import jobs

    env_app, client = env
    monkeypatch.setattr(jobs, "spawn", lambda *a, **k: None)  # jobs stay queued
    monkeypatch.setenv("PARTGRASP_MAX_RUNNING_JOBS", "1")  # what `partgrasp serve` reads
    app = AnnotatorApp(env_app.store, env_app.server, env_app.store_path)
    assert app.settings.max_running_jobs == 1
    view = JobsView(app, client, logged_in(app.store, "tutor"))
    view.per_part.value = 201  # one above the API's bound
    assert view.start("templates_build") is None
    assert client.notifications[-1] == (
        "Cannot start", "per_part must be a whole number from 1 to 200, got 201")
    view.per_part.value = 3
    first = view.start("templates_build")
    assert first is not None
    assert view.start("evaluate") is None  # the limit is full: refused, not queued
    title, body = client.notifications[-1]
    assert title == "Not started: too many jobs"
    assert f"(jobs {first}), the most allowed (PARTGRASP_MAX_RUNNING_JOBS = 1)" in body
    assert [j.id for j in app.store.list_jobs()] == [first]
    app.store.request_cancel(first)  # a place is free again
    assert view.start("evaluate") == first + 1


def test_login_admits_valid_keys_only_and_builds_the_roles_views(env):
    app, client = env
    app._on_connect(client)
    cid = client.client_id
    store = app.store
    revoked = make_key(store, "tutor")
    store.revoke_api_key(store.find_api_key(hash_key(revoked)).id)
    for bad in ("", "pg_not-a-key", revoked, make_key(store, "tutor") + "x", "y" * 100_000):
        assert app.login(cid, bad) is None
        assert app.clients[cid].views == {} and app.clients[cid].access is None
    assert client.notifications[-1] == ("Not logged in", "Unknown or revoked API key.")
    access = app.login(cid, make_key(store, "robot"))
    assert access.role == "robot" and list(app.clients[cid].views) == ["Label"]
    assert not app.clients[cid].views["Label"].editable
    assert app.login(cid, make_key(store, "admin")).role == "robot"  # no second login
    assert not app.show_view(cid, "Jobs") and "Jobs" not in app.clients[cid].views
    assert app.show_view(cid, "Category")


@pytest.mark.parametrize("text", ["claw", "claw_2.b-3", "x" * 64, "x" * 65, "", "has space",
                                  "<b>", "{x}", "claw\n", "naïve", "a/b", "x" * 200_000])
def test_ui_names_follow_the_rest_apis_rule(text):
    try:
        TypeAdapter(Name).validate_python(text)
        api_ok = True
    except ValidationError:
        api_ok = False
    try:
        check_name(text)
        ui_ok = True
    except ValueError:
        ui_ok = False
    assert ui_ok == api_ok
    assert ui_ok == (text in ("claw", "claw_2.b-3", "x" * 64))


def test_part_and_task_names_entered_in_the_ui_are_checked_and_nothing_else_stored(env):
    app, client = env
    view = LabellingView(app, client, logged_in(app.store, "tutor"))
    view.select_object(app.store.list_objects("hammer")[0].id)
    before = _snapshot(app.store)
    for bad in ("x" * 200_000, "x" * 65, EVIL, "two words"):
        res = view.add_part_name(bad)
        assert not res.ok and "Not added" in res.message
    view.select_segment(0)
    res = view.set_tasks("use, hand over")
    assert not res.ok and "task" in res.message
    assert _snapshot(app.store) == before
    assert view.set_tasks("use, handover").ok


def test_escape_makes_user_text_literal():
    assert escape("<b>{x}</b>") == "&#60;b&#62;&#123;x&#125;&#60;&#47;b&#62;"
    assert escape("a_b 7") == "a&#95;b 7"
    assert escape("a\nb\tc") == "a b c"
    assert escape("x" * 100) == "x" * 79 + "\u2026"
    assert len(legend_html(["x" * 200_000])) < 1000  # a long stored name is cut for display


def test_user_strings_are_escaped_in_the_views_html_and_markdown(env):
    app, client = env
    store = app.store
    src = store.list_objects("hammer")[0]
    v, f = store.object_mesh(src.id)
    from dataclasses import replace

    # A store made before the name rules: a hostile part name and object name.
    cat = store.get_category("hammer")
    store.ensure_categories([replace(cat.to_category(),
                                     parts=(*cat.parts, replace(cat.parts[0], name=EVIL)))])
    oid = store.add_object(name=EVIL, category="hammer", vertices=v, faces=f, source="imported")
    store.add_segmentation(oid, segment=np.zeros(len(f), dtype=np.int32), sdf=None, params={},
                           mode="ground_truth", parts=[dict(name=EVIL, segment_ids=[0],
                                                            tasks=[EVIL])])
    job = store.create_job("evaluate", {"category": EVIL})
    store.update_job(job, status="failed", error=EVIL)

    label = LabellingView(app, client, logged_in(store, "tutor"))
    label.select_object(oid)
    label.select_segment(0)
    label.notify(label.session.assign(0, None))  # a message quoting the name
    category = CategoryView(app, client, logged_in(store, "robot"))
    category.show()
    jobs = JobsView(app, client, logged_in(store, "tutor"))
    jobs.refresh()
    shown = [label.status_md.content, label.legend.content, label.selected_md.content,
             category.table_md.content, category.legend.content, jobs.finished_md.content]
    for text in shown:
        assert "<img" not in text and "{alert" not in text and "`y`" not in text
    assert escape(EVIL) in label.status_md.content and escape(EVIL) in label.legend.content
    assert escape(EVIL) in jobs.finished_md.content
