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
    413. Every error body is ``{"detail": ...}``. Each write is one store
    transaction, so a refused request stores nothing.
"""

from __future__ import annotations

import html
import json
import logging
import math
import threading
import time
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from db import AlreadyExists, NotFound, Store, VersionConflict
from server.api.deps import PayloadTooLarge, Unavailable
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


def _too_large(limit: int) -> dict:
    return {"detail": f"request body larger than {limit} bytes (PARTGRASP_MAX_UPLOAD_BYTES)"}


async def _send_json(send, status: int, payload: dict) -> None:
    body = json.dumps(payload).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode())]})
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


def _message(exc: BaseException) -> str:
    # KeyError (NotFound) quotes its message; the others print as they are.
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The PartGrasp REST application for ``settings`` (default: from the environment)."""
    from server.api import api_router
    from server.api.templates import PageCache

    settings = settings if settings is not None else Settings()
    holder = _StoreHolder(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        holder()  # open (and migrate) the store before the first request
        try:
            yield
        finally:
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
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes)
    if settings.server_timing:
        app.add_middleware(ServerTiming)  # outermost of ours: BodyLimit's refusals count too

    def handler(status: int):
        async def handle(request: Request, exc: Exception) -> JSONResponse:
            body = {"detail": _message(exc)}
            if isinstance(exc, VersionConflict):
                body["current_version"] = exc.current_version
                if exc.current_segmentation_id is not None:
                    body["current_segmentation_id"] = exc.current_segmentation_id
            return JSONResponse(body, status_code=status)
        return handle

    for exc_type, status in ((NotFound, 404), (VersionConflict, 409), (AlreadyExists, 409),
                             (PayloadTooLarge, 413), (ValueError, 422), (Unavailable, 503)):
        app.add_exception_handler(exc_type, handler(status))

    async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        # the default handler fails on NaN inputs (not JSON): echo them as strings
        return JSONResponse({"detail": _json_safe(jsonable_encoder(exc.errors()))},
                            status_code=422)

    app.add_exception_handler(RequestValidationError, invalid_request)
    app.include_router(api_router())

    @app.get("/health", tags=["health"])
    def health() -> dict:
        """Liveness: the store answers; its schema version and whether the UI runs."""
        store = holder()
        return {"status": "ok", "api_version": API_VERSION,
                "schema_version": store.schema_version, "ui": app.state.ui_url is not None}

    @app.get("/", include_in_schema=False)
    def landing() -> FileResponse:
        return FileResponse(ASSETS / "index.html", media_type="text/html")

    app.mount("/assets", StaticFiles(directory=ASSETS), name="assets")

    @app.get("/ui", include_in_schema=False)
    def ui(request: Request) -> Response:
        if app.state.ui_url is None:
            return HTMLResponse(_page("Labelling UI", "<p>The labelling UI is not running in "
                                      "this process; start it with <code>partgrasp serve</code>."
                                      "</p>"), status_code=503)
        url = str(app.state.ui_url).replace("{host}", request.url.hostname or "127.0.0.1")
        return RedirectResponse(url, status_code=307)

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
