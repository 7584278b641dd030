"""REST API latency: template queries and transfers with many concurrent clients on loopback.

Starts the API with uvicorn in a child process on 127.0.0.1 (a fresh store in
a temporary folder, filled with synthetic templates), then runs ``--clients``
concurrent clients (asyncio, one keep-alive HTTP/1.1 connection each) against it.

Two load models:

- ``closed``: every client sends its next request as soon as the previous
  answer arrives (the server is saturated; latency ~ clients / throughput);
- ``open``: every client sends one request every ``1 / --rate`` seconds (robots
  asking at a fixed rate), so latency shows the service time under load.

Measured: ``GET /api/v1/templates`` (category + part + task + hand, 20 per
page, on ``--templates`` stored templates), ``POST /api/v1/transfer`` with the
object as fitted primitives, and (fewer requests, 4 clients) with the object
as a mesh, which is segmented on every request. Prints p50 / p99 / max in ms
and the throughput. The goal is template queries p99 < 20 ms at 50 clients.

    python -m bench.api                       # defaults: 50 clients, 3000 queries
    python -m bench.api --clients 50 --requests 3000 --rate 2 --mesh-requests 8
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if sys.path and Path(sys.path[0]).resolve() == ROOT / "bench":
    # run as a script: bench/planner.py would shadow the planner package
    sys.path[0] = str(ROOT)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fill_store(home: Path, n_templates: int, seed: int = 0) -> str:
    """Synthetic templates for every category part (both hands); returns a robot key."""
    from db import open_store
    from planner.categories import CATEGORIES
    from server import pipeline
    from server.auth import create_key

    rng = np.random.default_rng(seed)
    with open_store(home) as store:
        pipeline.ensure_categories(store)
        pipeline.ensure_hands(store)
        slots = [(c.name, p.name, h) for c in CATEGORIES.values() for p in c.parts
                 for h in ("panda", "barrett_bh8")]
        rows = []
        for i in range(n_templates):
            cat, part, hand = slots[i % len(slots)]
            T = np.eye(4)
            T[:3, 3] = rng.normal(scale=0.02, size=3)
            rows.append(dict(category=cat, part_name=part, hand=hand, T_part_tcp=T,
                             transferability=float(rng.random()), q0=0.1, q1=0.05, q2=0.9,
                             sc=float(rng.random()), optimised=False,
                             tasks=["use", "handover"]))
        store.add_templates(rows)
        return create_key(store, "robot", label="bench")[1]


def start_server(home: Path, port: int) -> subprocess.Popen:
    """uvicorn with the app factory in a child process; returns once /health answers."""
    import httpx

    env = {**os.environ, "PARTGRASP_HOME": str(home), "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "server.app:create_app", "--host",
         "127.0.0.1", "--port", str(port), "--log-level", "warning", "--no-access-log",
         "--timeout-keep-alive", "60", "--backlog", "4096"],
        env=env, cwd=str(ROOT))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the API server did not start")


class _Connection:
    """One keep-alive HTTP/1.1 connection speaking just enough HTTP for the bench.

    A hand-written client because httpx's asyncio client costs ~1 ms of CPU per
    request, which on a 2-core machine shared with the server would be measured
    as server latency.
    """

    def __init__(self, host: str, port: int, key: str) -> None:
        self.host, self.port, self.key = host, port, key
        self.reader = self.writer = None

    async def request(self, method: str, path: str, body: bytes = b"") -> tuple[int, bytes]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        head = (f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
                f"X-API-Key: {self.key}\r\nContent-Length: {len(body)}\r\n")
        if body:
            head += "Content-Type: application/json\r\n"
        self.writer.write(head.encode() + b"\r\n" + body)
        status_line = await self.reader.readline()
        length = 0
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode().partition(":")
            if name.lower() == "content-length":
                length = int(value)
        data = await self.reader.readexactly(length)
        return int(status_line.split()[1]), data

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def run_load(host: str, port: int, key: str, request: tuple[str, str, bytes], *,
                   clients: int, requests: int, rate: float | None) -> tuple[np.ndarray, float]:
    """Latencies (s) of ``requests`` requests from ``clients`` connections, and the wall time.

    ``request`` is ``(method, path with query, body)``. ``rate`` None is the
    closed loop; else each client starts a request every ``1/rate`` s.
    """
    latencies: list[float] = []
    counter = iter(range(requests))
    conns = [_Connection(host, port, key) for _ in range(clients)]

    async def client_loop(conn: _Connection, k: int) -> None:
        next_at = time.perf_counter() + (k / clients / rate if rate else 0.0)
        for i in counter:
            if rate:
                delay = next_at - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                next_at += 1.0 / rate
            t0 = time.perf_counter()
            status, data = await conn.request(*request)
            latencies.append(time.perf_counter() - t0)
            if status != 200:
                raise RuntimeError(f"request {i}: {status} {data[:200]!r}")

    try:
        await asyncio.gather(*(c.request(*request) for c in conns))  # connect and warm up
        t0 = time.perf_counter()
        await asyncio.gather(*(client_loop(c, k) for k, c in enumerate(conns)))
        wall = time.perf_counter() - t0
    finally:
        for c in conns:
            c.close()
    return np.array(latencies), wall


def _report(name: str, lat: np.ndarray, wall: float, clients: int, mode: str) -> None:
    ms = lat * 1e3
    print(f"{name:<28} {mode:<14} {clients:>3} clients {len(ms):>5} req  "
          f"p50 {np.percentile(ms, 50):7.2f} ms  p99 {np.percentile(ms, 99):7.2f} ms  "
          f"max {ms.max():7.2f} ms  {len(ms) / wall:7.1f} req/s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--requests", type=int, default=3000, help="per measurement (bounded)")
    p.add_argument("--rate", type=float, default=2.0,
                   help="requests per second per client in the open-loop runs")
    p.add_argument("--templates", type=int, default=10_000, help="templates in the store")
    p.add_argument("--mesh-requests", type=int, default=8,
                   help="mesh transfers (segmented per request); 0 skips them")
    args = p.parse_args(argv)

    from planner import dataset
    from planner.mesh_io import mesh_to_ply_bytes

    with tempfile.TemporaryDirectory(prefix="partgrasp-bench-") as tmp:
        home = Path(tmp)
        key = fill_store(home, args.templates)
        port = _free_port()
        proc = start_server(home, port)

        query = urllib.parse.urlencode({"category": "hammer", "part": "handle", "task": "use",
                                        "hand": "panda", "limit": 20})
        templates = ("GET", f"/api/v1/templates?{query}", b"")
        primitives = {"category": "hammer", "hand": "panda", "task": "use", "max_grasps": 10,
                      "object": {"kind": "primitives", "parts": [
                          {"part": "head", "type": "box", "centre": {"x": 0.03, "y": 0, "z": 0.3},
                           "size": [0.1, 0.03, 0.03]},
                          {"part": "handle", "type": "cylinder",
                           "centre": {"x": 0, "y": 0, "z": 0.12},
                           "axes": [{"x": 0, "y": 0, "z": 1}, {"x": 1, "y": 0, "z": 0},
                                    {"x": 0, "y": 1, "z": 0}],
                           "size": [0.24, 0.03, 0.03]}]},
                      "pose": {"position": {"x": 0.6, "y": 0.0, "z": 0.1},
                               "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
        transfer = ("POST", "/api/v1/transfer", json.dumps(primitives).encode())
        (obj,) = dataset.generate_dataset({"hammer": 1}, seed=1_000_003)
        mesh_body = {**primitives, "object": {
            "kind": "mesh", "format": "ply",
            "data_base64": base64.b64encode(mesh_to_ply_bytes(obj.vertices, obj.faces)).decode()}}
        mesh_transfer = ("POST", "/api/v1/transfer", json.dumps(mesh_body).encode())

        try:
            print(f"{args.templates} templates in the store; server: uvicorn, 1 process, "
                  f"loopback; {os.cpu_count()} cores shared with the clients")
            for name, fn, n in (("GET /templates", templates, args.requests),
                                ("POST /transfer primitives", transfer, args.requests)):
                for clients, rate, mode in (
                        (1, None, "sequential"), (args.clients, None, "closed loop"),
                        (args.clients, args.rate, f"open {args.rate:g}/s")):
                    lat, wall = asyncio.run(run_load(
                        "127.0.0.1", port, key, fn, clients=clients,
                        requests=n if clients > 1 else min(n, 300), rate=rate))
                    _report(name, lat, wall, clients, mode)
            if args.mesh_requests:
                lat, wall = asyncio.run(run_load("127.0.0.1", port, key, mesh_transfer, clients=4,
                                                 requests=args.mesh_requests, rate=None))
                _report(f"POST /transfer mesh {len(obj.faces)}f", lat, wall, 4, "closed loop")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
