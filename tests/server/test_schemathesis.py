"""A bounded schemathesis run over the OpenAPI schema: no request may get a 5xx.

Every operation is fuzzed (valid and invalid inputs) with an admin key on a
store holding a few templates; job processes are not spawned.
"""

import tempfile
from pathlib import Path

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from server.app import create_app
from server.auth import HEADER, create_key
from tests.server.apiutil import make_settings, template_row

MAX_EXAMPLES = 12  # per operation; the run takes about 20 s on 2 cores


@pytest.fixture
def fuzz(tmp_path, monkeypatch):
    from server import jobs

    monkeypatch.setattr(jobs, "spawn", lambda *a, **k: None)
    app = create_app(make_settings(tmp_path, max_upload_bytes=100_000))
    store = app.state.store()
    store.add_templates([template_row("mug", p, t) for p, t in
                         (("body", 0.9), ("handle", 0.7), ("body", 0.3))])
    store.add_object(name="m0", category="mug", vertices=np.eye(3), faces=[[0, 1, 2]],
                     source="imported")
    _, key = create_key(store, "admin")
    return schemathesis.openapi.from_asgi("/openapi.json", app), key


def _operations():
    # a throw-away store, only to read the schema at collection time (never a fixed path:
    # a store left there by an older or newer schema would break collection)
    with tempfile.TemporaryDirectory() as home:
        app = create_app(make_settings(Path(home)))
        schema = schemathesis.openapi.from_asgi("/openapi.json", app)
        return [f"{op.ok().method.upper()} {op.ok().path}" for op in schema.get_all_operations()]


@pytest.mark.parametrize("operation", _operations())
def test_no_server_errors(fuzz, operation):
    schema, key = fuzz
    method, path = operation.split(" ")
    op = schema[path][method.lower()]

    @given(case=op.as_strategy())
    @settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    def check(case):
        response = case.call(headers={HEADER: key})
        assert response.status_code < 500, (
            f"{case.method} {case.formatted_path} -> {response.status_code}: "
            f"{response.text[:300]}")

    check()
