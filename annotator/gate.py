"""The UI's front door: the one port a browser reaches; foreign pages are refused at the handshake.

viser serves its page and its websocket on one port and accepts every
websocket, whatever page opened it (its server has no hook in the opening
handshake), and browsers let any web page open a websocket to localhost. So
the annotator's viser listens on 127.0.0.1 on a free port, and a
:class:`Gate` listens on the UI's address:

- a page request (plain HTTP GET) is answered with what viser answers for it
  (the client's static files, cached once fetched);
- a websocket handshake whose ``Origin`` is not the UI's own address
  (:func:`same_origin`) gets ``403`` and nothing else; an admitted one is
  relayed to viser frame by frame, with a secret header viser checks;
- :func:`lock_down` makes viser close every websocket that lacks the
  secret (someone who found viser's loopback port) before it sends anything.

The UI's own address: ``Origin`` names the same host and port as ``Host``
(the page came from this gate), the port is the gate's, and the host is a
loopback name, this machine's name or one of this machine's IP addresses. A
page served under another name that resolves to this machine (DNS
rebinding) carries that name in both headers and is refused.
"""

from __future__ import annotations

import asyncio
import hmac
import http
import ipaddress
import logging
import secrets
import socket
import threading
import urllib.error
import urllib.request
from urllib.parse import urlsplit

from viser import _messages as viser_messages
from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.http11 import Request, Response

log = logging.getLogger(__name__)

GATE_HEADER = "X-PartGrasp-Gate"
"""Header carrying the gate's secret on its connections to viser."""
MAX_MESSAGE_BYTES = 50 * 2**20
"""Largest message a browser may send (viser's own limit: camera renders come back this way)."""
PORT_TRIES = 100
"""A busy port moves the gate to the next one, this many times (as viser does)."""
START_TIMEOUT_S = 20.0
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1", "0.0.0.0", "::"})
"""Host names that always mean this machine (a wildcard address reaches it too)."""
_PASSED_HEADERS = ("Content-Type", "Content-Encoding", "Cache-Control")


def _parse_host(value: str | None, default_port: int | None) -> tuple[str, int | None] | None:
    """``(host, port)`` of an ``Origin`` URL or a ``Host`` header value (``//`` prefixed)."""
    if not value:
        return None
    try:
        parts = urlsplit(value)
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    if host is None:
        return None
    return host.lower(), port if port is not None else default_port


def is_this_machine(host: str) -> bool:
    """Whether ``host`` is a loopback name, this machine's name, or an IP address of it."""
    if host in LOOPBACK_NAMES or host in (socket.gethostname().lower(),
                                          socket.getfqdn().lower()):
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False  # another name: could resolve anywhere (DNS rebinding)
    if ip.is_loopback or ip.is_unspecified:
        return True
    family = socket.AF_INET6 if ip.version == 6 else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, 0))  # only an address of this machine can be bound
        except OSError:
            return False
    return True


def same_origin(origin: str | None, host_header: str | None, port: int) -> bool:
    """Whether a websocket handshake comes from a page served by the gate on ``port``.

    ``origin`` is the request's ``Origin`` header, ``host_header`` its
    ``Host``. A missing ``Origin`` is refused too: browsers always send it.
    """
    if not origin:
        return False
    scheme = urlsplit(origin).scheme
    if scheme not in ("http", "https"):
        return False
    o = _parse_host(origin, 443 if scheme == "https" else 80)
    h = _parse_host(f"//{host_header}" if host_header else None, 80)
    return o is not None and o == h and o[1] == port and is_this_machine(o[0])


