"""A bounded schemathesis run over the OpenAPI schema with every role's key.

No request may get a 5xx. A key whose role is below an operation's (a robot key on a
tutor route, a tutor key on an admin route) must never get a 2xx: it gets 403, or a
4xx for a request refused before the key is looked at (malformed body 400/422, too
large 413). Every operation is fuzzed (valid and invalid inputs) on a store holding a
few templates; job processes are not spawned.
"""

from pathlib import Path

import numpy as np
import pytest
import schemathesis
from fastapi.routing import APIRoute
from hypothesis import HealthCheck, given, settings

from server.app import create_app
from server.auth import HEADER, ROLE_RANK, create_key
from server.settings import Settings
from tests.server.apiutil import make_settings, template_row

EXAMPLES = {"admin": 12, "tutor": 4, "robot": 4}
"""Examples per operation and role; the whole run takes about 25 s on 2 cores."""
REFUSED_BEFORE_AUTH = (400, 413, 422)


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    from server import jobs

    mp = pytest.MonkeyPatch()
    mp.setattr(jobs, "spawn", lambda *a, **k: None)
    app = create_app(make_settings(tmp_path_factory.mktemp("fuzz"), max_upload_bytes=100_000))
    store = app.state.store()
    store.add_templates([template_row("mug", p, t) for p, t in
                         (("body", 0.9), ("handle", 0.7), ("body", 0.3))])
    store.add_object(name="m0", category="mug", vertices=np.eye(3), faces=[[0, 1, 2]],
                     source="imported")
    keys = {role: create_key(store, role)[1] for role in ROLE_RANK}
    yield schemathesis.openapi.from_asgi("/openapi.json", app), keys
    mp.undo()


def _required_roles(routes) -> list[tuple[str, str, str | None]]:
    """``(METHOD, route path, role)`` of every route: the highest role its key dependencies
    ask for (``server.auth.require``). Included routers (FastAPI keeps them apart, as
    ``original_router``) give their routes' paths without the prefixes above them."""

    def roles(dependant):
        for sub in dependant.dependencies:
            name = getattr(sub.call, "__name__", "")
            if name.startswith("require_"):
                yield name.removeprefix("require_")
            yield from roles(sub)

    out = []
    for route in routes:
        if isinstance(route, APIRoute):
            role = max(roles(route.dependant), key=ROLE_RANK.get, default=None)
            out.extend((method, route.path, role) for method in route.methods)
        elif hasattr(route, "original_router"):
            out.extend(_required_roles(route.original_router.routes))
    return out


def documented_role(method: str, path: str) -> str | None:
    """The role the README gives an operation: robot reads and transfers, tutor also labels,
    uploads and starts or cancels jobs, admin also manages keys and deletes."""
    if not path.startswith("/api/"):
        return None
    if path.startswith("/api/v1/keys") or method == "DELETE":
        return "admin"
    if method == "GET" or path.startswith("/api/v1/transfer"):
        return "robot"
    return "tutor"


def _app():
    return create_app(Settings(home=Path("/nonexistent")))  # app.openapi() opens no store


def _schema_operations() -> list[tuple[str, str]]:
    schema = schemathesis.openapi.from_dict(_app().openapi())
    return [(op.ok().method.upper(), op.ok().path) for op in schema.get_all_operations()]


def _operations():
    return [(m, p, role, documented_role(m, p)) for m, p in _schema_operations()
            for role in EXAMPLES]


def test_every_route_asks_for_its_documented_role():
    code = _required_roles(_app().routes)
    for method, path in _schema_operations():
        asked = {role for m, p, role in code if m == method and path.endswith(p)}
        assert asked == {documented_role(method, path)}, (method, path, asked)


@pytest.mark.parametrize("method, path, role, needs", _operations(),
                         ids=lambda v: v if isinstance(v, str) else None)
def test_no_server_errors_and_no_role_crosses_its_boundary(fuzz, method, path, role, needs):
    schema, keys = fuzz
    op = schema[path][method.lower()]
    below = needs is not None and ROLE_RANK[role] < ROLE_RANK[needs]

    @given(case=op.as_strategy())
    @settings(max_examples=EXAMPLES[role], deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    def check(case):
        response = case.call(headers={HEADER: keys[role]})
        assert response.status_code < 500, (
            f"{case.method} {case.formatted_path} -> {response.status_code}: "
            f"{response.text[:300]}")
        if below:
            assert response.status_code in (403, *REFUSED_BEFORE_AUTH), (
                f"a {role} key on a {needs} route: {case.method} {case.formatted_path} -> "
                f"{response.status_code}: {response.text[:300]}")

    check()
