"""The UI's access control seen from a raw websocket client (no browser), as an attacker sees it.

Foreign pages are refused at the handshake; without a key a client gets the
login form and nothing of the store; a robot key cannot reach tutor
controls, neither through its own GUI nor by driving another client's
element ids; viser's own port takes nobody but the gate.
"""

from __future__ import annotations

import pytest
from viser import _messages
from websockets.exceptions import InvalidStatus

from annotator.app import start_annotator
from annotator.gate import same_origin
from tests.annotator.fakes import make_key
from tests.annotator.wsclient import RawClient


@pytest.fixture
def ui(store_path):
    handle = start_annotator(store_path, port=0)
    clients: list[RawClient] = []

    def open_client(origin="own", **kwargs) -> RawClient:
        c = RawClient(handle.url, handle.url.rstrip("/") if origin == "own" else origin,
                      **kwargs)
        clients.append(c)
        return c

    try:
        yield handle, open_client
    finally:
        for c in clients:
            c.close()
        handle.stop()


def _logged_in(open_client, key: str) -> RawClient:
    c = open_client()
    c.hello()
    c.log_in(key)
    c.element("GuiButtonGroupMessage", "View")  # the views are built
    return c


@pytest.mark.parametrize("origin", ["http://evil.example", None, "null"])
def test_a_foreign_or_missing_origin_is_refused_at_the_handshake(ui, origin):
    handle, open_client = ui
    with pytest.raises(InvalidStatus) as info:
        open_client(origin=origin)
    assert info.value.response.status_code == 403
    assert handle.app.clients == {}  # nothing reached viser


def test_same_origin_rule():
    assert same_origin("http://127.0.0.1:8080", "127.0.0.1:8080", 8080)
    assert same_origin("http://localhost:8080", "localhost:8080", 8080)
    assert same_origin("http://[::1]:8080", "[::1]:8080", 8080)
    assert not same_origin("http://evil.example:8080", "127.0.0.1:8080", 8080)
    # DNS rebinding: a foreign name resolving to this machine carries its name in both headers.
    assert not same_origin("http://evil.example:8080", "evil.example:8080", 8080)
    assert not same_origin("http://127.0.0.1:9999", "127.0.0.1:8080", 8080)  # another port
    assert not same_origin("http://127.0.0.1:9999", "127.0.0.1:9999", 8080)  # not the UI's
    assert not same_origin("file://", "127.0.0.1:8080", 8080)
    assert not same_origin("http://8.8.8.8:8080", "8.8.8.8:8080", 8080)  # not this machine
    assert not same_origin(None, "127.0.0.1:8080", 8080)


def test_viser_port_itself_closes_a_direct_connection_before_sending_anything(ui):
    handle, _ = ui
    url = f"http://127.0.0.1:{handle.server.get_port()}/"
    c = RawClient(url, origin=url.rstrip("/"))  # its handshake passes: viser has no hook
    try:
        with pytest.raises(TimeoutError):
            c.until(lambda m: True, timeout_s=10)
        assert c.closed is not None and c.closed.rcvd.code == 1008
        assert c.messages == [] and handle.app.clients == {}
    finally:
        c.close()


def test_without_a_key_only_the_login_form_is_sent_and_no_view_is_built(ui, store_path):
    handle, open_client = ui
    c = open_client()
    c.hello()
    c.log_in("pg_not-a-key")
    c.notification("Not logged in")
    (cid,) = handle.app.clients
    assert handle.app.clients[cid].views == {} and handle.app.clients[cid].access is None
    login_folder = next(m["uuid"] for m in c.messages if m["type"] == "GuiFolderMessage")
    created = [m for m in c.messages if "container_uuid" in m]
    assert [m["uuid"] for m in created if m["container_uuid"] == "root"] == [login_folder]
    assert {m["type"] for m in created} == {"GuiFolderMessage", "GuiMarkdownMessage",
                                            "GuiTextMessage", "GuiButtonMessage"}
    assert {m["uuid"] for m in c.messages if m["type"] == "GuiUpdateMessage"} <= {
        m["uuid"] for m in created}
    # Scene: viser's own defaults only (hidden world axes, the up direction).
    assert {m["name"] for m in c.messages if "name" in m} == {"/WorldAxes", ""}
    names = [o.name for o in handle.app.store.list_objects()] + ["hammer", "handle"]
    assert not any(n in repr(c.messages) for n in names)  # nothing of the store


def test_a_share_url_request_is_dropped(ui, monkeypatch):
    handle, open_client = ui
    asked = []
    monkeypatch.setattr(handle.server, "request_share_url", lambda *a, **k: asked.append(a))
    c = open_client()
    c.hello()
    c.send(_messages.ShareUrlRequest())
    c.log_in("pg_not-a-key")  # answered after the share request was handled
    c.notification("Not logged in")
    assert asked == []


def test_a_robot_key_gets_read_only_views_and_cannot_open_tutor_ones(ui):
    handle, open_client = ui
    store = handle.app.store
    robot = _logged_in(open_client, make_key(store, "robot"))
    labels = {m.get("props", {}).get("label") for m in robot.messages}
    assert "Label parts" in labels and "Reload" in labels
    assert not labels & {"Part", "Add part name", "Undo", "Functional label", "Click",
                         "Re-run", "Remove part name"}
    view = robot.until(lambda m: m["type"] == "GuiButtonGroupMessage"
                       and m["props"]["label"] == "View")
    assert "Jobs" not in view["props"]["options"]
    robot.set_value(view["uuid"], "Jobs")  # a forged choice: no such button for robots
    robot.notification("Not allowed")
    (cv,) = handle.app.clients.values()
    assert "Jobs" not in cv.views
    assert not any(m.get("props", {}).get("label") == "Jobs" for m in robot.messages
                   if m["type"] == "GuiFolderMessage")


def test_a_robot_cannot_drive_a_tutors_gui_elements(ui):
    handle, open_client = ui
    store = handle.app.store
    tutor = _logged_in(open_client, make_key(store, "tutor"))
    name_field = tutor.element("GuiTextMessage", "New part name")
    add_button = tutor.element("GuiButtonMessage", "Add part name")
    robot = _logged_in(open_client, make_key(store, "robot"))
    robot.set_value(name_field, "claw")  # the tutor's element ids, sent by the robot
    robot.set_value(add_button, True)
    reload_button = robot.element("GuiButtonMessage", "Reload")
    robot.set_value(reload_button, True)  # handled after the forged messages: its answer
    robot.until(lambda m: m["type"] == "GuiUpdateMessage"
                and "Reloaded" in str(m["updates"].get("_markdown", "")))
    assert "claw" not in store.get_category("hammer").part_names
    # The same two messages from the tutor's own connection do add the name.
    tutor.set_value(name_field, "claw")
    tutor.set_value(add_button, True)
    tutor.until(lambda m: m["type"] == "GuiUpdateMessage"
                and "claw" in str(m["updates"].get("_markdown", "")))
    assert "claw" in store.get_category("hammer").part_names
