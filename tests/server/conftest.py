"""Fixtures of the REST API tests."""

import pytest

from server.app import create_app
from server.auth import create_key
from tests.server.apiutil import Api, make_settings


@pytest.fixture
def api(tmp_path):
    from fastapi.testclient import TestClient

    settings = make_settings(tmp_path, max_upload_bytes=200_000)
    app = create_app(settings)
    with TestClient(app) as client:
        store = app.state.store()
        keys = {role: create_key(store, role, label=f"test {role}")[1]
                for role in ("robot", "tutor", "admin")}
        yield Api(client, store, settings, keys)
