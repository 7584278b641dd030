"""``partgrasp serve``: the REST API (uvicorn) and the labelling UI (viser) in one process.

The API runs in the main thread (uvicorn handles Ctrl-C there and shuts down
gracefully); the annotator UI runs on its own port with its own threads
(``annotator.app.start_annotator``) and is stopped after the API has stopped.
Both log the addresses they actually bound (port 0 means any free port).

Before anything starts, the store must pass ``PRAGMA quick_check``
(``Settings.check_db``; a damaged store is refused with one line) and the API
port is bound: a busy port is one line (:class:`PortInUse`), and the UI is
only started once the API's socket is ours. uvicorn runs with the connection
limits of :mod:`server.connections` and the settings' keep-alive time.

:class:`BackgroundServer` runs the API alone in a thread on loopback, for
tests, benchmarks and examples.
"""

from __future__ import annotations

import errno
import logging
import socket
import threading
from pathlib import Path

from db.faults import StoreDamaged, quick_check
from server.settings import Settings

log = logging.getLogger(__name__)

STARTUP_TIMEOUT_S = 20.0


HOT_MODULES = ("planner.geometry",)
"""Modules the template route imports on first use, loaded before the heap is frozen."""


def freeze_heap() -> None:
    """Collect once, then keep everything alive now out of the cyclic collector (``gc.freeze``).

    After startup the heap holds ~100k long-lived objects (FastAPI, pydantic,
    numpy, the planner); a full (generation 2) collection walks all of them,
    which measured 80-90 ms of CPU time, a stall that came every ~1000
    template queries and delayed every request queued behind it. Frozen, they
    are never walked again; garbage made by requests is collected as before.
    Only for a process that serves (it holds on to whatever is alive now).
    """
    import gc
    import importlib

    for name in HOT_MODULES:
        importlib.import_module(name)
    gc.collect()
    gc.freeze()
    log.debug("%d objects frozen out of the cyclic collector", gc.get_freeze_count())


class PortInUse(ValueError):
    """The API's port is taken (bad input: one line, exit 2)."""


