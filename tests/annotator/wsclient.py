"""A viser client without a browser: viser's wire format over a plain websocket.

What an attacker (or a page in the tutor's browser) can do: open the UI's
websocket with any ``Origin`` and send any viser message, such as a GUI
update with another client's element id. Frames from the server are
``[8 bytes msgpack length][8 bytes zstd length][zstd msgpack][binary buffers]``
(viser's ``_message_producer``); messages to the server are msgpack dicts.
"""

from __future__ import annotations

import time

import msgspec
import viser
import zstandard
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = f"viser-v{viser.__version__}"


def decode(frame: bytes) -> list[dict]:
    """The messages of one server frame (binary buffers left as placeholders)."""
    n_inner = int.from_bytes(frame[:8], "little")
    n_zstd = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + n_zstd],
                                                    max_output_size=n_inner)
    return list(msgspec.msgpack.decode(inner)["messages"])


class RawClient:
    """One websocket to ``url`` (``http://host:port/``) sending ``origin`` (None: no header).

    ``messages`` holds every message received so far, in order.
    """

    def __init__(self, url: str, origin: str | None, **kwargs) -> None:
        self.ws = connect(url.replace("http://", "ws://", 1), origin=origin,
                          subprotocols=[SUBPROTOCOL], compression=None, max_size=None,
                          open_timeout=10, **kwargs)
        self.messages: list[dict] = []
        self.closed: ConnectionClosed | None = None

    def close(self) -> None:
        self.ws.close()

    def send(self, message) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def hello(self) -> None:
        """Send a camera, as the browser does first (viser counts a client connected then)."""
        self.send(_messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.0, -1.0, 0.5), fov=1.0, near=0.01,
            far=100.0, image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0)))

    def set_value(self, uuid: str, value) -> None:
        """Type into a text field, pick an option or (``True``) click a button."""
        self.send(_messages.GuiUpdateMessage(uuid, {"value": value}))

    def until(self, predicate, timeout_s: float = 30.0) -> dict:
        """Receive until a message matches ``predicate(message)``; return it."""
        seen = 0
        deadline = time.monotonic() + timeout_s
        while True:
            for m in self.messages[seen:]:
                if predicate(m):
                    return m
            seen = len(self.messages)
            if time.monotonic() >= deadline:
                break
            try:
                frame = self.ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
            except TimeoutError:
                break
            except ConnectionClosed as err:
                self.closed = err
                break
            self.messages.extend(decode(frame))  # the whole frame: later calls look at it
        raise TimeoutError(f"no matching message; got {[m['type'] for m in self.messages]}")

    def element(self, kind: str, label: str, timeout_s: float = 30.0) -> str:
        """The uuid of the GUI element of message type ``kind`` with ``label``."""
        return self.until(lambda m: m["type"] == kind
                          and m.get("props", {}).get("label") == label, timeout_s)["uuid"]

    def notification(self, title: str, timeout_s: float = 30.0) -> dict:
        return self.until(lambda m: m["type"] == "NotificationShowMessage"
                          and m["props"]["title"] == title, timeout_s)

    def log_in(self, key: str) -> None:
        """Fill the login form with ``key`` and press "Log in"."""
        self.set_value(self.element("GuiTextMessage", "API key"), key)
        self.set_value(self.element("GuiButtonMessage", "Log in"), True)
