"""A stand-in for a browser client: the server's own GUI and scene APIs, a fake camera."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np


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
