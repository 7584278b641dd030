"""HTTP limits against a real uvicorn on loopback: half-sent requests are dropped after the
request timeout, connections beyond the limit get a JSON 503 at once, ``/health`` answers
while heavy routes fill the server, heavy requests beyond their limit get 503 +
Retry-After, and errors echo no large input."""

from __future__ import annotations

import json
import socket
import threading

import httpx
import pytest

from server.api import transfer
from server.api.models import TransferResponse
from server.auth import HEADER, create_key
from server.serve import BackgroundServer
from tests.server.apiutil import make_settings

HALF_SENT = (
    b"GET /api/v1/hands HTTP/1.1\r\nHost: x\r\nX-API-Key: pg_",  # head never finished
    b"POST /api/v1/objects HTTP/1.1\r\nHost: x\r\nContent-Length: 5000\r\n"
    b"Content-Type: multipart/form-data; boundary=b\r\n\r\n--b\r\n",  # body never finished
    b"",  # connected, nothing sent
)


def _open(port: int, data: bytes) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    if data:
        s.sendall(data)
    return s


def _answer(s: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection."""
    chunks = []
    while chunk := s.recv(65536):
        chunks.append(chunk)
    s.close()
    return b"".join(chunks)


def _status_and_json(raw: bytes) -> tuple[int, dict, bytes]:
    head, _, body = raw.partition(b"\r\n\r\n")
    return int(head.split()[1]), json.loads(body), head.lower()


def test_half_sent_requests_are_dropped_after_the_timeout_and_the_api_stays_up(tmp_path):
    settings = make_settings(tmp_path, request_timeout_s=1.5, max_connections=40)
    with BackgroundServer(settings) as srv:
        held = [_open(srv.port, HALF_SENT[i % 3]) for i in range(40)]
        # beyond the limit: refused at once, JSON, with Retry-After (the 40 are still held)
        extra = [_open(srv.port, b"") for _ in range(200)]
        for s in extra:
            status, body, head = _status_and_json(_answer(s))
            assert status == 503 and b"retry-after: 1" in head
            assert "too many open connections" in body["detail"]
        for i, s in enumerate(held):  # each is answered (JSON) and closed once its time is up
            status, body, head = _status_and_json(_answer(s))
            assert b"content-type: application/json" in head
            if HALF_SENT[i % 3].startswith(b"POST"):  # an upload without a key: 401 at once
                assert status == 401
            else:
                assert status == 408 and "not received within 1.5 s" in body["detail"]
        r = httpx.get(srv.url + "health", timeout=30)
        assert r.status_code == 200 and r.json()["status"] == "ok"


def test_one_client_holding_its_connections_does_not_keep_others_out(tmp_path):
    settings = make_settings(tmp_path, request_timeout_s=60, max_connections_per_client=5)
    with BackgroundServer(settings) as srv:
        held = [_open(srv.port, HALF_SENT[0]) for _ in range(5)]
        status, body, _ = _status_and_json(_answer(_open(srv.port, b"")))
        assert status == 503 and "from 127.0.0.1 (more than 5" in body["detail"]
        other = socket.create_connection(("127.0.0.1", srv.port), timeout=30,
                                         source_address=("127.0.0.2", 0))
        other.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        status, body, _ = _status_and_json(_answer(other))
        assert status == 200 and body["status"] == "ok"
        for s in held:
            s.close()


def test_a_request_that_arrives_in_time_is_served_and_a_huge_head_is_refused(tmp_path):
    settings = make_settings(tmp_path, request_timeout_s=30)
    with BackgroundServer(settings) as srv:
        s = _open(srv.port, b"GET /health HTTP/1.1\r\nHost: x\r\n")
        s.sendall(b"Connection: close\r\n\r\n")  # the rest, later but in time
        assert b'"status":"ok"' in _answer(s)
        s = _open(srv.port, b"GET /health HTTP/1.1\r\n" + b"X-Padding: " + b"a" * 70_000)
        status, body, _ = _status_and_json(_answer(s))
        assert status == 431 and "larger than 65536 bytes" in body["detail"]
        s = _open(srv.port, b"NOT HTTP AT ALL\r\n\r\n")
        status, body, head = _status_and_json(_answer(s))
        assert status == 400 and b"content-type: application/json" in head


@pytest.fixture
def blocked_transfers(monkeypatch):
    """``run_transfer`` waits for ``release`` (a transfer that takes as long as the test wants);
    ``started`` counts the ones running."""
    release, started, lock = threading.Event(), [], threading.Lock()

    def slow(store, settings, req, mesh_bytes=None):
        with lock:
            started.append(req.category)
        release.wait(60)
        return TransferResponse(category=req.category, hand=req.hand, task=None, grasps=[],
                                parts=[], unmatched_parts=[], excluded_parts=[])

    monkeypatch.setattr(transfer, "run_transfer", slow)
    yield release, started
    release.set()


MESH = {"category": "mug", "hand": "panda", "object": {
    "kind": "mesh", "format": "ply", "data_base64": "AAAA"},
    "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0,
                                                                   "w": 1}}}


def _wait_for(cond, what: str) -> None:
    import time

    deadline = time.monotonic() + 60
    while not cond():
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


def test_health_answers_while_heavy_requests_fill_the_thread_pool(tmp_path, blocked_transfers):
    """45 heavy requests (more than the 40 threads of the request pool) hold their threads;
    /health does not use the pool and answers at once."""
    release, started = blocked_transfers
    settings = make_settings(tmp_path, max_heavy_requests=45)
    with BackgroundServer(settings) as srv:
        key = create_key(srv.app.state.store(), "robot")[1]
        results = []

        def send():
            r = httpx.post(srv.url + "api/v1/transfer", json=MESH, headers={HEADER: key},
                           timeout=120)
            results.append(r.status_code)

        threads = [threading.Thread(target=send) for _ in range(45)]
        for t in threads:
            t.start()
        _wait_for(lambda: len(started) == 40, "40 transfers hold the request threads")
        for _ in range(3):
            r = httpx.get(srv.url + "health", timeout=30)
            assert r.status_code == 200 and r.json()["status"] == "ok"
        assert len(started) == 40 and results == []  # all still blocked meanwhile
        release.set()
        for t in threads:
            t.join(120)
        assert results == [200] * 45


def test_heavy_requests_beyond_the_limit_get_503_with_retry_after(tmp_path, blocked_transfers):
    release, started = blocked_transfers
    settings = make_settings(tmp_path, max_heavy_requests=2)
    with BackgroundServer(settings) as srv:
        key = {HEADER: create_key(srv.app.state.store(), "robot")[1]}
        first = []
        threads = [threading.Thread(target=lambda: first.append(httpx.post(
            srv.url + "api/v1/transfer", json=MESH, headers=key, timeout=120).status_code))
            for _ in range(2)]
        for t in threads:
            t.start()
        _wait_for(lambda: srv.app.state.heavy_slots.in_use == 2, "both slots taken")
        r = httpx.post(srv.url + "api/v1/transfer", json=MESH, headers=key, timeout=30)
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        assert "PARTGRASP_MAX_HEAVY_REQUESTS" in r.json()["detail"]
        r = httpx.post(srv.url + "api/v1/transfer", json=MESH, timeout=30)  # no key
        assert r.status_code == 401  # a caller without a key never reaches a slot
        # a large body is refused from its head, before any of it is read or parsed: 503
        # while the slots are taken, 401 without a valid key (whatever the slots)
        big = (b"POST /api/v1/transfer HTTP/1.1\r\nHost: x\r\nContent-Type: application/json"
               b"\r\nContent-Length: 9000000\r\n")
        for extra, expected in ((b"X-API-Key: " + key[HEADER].encode() + b"\r\n", 503),
                                (b"", 401), (b"X-API-Key: pg_nope\r\n", 401)):
            s = _open(srv.port, big + extra + b"\r\n")
            status, body, head = _status_and_json(s.recv(65536))
            s.close()
            assert status == expected, body
        assert srv.app.state.heavy_slots.in_use == 2
        release.set()
        for t in threads:
            t.join(120)
        assert first == [200, 200] and len(started) == 2
        assert srv.app.state.heavy_slots.in_use == 0


def test_light_requests_do_not_take_heavy_slots(api):
    assert api.client.app.state.heavy_slots.in_use == 0
    prims = {**MESH, "object": {"kind": "primitives", "parts": [
        {"part": "body", "type": "cylinder", "centre": {"x": 0, "y": 0, "z": 0.05},
         "size": [0.1, 0.08, 0.08]}]}}
    slots = api.client.app.state.heavy_slots
    slots.n = slots._free = 0  # every heavy slot taken
    assert api.post("/api/v1/transfer", json=prims).status_code == 200
    assert api.post("/api/v1/transfer", json={**prims, "simulate": True}).status_code == 503
    assert api.post("/api/v1/transfer", json=MESH).status_code == 503
    assert api.get("/api/v1/objects").status_code == 200


def test_422s_do_not_echo_large_inputs(api):
    cloud = {**MESH, "object": {"kind": "cloud", "points": [[0.1, 0.2, "x"]] * 9000}}
    r = api.post("/api/v1/transfer", json=cloud)
    assert r.status_code == 422 and len(r.content) < 10_000, len(r.content)
    assert r.json()["detail"][-1]["msg"] == "8980 more errors not shown"
    huge = "v" * 150_000
    r = api.put("/api/v1/objects/1/parts", "tutor", json={"version": huge, "parts": []})
    assert r.status_code == 422 and len(r.content) < 2_000
    (err,) = r.json()["detail"]
    assert err["input"].startswith('"vvvv') and err["input"].endswith("more characters)")
    r = api.post("/api/v1/jobs", "tutor", json={"kind": "templates_build", "params": {
        "category": "mug", "per_part": list(range(20_000))}})
    assert r.status_code == 422 and len(r.content) < 1_000
    assert "per_part must be a whole number from 1 to 200, got [0, 1, 2" in r.json()["detail"]
    assert api.store.counts()["jobs"] == 0


def test_ui_redirects_to_the_configured_address_not_the_host_header(api):
    api.client.app.state.ui_url = "http://127.0.0.1:8080/"
    r = api.client.get("/ui", headers={"Host": "evil.example:8000"}, follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "http://127.0.0.1:8080/"
