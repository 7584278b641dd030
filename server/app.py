"""The FastAPI application: ``create_app(settings)``.

Routes
    ``/api/v1/...``  the REST API (:mod:`server.api`), OpenAPI docs at ``/docs``;
    ``/health``      liveness and the store's schema version (no key needed);
    ``/``            the landing page from ``frontend_assets/`` (links below);
    ``/ui``          redirect to the labelling UI when ``partgrasp serve`` runs it;
    ``/reports/``    the evaluation reports folder (``Settings.reports_dir``).

Errors
    Store and core errors become status codes in one place (here):
    ``NotFound`` 404, ``VersionConflict`` 409 with ``current_version`` (and
    ``current_segmentation_id`` for labels), ``AlreadyExists`` 409,
    ``ValueError`` (bad input, e.g. a malformed mesh) 422, an oversized body
    413, too many jobs 429, too many heavy requests 503 (both with
    ``Retry-After``). Storage faults (:mod:`db.faults`): a damaged store 500,
    a full disk, a read-only file or a lock held too long 503; anything else
    unhandled 500. Every error body is JSON ``{"detail": ...}``, with long
    messages and echoed inputs cut to a few hundred characters. Each write is
    one store transaction, so a refused request stores nothing.
"""

from __future__ import annotations

import html
import json
import logging
import math
import sqlite3
import threading
import time
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.requests import ClientDisconnect

from db import AlreadyExists, NotFound, Store, StoreDamaged, VersionConflict
from db.faults import classify
from server.api.deps import (
    HOLDS_HEAVY_SLOT,
    Busy,
    PayloadTooLarge,
    Slots,
    Unavailable,
    busy,
    heavy_by_head,
)
from server.auth import HEADER, NO_KEY, authenticate
from server.health import HealthCheck
from server.jobs import TooManyJobs
from server.memory import Trimmer
from server.settings import Settings

log = logging.getLogger(__name__)

ASSETS = Path(__file__).resolve().parent.parent / "frontend_assets"
"""Static files of the landing page (repository folder ``frontend_assets/``)."""
API_VERSION = "1"


class _StoreHolder:
    """Opens the store on first use (thread-safe) so that creating the app touches no files."""

    def __init__(self, settings: Settings) -> None:
        self._settings = settings
        self._store: Store | None = None
        self._lock = threading.Lock()

    def __call__(self) -> Store:
        if self._store is None:
            with self._lock:
                if self._store is None:
                    from db import open_store
                    from server import pipeline

                    store = open_store(self._settings.resolved_home())
                    pipeline.ensure_categories(store)
                    pipeline.ensure_hands(store)
                    self._store = store
                    log.info("store %s", store.path)
        return self._store

    def close(self) -> None:
        with self._lock:
            if self._store is not None:
                self._store.close()
                self._store = None


class BodyLimit:
    """ASGI middleware: refuse request bodies above ``max_bytes`` with 413.

    A declared ``Content-Length`` is checked before anything is read; a
    chunked body is read up to the limit and replayed to the app.
    """

    def __init__(self, app, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or ())
        declared = headers.get(b"content-length")
        if declared is not None:
            try:
                too_large = int(declared) > self.max_bytes
            except ValueError:
                await _send_json(send, 400, {"detail": "Content-Length is not a number"})
                return
            if too_large:
                await _send_json(send, 413, _too_large(self.max_bytes))
                return
            await self.app(scope, receive, send)
            return
        if b"chunked" not in headers.get(b"transfer-encoding", b""):
            await self.app(scope, receive, send)
            return
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes:
                await _send_json(send, 413, _too_large(self.max_bytes))
                return
            more = message.get("more_body", False)
        body = b"".join(chunks)
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class HeavyGate:
    """ASGI middleware: a request heavy by its head (``server.api.deps.heavy_by_head``: a
    large transfer body, an upload) takes its heavy slot before its body is read.

    Its key is checked first (401 without reading the body: a caller without
    a key cannot make the server read and parse megabytes), then a slot is
    taken for the whole request or it is refused with 503 and ``Retry-After``.
    Fifty 1 MB clouds arriving together were otherwise all read and parsed as
    JSON on the event loop (seconds of it on a busy machine, ``/health``
    waiting behind) before the slot dependency refused 48 of them. Requests
    heavy only by their parsed body (a small mesh, ``simulate``) take their
    slot in ``server.api.deps.heavy_slot``.
    """

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or not heavy_by_head(
                scope["method"], scope["path"], headers := dict(scope.get("headers") or ())):
            await self.app(scope, receive, send)
            return
        state = scope["app"].state
        if _declared_length(headers) > state.settings.max_upload_bytes:
            await self.app(scope, receive, send)  # BodyLimit's 413 says more than a 401
            return
        if state.settings.auth:
            key = headers.get(HEADER.lower().encode())
            if authenticate(state.store(), key.decode("latin-1") if key else None) is None:
                await _send_json(send, 401, {"detail": NO_KEY},
                                 headers=[(b"www-authenticate", HEADER.encode())])
                return
        slots: Slots = state.heavy_slots
        if not slots.take():
            refusal = busy(slots)
            await _send_json(send, 503, {"detail": str(refusal)},
                             headers=[(b"retry-after", b"%d" % refusal.retry_after_s)])
            return
        scope[HOLDS_HEAVY_SLOT] = True
        try:
            await self.app(scope, receive, send)
        finally:
            slots.give_back()


