"""REST API latency: template queries and transfers with many concurrent clients on loopback.

Starts the API as ``partgrasp serve`` does (uvicorn, one process) in a child
process on 127.0.0.1 (a fresh store in a temporary folder, filled with
synthetic templates), then runs ``--clients`` concurrent clients (one
keep-alive HTTP/1.1 connection each, asyncio) in ``--procs`` load-generator
processes of their own. Server and clients share this machine's cores.

Two load models:

- ``closed``: every client sends its next request as soon as the previous
  answer arrives (the server is saturated; latency ~ clients / throughput);
- ``open``: every client sends one request every ``1 / --rate`` seconds from
  a random phase (robots asking at a fixed rate), so latency shows the
  service time under load; this is the headline figure. A request is timed
  from its *scheduled* send time, so a stall also counts against the requests
  it delayed (no coordinated omission).

Measured: ``GET /api/v1/templates`` (category + part + task + hand, 20 per
page, on ``--templates`` stored templates), ``POST /api/v1/transfer`` with the
object as fitted primitives, and (fewer requests, 4 clients) with the object
as a mesh, which is segmented on every request. Prints p50 / p99 / max in ms
and the throughput, and beside them the server's own time per request (its
``Server-Timing`` header), its CPU time per request and the load generator's
own lag, so that a slow figure can be told apart as server work, waiting for
a core, or a late client. Beside each open-loop run an "ideal server" (a
process doing 0.5 ms of CPU 100 times a second, timed the same way) shows
what the machine's scheduling alone costs meanwhile. The goal is template
queries p99 < 20 ms at 50 clients (open loop).

A third mode, ``--cloud-burst N``, sends N cloud transfers at once (one
connection each; a depth cloud of a novel hammer, as ``bench/online.py``
captures it) to a server over a copy of ``--home`` (a store with templates,
e.g. the demo's), polls ``/health`` from a thread of its own meanwhile, and
prints the answers' statuses, the server's peak RSS (``VmHWM``) and its RSS
before and 5 s after, and the ``/health`` latencies during the burst.

    python -m bench.api                       # defaults: 50 clients, 3000 queries
    python -m bench.api --only templates --modes open   # the headline figure alone
    python -m bench.api --clients 50 --requests 3000 --rate 2 --mesh-requests 8
A fourth, ``--slowloris N``, opens N connections that never finish their
request (half a head, a body cut short, nothing at all) from ``--sources``
loopback addresses, then times ``/health`` from another address and from
one of theirs, and waits until the server has closed every one of them.

    python -m bench.api --cloud-burst 50 --home /work/homes/demo
    PARTGRASP_MAX_HEAVY_REQUESTS=50 python -m bench.api --cloud-burst 50 --home ...  # no limit
    python -m bench.api --slowloris 1100 --sources 1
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


GOAL_MS = 20.0
"""Template queries p99 under this at 50 clients (issue 7): the share above it is printed."""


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


def start_server(home: Path, port: int, *, ui: bool = False) -> subprocess.Popen:
    """The API as ``partgrasp serve`` runs it (``server.serve.serve``; the labelling UI in
    the same process if ``ui``) in a child process, with the Server-Timing header on;
    returns once /health answers."""
    import httpx

    env = {**os.environ, "PARTGRASP_HOME": str(home), "PYTHONPATH": str(ROOT),
           "PARTGRASP_API_PORT": str(port), "PARTGRASP_UI_PORT": str(_free_port()),
           "PARTGRASP_SERVER_TIMING": "true"}
    proc = subprocess.Popen(
        [sys.executable, "-c", "from server.serve import serve; from server.settings import "
         f"Settings; serve(Settings(), ui={bool(ui)})"], env=env, cwd=str(ROOT))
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

    async def request(self, method: str, path: str,
                      body: bytes = b"") -> tuple[int, bytes, float]:
        """``(status, body, server ms)``; server ms is the Server-Timing ``app;dur`` or NaN."""
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        head = (f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
                f"X-API-Key: {self.key}\r\nContent-Length: {len(body)}\r\n")
        if body:
            head += "Content-Type: application/json\r\n"
        self.writer.write(head.encode() + b"\r\n" + body)
        status_line = await self.reader.readline()
        length, server_ms = 0, float("nan")
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode().partition(":")
            name = name.lower()
            if name == "content-length":
                length = int(value)
            elif name == "server-timing" and "dur=" in value:
                server_ms = float(value.split("dur=")[1].split(";")[0].split(",")[0])
        data = await self.reader.readexactly(length)
        return int(status_line.split()[1]), data, server_ms

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def _client_loops(host: str, port: int, key: str, request: tuple[str, str, bytes],
                        schedules: list[np.ndarray | int], start_at, ready) -> np.ndarray:
    """Run one connection per schedule; (n, 5) rows: scheduled, sent, done (s), server ms, lag.

    A schedule is an array of send times (s after the start; open loop) or a
    request count (closed loop: each request is scheduled when the previous
    answer arrives). ``ready()`` is called once every connection has answered
    one warm-up request; ``start_at()`` then returns the common start
    (``time.monotonic``, shared by all processes). ``lag`` (s) is how late a
    request was sent after it was due and its connection was free: the load
    generator's own delay.
    """
    conns = [_Connection(host, port, key) for _ in schedules]
    rows: list[tuple[float, float, float, float, float]] = []

    async def loop(conn: _Connection, schedule, t_start: float) -> None:
        closed = not isinstance(schedule, np.ndarray)
        times = range(int(schedule)) if closed else (t_start + schedule).tolist()
        t_free = t_start
        await asyncio.sleep(max(0.0, t_start - time.monotonic()))  # the closed loop too
        for t_sched in times:
            if closed:
                t_sched = time.monotonic()
            else:
                delay = t_sched - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
            t_sent = time.monotonic()
            status, data, server_ms = await conn.request(*request)
            t_done = time.monotonic()
            rows.append((t_sched, t_sent, t_done, server_ms, t_sent - max(t_sched, t_free)))
            t_free = t_done
            if status != 200:
                raise RuntimeError(f"{status} {data[:200]!r}")

    try:
        await asyncio.gather(*(c.request(*request) for c in conns))  # connect and warm up
        ready()
        t_start = await asyncio.get_running_loop().run_in_executor(None, start_at)
        await asyncio.gather(*(loop(c, s, t_start) for c, s in zip(conns, schedules,
                                                                     strict=True)))
    finally:
        for c in conns:
            c.close()
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def _worker(host: str, port: int, key: str, request, schedules, conn) -> None:
    """A load-generator process: its share of the clients, results sent back through ``conn``."""
    import gc

    gc.disable()  # a short-lived process: no collector pauses in the measured clock
    try:
        rows = asyncio.run(_client_loops(host, port, key, request, schedules,
                                         start_at=conn.recv, ready=lambda: conn.send("ready")))
        conn.send(rows)
    except BaseException as exc:  # noqa: BLE001 - reported by the parent
        conn.send(exc)
        raise


def run_load(host: str, port: int, key: str, request: tuple[str, str, bytes], *, clients: int,
             requests: int, rate: float | None, procs: int = 2,
             seed: int = 0) -> tuple[np.ndarray, float]:
    """Run ``requests`` requests from ``clients`` connections in ``procs`` processes.

    ``request`` is ``(method, path with query, body)``. ``rate`` None is the
    closed loop; else each client sends one request every ``1/rate`` s from a
    random phase in ``[0, 1/rate)`` (seeded), and a request is timed from its
    scheduled send time, so a late answer also delays (and counts against) the
    client's next request (no coordinated omission). Returns the (n, 5) rows
    of :func:`_client_loops` (times in s, ``time.monotonic``) and
    the wall time from the start to the last answer.
    """
    import multiprocessing as mp

    counts = np.full(clients, requests // clients)
    counts[: requests % clients] += 1
    if rate:
        phases = np.random.default_rng(seed).random(clients) / rate
        schedules = [phase + np.arange(n) / rate for phase, n in zip(phases, counts, strict=True)]
    else:
        schedules = [int(n) for n in counts]
    procs = max(1, min(procs, clients))
    ctx = mp.get_context("spawn")  # a fresh interpreter: nothing of the bench's own heap
    pipes, workers = [], []
    for share in np.array_split(np.arange(clients), procs):
        parent, child = ctx.Pipe()
        w = ctx.Process(target=_worker, daemon=True, args=(
            host, port, key, request, [schedules[i] for i in share], child))
        w.start()
        pipes.append(parent)
        workers.append(w)
    try:
        for p in pipes:
            if (msg := p.recv()) != "ready":
                raise RuntimeError(f"load generator failed: {msg!r}")
        t_start = time.monotonic() + 0.2
        for p in pipes:
            p.send(t_start)
        results = [p.recv() for p in pipes]
    finally:
        for w in workers:
            w.join(timeout=60)
            if w.is_alive():
                w.kill()
    for r in results:
        if isinstance(r, BaseException):
            raise RuntimeError("load generator failed") from r
    rows = np.concatenate(results)
    return rows, float(rows[:, 2].max() - t_start)


def _probe(duration_s: float, conn, *, rate_hz: float = 100.0, work_s: float = 5e-4) -> None:
    """An ideal server in a process of its own: ``work_s`` of CPU per tick at ``rate_hz``.

    Sends back the latencies (s) of its ticks, each timed from its scheduled
    time as the requests are: what any server would see of this machine's
    scheduling during the measurement (other users, the hypervisor), without
    network, GIL or Python of its own beyond a busy loop.
    """
    import gc

    gc.disable()
    lat, t0 = [], time.monotonic()
    for k in range(int(duration_s * rate_hz)):
        due = t0 + k / rate_hz
        if (delay := due - time.monotonic()) > 0:
            time.sleep(delay)
        end = time.thread_time() + work_s
        while time.thread_time() < end:
            pass
        lat.append(time.monotonic() - due)
    conn.send(np.array(lat))


def _cpu_s(pid: int) -> float:
    """User + system CPU time (s) of process ``pid`` so far (Linux ``/proc``; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _machine_ticks() -> np.ndarray:
    """All CPUs' ``(total, idle + iowait, steal)`` clock ticks so far (Linux; zeros elsewhere)."""
    try:
        v = np.array(Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:], dtype=float)
    except (OSError, ValueError):
        return np.zeros(3)
    return np.array([v[:8].sum(), v[3] + v[4], v[7]])


