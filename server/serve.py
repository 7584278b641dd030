"""``partgrasp serve``: the REST API (uvicorn) and the labelling UI (viser) in one process.

The API runs in the main thread (uvicorn handles Ctrl-C there and shuts down
gracefully); the annotator UI runs on its own port with its own threads
(``annotator.app.start_annotator``) and is stopped after the API has stopped.
Both log the addresses they actually bound (port 0 means any free port).

Before anything starts, the store must pass ``PRAGMA quick_check``
(``Settings.check_db``; a damaged store is refused with one line).

:class:`BackgroundServer` runs the API alone in a thread on loopback, for
tests, benchmarks and examples.
"""

from __future__ import annotations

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


def _uvicorn_server(app, host: str, port: int, on_ready=None, *, freeze: bool = False):
    """A ``uvicorn.Server`` for ``app`` that reports the port it bound once started.

    ``freeze`` calls :func:`freeze_heap` once the server is up (the process is a server).
    """
    import uvicorn

    class Server(uvicorn.Server):
        async def startup(self, sockets=None) -> None:
            await super().startup(sockets=sockets)
            if self.started and freeze:
                freeze_heap()
            if self.started and on_ready is not None:
                on_ready(bound_port(self))

    config = uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False,
                            lifespan="on")
    return Server(config)


def bound_port(server) -> int:
    """The TCP port a started ``uvicorn.Server`` listens on."""
    for s in server.servers:
        for sock in s.sockets:
            return int(sock.getsockname()[1])
    raise RuntimeError("the server has no listening socket")


def _url(host: str, port: int) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/"


def _public_host(host: str) -> str:
    """The host to show (and redirect browsers to) for servers bound to ``host``."""
    return socket.getfqdn() if host in ("", "0.0.0.0", "::") else host


def check_store(settings: Settings) -> None:
    """Refuse a store that fails ``PRAGMA quick_check`` (:class:`db.StoreDamaged`, one line)."""
    path = store_file(settings)
    problems = quick_check(path)
    if problems:
        more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
        raise StoreDamaged(
            f"{path} fails PRAGMA quick_check: {problems[0]}{more}; partgrasp db check lists "
            "the damage (serve --skip-db-check serves it anyway)")


def start_ui(settings: Settings):
    """Start the annotator UI on ``settings.ui_port``; None (logged) if it is not installed."""
    try:
        from annotator.app import start_annotator
    except ImportError as exc:
        log.warning("the labelling UI is not available in this build (%s); serving the API only",
                    exc)
        return None
    return start_annotator(store_file(settings), host=settings.host, port=settings.ui_port)


def serve(settings: Settings, *, ui: bool = True) -> None:
    """Serve the API and (``ui``) the labelling UI until Ctrl-C; logs the real addresses.

    Raises :class:`db.StoreDamaged` for a store failing ``quick_check`` (unless
    ``settings.check_db`` is off), before the UI starts.
    """
    from server.app import create_app

    if settings.check_db:
        check_store(settings)
    app = create_app(settings)
    app.state.store()  # create and migrate the store before the UI opens the same file
    handle = start_ui(settings) if ui else None
    if handle is not None:
        app.state.ui_url = _url(_public_host(settings.host), int(handle.port))
        log.info("labelling UI on %s", _url(settings.host, int(handle.port)))

    def ready(port: int) -> None:
        url = _url(settings.host, port)
        log.info("REST API on %sapi/v1 (docs %sdocs, landing page %s); Ctrl-C stops",
                    url, url, url)

    server = _uvicorn_server(app, settings.host, settings.api_port, ready, freeze=True)
    try:
        server.run()
    except KeyboardInterrupt:  # uvicorn re-raises Ctrl-C after its graceful shutdown
        pass
    finally:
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
        self._server = _uvicorn_server(self.app, host, port, ready)
        self._thread = threading.Thread(target=self._server.run, name="partgrasp-api",
                                        daemon=True)

    @property
    def url(self) -> str:
        """``http://host:port/``."""
        return _url(self.host, int(self.port))

    def __enter__(self) -> BackgroundServer:
        self._thread.start()
        if not self._ready.wait(STARTUP_TIMEOUT_S):
            self._server.should_exit = True
            raise RuntimeError("the API server did not start")
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=STARTUP_TIMEOUT_S)


def store_file(settings: Settings) -> Path:
    """The SQLite file the servers use."""
    from db import DB_FILENAME

    return settings.resolved_home() / DB_FILENAME