class ServerTiming:
    """ASGI middleware: a ``Server-Timing: app;dur=<ms>`` header on every HTTP response.

    ``dur`` is the time (ms, ``time.perf_counter``) from the request reaching
    the app to the app sending its response head, i.e. the handler's own
    duration (routing, auth, store queries, encoding), without the time the
    request waited in the event loop or on the network. Compared with the
    latency a client observes, it tells stalls of the server apart from
    queueing (``Settings.server_timing`` switches it on).
    """

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()

        async def timed_send(message) -> None:
            if message["type"] == "http.response.start":
                dur_ms = (time.perf_counter() - t0) * 1e3
                message = {**message, "headers": [
                    *message.get("headers", ()), (b"server-timing", b"app;dur=%.3f" % dur_ms)]}
            await send(message)

        await self.app(scope, receive, timed_send)


def _declared_length(headers: dict[bytes, bytes]) -> int:
    """The request's ``Content-Length`` (0 if absent or not a number)."""
    try:
        return int(headers.get(b"content-length", b"0"))
    except ValueError:
        return 0


def _too_large(limit: int) -> dict:
    return {"detail": f"request body larger than {limit} bytes (PARTGRASP_MAX_UPLOAD_BYTES)"}


async def _send_json(send, status: int, payload: dict, headers=()) -> None:
    body = json.dumps(payload).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()), *headers]})
    await send({"type": "http.response.body", "body": body})


