"""The annotator app: one viser server, one set of views per logged-in browser tab.

:func:`start_annotator` opens the store, starts a ``viser.ViserServer`` on
loopback behind the UI's gate (:mod:`annotator.gate`: foreign pages are
refused at the websocket handshake) and, for every client that connects,
shows a login form only: nothing of the store, no scene and no other GUI
goes to a client before it has logged in with an API key
(:mod:`annotator.access`). After login the views its key's role allows
(:data:`ROLE_VIEWS`: labelling, category, grasps, transfer, plots, jobs) are
built in that client's own GUI and scene, so tutors working at the same time
each see their own object. A "View" button group at the top switches between
them. Only the labelling view is built at login, its object sent before its
GUI (what a tutor waits for); each other view is built the first time it is
shown. All data goes through the store, so a reload or a restarted server
shows exactly what was saved.
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from annotator.access import Access
from annotator.gate import Gate, lock_down
from server.settings import Settings

log = logging.getLogger(__name__)

VIEWS = ("Label", "Category", "Grasps", "Transfer", "Plots", "Jobs")
ROLE_VIEWS = {"robot": ("Label", "Category", "Grasps", "Transfer", "Plots"),
              "tutor": VIEWS, "admin": VIEWS}
"""The views each role sees. A robot's labelling view shows objects and labels but has no
editing controls; an admin's also removes unused part names."""
KEY_HINT = "make one with `partgrasp keys create --role tutor` (or `robot`, `admin`)"


