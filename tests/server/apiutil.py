"""Helpers of the REST API tests (the ``api`` fixture is in ``conftest.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.auth import HEADER
from server.settings import Settings

S = np.sqrt(0.5)


@dataclass
class Api:
    """A TestClient over a fresh store, with one key per role (headers ready to send)."""

    client: object
    store: object
    settings: Settings
    keys: dict[str, str]

    def headers(self, role: str) -> dict[str, str]:
        return {HEADER: self.keys[role]}

    def get(self, url: str, role: str = "robot", **kw):
        return self.client.get(url, headers=self.headers(role), **kw)

    def post(self, url: str, role: str = "robot", **kw):
        return self.client.post(url, headers=self.headers(role), **kw)

    def put(self, url: str, role: str = "robot", **kw):
        return self.client.put(url, headers=self.headers(role), **kw)

    def delete(self, url: str, role: str = "robot", **kw):
        return self.client.delete(url, headers=self.headers(role), **kw)


def make_settings(tmp_path, **overrides) -> Settings:
    return Settings(home=tmp_path / "home", **overrides)


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def template_row(category: str, part: str, T: float, *, hand: str = "panda",
                 T_part_tcp: np.ndarray | None = None, tasks=None, source_grasp_id=None) -> dict:
    """A template row for ``Store.add_templates`` with transferability ``T``."""
    return dict(category=category, part_name=part, hand=hand,
                T_part_tcp=np.eye(4) if T_part_tcp is None else T_part_tcp,
                transferability=T, q0=0.1, q1=0.05, q2=0.9, sc=0.8, optimised=True,
                tasks=tasks, source_grasp_id=source_grasp_id)


def box_ply(size=(0.04, 0.04, 0.3)) -> bytes:
    """A closed box mesh (metres) as PLY bytes."""
    import trimesh

    from planner.mesh_io import mesh_to_ply_bytes

    m = trimesh.creation.box(extents=size)
    m.apply_translation([0.0, 0.0, size[2] / 2])
    return mesh_to_ply_bytes(np.asarray(m.vertices), np.asarray(m.faces))


def cloud_request(cloud: np.ndarray, viewpoint: np.ndarray, *, object_step: int = 1,
                  table_step: int = 10, task: str = "use") -> dict:
    """A hammer cloud transfer request as a robot would send it under a small body limit:
    every ``object_step``-th point above the table, every ``table_step``-th on it, at
    0.1 mm resolution, with the sensor's viewpoint and ``+z`` up."""
    above = cloud[:, 2] > 0.004
    rows = np.round(np.concatenate([cloud[above][::object_step], cloud[~above][::table_step]]),
                    4)
    return {"category": "hammer", "hand": "panda", "task": task,
            "object": {"kind": "cloud", "points": rows.tolist(),
                       "viewpoint": dict(zip("xyz", np.asarray(viewpoint).tolist(), strict=True)),
                       "up": {"x": 0, "y": 0, "z": 1}}}
