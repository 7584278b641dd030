"""Dependencies shared by the routers: the store, the settings, the callers' roles and the
bound on heavy requests."""

from __future__ import annotations

import threading
from collections.abc import AsyncIterator, Callable
from typing import Annotated

from fastapi import Depends, Request

from db import Store
from server.auth import Principal, require
from server.settings import Settings


async def get_store(request: Request) -> Store:
    """The app's store (opened on first use; one connection shared behind its lock)."""
    return request.app.state.store()


async def get_settings(request: Request) -> Settings:
    """The settings the app was created with."""
    return request.app.state.settings


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
Robot = Annotated[Principal, Depends(require("robot"))]
Tutor = Annotated[Principal, Depends(require("tutor"))]
Admin = Annotated[Principal, Depends(require("admin"))]

AUTH_RESPONSES = {
    401: {"description": "no valid API key (send X-API-Key)"},
    403: {"description": "the key's role is too low for this route"},
}


class PayloadTooLarge(Exception):
    """A request body or upload above ``Settings.max_upload_bytes`` (413)."""


class Unavailable(Exception):
    """A feature whose module is not installed in this build (503)."""


class Busy(Exception):
    """Every slot of a bounded kind of work is taken (503 with ``Retry-After``)."""

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class Slots:
    """``n`` slots taken without waiting (thread-safe): :meth:`take` is False when none is free.

    ``on_idle()`` is called each time the last slot taken is given back (the server then
    returns the heavy requests' memory, ``server.memory.Trimmer``); it must return at once.
    """

    def __init__(self, n: int, *, on_idle: Callable[[], None] | None = None) -> None:
        self.n = int(n)
        self._free = int(n)
        self._lock = threading.Lock()
        self._on_idle = on_idle

    def take(self) -> bool:
        with self._lock:
            if self._free == 0:
                return False
            self._free -= 1
            return True

    def give_back(self) -> None:
        with self._lock:
            self._free = min(self._free + 1, self.n)
            idle = self._free == self.n
        if idle and self._on_idle is not None:
            self._on_idle()

    @property
    def in_use(self) -> int:
        with self._lock:
            return self.n - self._free


HEAVY_RETRY_AFTER_S = 1
"""``Retry-After`` of a heavy request refused because all slots are taken, seconds."""


HOLDS_HEAVY_SLOT = "partgrasp.heavy_slot"
"""ASGI scope key set by ``server.app.HeavyGate`` on a request that holds its slot already."""
LIGHT_BODY_BYTES = 64 * 1024
"""A transfer body up to this size may be light (fitted primitives); a larger one is heavy."""
HEAVY_PATHS = ("/api/v1/transfer", "/api/v1/transfer/upload", "/api/v1/objects")
"""POST routes that may be heavy: a transfer, and the uploads."""


def heavy_by_head(method: str, path: str, headers: dict[bytes, bytes]) -> bool:
    """Whether a request is heavy by its head alone: a POST to :data:`HEAVY_PATHS` with a
    body declared larger than :data:`LIGHT_BODY_BYTES`, or a multipart upload (so it can be
    refused before its body is read and parsed)."""
    if method != "POST" or path.rstrip("/") not in HEAVY_PATHS:
        return False
    if headers.get(b"content-type", b"").startswith(b"multipart/"):
        return True
    try:
        return int(headers.get(b"content-length", b"0")) > LIGHT_BODY_BYTES
    except ValueError:
        return False


def busy(slots: Slots) -> Busy:
    """The refusal of a heavy request when all of ``slots`` are taken."""
    return Busy(f"the server is busy with {slots.n} transfers or uploads "
                "(PARTGRASP_MAX_HEAVY_REQUESTS); retry shortly", retry_after_s=HEAVY_RETRY_AFTER_S)


async def _is_heavy(request: Request) -> bool:
    """Whether a request does seconds of CPU and memory work: an upload, or a transfer of a mesh
    or a cloud or with ``simulate`` (a transfer of fitted primitives is a few matrix products)."""
    if request.method != "POST":
        return False
    if not request.url.path.endswith("/transfer"):
        return True  # uploads: an object's mesh, a transfer's file
    try:
        body = await request.json()  # parsed once already (Starlette keeps it)
    except ValueError:
        return True
    obj = body.get("object") if isinstance(body, dict) else None
    return not (isinstance(obj, dict) and obj.get("kind") == "primitives"
                and not body.get("simulate"))


async def heavy_slot(request: Request, _: Robot) -> AsyncIterator[None]:
    """Hold one of ``Settings.max_heavy_requests`` slots while a heavy request runs.

    Past the limit the request is refused at once with 503 and ``Retry-After``
    (it is not queued: a queue of transfers would hold their memory and make
    every answer late). Light requests pass untouched. Runs after the key
    check, so requests without a valid key never hold a slot; the body was
    read (within the request timeout) before, so a slow sender does not either.
    ``server.app.HeavyGate`` takes the slot of a request heavy by its head
    (a large body, an upload) earlier, before the body is read.
    """
    if request.scope.get(HOLDS_HEAVY_SLOT) or not await _is_heavy(request):
        yield
        return
    slots: Slots = request.app.state.heavy_slots
    if not slots.take():
        raise busy(slots)
    try:
        yield
    finally:
        slots.give_back()


HeavySlot = Depends(heavy_slot)
"""Add to the routers of transfers and uploads (``server.api.api_router``)."""
