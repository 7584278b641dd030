"""The template-page cache: answers are reused until any write, from any connection."""

import dataclasses

from db import open_store
from planner.categories import CATEGORIES
from server.api import templates
from server.api.templates import PageCache
from tests.server.apiutil import template_row

QUERY = {"category": "hammer", "part": "handle", "hand": "panda", "limit": 3}


def _ids(api, **params):
    r = api.get("/api/v1/templates", params={**QUERY, **params})
    assert r.status_code == 200, r.text
    return [t["id"] for t in r.json()["items"]]


def test_repeated_query_is_answered_from_the_cache(api, monkeypatch):
    api.store.add_templates([template_row("hammer", "handle", t) for t in (0.3, 0.2, 0.1, 0.05)])
    calls = []

    def counted(*args, **kw):
        calls.append(kw)
        return query_allowed(*args, **kw)

    query_allowed = templates.query_allowed
    monkeypatch.setattr(templates, "query_allowed", counted)
    first = api.get("/api/v1/templates", params=QUERY)
    assert api.get("/api/v1/templates", params=QUERY).content == first.content
    assert len(calls) == 1
    assert len(_ids(api, limit=2)) == 2 and len(calls) == 2  # another page is another key
    assert api.get("/api/v1/templates", params={**QUERY, "hand": "shadow"}).status_code == 404
    assert api.get("/api/v1/templates", params={**QUERY, "hand": "shadow"}).status_code == 404
    assert len(calls) == 4  # errors are not kept
    assert api.client.get("/api/v1/templates", params=QUERY).status_code == 401  # no key


def test_a_write_of_this_server_invalidates(api):
    (low,) = api.store.add_templates([template_row("hammer", "handle", 0.2)])
    assert _ids(api) == [low]
    (high,) = api.store.add_templates([template_row("hammer", "handle", 0.9)])
    assert _ids(api) == [high, low]
    api.store.delete_templates(category="hammer", part="handle")
    assert _ids(api) == []


def test_a_write_of_another_process_invalidates(api):
    (low,) = api.store.add_templates([template_row("hammer", "handle", 0.2)])
    assert _ids(api) == [low]
    with open_store(api.settings.resolved_home()) as other:  # its own connection, as a job has
        (high,) = other.add_templates([template_row("hammer", "handle", 0.9)])
    assert _ids(api) == [high, low]


def test_a_tutors_rule_change_invalidates(api):
    api.store.add_templates([template_row("hammer", "handle", 0.2)])
    assert len(_ids(api)) == 1
    hammer = CATEGORIES["hammer"]
    prohibited = dataclasses.replace(hammer, parts=tuple(
        dataclasses.replace(p, grasp_prohibited=p.name == "handle") for p in hammer.parts))
    api.store.ensure_categories([prohibited])
    page = api.get("/api/v1/templates", params=QUERY).json()
    assert page["items"] == []
    assert page["excluded_parts"] == [{"part": "handle", "reason": "grasp-prohibited"}]


def test_store_data_version_moves_on_writes_only(api):
    v0 = api.store.data_version()
    api.store.query_templates(category="hammer")
    assert api.store.data_version() == v0  # reads change nothing
    api.store.add_templates([template_row("hammer", "head", 0.5)])
    v1 = api.store.data_version()
    assert v1 != v0
    with open_store(api.settings.resolved_home()) as other:
        other.add_templates([template_row("hammer", "head", 0.4)])
    assert api.store.data_version() != v1


def test_page_cache_versions_and_eviction():
    cache = PageCache(maxsize=2)
    assert cache.get(1, "a") is None
    cache.put(1, "a", b"A")
    cache.put(1, "b", b"B")
    assert cache.get(1, "a") == b"A"  # now "b" is the least recently used
    cache.put(1, "c", b"C")
    assert (cache.get(1, "b"), cache.get(1, "a"), cache.get(1, "c")) == (None, b"A", b"C")
    assert cache.get(2, "a") is None  # a new version empties the cache
    cache.put(1, "a", b"old")  # computed from the data of version 1: dropped
    assert cache.get(2, "a") is None