@dataclass
class ClientViews:
    """One client: its login, then the views built for it (each the first time it is shown)."""

    client: object
    access: Access | None = None
    views: dict[str, object] = field(default_factory=dict)
    active: str = "Label"
    build_s: float = 0.0  # server time from login to the first view and its scene sent
    login_form: tuple = ()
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
        settings: the server's ``server.settings.Settings`` (the limits the UI applies as
            the REST API does, e.g. ``max_running_jobs``); None reads the environment.
    """

    def __init__(self, store, server, store_path: Path, *,
                 settings: Settings | None = None) -> None:
        self.store, self.server, self.store_path = store, server, Path(store_path)
        self.settings = Settings() if settings is None else settings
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
        """A new tab: the login form and nothing else."""
        cv = ClientViews(client)
        with self._lock:
            self.clients[client.client_id] = cv
        gui = client.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        folder = gui.add_folder("Log in", order=0)
        with folder:
            gui.add_markdown(f"Enter your PartGrasp API key ({KEY_HINT}).")
            key = gui.add_text("API key", initial_value="")
            button = gui.add_button("Log in")
        button.on_click(lambda _: self.login(client.client_id, key.value))
        cv.login_form = (folder, key, button)
        self.fire("client_connected", client.client_id)

    def login(self, client_id: int, key: str) -> Access | None:
        """Check ``key`` against the store; if valid, build the views its role allows.

        Returns the client's access, or None (a notification says why) for a
        missing, unknown or revoked key. Logging in again changes nothing.
        """
        cv = self.clients.get(client_id)
        if cv is None:
            return None
        self.fire("login_received", client_id)
        with cv.lock:
            if cv.access is not None:
                return cv.access
            access = Access.login(self.store, key)
            if access is None:
                cv.client.add_notification("Not logged in", "Unknown or revoked API key.",
                                           color="red", auto_close_seconds=8.0)
                self.fire("login_refused", client_id)
                return None
            t0 = time.perf_counter()
            cv.access = access
            cv.login_form[0].remove()  # the folder, with the key field and the button
            cv.login_form = ()
            log.info("UI client %d logged in with key %d (%s)", client_id, access.key_id,
                     access.role)
            self._build(cv)
            cv.build_s = time.perf_counter() - t0
        self.fire("client_ready", client_id, cv)
        return access

    def _build(self, cv: ClientViews) -> None:
        client = cv.client
        configure_scene(client.scene)
        # The labelling view first, and its object before any GUI (see LabellingView):
        # the tutor waits for the object. The other views are built when first shown,
        # so their hidden folders do not delay the first frame.
        self.show_view(client.client_id, "Label")
        switch = client.gui.add_button_group("View", ROLE_VIEWS[cv.access.role], order=0)
        switch.on_click(lambda e: self.show_view(client.client_id, e.target.value))
        client.gui.add_markdown(f"Logged in with a **{cv.access.role}** key "
                                f"(key {cv.access.key_id}).", order=1)

    def _on_disconnect(self, client) -> None:
        with self._lock:
            cv = self.clients.pop(client.client_id, None)
        self.current_object.pop(client.client_id, None)
        if cv is not None:
            for v in cv.views.values():
                close = getattr(v, "close", None)
                if close is not None:
                    close()

    def show_view(self, client_id: int, name: str) -> bool:
        """Show view ``name`` to a logged-in client, hiding the others; False if its role
        may not see it (one of :data:`ROLE_VIEWS`; a notification says so).

        A view is built the first time it is shown.
        """
        cv = self.clients[client_id]
        with cv.lock:
            if cv.access is None or name not in ROLE_VIEWS.get(cv.access.role, ()):
                cv.client.add_notification(
                    "Not allowed", f"A {cv.access.role if cv.access else 'logged-out'} client "
                    f"cannot open that view.", color="red", auto_close_seconds=8.0)
                self.fire("view_refused", client_id, name)
                return False
            if name not in cv.views:
                cv.views[name] = _view_classes()[name](self, cv.client, cv.access)
            cv.active = name
            for key, view in cv.views.items():
                if key != name:
                    view.set_visible(False)
            cv.views[name].set_visible(True)
        self.fire("view_shown", client_id, name)
        return True


@dataclass
class AnnotatorHandle:
    """A running annotator: ``url`` to open, ``stop()`` to end it.

    ``host``/``port`` are the gate's (the UI's address); ``server`` is the
    viser server behind it on 127.0.0.1:``server.get_port()``.
    """

    app: AnnotatorApp
    server: object
    host: str
    port: int
    gate: Gate | None = None

    @property
    def url(self) -> str:
        shown = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{shown}:{self.port}/"

    def stop(self) -> None:
        """Stop the gate and the viser server and close the store."""
        if self.gate is not None:
            self.gate.stop()
        self.server.stop()
        self.app.store.close()


def configure_scene(scene) -> None:
    """The scene settings a logged-in client gets (``scene``: its ``client.scene``):
    +z up, plain lights, no shadows.

    Plain lights, no HDRI environment map and no shadow maps: in software WebGL
    (SwiftShader) the image-based lighting and shadow passes dominate each frame.
    """
    scene.set_up_direction("+z")
    scene.configure_environment_map(hdri=None)
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255),
                               ground_color=(120, 120, 130), intensity=2.0)


def start_annotator(store_path: str | Path, *, host: str = "127.0.0.1",
                    port: int = 8080, settings: Settings | None = None) -> AnnotatorHandle:
    """Start the annotator UI on ``host:port`` over the store file ``store_path``.

    ``settings``: the limits of :class:`AnnotatorApp` (None: from the environment).

    ``store_path`` is the SQLite file (or the data folder holding
    ``partgrasp.sqlite``). ``port=0`` picks a free port; a busy port moves
    the UI to the next one: ``handle.port`` is the real one. viser itself
    listens on 127.0.0.1 on a free port and takes connections from the gate only.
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

    with contextlib.redirect_stdout(io.StringIO()):  # its banner names viser's own port,
        server = viser.ViserServer(host="127.0.0.1", port=0,  # not the UI's address
                                   label="PartGrasp annotator", verbose=False)
    try:
        gate = Gate(host, port, int(server.get_port())).start()
    except BaseException:
        server.stop()
        store.close()
        raise
    lock_down(server, gate.secret)
    app = AnnotatorApp(store, server, path, settings=settings)
    if port and gate.port != port:
        log.warning("port %d busy: the annotator listens on %d", port, gate.port)
    handle = AnnotatorHandle(app, server, host, int(gate.port), gate)
    log.info("annotator at %s (log in with an API key: %s)", handle.url, KEY_HINT)
    return handle