class Gate:
    """The front door on ``host:port`` for the viser server on 127.0.0.1:``backend_port``.

    ``port=0`` picks a free port; a busy one moves to the next. ``start()``
    returns once the gate listens (``.port`` is then the real port);
    ``stop()`` closes it and every relayed connection.
    """

    def __init__(self, host: str, port: int, backend_port: int) -> None:
        self.host, self.requested_port, self.backend_port = host, int(port), int(backend_port)
        self.secret = secrets.token_urlsafe(32)
        self.port: int | None = None
        self.addresses: list[str] = []  # the addresses listened on, once started
        self._pages: dict[tuple[str, bool], tuple[int, list[tuple[str, str]], bytes]] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> Gate:
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), daemon=True,
                                        name="annotator-gate")
        self._thread.start()
        if not ready.wait(START_TIMEOUT_S):
            raise RuntimeError("the UI gate did not start")
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:  # the loop has already closed
                pass
        if self._thread is not None:
            self._thread.join(timeout=START_TIMEOUT_S)

    def _run(self, ready: threading.Event) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._main(ready))
        finally:
            self._loop.close()

    async def _main(self, ready: threading.Event) -> None:
        self._stop = asyncio.Event()
        try:
            server = await self._bind()
        except OSError as err:
            self._error = err
            ready.set()
            return
        self.port = int(server.sockets[0].getsockname()[1])
        self.addresses = sorted({str(sock.getsockname()[0]) for sock in server.sockets})
        ready.set()
        try:
            await self._stop.wait()
        finally:
            server.close()
            await server.wait_closed()

    async def _bind(self):
        tries = 1 if self.requested_port == 0 else PORT_TRIES
        for k in range(tries):
            port = self.requested_port + k if self.requested_port else 0
            try:
                return await serve(
                    self._relay, self.host, port, process_request=self._admit,
                    select_subprotocol=_viser_subprotocol, compression=None,
                    max_size=MAX_MESSAGE_BYTES, server_header=None)
            except OSError:
                if k == tries - 1:
                    raise
        raise AssertionError("unreachable")

    # -- the handshake -----------------------------------------------------------------
    async def _admit(self, connection: ServerConnection, request: Request) -> Response | None:
        """Answer page requests; refuse websockets from other origins (403); admit the rest."""
        if request.headers.get("Upgrade", "").lower() != "websocket":
            return await self._page(request)
        if not same_origin(request.headers.get("Origin"), request.headers.get("Host"),
                           int(self.port)):
            log.warning("UI websocket refused: Origin %r, Host %r",
                        request.headers.get("Origin"), request.headers.get("Host"))
            return connection.respond(http.HTTPStatus.FORBIDDEN,
                                      "A page of another origin may not open the PartGrasp UI.\n")
        return None

    async def _page(self, request: Request) -> Response:
        path = request.path.partition("?")[0]
        if not path.startswith("/"):  # never let the path change the host fetched from
            return _response(400, [("Content-Type", "text/plain")], b"bad request path\n")
        gz = "gzip" in request.headers.get("Accept-Encoding", "")
        page = self._pages.get((path, gz))
        if page is None:
            page = await asyncio.to_thread(self._fetch, path, gz)
            if page[0] == 200:  # viser's static files: a bounded set, never changed
                self._pages[(path, gz)] = page
        return _response(*page)

    def _fetch(self, path: str, gz: bool) -> tuple[int, list[tuple[str, str]], bytes]:
        req = urllib.request.Request(f"http://127.0.0.1:{self.backend_port}{path}",
                                     headers={"Accept-Encoding": "gzip" if gz else "identity"})
        try:
            with urllib.request.urlopen(req, timeout=START_TIMEOUT_S) as r:
                return r.status, _passed(r.headers), r.read()
        except urllib.error.HTTPError as err:
            return err.code, _passed(err.headers), err.read()
        except (OSError, ValueError) as err:
            log.warning("UI page %s: viser did not answer (%s)", path, err)
            return 502, [("Content-Type", "text/plain")], b"the UI server did not answer\n"

    # -- the relay ---------------------------------------------------------------------
    async def _relay(self, browser: ServerConnection) -> None:
        """Carry frames both ways between an admitted browser and viser until either closes."""
        protocols = [browser.subprotocol] if browser.subprotocol else None
        try:
            async with connect(f"ws://127.0.0.1:{self.backend_port}/", subprotocols=protocols,
                               additional_headers={GATE_HEADER: self.secret},
                               compression=None, max_size=None,
                               open_timeout=START_TIMEOUT_S) as viser:
                await _pipe(browser, viser)
                if viser.close_code is not None and viser.close_code not in (1005, 1006):
                    await browser.close(viser.close_code, viser.close_reason or "")
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as err:
            log.warning("UI relay to viser failed: %s", err)
            await browser.close(1011, "the UI server did not answer")


async def _pipe(a, b) -> None:
    """Forward messages a -> b and b -> a until one side closes."""

    async def forward(src, dst) -> None:
        try:
            async for message in src:
                await dst.send(message)
        except ConnectionClosed:
            pass

    tasks = [asyncio.create_task(forward(a, b)), asyncio.create_task(forward(b, a))]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


def _viser_subprotocol(_connection, offered):
    """The ``viser-v<version>`` subprotocol the viser client offers (viser checks it)."""
    return next((p for p in offered if p.startswith("viser-v")), None)


def _passed(headers) -> list[tuple[str, str]]:
    return [(k, headers[k]) for k in _PASSED_HEADERS if headers.get(k)]


def _response(status: int, headers: list[tuple[str, str]], body: bytes) -> Response:
    h = Headers(headers)
    h["Content-Length"] = str(len(body))
    return Response(status, http.HTTPStatus(status).phrase, h, body)


def lock_down(viser_server, secret: str) -> None:
    """Make ``viser_server`` close every websocket that lacks the gate's secret, unanswered,
    and drop share-URL requests (:func:`drop_share_requests`).

    viser has no hook in its handshake; the callbacks of its websocket layer
    run after the handshake and before the first message is sent, so the
    check closes the connection there (code 1008). This reads viser's
    websocket layer (``_websock_server`` and its live connections), which the
    pinned viser 1.1.1 has; a test connects to viser's port directly to keep it so.
    """
    ws = viser_server._websock_server
    expected = secret.encode()

    async def check(conn) -> None:
        raw = ws._live_connections.get(conn.client_id)
        request = getattr(raw, "request", None)
        presented = "" if request is None else request.headers.get(GATE_HEADER, "")
        if raw is not None and not hmac.compare_digest(presented.encode(), expected):
            log.warning("direct connection to the UI's viser port closed")
            await raw.close(1008, "open the UI at its own address")

    ws.on_client_connect(check)
    drop_share_requests(viser_server)


def drop_share_requests(viser_server) -> None:
    """Ignore the share button's requests: any client could otherwise open a public tunnel
    (share.viser.studio) to viser's own port, past the gate and the loopback address.

    (viser registers these handlers on its websocket layer; a test sends one.)
    """
    ws = viser_server._websock_server
    for message in (viser_messages.ShareUrlRequest, viser_messages.ShareUrlDisconnect):
        ws.unregister_handler(message)
