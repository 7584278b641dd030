"""Template grasps of a category's parts, filtered by the tutors' rules, best first.

The rules (from the category's stored vocabulary):

- a part marked grasp-prohibited never gets a grasp;
- for a ``handover`` the receiver needs the part whose functional label is
  ``handle``, so only grasps on other parts are offered (leave the handle free).

``task`` also keeps only templates whose task list names it (the tutors'
labels of which parts serve which task).

Robots ask the same few questions over and over, so the answers (JSON bytes)
are kept in a :class:`PageCache` for as long as the store's data is unchanged
(``Store.data_version``: any write, by this server or another process, starts
a new cache).
"""

from __future__ import annotations

import heapq
import threading
from collections import OrderedDict
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, Response

from db import NotFound
from server.api.deps import AUTH_RESPONSES, Robot, StoreDep
from server.api.models import ErrorOut, ExcludedPart, TemplatePage, template_page_json
from server.limits import MAX_PAGE

router = APIRouter(prefix="/templates", tags=["templates"], responses=AUTH_RESPONSES)

HANDOVER_TASK = "handover"
RECEIVER_LABEL = "handle"
CACHED_PAGES = 256
"""Template pages kept per data version (a page of 20 is ~10 kB of JSON)."""


class PageCache:
    """Answers (bytes) by query, valid while ``Store.data_version()`` stays the same.

    ``get`` and ``put`` take the version read *before* the answer was
    computed: a write committed meanwhile makes a new version, so an answer
    is never kept under a version newer than the data it was built from. The
    least recently used answer goes first beyond ``maxsize``. Thread-safe.
    """

    def __init__(self, maxsize: int = CACHED_PAGES) -> None:
        self.maxsize = int(maxsize)
        self._version: object = None
        self._pages: OrderedDict[tuple, bytes] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, version: object, key: tuple) -> bytes | None:
        """The answer to ``key`` at ``version``, or None (a new version empties the cache)."""
        with self._lock:
            if version != self._version:
                self._version = version
                self._pages.clear()
                return None
            body = self._pages.get(key)
            if body is not None:
                self._pages.move_to_end(key)
            return body

    def put(self, version: object, key: tuple, body: bytes) -> None:
        """Keep ``body`` as the answer to ``key`` at ``version`` (dropped if outdated)."""
        with self._lock:
            if version != self._version:
                return
            self._pages[key] = body
            self._pages.move_to_end(key)
            while len(self._pages) > self.maxsize:
                self._pages.popitem(last=False)


async def get_page_cache(request: Request) -> PageCache:
    """The app's cache of template pages (``app.state.template_pages``)."""
    return request.app.state.template_pages


def category_or_422(store, name: str):
    """The stored category ``name``; ``ValueError`` (422) naming the known ones otherwise."""
    try:
        return store.get_category(name)
    except NotFound:
        known = ", ".join(c.name for c in store.list_categories())
        raise ValueError(f"unknown category {name!r} (known: {known})") from None


def allowed_parts(category, task: str | None) -> tuple[list[str], list[ExcludedPart]]:
    """Split a ``db.rows.CategoryRow``'s parts into allowed and excluded (with reasons)."""
    allowed, excluded = [], []
    for p in category.parts:
        if p.grasp_prohibited:
            excluded.append(ExcludedPart(part=p.name, reason="grasp-prohibited"))
        elif task == HANDOVER_TASK and p.functional_label == RECEIVER_LABEL:
            excluded.append(ExcludedPart(
                part=p.name, reason="the receiver of a handover needs the handle part"))
        else:
            allowed.append(p.name)
    return allowed, excluded


def query_allowed(
    store, *, category: str, parts: list[str] | None, task: str | None, hand: str | None,
    limit: int, offset: int,
):
    """Templates of the allowed parts, best first (T descending, then id), one page.

    ``parts`` None means every part of the category. Returns ``(rows, excluded,
    has_more)`` where ``rows`` are ``db.rows.TemplateRow``. ``ValueError`` for
    an unknown category or part.
    """
    cat = category_or_422(store, category)
    allowed, excluded = allowed_parts(cat, task)
    wanted = list(cat.part_names) if parts is None else list(dict.fromkeys(parts))
    unknown = [p for p in wanted if p not in cat.part_names]
    if unknown:
        raise ValueError(f"{category!r} has no part {unknown[0]!r} (parts: "
                         f"{', '.join(cat.part_names)})")
    if hand is not None:
        store.get_hand(hand)  # 404 for an unknown hand, not an empty page
    chosen = [p for p in wanted if p in allowed]
    if not chosen:
        return [], excluded, False
    if len(chosen) == len(cat.part_names):  # nothing excluded: one indexed query
        rows = store.query_templates(category=category, task=task, hand=hand,
                                     limit=limit + 1, offset=offset)
    elif len(chosen) == 1:
        rows = store.query_templates(category=category, part=chosen[0], task=task, hand=hand,
                                     limit=limit + 1, offset=offset)
    else:
        # The page of the union lies within each part's first offset+limit+1 rows.
        per_part = [store.query_templates(category=category, part=p, task=task, hand=hand,
                                          limit=offset + limit + 1, offset=0) for p in chosen]
        merged = heapq.merge(*per_part, key=lambda r: (-r.transferability, r.id))
        rows = list(merged)[offset:offset + limit + 1]
    return rows[:limit], excluded, len(rows) > limit


@router.get("", response_model=TemplatePage, responses={
    404: {"model": ErrorOut, "description": "unknown hand"},
    422: {"model": ErrorOut, "description": "unknown category or part, bad paging"}})
async def query_templates(
    store: StoreDep,
    _: Robot,
    cache: Annotated[PageCache, Depends(get_page_cache)],
    category: Annotated[str, Query(min_length=1, max_length=64)],
    part: Annotated[str | None, Query(max_length=64)] = None,
    task: Annotated[str | None, Query(max_length=64)] = None,
    hand: Annotated[str | None, Query(max_length=64)] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 20,
    offset: Annotated[int, Query(ge=0, le=100_000)] = 0,
) -> Response:
    """Templates of a category (part, task, hand optional), by T, within the tutors' rules."""
    version, key = store.data_version(), (category, part, task, hand, limit, offset)
    body = cache.get(version, key)
    if body is None:
        rows, excluded, more = query_allowed(
            store, category=category, parts=None if part is None else [part], task=task,
            hand=hand, limit=limit, offset=offset)
        body = template_page_json(rows, limit=limit, offset=offset,
                                  next_offset=offset + limit if more else None,
                                  excluded=excluded)
        cache.put(version, key, body)  # errors (404, 422) raised above are not kept
    return Response(body, media_type="application/json")
