"""HTTP connection limits that uvicorn 0.56 lacks: request read time, open connections, head size.

uvicorn bounds only the idle time *between* requests (``timeout_keep_alive``)
and, with ``limit_concurrency``, answers a text/plain 503 once a request head
has arrived. A client that opens a connection and sends nothing, or half a
head, or a body slower than a byte a minute, holds its socket and its state
forever, and enough of them make the server unreachable. :func:`protocol`
returns uvicorn's httptools protocol with three limits added:

- **read time**: from a connection's first moment (and from the first byte
  of every later request) to the end of the request's body, at most
  ``read_timeout_s``; past it the connection is answered 408 (if no response
  has started) and closed. A request's body is then no longer awaited by the
  app either (it sees a disconnect).
- **open connections**: a connection beyond ``max_connections``, or beyond
  ``max_per_client`` from one client address, is answered 503 with
  ``Retry-After`` at once and closed, before anything is read (so one client
  holding its share cannot keep the others out).
- **head size**: a request line plus headers above ``max_head_bytes`` is
  answered 431 and closed (otherwise they accumulate without bound).

Every refusal, and the parser's own 400 for malformed HTTP, is a JSON body
``{"detail": ...}`` like the app's errors. The body size is bounded by
``server.app.BodyLimit``.
"""

from __future__ import annotations

import asyncio
import json
from collections import Counter

from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol

RETRY_AFTER_S = 1
"""``Retry-After`` of a connection refused for the connection limit, seconds."""
LINGER_S = 1.0
"""How long a refused connection's late bytes are read and dropped before it is closed."""


def protocol(*, read_timeout_s: float, max_connections: int, max_per_client: int | None = None,
             max_head_bytes: int = 64 * 1024) -> type[asyncio.Protocol]:
    """An ``asyncio.Protocol`` class for ``uvicorn.Config(http=...)`` with these limits.

    ``max_per_client`` None: no bound per client address beyond ``max_connections``.
    """
    per_client: Counter[str] = Counter()  # open connections by client address (one loop)

    class LimitedProtocol(HttpToolsProtocol):
        """uvicorn's ``HttpToolsProtocol`` with the limits of :mod:`server.connections`."""

        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self._read_timer: asyncio.TimerHandle | None = None
            self._head_bytes = 0
            self._reading_head = True
            self._address: str | None = None
            self._refused = False

        # -- the read-time limit ---------------------------------------------------------

        def _arm(self) -> None:
            if self._read_timer is None:
                self._read_timer = self.loop.call_later(read_timeout_s, self._read_timed_out)

        def _disarm(self) -> None:
            if self._read_timer is not None:
                self._read_timer.cancel()
                self._read_timer = None

        def _read_timed_out(self) -> None:
            self._read_timer = None
            if self.cycle is not None and self.cycle.response_started:
                self.transport.close()  # a response is under way: just stop waiting
                return
            self._refuse(408, f"the request was not received within {read_timeout_s:g} s "
                              "(PARTGRASP_REQUEST_TIMEOUT_S)")

        # -- uvicorn's protocol hooks ----------------------------------------------------

        def connection_made(self, transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._address = self.client[0] if self.client else ""
            per_client[self._address] += 1
            if len(self.connections) > max_connections:
                self._refuse(503, f"too many open connections (more than {max_connections}, "
                                  "PARTGRASP_MAX_CONNECTIONS); retry shortly",
                             retry_after=RETRY_AFTER_S)
                return
            if max_per_client is not None and per_client[self._address] > max_per_client:
                self._refuse(503, f"too many open connections from {self._address} (more than "
                                  f"{max_per_client}, PARTGRASP_MAX_CONNECTIONS_PER_CLIENT); "
                                  "retry shortly", retry_after=RETRY_AFTER_S)
                return
            self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            self._forget()
            super().connection_lost(exc)

        def _forget(self) -> None:
            """Stop counting this connection against the limits (idempotent)."""
            if self._address is not None:
                per_client[self._address] -= 1
                if per_client[self._address] <= 0:
                    del per_client[self._address]
                self._address = None

        def data_received(self, data: bytes) -> None:
            if self.transport.is_closing() or self._refused:
                return  # answered already: dropped
            self._arm()  # bytes of a request: it must now complete in time
            if self._reading_head:  # the parser reports a header only once it is complete
                self._head_bytes += len(data)
            super().data_received(data)
            if self._reading_head and self._head_bytes > max_head_bytes:
                self._refuse(431, f"request line and headers larger than {max_head_bytes} bytes")

        def on_message_begin(self) -> None:
            super().on_message_begin()
            self._arm()

        def on_headers_complete(self) -> None:
            self._reading_head = False
            super().on_headers_complete()

        def on_message_complete(self) -> None:
            self._disarm()
            self._head_bytes, self._reading_head = 0, True  # the next request's head
            super().on_message_complete()

        def send_400_response(self, msg: str) -> None:
            self._refuse(400, msg)

        # -- refusals --------------------------------------------------------------------

        def _refuse(self, status: int, detail: str, *, retry_after: int | None = None) -> None:
            """Answer ``status`` with a JSON body and close the connection.

            The sending side is shut first and what the client still sends is
            read and dropped for up to :data:`LINGER_S`: closing with unread
            data would make the kernel reset the connection, and the client
            would see a reset instead of the answer.
            """
            self._disarm()
            if self.transport.is_closing() or self._refused:
                return
            self._refused = True
            self.connections.discard(self)  # a lingering refused one holds no place
            self._forget()
            body = json.dumps({"detail": detail}).encode()
            head = [STATUS_LINE[status], b"content-type: application/json\r\n",
                    b"content-length: %d\r\n" % len(body), b"connection: close\r\n"]
            if retry_after is not None:
                head.append(b"retry-after: %d\r\n" % retry_after)
            self.transport.write(b"".join(head) + b"\r\n" + body)
            if self.transport.can_write_eof():
                self.transport.write_eof()
                self.loop.call_later(LINGER_S, self.transport.close)
            else:
                self.transport.close()

    return LimitedProtocol