def _json_safe(value):
    """``value`` with non-finite floats (which JSON cannot carry) replaced by strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


MAX_DETAIL_CHARS = 1000
"""Longest error message in a response (a message quoting a huge input is cut)."""
MAX_INPUT_CHARS = 200
"""Longest echo of an invalid input in a 422 body."""
MAX_ERRORS = 20
"""Most validation errors listed in a 422 body (a cloud of bad points has one per point)."""


def _message(exc: BaseException) -> str:
    # KeyError (NotFound) quotes its message; the others print as they are.
    if isinstance(exc, KeyError) and exc.args:
        return _cut(str(exc.args[0]), MAX_DETAIL_CHARS)
    return _cut(str(exc), MAX_DETAIL_CHARS)


def _cut(text: str, limit: int) -> str:
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text) - limit} more characters)"


def _short_input(value):
    """An invalid input as a 422 echoes it: as it is when small, else the start of its JSON."""
    text = json.dumps(value, default=str)
    if len(text) <= MAX_INPUT_CHARS:
        return value
    return _cut(text, MAX_INPUT_CHARS)


_FAULT_STATUS = {"damaged": 500, "full": 503, "readonly": 503, "io": 503, "busy": 503}
_FAULT_TEXT = {
    "damaged": "the store is damaged ({}); run partgrasp db check",
    "full": "the store cannot be written: {}",
    "readonly": "the store cannot be written: {}",
    "io": "the store could not be read or written: {}",
    "busy": "the store is locked by another writer: {}; retry shortly",
}


def create_app(settings: Settings | None = None) -> FastAPI:
    """The PartGrasp REST application for ``settings`` (default: from the environment)."""
    from server.api import api_router
    from server.api.models import ErrorOut
    from server.api.templates import PageCache

    settings = settings if settings is not None else Settings()
    holder = _StoreHolder(settings)
    health_check = HealthCheck(holder, settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        holder()  # open (and migrate) the store before the first request
        try:
            yield
        finally:
            health_check.close()
            holder.close()

    app = FastAPI(
        title="PartGrasp",
        version=API_VERSION,
        description=(
            "Part-based grasp planning for familiar objects (after Vahrenkamp et al., "
            "Humanoids 2016). Send an API key in the `X-API-Key` header (make one with "
            "`partgrasp keys create --role robot`). Poses are position (m) + quaternion "
            "(x, y, z, w), as in ROS messages."
        ),
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.store = holder
    app.state.ui_url = None  # set by server.serve when the labelling UI runs
    app.state.template_pages = PageCache()
    # when the last heavy request ends, its freed memory goes back to the system
    app.state.trimmer = Trimmer()
    app.state.heavy_slots = Slots(settings.max_heavy_requests, on_idle=app.state.trimmer.request)
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes)
    app.add_middleware(HeavyGate)  # outside BodyLimit: a refused body is not even buffered
    if settings.server_timing:
        app.add_middleware(ServerTiming)  # outermost of ours: BodyLimit's refusals count too

    def handler(status: int):
        async def handle(request: Request, exc: Exception) -> JSONResponse:
            body = {"detail": _message(exc)}
            headers = None
            if isinstance(exc, VersionConflict):
                body["current_version"] = exc.current_version
                if exc.current_segmentation_id is not None:
                    body["current_segmentation_id"] = exc.current_segmentation_id
            if isinstance(exc, Busy | TooManyJobs):
                headers = {"Retry-After": str(exc.retry_after_s)}
            return JSONResponse(body, status_code=status, headers=headers)
        return handle

    for exc_type, status in ((NotFound, 404), (VersionConflict, 409), (AlreadyExists, 409),
                             (PayloadTooLarge, 413), (ValueError, 422), (TooManyJobs, 429),
                             (Unavailable, 503), (Busy, 503)):
        app.add_exception_handler(exc_type, handler(status))

    async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        # the default handler fails on NaN inputs (not JSON): echo them as strings, and
        # only the start of a large one (a 12 MB cloud is not sent back)
        errors = list(exc.errors())
        more = len(errors) - MAX_ERRORS
        errors = _json_safe(jsonable_encoder(errors[:MAX_ERRORS]))
        if more > 0:
            errors.append({"type": "truncated", "loc": [], "msg": f"{more} more errors not shown"})
        for e in errors:
            if isinstance(e, dict) and "input" in e:
                e["input"] = _short_input(e["input"])
            if isinstance(e, dict) and isinstance(e.get("msg"), str):
                e["msg"] = _cut(e["msg"], MAX_DETAIL_CHARS)
        return JSONResponse({"detail": errors}, status_code=422)

    async def store_fault(request: Request, exc: Exception) -> JSONResponse:
        fault = classify(exc)
        log.error("%s %s: store fault (%s): %s", request.method, request.url.path,
                  fault.kind, fault.message)
        store = holder()
        health_check.recorded.record(fault, store.data_version()[0])
        status = _FAULT_STATUS.get(fault.kind, 500)
        detail = _FAULT_TEXT.get(fault.kind, "the store failed: {}").format(fault.message)
        headers = {"Retry-After": "5"} if status == 503 else None
        return JSONResponse({"detail": _cut(detail, MAX_DETAIL_CHARS)}, status_code=status,
                            headers=headers)

    async def client_gone(request: Request, exc: Exception) -> Response:
        return Response(status_code=400)  # nobody reads it: the client hung up mid-request

    async def unhandled(request: Request, exc: Exception) -> JSONResponse:
        # the traceback goes to the log (Starlette re-raises after this answer)
        return JSONResponse({"detail": f"internal error ({type(exc).__name__}); the server log "
                                       "has the details"}, status_code=500)

    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(sqlite3.Error, store_fault)
    app.add_exception_handler(StoreDamaged, store_fault)
    app.add_exception_handler(ClientDisconnect, client_gone)
    app.add_exception_handler(Exception, unhandled)
    app.include_router(api_router())

    @app.get("/health", tags=["health"], responses={503: {"model": ErrorOut}})
    async def health() -> JSONResponse:
        """Whether the store can be read and written (503 with the reason if not); its schema
        version and whether the UI runs. Answered even when heavy requests fill the server."""
        status, body = await health_check.answer()
        body = {**body, "api_version": API_VERSION, "ui": app.state.ui_url is not None}
        return JSONResponse(body, status_code=status)

    @app.get("/", include_in_schema=False)
    def landing() -> FileResponse:
        return FileResponse(ASSETS / "index.html", media_type="text/html")

    app.mount("/assets", StaticFiles(directory=ASSETS), name="assets")

    @app.get("/ui", include_in_schema=False)
    def ui() -> Response:
        if app.state.ui_url is None:
            return HTMLResponse(_page("Labelling UI", "<p>The labelling UI is not running in "
                                      "this process; start it with <code>partgrasp serve</code>."
                                      "</p>"), status_code=503)
        # the address serve configured, never one built from the request's Host header
        return RedirectResponse(str(app.state.ui_url), status_code=307)

    @app.get("/reports/{path:path}", include_in_schema=False)
    def reports(path: str) -> Response:
        return _report(holder, settings.resolved_reports_dir(), path)

    return app


def _page(title: str, body: str) -> str:
    return (f"<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>"
            f"{html.escape(title)} - PartGrasp</title><link rel=\"stylesheet\" "
            f"href=\"/assets/style.css\"></head><body><header><h1>{html.escape(title)}</h1>"
            f"<p><a href=\"/\">PartGrasp</a></p></header><main>{body}</main></body></html>")


def _report(holder: _StoreHolder, folder: Path, path: str) -> Response:
    """A file of the reports folder, or (for ``/reports/``) its index or a listing."""
    root = folder.resolve()
    target = (root / path).resolve()
    if not target.is_relative_to(root):
        return JSONResponse({"detail": "no such report"}, status_code=404)
    if target.is_dir():
        if (target / "index.html").is_file():
            return FileResponse(target / "index.html", media_type="text/html")
        if target != root:
            return JSONResponse({"detail": "no such report"}, status_code=404)
        return HTMLResponse(_listing(holder(), root))
    if target.is_file():
        return FileResponse(target)
    if target == root:
        return HTMLResponse(_listing(holder(), root))
    return JSONResponse({"detail": "no such report"}, status_code=404)


def _listing(store: Store, root: Path) -> str:
    """The evaluations stored and the files of the reports folder, as an HTML page."""
    rows = store.list_evaluations()
    files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                   if p.is_file()) if root.is_dir() else []
    parts = []
    if rows:
        parts.append("<table><tr><th>id</th><th>kind</th><th>category</th><th>hand</th>"
                     "<th>metrics</th></tr>")
        for r in rows:
            metrics = ", ".join(f"{k}: {v:.3g}" if isinstance(v, float) else f"{k}: {v}"
                                for k, v in r.metrics.items())
            parts.append(f"<tr><td>{r.id}</td><td>{html.escape(r.kind)}</td>"
                         f"<td>{html.escape(r.category or 'all')}</td>"
                         f"<td>{html.escape(r.hand or '-')}</td>"
                         f"<td>{html.escape(metrics)}</td></tr>")
        parts.append("</table>")
    if files:
        parts.append("<ul>" + "".join(
            f"<li><a href=\"/reports/{html.escape(f)}\">{html.escape(f)}</a></li>"
            for f in files) + "</ul>")
    if not parts:
        parts.append("<p>No evaluation results yet: run an evaluation job "
                     "(<code>POST /api/v1/jobs</code> with kind <code>evaluate</code>).</p>")
    return _page("Evaluation reports", "".join(parts))