def bind(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``host:port`` (0 = any free port), ready for uvicorn to listen on.

    Raises :class:`PortInUse` naming the port and the setting if it is taken.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a listener still refuses
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise PortInUse(f"port {port} on {host} is in use: stop what listens there, or "
                            "choose another with --api-port (PARTGRASP_API_PORT)") from None
        raise PortInUse(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    return sock


def _uvicorn_server(app, on_ready=None, *, freeze: bool = False):
    """A ``uvicorn.Server`` for ``app`` that reports the port it bound once started.

    Run it with ``server.run(sockets=[bind(...)])``. Its limits come from the
    app's settings (:mod:`server.connections`). ``freeze`` calls
    :func:`freeze_heap` once the server is up (the process is a server).
    """
    import uvicorn

    from server.connections import protocol

    settings: Settings = app.state.settings

    class Server(uvicorn.Server):
        async def startup(self, sockets=None) -> None:
            await super().startup(sockets=sockets)
            if self.started and freeze:
                freeze_heap()
            if self.started and on_ready is not None:
                on_ready(bound_port(self))

    http = protocol(read_timeout_s=settings.request_timeout_s,
                    max_connections=settings.max_connections,
                    max_per_client=settings.max_connections_per_client)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on",
                            http=http, timeout_keep_alive=settings.keep_alive_s)
    return Server(config)


def _public_host(host: str) -> str:
    """The host to show (and redirect browsers to) for servers bound to ``host``."""
    return socket.getfqdn() if host in ("", "0.0.0.0", "::") else host


def _raise_file_limit(needed: int) -> None:
    """Raise the soft limit of open files to ``needed`` if the hard limit allows (Linux)."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not on Linux
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < needed:
        target = needed if hard == resource.RLIM_INFINITY else min(needed, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        if target < needed:
            log.warning("open-file limit %d is below PARTGRASP_MAX_CONNECTIONS + 256 (%d): "
                        "connections may fail before the limit answers 503", target, needed)


def check_store(settings: Settings) -> None:
    """Refuse a store that fails ``PRAGMA quick_check`` (:class:`db.StoreDamaged`, one line)."""
    path = store_file(settings)
    problems = quick_check(path)
    if problems:
        more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
        raise StoreDamaged(f"{path} fails PRAGMA quick_check: {problems[0]}{more}; "
                           "serve --skip-db-check serves it anyway")


def bound_port(server) -> int:
    """The TCP port a started ``uvicorn.Server`` listens on."""
    for s in server.servers:
        for sock in s.sockets:
            return int(sock.getsockname()[1])
    raise RuntimeError("the server has no listening socket")


def _url(host: str, port: int) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/"


def start_ui(settings: Settings):
    """Start the annotator UI on ``settings.ui_port``; None (logged) if it is not installed."""
    try:
        from annotator.app import start_annotator
    except ImportError as exc:
        log.warning("the labelling UI is not available in this build (%s); serving the API only",
                    exc)
        return None
    return start_annotator(store_file(settings), host=settings.ui_host, port=settings.ui_port,
                           settings=settings)


def serve(settings: Settings, *, ui: bool = True) -> None:
    """Serve the API and (``ui``) the labelling UI until Ctrl-C; logs the real addresses.

    Raises :class:`db.StoreDamaged` for a store failing ``quick_check`` (unless
    ``settings.check_db`` is off) and :class:`PortInUse` for a taken API port,
    before the UI starts.
    """
    from server.app import create_app

    if settings.check_db:
        check_store(settings)
    sock = bind(settings.host, settings.api_port)
    try:
        _raise_file_limit(settings.max_connections + 256)
        app = create_app(settings)
        app.state.store()  # create and migrate the store before the UI opens the same file
        handle = start_ui(settings) if ui else None
    except BaseException:
        sock.close()
        raise
    if handle is not None:
        # /ui redirects to the UI's configured address, never to a Host header's
        app.state.ui_url = _url(_public_host(settings.ui_host), int(handle.port))
        log.info("labelling UI on %s (log in with an API key)", handle.url)

    def ready(port: int) -> None:
        url = _url(settings.host, port)
        log.info("REST API on %sapi/v1 (docs %sdocs, landing page %s); Ctrl-C stops",
                    url, url, url)

    server = _uvicorn_server(app, ready, freeze=True)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # uvicorn re-raises Ctrl-C after its graceful shutdown
        pass
    finally:
        sock.close()
        if handle is not None:
            handle.stop()
            log.info("labelling UI stopped")
    log.info("REST API stopped")


class BackgroundServer:
    """The REST API on a free loopback port in a background thread (tests, bench, examples).

    ``with BackgroundServer(settings) as srv: httpx.get(srv.url + "health")``;
    ``srv.port`` is the bound port. Leaving the block shuts uvicorn down.
    """

    def __init__(self, settings: Settings, *, host: str = "127.0.0.1", port: int = 0) -> None:
        from server.app import create_app

        self.app = create_app(settings)
        self._ready = threading.Event()
        self.port: int | None = None

        def ready(p: int) -> None:
            self.port = p
            self._ready.set()

        self.host = host
        self._bind = (host, port)
        self._server = _uvicorn_server(self.app, ready)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """``http://host:port/``."""
        return _url(self.host, int(self.port))

    def __enter__(self) -> BackgroundServer:
        sock = bind(*self._bind)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]},
                                        name="partgrasp-api", daemon=True)
        self._thread.start()
        if not self._ready.wait(STARTUP_TIMEOUT_S):
            self._server.should_exit = True
            raise RuntimeError("the API server did not start")
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=STARTUP_TIMEOUT_S)


def store_file(settings: Settings) -> Path:
    """The SQLite file the servers use."""
    from db import DB_FILENAME

    return settings.resolved_home() / DB_FILENAME
