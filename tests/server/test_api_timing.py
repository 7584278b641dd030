"""The Server-Timing header (``Settings.server_timing``) that bench/api.py reads."""

import re

from fastapi.testclient import TestClient

from server.app import create_app
from tests.server.apiutil import make_settings


def test_server_timing_header_only_when_enabled(tmp_path):
    pattern = re.compile(r"^app;dur=(\d+\.\d{3})$")
    settings = make_settings(tmp_path, server_timing=True, max_upload_bytes=100_000)
    with TestClient(create_app(settings)) as client:
        responses = (client.get("/health"), client.get("/api/v1/hands"),
                     client.post("/api/v1/transfer", content=b"x" * 200_000,
                                 headers={"content-type": "application/json"}))
        assert [r.status_code for r in responses] == [200, 401, 413]
        for r in responses:
            m = pattern.match(r.headers["server-timing"])
            assert m is not None and float(m.group(1)) >= 0, r.headers
    with TestClient(create_app(make_settings(tmp_path))) as client:
        assert "server-timing" not in client.get("/health").headers