def _report(name: str, rows: np.ndarray, wall: float, clients: int, mode: str,
            server_cpu_s: float, ticks: np.ndarray) -> None:
    """One line: client latency from the scheduled send, the server's own time, the lags.

    ``gen lag`` is how late the load generator sent a request after it was due
    and its connection was free (its own distortion; should be ~0);
    ``server cpu`` the server process's CPU time per request; ``machine`` how
    busy all cores were meanwhile (everything: server, clients, other users)
    and the share the hypervisor stole, ``ticks`` being the change of
    :func:`_machine_ticks` over the run.
    """
    sched, sent, done, server_ms, lag = rows.T
    lat = (done - sched) * 1e3
    gen_lag = lag * 1e3
    total = max(ticks[0], 1.0)
    busy, steal = 100 * (1 - ticks[1] / total), 100 * ticks[2] / total
    pct = lambda a, q: float(np.percentile(a, q)) if len(a) else float("nan")  # noqa: E731
    print(f"{name:<26} {mode:<11} {clients:>3} cl {len(lat):>5} req "
          f"p50 {pct(lat, 50):7.2f} p99 {pct(lat, 99):7.2f} max {lat.max():7.2f} ms "
          f"({100 * np.mean(lat > GOAL_MS):4.1f}% > {GOAL_MS:g}) | "
          f"server p50 {pct(server_ms, 50):5.2f} p99 {pct(server_ms, 99):6.2f} "
          f"max {np.nanmax(server_ms):6.2f} ms | gen lag p99 {pct(gen_lag, 99):5.2f} ms | "
          f"{len(lat) / wall:6.1f} req/s, server cpu {server_cpu_s / len(lat) * 1e3:5.2f} ms/req "
          f"| machine {busy:3.0f}% busy, {steal:2.0f}% stolen, load {os.getloadavg()[0]:.2f}",
          flush=True)


