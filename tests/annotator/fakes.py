"""Stand-ins for a browser client (the server's GUI and scene APIs, a fake camera) and its login.

Views are built for a logged-in client only: tests log in with a real key
made in the test's store (:func:`logged_in`), the same check the login form
runs.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from annotator.access import Access
from server.auth import create_key


class FakeClient:
    """Quacks like ``viser.ClientHandle`` for the views' handlers (no browser)."""

    def __init__(self, server, client_id: int = 0) -> None:
        self.gui = server.gui
        self.scene = server.scene
        self.client_id = client_id
        self.camera = SimpleNamespace(position=(1.0, -1.0, 0.5), look_at=(0, 0, 0),
                                      up_direction=(0, 0, 1))
        self.notifications: list[tuple[str, str]] = []

    def add_notification(self, title, body, **_kw):
        self.notifications.append((title, body))
        return SimpleNamespace(remove=lambda: None)


def ray_at(vertices: np.ndarray, faces: np.ndarray, face: int, offset=(0.0, 0.0, 0.0)):
    """A click event whose ray hits ``face`` head-on from outside (world = object + offset)."""
    tri = vertices[faces[face]]
    c = tri.mean(axis=0)
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    n /= np.linalg.norm(n)
    origin = c + 0.2 * n + np.asarray(offset)
    return SimpleNamespace(ray_origin=tuple(origin), ray_direction=tuple(-n), client=None)


def make_key(store, role: str) -> str:
    """A new API key of ``role`` in the store (what ``partgrasp keys create`` makes)."""
    return create_key(store, role, label="test")[1]


def logged_in(store, role: str = "tutor") -> Access:
    """The access a client gets by logging in with a new key of ``role``."""
    access = Access.login(store, make_key(store, role))
    assert access is not None and access.role == role
    return access
