"""Held-out bench: first-grasp success of ``POST /api/v1/transfer`` on novel objects.

The yardstick of issue 13. The novel objects (``bench/novel_objects.py``:
implicit surfaces polygonised by marching cubes) are never used to fit or
tune anything; the grasps are judged by ``bench/grasp_check.py``, which shares
no code with the server.

The bench copies the store (``--home``, default ``$PARTGRASP_HOME``; it must
hold Panda templates) into a temporary folder, makes a robot key there with
``partgrasp keys create``, starts the FastAPI app on the copy (in process,
through FastAPI's TestClient: HTTP requests and answers, nothing else), and for
every novel object and every part of its category that may be grasped sends
``POST /api/v1/transfer`` with ``parts=[part]``, hand ``panda``, the object as

- ``mesh``: binary PLY (base64) in the canonical frame, under a random pose in
  the robot's frame (a uniformly random rotation and a position on a table);
- ``primitives``: one cylinder or box per ground-truth part, fitted here to the
  part's faces (principal axes; a cylinder when the two smaller extents are
  within 25 % of each other and the section is round);
- ``cloud``: a depth image ray-cast by this bench's own pinhole camera of the
  object resting on a table (tools on a stable side from trimesh's stable
  poses, mugs and bottles upright, random yaw), with the table's points, 1 mm
  of depth noise, the viewpoint and the up direction.

Each returned grasp's TCP pose is mapped back to the object frame
(``T_obj_tcp = inv(T_robot_obj) @ T_robot_tcp``) and checked. The first
grasp is the one a robot takes: ``grasps[0]`` for a mesh or primitives, the
``chosen`` one for a cloud (the first the server found reachable). Figures per
category and part:

- requests; top-1 on part: the first grasp's contacts lie mostly on the
  requested part; top-1 success: the independent check passes (no collision
  deeper than 0.5 mm, both fingers touching, force closure with mu 0.5, more
  than half the contacts on the part); a request without a grasp fails;
- top-5 success: the share of the first five grasps (clouds: ``chosen``, then
  the next ones not marked infeasible) that pass, missing grasps counted as
  failures;
- the server's median answer time (its ``Server-Timing`` header);
- with ``--dynamics``: the share of first grasps that hold in
  ``planner.dynamics`` when that module exists (else the column is left out).

    python -m bench.novel --home /work/homes/demo --json novel.json
    python -m bench.novel --category mug --modes mesh,cloud
"""

from __future__ import annotations

import argparse
import base64
import importlib
import importlib.util
import json
import math
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent
if sys.path and Path(sys.path[0]).resolve() == ROOT / "bench":
    sys.path[0] = str(ROOT)  # run as a script: bench/planner.py would shadow the planner package

from bench import grasp_check, novel_objects  # noqa: E402

MODES = ("mesh", "primitives", "cloud")
TOP_K = 5
MAX_GRASPS = 10
UPRIGHT = ("mug", "spray_bottle")
"""Categories that rest on their base; the tools lie on a side."""


@dataclass(frozen=True)
class Scene:
    """Where the cloud's object rests and where the camera looks from (robot frame, metres)."""

    object_region: tuple[float, float, float, float] = (0.48, 0.62, -0.12, 0.12)
    """``(x_min, x_max, y_min, y_max)`` of the object's centre on the table (z = 0)."""
    camera_offset: tuple[float, float, float] = (0.42, 0.18, 0.5)
    """Camera position relative to the object's centre."""
    fov_deg: float = 32.0
    image_size: tuple[int, int] = (224, 168)
    table_half: float = 0.35
    """Half side of the table square around the object that the camera sees."""
    depth_noise: float = 0.001
    """Standard deviation of the noise along each ray."""


SCENE = Scene()