def _rss_kb(pid: int) -> dict[str, int]:
    """``VmRSS`` and ``VmHWM`` (peak RSS) of process ``pid`` in kB (Linux ``/proc``)."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0])
    return out


def _cloud_body(home: Path) -> bytes:
    """A cloud transfer request: a novel hammer on the table, as ``bench/online.py`` sees it."""
    from db import open_store
    from planner.dataset import generate_object
    from planner.robot_sim import RobotScene, RobotSimParams
    from server import online

    with open_store(home) as store:
        seed = online.novel_seed(store)
    obj = generate_object("hammer", 0, seed)
    rng = np.random.default_rng([seed, 0, 7])
    with RobotScene(params=RobotSimParams(image_size=(224, 168), camera_fov_deg=30.0)) as scene:
        scene.add_object(obj.vertices, obj.faces, rng=rng)
        cap = scene.capture(rng)
    pts = cap.points[rng.choice(len(cap.points), min(30_000, len(cap.points)), replace=False)]
    v = cap.viewpoint
    return json.dumps({"category": "hammer", "hand": "panda", "max_grasps": 5, "object": {
        "kind": "cloud", "points": np.round(pts, 5).tolist(),
        "viewpoint": {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])},
        "up": {"x": 0.0, "y": 0.0, "z": 1.0}}}).encode()


def cloud_burst(home: Path, n: int) -> None:
    """N concurrent cloud transfers; statuses, server memory and /health latency meanwhile."""
    import shutil
    import threading
    from collections import Counter

    import httpx

    with tempfile.TemporaryDirectory(prefix="partgrasp-burst-") as tmp:
        copy = Path(tmp) / "home"
        shutil.copytree(home, copy, ignore=shutil.ignore_patterns("*-wal", "*-shm"))
        from db import open_store
        from server.auth import create_key

        with open_store(copy) as store:
            key = create_key(store, "robot", label="bench")[1]
        body = _cloud_body(copy)
        port = _free_port()
        proc = start_server(copy, port)
        try:
            base = f"http://127.0.0.1:{port}"
            # one transfer first: imports and caches warm, as on a server that has served
            r = httpx.post(base + "/api/v1/transfer", content=body, timeout=300,
                           headers={"X-API-Key": key, "Content-Type": "application/json"})
            print(f"warm-up transfer: {r.status_code} in {r.elapsed.total_seconds():.2f} s; "
                  f"cloud {len(body) / 1e6:.1f} MB of JSON; load {os.getloadavg()[0]:.2f}")
            before = _rss_kb(proc.pid)
            done = threading.Event()
            health: list[tuple[float, int]] = []
            rss: list[int] = []

            def poll() -> None:
                with httpx.Client(base_url=base, timeout=120) as client:
                    while not done.is_set():
                        t0 = time.monotonic()
                        status = client.get("/health").status_code
                        health.append((time.monotonic() - t0, status))
                        rss.append(_rss_kb(proc.pid)["VmRSS"])
                        time.sleep(0.1)

            async def burst() -> tuple[list[int], float]:
                conns = [_Connection("127.0.0.1", port, key) for _ in range(n)]
                t0 = time.monotonic()
                try:
                    answers = await asyncio.gather(*(
                        c.request("POST", "/api/v1/transfer", body) for c in conns))
                finally:
                    for c in conns:
                        c.close()
                return [a[0] for a in answers], time.monotonic() - t0

            poller = threading.Thread(target=poll, daemon=True)
            poller.start()
            statuses, wall = asyncio.run(burst())
            done.set()
            poller.join(timeout=130)
            peak = _rss_kb(proc.pid)["VmHWM"]
            time.sleep(5.0)
            after = _rss_kb(proc.pid)["VmRSS"]
            lat = np.array([t for t, _ in health]) * 1e3
            limit = os.environ.get("PARTGRASP_MAX_HEAVY_REQUESTS", "default")
            print(f"{n} concurrent cloud transfers in {wall:.1f} s: "
                  + ", ".join(f"{c} x {s}" for s, c in sorted(Counter(statuses).items()))
                  + f" (PARTGRASP_MAX_HEAVY_REQUESTS={limit})")
            print(f"server RSS: {before['VmRSS'] / 1024:.0f} MB before, peak "
                  f"{peak / 1024:.0f} MB, {after / 1024:.0f} MB 5 s after")
            print(f"/health during the burst: {len(lat)} probes, p50 {np.percentile(lat, 50):.1f} "
                  f"max {lat.max():.1f} ms, statuses "
                  f"{dict(Counter(s for _, s in health))}; load {os.getloadavg()[0]:.2f}")
        finally:
            proc.terminate()
            proc.wait(timeout=60)


_HALF_SENT = (b"GET /api/v1/hands HTTP/1.1\r\nHost: x\r\nX-API-Key: pg_",
              b"POST /api/v1/objects HTTP/1.1\r\nHost: x\r\nContent-Length: 5000\r\n\r\n--b",
              b"")


def _health_once(port: int, source: str) -> tuple[int, float]:
    """``(status, seconds)`` of one ``GET /health`` sent from the loopback address ``source``."""
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", port), timeout=120,
                                  source_address=(source, 0)) as s:
        s.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    return int(data.split()[1]), time.monotonic() - t0


def slowloris(n: int, sources: int) -> None:
    """N never-finished requests; /health meanwhile; time until the server dropped them all."""
    import selectors
    from collections import Counter

    with tempfile.TemporaryDirectory(prefix="partgrasp-slow-") as tmp:
        port = _free_port()
        proc = start_server(Path(tmp), port)
        try:
            t0 = time.monotonic()
            conns = []
            for i in range(n):
                src = f"127.0.1.{1 + i % sources}"
                s = socket.create_connection(("127.0.0.1", port), timeout=30,
                                             source_address=(src, 0))
                if _HALF_SENT[i % 3]:
                    s.sendall(_HALF_SENT[i % 3])
                s.setblocking(False)
                conns.append(s)
            print(f"{n} half-sent connections from {sources} address(es) opened in "
                  f"{time.monotonic() - t0:.1f} s; load {os.getloadavg()[0]:.2f}")
            for who in ("127.0.0.2", "127.0.1.1"):
                status, dt = _health_once(port, who)
                print(f"  /health from {who} meanwhile: {status} in {dt * 1e3:.0f} ms")
            sel = selectors.DefaultSelector()
            for s in conns:
                sel.register(s, selectors.EVENT_READ, [b""])
            answers, closed_at = Counter(), []
            while len(closed_at) < n and time.monotonic() - t0 < 600:
                for key, _ in sel.select(timeout=1.0):
                    try:
                        chunk = key.fileobj.recv(65536)
                    except OSError:
                        chunk = b""
                    if chunk:
                        key.data[0] += chunk
                        continue
                    head = key.data[0].split(b"\r\n", 1)[0].split()
                    answers[int(head[1]) if len(head) > 1 else "reset"] += 1
                    closed_at.append(time.monotonic() - t0)
                    sel.unregister(key.fileobj)
                    key.fileobj.close()
            refused = sorted(t for t in closed_at if t < 5.0)
            print(f"  answers: {dict(answers)}; {len(refused)} closed within 5 s, the last of "
                  f"all after {max(closed_at):.1f} s")
            status, dt = _health_once(port, "127.0.1.1")
            print(f"  /health afterwards from 127.0.1.1: {status} in {dt * 1e3:.0f} ms")
        finally:
            proc.terminate()
            proc.wait(timeout=60)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--requests", type=int, default=3000, help="per measurement (bounded)")
    p.add_argument("--rate", type=float, default=2.0,
                   help="requests per second per client in the open-loop runs")
    p.add_argument("--templates", type=int, default=10_000, help="templates in the store")
    p.add_argument("--mesh-requests", type=int, default=8,
                   help="mesh transfers (segmented per request); 0 skips them")
    p.add_argument("--procs", type=int, default=2, help="load-generator processes")
    p.add_argument("--only", choices=("templates", "transfer"), default=None,
                   help="measure one endpoint only")
    p.add_argument("--ui", action="store_true",
                   help="run the labelling UI in the server process too, as partgrasp serve does")
    p.add_argument("--modes", default="sequential,closed,open",
                   help="comma-separated load models to run (sequential, closed, open)")
    p.add_argument("--cloud-burst", type=int, default=0, metavar="N",
                   help="instead: N concurrent cloud transfers on a copy of --home; peak RSS "
                        "and /health latency meanwhile")
    p.add_argument("--home", type=Path, default=None,
                   help="--cloud-burst: the store to copy (with templates; default "
                        "$PARTGRASP_HOME)")
    p.add_argument("--slowloris", type=int, default=0, metavar="N",
                   help="instead: N connections that never finish a request; /health meanwhile")
    p.add_argument("--sources", type=int, default=1,
                   help="--slowloris: loopback addresses the connections come from")
    args = p.parse_args(argv)
    if args.slowloris:
        slowloris(args.slowloris, args.sources)
        return 0
    if args.cloud_burst:
        from db.store import default_home

        cloud_burst(args.home or default_home(), args.cloud_burst)
        return 0

    from planner import dataset
    from planner.mesh_io import mesh_to_ply_bytes

    with tempfile.TemporaryDirectory(prefix="partgrasp-bench-") as tmp:
        home = Path(tmp)
        key = fill_store(home, args.templates)
        port = _free_port()
        proc = start_server(home, port, ui=args.ui)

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

        def measure(name, request, *, clients, requests, rate, mode, procs=args.procs):
            probe = None
            if rate:  # the ideal server beside the open-loop runs
                import multiprocessing as mp

                ctx = mp.get_context("spawn")
                probe_out, probe_in = ctx.Pipe(duplex=False)
                probe = ctx.Process(target=_probe, args=(requests / clients / rate, probe_in),
                                    daemon=True)
                probe.start()
            cpu0, ticks0 = _cpu_s(proc.pid), _machine_ticks()
            rows, wall = run_load("127.0.0.1", port, key, request, clients=clients,
                                  requests=requests, rate=rate, procs=procs)
            _report(name, rows, wall, clients, mode, _cpu_s(proc.pid) - cpu0,
                    _machine_ticks() - ticks0)
            if probe is not None:
                ideal = probe_out.recv() * 1e3
                probe.join(timeout=30)
                print(f"{'':26} ideal server beside it (0.5 ms of CPU per tick, 100/s): "
                      f"p50 {np.percentile(ideal, 50):.2f} p99 {np.percentile(ideal, 99):.2f} "
                      f"max {ideal.max():.2f} ms ({100 * np.mean(ideal > GOAL_MS):.1f}% > "
                      f"{GOAL_MS:g})", flush=True)

        modes = {m.strip() for m in args.modes.split(",")}
        endpoints = [("GET /templates", templates), ("POST /transfer primitives", transfer)]
        if args.only is not None:
            endpoints = endpoints[:1] if args.only == "templates" else endpoints[1:]
        try:
            print(f"{args.templates} templates in the store; server: uvicorn, 1 process"
                  f"{' with the labelling UI' if args.ui else ''}, "
                  f"loopback; load generator: {args.procs} processes; {os.cpu_count()} cores "
                  f"shared by server and clients; load {os.getloadavg()[0]:.2f}")
            print("latency from the scheduled send to the answer (ms); server = its "
                  "Server-Timing app;dur; gen lag = the load generator's own delay")
            for name, request in endpoints:
                for clients, rate, mode in (
                        (1, None, "sequential"), (args.clients, None, "closed"),
                        (args.clients, args.rate, f"open {args.rate:g}/s")):
                    if mode.split()[0] not in modes:
                        continue
                    measure(name, request, clients=clients, rate=rate, mode=mode,
                            requests=args.requests if clients > 1 else min(args.requests, 300))
            if args.mesh_requests and args.only != "templates":
                measure(f"POST /transfer mesh {len(obj.faces)}f", mesh_transfer, clients=4,
                        requests=args.mesh_requests, rate=None, mode="closed")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
