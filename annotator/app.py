"""The annotator app: one viser server, one set of views per browser tab.

:func:`start_annotator` opens the store, starts a ``viser.ViserServer`` and,
for every client that connects, builds the views (labelling, category,
grasps, transfer, plots, jobs) in that client's own GUI and scene, so tutors
working at the same time each see their own object. A "View" button group at
the top switches between them. Only the labelling view is built on connect,
its object sent before its GUI (what a tutor waits for on opening the page);
each other view is built the first time it is shown. All data goes through
the store, so a reload or a restarted server shows exactly what was saved.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

VIEWS = ("Label", "Category", "Grasps", "Transfer", "Plots", "Jobs")


@dataclass
class ClientViews:
    """The views built for one client (each built the first time it is shown)."""

    client: object
    views: dict[str, object] = field(default_factory=dict)
    active: str = "Label"
    build_s: float = 0.0  # server time to build the first view and send its scene
    lock: threading.RLock = field(default_factory=threading.RLock)


def _view_classes() -> dict[str, type]:
    """The view class of each name in :data:`VIEWS`."""
    from annotator.category_view import CategoryView
    from annotator.grasps import GraspView, TransferView
    from annotator.jobs_view import JobsView
    from annotator.labelling import LabellingView
    from annotator.plots import PlotsView

    return {"Label": LabellingView, "Category": CategoryView, "Grasps": GraspView,
            "Transfer": TransferView, "Plots": PlotsView, "Jobs": JobsView}


class AnnotatorApp:
    """Shared state of the running app: the store, the server and each client's views.

    Args:
        store: an open ``db.Store`` (shared by all clients; it is thread-safe).
        server: the ``viser.ViserServer``.
        store_path: path of the SQLite file (for jobs started from the UI).
    """

    def __init__(self, store, server, store_path: Path) -> None:
        self.store, self.server, self.store_path = store, server, Path(store_path)
        self.clients: dict[int, ClientViews] = {}
        self.current_object: dict[int, int] = {}
        self._listeners: dict[str, list[Callable]] = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

    # -- events for tests and benchmarks -------------------------------------------
    def listen(self, name: str, fn: Callable) -> None:
        """Call ``fn(*args)`` whenever the app fires event ``name`` (e.g. ``label_click``)."""
        self._listeners.setdefault(name, []).append(fn)

    def fire(self, name: str, *args) -> None:
        for fn in list(self._listeners.get(name, ())):
            try:
                fn(*args)
            except Exception:  # a listener must not break the UI
                log.exception("listener for %s failed", name)

    # -- clients ---------------------------------------------------------------------
    def _on_connect(self, client) -> None:
        import time

        t0 = time.perf_counter()
        self.fire("client_connected", client.client_id)
        cv = ClientViews(client)
        with self._lock:
            self.clients[client.client_id] = cv
        # The labelling view first, and its object before any GUI (see LabellingView):
        # the tutor waits for the object. The other views are built when first shown,
        # so their hidden folders do not delay the first frame.
        self.show_view(client.client_id, "Label")
        client.gui.configure_theme(control_width="large")
        switch = client.gui.add_button_group("View", VIEWS, order=0)
        switch.on_click(lambda e: self.show_view(client.client_id, e.target.value))
        cv.build_s = time.perf_counter() - t0
        self.fire("client_ready", client.client_id, cv)

    def _on_disconnect(self, client) -> None:
        with self._lock:
            cv = self.clients.pop(client.client_id, None)
        self.current_object.pop(client.client_id, None)
        if cv is not None:
            for v in cv.views.values():
                close = getattr(v, "close", None)
                if close is not None:
                    close()

    def show_view(self, client_id: int, name: str) -> None:
        """Show view ``name`` (one of :data:`VIEWS`) to a client, hiding the others.

        A view is built the first time it is shown.
        """
        cv = self.clients[client_id]
        with cv.lock:
            if name not in cv.views:
                cv.views[name] = _view_classes()[name](self, cv.client)
            cv.active = name
            for key, view in cv.views.items():
                if key != name:
                    view.set_visible(False)
            cv.views[name].set_visible(True)
        self.fire("view_shown", client_id, name)


@dataclass
class AnnotatorHandle:
    """A running annotator: ``url`` to open, ``stop()`` to end it."""

    app: AnnotatorApp
    server: object
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def stop(self) -> None:
        """Stop the viser server and close the store."""
        self.server.stop()
        self.app.store.close()


def configure_scene(server) -> None:
    """The scene settings every client gets: +z up, plain lights, no shadows.

    Plain lights, no HDRI environment map and no shadow maps: in software WebGL
    (SwiftShader) the image-based lighting and shadow passes dominate each frame.
    """
    server.scene.set_up_direction("+z")
    server.scene.configure_environment_map(hdri=None)
    server.scene.configure_default_lights(enabled=True, cast_shadow=False)
    server.scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255),
                                      ground_color=(120, 120, 130), intensity=2.0)


def start_annotator(store_path: str | Path, *, host: str = "127.0.0.1",
                    port: int = 8080) -> AnnotatorHandle:
    """Start the annotator UI on ``host:port`` over the store file ``store_path``.

    ``store_path`` is the SQLite file (or the data folder holding
    ``partgrasp.sqlite``). ``port=0`` picks a free port. viser moves to the
    next port when the given one is busy: ``handle.port`` is the real one.
    """
    import viser

    from db import Store
    from server import pipeline

    path = Path(store_path)
    if path.is_dir():
        from db.store import DB_FILENAME

        path = path / DB_FILENAME
    store = Store(path)
    pipeline.ensure_categories(store)
    pipeline.ensure_hands(store)
    # Import the views, and scipy's graph module for closed_outward, now rather than
    # on the first connect: the tutor would wait for them (~0.4 s on 2 cores).
    _view_classes()
    import scipy.sparse.csgraph  # noqa: F401

    server = viser.ViserServer(host=host, port=port, label="PartGrasp annotator", verbose=False)
    configure_scene(server)
    app = AnnotatorApp(store, server, path)
    real = int(server.get_port())
    if port and real != port:
        log.warning("port %d busy: the annotator listens on %d", port, real)
    log.info("annotator at http://%s:%d/", host, real)
    return AnnotatorHandle(app, server, host, real)