# -- poses and inputs -------------------------------------------------------------------


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) uniformly random rotation (from a random unit quaternion)."""
    q = rng.normal(size=4)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def pose_json(T: np.ndarray) -> dict:
    """The API's pose (position, quaternion x y z w) of a (4, 4) transform."""
    R = T[:3, :3]
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = math.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = math.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = math.copysign(x, R[2, 1] - R[1, 2])
    y = math.copysign(y, R[0, 2] - R[2, 0])
    z = math.copysign(z, R[1, 0] - R[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return {"position": dict(zip("xyz", map(float, T[:3, 3]), strict=True)),
            "orientation": {"x": x / n, "y": y / n, "z": z / n, "w": w / n}}


def pose_matrix(pose: dict) -> np.ndarray:
    """(4, 4) transform of the API's pose dict (quaternion x y z w)."""
    q = pose["orientation"]
    x, y, z, w = (q[k] for k in "xyzw")
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = [pose["position"][k] for k in "xyz"]
    return T


def ply_bytes(obj: novel_objects.NovelObject) -> bytes:
    """Binary PLY of the object's mesh (face i of the file is face i of the object)."""
    return obj.mesh().export(file_type="ply", encoding="binary")


def fit_primitive(vertices: np.ndarray, faces: np.ndarray, idx: np.ndarray, part: str) -> dict:
    """A cylinder or box for the faces ``idx`` of a mesh, as the API's ``Primitive`` dict.

    Axes: area-weighted principal axes of the part's surface; extents: the
    2nd-98th percentile span of surface samples along each axis (robust to a
    few faces of blend). A cylinder (axis along the largest extent) when the
    two smaller extents are within 25 % of each other and the samples' radial
    distance is round (its spread under 20 % of the radius), else a box.
    """
    sub = trimesh.Trimesh(vertices, faces[idx], process=False)
    pts, _ = trimesh.sample.sample_surface(sub, 4000, seed=0)
    c0 = pts.mean(axis=0)
    _, _, Vt = np.linalg.svd(pts - c0, full_matrices=False)
    ax = Vt.copy()
    if np.linalg.det(ax) < 0:
        ax[2] = -ax[2]
    local = (pts - c0) @ ax.T
    lo, hi = np.percentile(local, 2, axis=0), np.percentile(local, 98, axis=0)
    size = np.maximum(hi - lo, 1e-3)
    centre = c0 + ((lo + hi) / 2) @ ax
    order = np.argsort(-size)
    ax, size = ax[order], size[order]
    if np.linalg.det(ax) < 0:
        ax[2] = -ax[2]
    local = (pts - centre) @ ax.T
    radial = np.hypot(local[:, 1], local[:, 2])
    r = float(np.percentile(radial, 95))
    round_ = size[2] > 0.75 * size[1] and float(np.std(radial)) < 0.2 * max(r, 1e-6)
    kind = "cylinder" if round_ else "box"
    if round_:
        size = np.array([size[0], 2 * r, 2 * r])
    vec = [dict(zip("xyz", map(float, a), strict=True)) for a in ax]
    return {"part": part, "type": kind, "centre": dict(zip("xyz", map(float, centre),
                                                          strict=True)),
            "axes": vec, "size": [float(s) for s in size]}


def rest_pose(obj: novel_objects.NovelObject, rng: np.random.Generator,
              scene: Scene = SCENE) -> np.ndarray:
    """(4, 4) ``T_robot_obj`` of the object resting on the table (z = 0) at a random yaw."""
    mesh = obj.mesh()
    if obj.category in UPRIGHT:
        T_rest = np.eye(4)
    else:
        poses, prob = mesh.compute_stable_poses(n_samples=1, threshold=0.02)
        T_rest = poses[int(np.argmax(prob))] if len(poses) else np.eye(4)
    yaw = rng.uniform(-np.pi, np.pi)
    Rz = np.eye(4)
    Rz[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T = Rz @ T_rest
    w = mesh.vertices @ T[:3, :3].T + T[:3, 3]
    x0, x1, y0, y1 = scene.object_region
    centre = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
    T[:2, 3] += centre - (w[:, :2].max(axis=0) + w[:, :2].min(axis=0)) / 2
    T[2, 3] -= w[:, 2].min()
    return T


def render_cloud(obj: novel_objects.NovelObject, T_robot_obj: np.ndarray,
                 rng: np.random.Generator, scene: Scene = SCENE
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast depth camera of the object on the table plane z = 0, robot frame.

    A pinhole camera at ``scene.camera_offset`` from the object's centre looks
    at it; every pixel's ray hits the object (embree) or the table square.
    Returns ``(points (N, 3) float, eye (3,))`` with Gaussian depth noise.
    """
    mesh = obj.mesh()
    mesh.apply_transform(T_robot_obj)
    target = mesh.bounds.mean(axis=0)
    eye = target + np.asarray(scene.camera_offset)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    W, H = scene.image_size
    f = (W / 2) / math.tan(math.radians(scene.fov_deg) / 2)
    u, v = np.meshgrid(np.arange(W) + 0.5 - W / 2, np.arange(H) + 0.5 - H / 2)
    dirs = (fwd[None] * f + u.reshape(-1, 1) * right + v.reshape(-1, 1) * down)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    depth = np.full(len(dirs), np.inf)
    locs, ray, _ = mesh.ray.intersects_location(np.broadcast_to(eye, dirs.shape), dirs,
                                                multiple_hits=False)
    depth[ray] = np.linalg.norm(locs - eye, axis=1)
    with np.errstate(divide="ignore"):
        t_table = np.where(dirs[:, 2] < 0, -eye[2] / dirs[:, 2], np.inf)
    hit_table = eye + t_table[:, None] * dirs
    on_table = (np.abs(hit_table[:, :2] - target[:2]) <= scene.table_half).all(axis=1)
    depth = np.minimum(depth, np.where(on_table, t_table, np.inf))
    ok = np.isfinite(depth)
    depth = depth[ok] + rng.normal(scale=scene.depth_noise, size=int(ok.sum()))
    return eye + depth[:, None] * dirs[ok], eye


def request_body(obj: novel_objects.NovelObject, part: str, mode: str,
                 rng: np.random.Generator) -> tuple[dict, np.ndarray]:
    """The transfer request for ``obj`` in ``mode`` and the object's ``T_robot_obj`` (4, 4)."""
    body = {"category": obj.category, "hand": "panda", "parts": [part],
            "max_grasps": MAX_GRASPS}
    if mode == "cloud":
        T = rest_pose(obj, rng)
        pts, eye = render_cloud(obj, T, rng)
        body["object"] = {"kind": "cloud", "points": np.round(pts, 5).tolist(),
                          "viewpoint": dict(zip("xyz", map(float, eye), strict=True)),
                          "up": {"x": 0.0, "y": 0.0, "z": 1.0}}
        return body, T
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = [rng.uniform(0.4, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(0.0, 0.3)]
    body["pose"] = pose_json(T)
    if mode == "mesh":
        body["object"] = {"kind": "mesh", "format": "ply", "units": "m",
                          "data_base64": base64.b64encode(ply_bytes(obj)).decode("ascii")}
    else:
        body["object"] = {"kind": "primitives", "parts": [
            fit_primitive(obj.vertices, obj.faces, obj.part_faces(p), p)
            for p in obj.part_names if len(obj.part_faces(p))]}
    return body, T


# -- the server -------------------------------------------------------------------------


def copy_store(home: Path, into: Path) -> Path:
    """A consistent copy of ``home``'s SQLite store (and its cache) into ``into``."""
    src = home / "partgrasp.sqlite"
    if not src.is_file():
        raise SystemExit(f"error: no store at {src} (give --home or set PARTGRASP_HOME)")
    into.mkdir(parents=True, exist_ok=True)
    with sqlite3.connect(f"file:{src}?mode=ro", uri=True) as a, \
            sqlite3.connect(into / "partgrasp.sqlite") as b:
        a.backup(b)
    if (home / "cache").is_dir():
        shutil.copytree(home / "cache", into / "cache", dirs_exist_ok=True)
    return into


def robot_key(home: Path) -> str:
    """A new robot key in the store at ``home``, made with ``partgrasp keys create``."""
    out = subprocess.run([sys.executable, "-m", "server.cli", "--home", str(home), "keys",
                          "create", "--role", "robot", "--label", "bench.novel"],
                         cwd=ROOT, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    return out.stdout.split()[0]


class Api:
    """The project's FastAPI app on a store, spoken to over HTTP (FastAPI's TestClient)."""

    def __init__(self, home: Path, key: str) -> None:
        from fastapi.testclient import TestClient

        from server.app import create_app
        from server.settings import Settings

        app = create_app(Settings(home=home, server_timing=True, max_transfer_faces=50_000))
        self._cm = TestClient(app)
        self.client = self._cm.__enter__()
        self.headers = {"X-API-Key": key}

    def close(self) -> None:
        self._cm.__exit__(None, None, None)

    def get(self, path: str, **params) -> dict:
        r = self.client.get(path, params=params, headers=self.headers)
        r.raise_for_status()
        return r.json()

    def transfer(self, body: dict) -> tuple[int, dict, float]:
        """``(status, answer, server ms)`` of one transfer request."""
        t0 = time.perf_counter()
        r = self.client.post("/api/v1/transfer", json=body, headers=self.headers)
        wall = (time.perf_counter() - t0) * 1000
        ms = wall
        for item in r.headers.get("server-timing", "").split(","):
            if item.strip().startswith("app;dur="):
                ms = float(item.split("=", 1)[1])
        try:
            answer = r.json()
        except ValueError:
            answer = {"detail": r.text[:500]}
        return r.status_code, answer, ms


# -- dynamics (optional) -----------------------------------------------------------------

DYNAMICS_FUNCTIONS = ("lift_test", "simulate_lift", "execute_lift")
"""Functions of ``planner.dynamics`` tried in this order: ``f(vertices, faces, hand, T_obj_tcp)``
returning an object with a boolean ``held`` (or a bool)."""


def dynamics_check():
    """A callable ``(obj, T_obj_tcp) -> bool`` from ``planner.dynamics``, or a reason string."""
    if importlib.util.find_spec("planner.dynamics") is None:
        return "planner.dynamics is not available"
    mod = importlib.import_module("planner.dynamics")
    fn = next((getattr(mod, n) for n in DYNAMICS_FUNCTIONS if callable(getattr(mod, n, None))),
              None)
    if fn is None:
        return f"planner.dynamics has none of {', '.join(DYNAMICS_FUNCTIONS)}"
    from planner.hands import load_builtin_hand

    hand = load_builtin_hand("panda")

    def held(obj, T_obj_tcp) -> bool:
        out = fn(obj.vertices, obj.faces, hand, T_obj_tcp)
        return bool(getattr(out, "held", out))
    return held


# -- the bench ---------------------------------------------------------------------------


@dataclass
class Outcome:
    """One request and what the check found."""

    object: str
    category: str
    part: str
    mode: str
    status: int
    server_ms: float
    n_grasps: int
    top1: dict | None
    top5_pass: int
    failure: str | None = None
    dynamics_held: bool | None = None
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def first_grasps(answer: dict, mode: str) -> list[dict]:
    """The grasps a robot would try, in order: all (mesh, primitives), or (cloud) ``chosen``
    first, then the others in rank order that the server did not find infeasible."""
    grasps = list(answer.get("grasps") or [])
    if mode != "cloud":
        return grasps
    chosen = answer.get("chosen")
    feasible = [g for g in grasps if g.get("feasible") is not False]  # None: not checked
    if chosen is not None:
        first = [g for g in grasps if g.get("rank") == chosen]
        feasible = first + [g for g in feasible if g.get("rank") != chosen]
    return feasible


def request_rng(seed: int, name: str, part: str, mode: str) -> np.random.Generator:
    """The random stream of one request: the same pose and noise whatever else is run."""
    key = [seed, zlib.crc32(name.encode()), zlib.crc32(part.encode()), MODES.index(mode)]
    return np.random.default_rng(np.random.SeedSequence(key))


def run_one(api: Api, hand: grasp_check.PandaHand, obj: novel_objects.NovelObject,
            model: grasp_check.ObjectModel, part: str, mode: str, rng: np.random.Generator,
            dynamics=None) -> Outcome:
    """Send one request and check the first five grasps it returns."""
    body, T_robot_obj = request_body(obj, part, mode, rng)
    status, answer, ms = api.transfer(body)
    out = Outcome(object=obj.name, category=obj.category, part=part, mode=mode, status=status,
                  server_ms=ms, n_grasps=0, top1=None, top5_pass=0)
    if status != 200:
        out.failure = f"HTTP {status}: {str(answer.get('detail'))[:300]}"
        out.extra["request"] = body  # to report it with the input that causes it
        return out
    out.failure = answer.get("failure")
    for k in ("message", "unmatched_parts", "too_wide_parts", "verification_surface"):
        if answer.get(k):
            out.extra[k] = answer[k]
    grasps = first_grasps(answer, mode)
    out.n_grasps = len(grasps)
    T_obj_robot = np.linalg.inv(T_robot_obj)
    for i, g in enumerate(grasps[:TOP_K]):
        T_obj_tcp = T_obj_robot @ pose_matrix(g["pose"])
        res = grasp_check.check_grasp(model, hand, T_obj_tcp, part)
        out.top5_pass += int(res.success)
        if i == 0:
            out.top1 = {**res.as_dict(), "template_id": g.get("template_id"),
                        "part_returned": g.get("part"), "rank": g.get("rank"),
                        **{k: g[k] for k in ("verified", "source") if k in g}}
            if dynamics is not None:
                out.dynamics_held = bool(dynamics(obj, T_obj_tcp))
    return out


def summarise(rows: list[Outcome], with_dynamics: bool) -> list[dict]:
    """Per (mode, category, part) and per mode overall: the table's figures."""
    groups: dict[tuple, list[Outcome]] = {}
    for r in rows:
        groups.setdefault((r.mode, r.category, r.part), []).append(r)
        groups.setdefault((r.mode, "all", ""), []).append(r)
    out = []
    for (mode, cat, part), rs in sorted(groups.items(), key=lambda kv: (
            MODES.index(kv[0][0]), kv[0][1] == "all", kv[0][1], kv[0][2])):
        n = len(rs)
        row = {"mode": mode, "category": cat, "part": part, "requests": n,
               "top1_on_part": sum(bool(r.top1 and r.top1["on_part_share"] > 0.5) for r in rs) / n,
               "top1_success": sum(bool(r.top1 and r.top1["success"]) for r in rs) / n,
               "top5_success": sum(r.top5_pass for r in rs) / (TOP_K * n),
               "median_ms": float(np.median([r.server_ms for r in rs])),
               "top1_collides": sum(bool(r.top1 and r.top1["collision"]) for r in rs),
               "no_grasp": sum(r.top1 is None for r in rs)}
        if with_dynamics:
            row["dynamics_success"] = sum(bool(r.dynamics_held) for r in rs) / n
        out.append(row)
    return out


def print_table(summary: list[dict], with_dynamics: bool) -> None:
    head = (f"{'mode':<10} {'category':<13} {'part':<13} {'requests':>8} {'top-1 on part':>13} "
            f"{'top-1 success':>13} {'top-5 success':>13} {'median ms':>9} {'no grasp':>8}")
    if with_dynamics:
        head += f" {'dynamics':>8}"
    print(head)
    for s in summary:
        line = (f"{s['mode']:<10} {s['category']:<13} {s['part']:<13} {s['requests']:>8} "
                f"{s['top1_on_part']:>13.0%} {s['top1_success']:>13.0%} "
                f"{s['top5_success']:>13.0%} {s['median_ms']:>9.0f} {s['no_grasp']:>8}")
        if with_dynamics:
            line += f" {s['dynamics_success']:>8.0%}"
        print(line)


def main(argv=None) -> int:
    """Run the bench; print the table; ``--json`` writes every request's outcome."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--home", type=Path, default=None,
                    help="store with Panda templates to copy (default $PARTGRASP_HOME)")
    ap.add_argument("--json", type=Path, default=None, help="write outcomes and figures here")
    ap.add_argument("--category", action="append", choices=list(novel_objects.BUILDERS),
                    help="only these categories (repeatable; default all)")
    ap.add_argument("--modes", default=",".join(MODES),
                    help="comma-separated object kinds to send: mesh,primitives,cloud")
    ap.add_argument("--dynamics", action="store_true",
                    help="also run the first grasp in planner.dynamics if it exists")
    ap.add_argument("--set", choices=("heldout", "dev"), default="heldout",
                    help="which objects: the held-out set (default; never tune on it) or the "
                         "development set built the same way from another seed")
    ap.add_argument("--object", action="append", default=None, metavar="NAME",
                    help="only the objects whose name contains NAME (repeatable)")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the poses, clouds and noise (each request draws its own "
                         "stream from it, its object, part and mode)")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        print(f"error: --modes takes {', '.join(MODES)} (got {args.modes!r})", file=sys.stderr)
        return 2
    home = args.home or (Path(os.environ["PARTGRASP_HOME"]) if os.environ.get("PARTGRASP_HOME")
                         else None)
    if home is None:
        print("error: give --home or set PARTGRASP_HOME", file=sys.stderr)
        return 2
    dynamics = None
    if args.dynamics:
        dynamics = dynamics_check()
        if isinstance(dynamics, str):
            print(f"dynamics column left out: {dynamics}")
            dynamics = None

    t0 = time.perf_counter()
    set_seed = novel_objects.SEED if args.set == "heldout" else novel_objects.DEV_SEED
    objects = novel_objects.novel_set(args.category, seed=set_seed, progress=True)
    if args.object:
        objects = [o for o in objects if any(n in o.name for n in args.object)]
    print(f"{len(objects)} novel objects built in {time.perf_counter() - t0:.0f} s")
    hand = grasp_check.PandaHand.load()
    rows: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="novel-bench-") as tmp:
        store = copy_store(Path(home), Path(tmp) / "home")
        key = robot_key(store)
        api = Api(store, key)
        try:
            cats = {c["name"]: c for c in api.get("/api/v1/categories")}
            jobs = [(o, p["name"], m) for o in objects for p in cats[o.category]["parts"]
                    if not p["grasp_prohibited"] for m in modes]
            bar = jobs
            if sys.stderr.isatty():
                from tqdm import tqdm

                bar = tqdm(jobs, desc="transfer requests", unit="req")
            models: dict[str, grasp_check.ObjectModel] = {}
            for obj, part, mode in bar:
                if obj.name not in models:
                    models[obj.name] = grasp_check.ObjectModel.from_arrays(
                        obj.vertices, obj.faces, obj.face_parts)
                rng = request_rng(args.seed, obj.name, part, mode)
                rows.append(run_one(api, hand, obj, models[obj.name], part, mode, rng, dynamics))
        finally:
            api.close()
    summary = summarise(rows, dynamics is not None)
    print_table(summary, dynamics is not None)
    collide = [r for r in rows if r.top1 and r.top1["collision"]]
    print(f"no returned top-1 collides: {'yes' if not collide else 'no'} "
          f"({len(collide)} of {len(rows)} first grasps collide)")
    for r in rows:
        if r.status != 200:
            print(f"HTTP {r.status} on {r.object} {r.part} {r.mode}: {r.failure}")
    if args.json:
        args.json.write_text(json.dumps({
            "command": " ".join(sys.argv), "summary": summary,
            "outcomes": [r.as_dict() for r in rows]}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
