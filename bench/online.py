"""Time the online answer, verification included: 30k-point clouds and 20k-face meshes (goal < 1 s).

Run: ``python -m bench.online [--home DIR] [--points 30000] [--repeat 5] [--faces 20000]``.

Clouds: for each category, novel objects (data-set seed outside the store's) are
put on the simulated table and captured by a depth camera zoomed on the
workspace (224 x 168 pixels, 30 degrees: about 35k points, cut to ``--points``
at random), or with ``--full`` by the demo's 640 x 480 camera (about 217k
points, all used); each cloud is handed to
:func:`server.online.transfer_from_cloud` (perception, matching, the surface of
fitted primitives, verification of the templates on it, Panda IK and collision
checks until the first verified grasp is feasible).

Meshes: novel objects generated finely enough to have about ``--faces`` faces are
answered from their PLY bytes as REST does (:func:`planner.mesh_io.load_mesh_bytes`,
then :func:`server.transfer.transfer_mesh`: segmentation, part mapping, the
object's simulation, verification; no HTTP and no JSON).

Each request is a different object (``--repeat`` of them per category, after one
warm-up object), so no cache of a mesh's collision shapes helps. Prints the
median time of each stage per category and the median answer time over all
cloud and all mesh requests, with the CPU time of this process (the SDF's forked
ray-casting child not counted): on a machine shared with other work the CPU time
is the steadier figure. The store must hold the categories' templates
(``partgrasp templates build`` or ``partgrasp demo robot``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

# bench/planner.py would shadow the planner package when run as a script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

RESOLUTION_FACES = {"hammer": 1.0, "screwdriver": 1.4, "flashlight": 1.2, "spray_bottle": 1.1,
                    "mug": 1.0}
"""Generator resolution per 1k faces wanted, roughly (resolution 80 gives 20-24k faces)."""


def _median(rows: list[dict], keys) -> dict[str, float]:
    return {k: float(np.median([r.get(k, 0.0) for r in rows])) for k in keys}


def bench_clouds(store, cats, args, seed) -> list[tuple[float, float]]:
    """Cloud requests: print per category, return every request's wall and CPU time."""
    from planner import feasibility
    from planner.dataset import generate_object
    from planner.robot_sim import PARAMS, RobotScene, RobotSimParams
    from server import online

    up = np.array([0.0, 0.0, 1.0])
    cam = PARAMS if args.full else RobotSimParams(image_size=(224, 168), camera_fov_deg=30.0)
    print(f"{'cloud':<12} {'points':>7} {'perceive':>9} {'match':>7} {'surface':>8} "
          f"{'verify+arm':>10} {'total':>7} {'cpu':>7}  result of the last")
    totals = []
    with feasibility.ArmModel() as arm:
        for cat in cats:
            rows, what, n_pts = [], "", 0
            for k in range(args.repeat + 1):
                i = args.index + k
                obj = generate_object(cat, i, seed)
                rng = np.random.default_rng([seed, i, 7])
                with RobotScene(params=cam) as scene:
                    scene.add_object(obj.vertices, obj.faces, rng=rng)
                    cap = scene.capture(rng)
                pts = cap.points
                if not args.full and len(pts) > args.points:
                    pts = pts[rng.choice(len(pts), args.points, replace=False)]
                t0, c0 = time.perf_counter(), time.process_time()
                res = online.transfer_from_cloud(store, pts, category=cat,
                                                 viewpoint=cap.viewpoint, up=up, arm=arm)
                if k == 0:
                    continue  # warm-up
                rows.append({**res.seconds, "total": time.perf_counter() - t0,
                             "cpu": time.process_time() - c0})
                n_pts = len(pts)
                what = (f"grasp {res.chosen + 1} ({res.grasp.part}, {res.grasp.source})"
                        if res.chosen >= 0 else f"{res.failure}: {res.message}")
            med = _median(rows, ("perception", "matching", "surface",
                                 "verification_and_feasibility", "total", "cpu"))
            totals += [(r["total"], r["cpu"]) for r in rows]
            print(f"{cat:<12} {n_pts:>7} {med['perception']:>8.3f}s {med['matching']:>6.3f}s "
                  f"{med['surface']:>7.3f}s {med['verification_and_feasibility']:>9.3f}s "
                  f"{med['total']:>6.3f}s {med['cpu']:>6.3f}s  {what}")
    return totals


def bench_meshes(store, settings, cats, args, seed) -> list[tuple[float, float]]:
    """Mesh requests: print per category, return every request's wall and CPU time."""
    from planner import mesh_io
    from planner.dataset import generate_object
    from server import pipeline, transfer

    hand = pipeline.load_hand(store, "panda")
    limits = mesh_io.ImportLimits(max_faces=settings.max_transfer_faces,
                                  max_file_bytes=settings.max_upload_bytes)
    print(f"{'mesh':<12} {'faces':>7} {'parse':>7} {'segment':>8} {'simulation':>10} "
          f"{'verify':>7} {'total':>7} {'cpu':>7}  result of the last")
    totals = []
    for cat in cats:
        res_k = max(8, int(round(args.faces / 1000 * RESOLUTION_FACES.get(cat, 1.0) * 4)))
        rows, what, faces = [], "", 0
        for k in range(args.repeat + 1):
            obj = generate_object(cat, args.index + k, seed, resolution=res_k)
            data = mesh_io.mesh_to_ply_bytes(obj.vertices, obj.faces)
            t0, c0 = time.perf_counter(), time.process_time()
            mesh = mesh_io.load_mesh_bytes(data, "ply", units="m", limits=limits,
                                           name="object")
            t1 = time.perf_counter()
            out = transfer.transfer_mesh(store, mesh.vertices, mesh.faces, category=cat,
                                         hand=hand, task=None, parts=list(obj.part_names),
                                         max_grasps=10)
            dt = time.perf_counter() - t0
            if k == 0:
                continue
            rows.append({"total": dt, "parse": t1 - t0, "cpu": time.process_time() - c0,
                         **out.answer.seconds})
            faces = len(obj.faces)
            a = out.answer
            g = a.grasps[0] if a.grasps else None
            what = (f"{a.n_verified} verified of {a.checks} checked, first {g.part} "
                    f"({g.source})" if g else f"none of {a.checks} verified")
        med = _median(rows, ("parse", "segmentation", "simulation", "verification", "total",
                             "cpu"))
        totals += [(r["total"], r["cpu"]) for r in rows]
        print(f"{cat:<12} {faces:>7} {med['parse']:>6.3f}s {med['segmentation']:>7.3f}s "
              f"{med['simulation']:>9.3f}s {med['verification']:>6.3f}s {med['total']:>6.3f}s "
              f"{med['cpu']:>6.3f}s  {what}")
    return totals


def main() -> None:
    """Time cloud and mesh answers, one novel object per request."""
    from db import open_store
    from server import online
    from server.settings import Settings

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--home", default=None, help="store folder (default $PARTGRASP_HOME)")
    ap.add_argument("--category", action="append", default=None)
    ap.add_argument("--points", type=int, default=30_000)
    ap.add_argument("--faces", type=int, default=20_000, help="faces of a mesh request, about")
    ap.add_argument("--repeat", type=int, default=5, help="requests (objects) per category")
    ap.add_argument("--index", type=int, default=0, help="first novel object index")
    ap.add_argument("--full", action="store_true", help="the demo's 640 x 480 camera")
    ap.add_argument("--only", choices=("cloud", "mesh"), default=None)
    args = ap.parse_args()
    cats = args.category or ["hammer", "screwdriver", "mug", "spray_bottle"]
    store = open_store(args.home)
    settings = Settings(home=Path(store.path).parent)
    cats = [c for c in cats if store.query_templates(category=c, hand="panda", limit=1)]
    seed = online.novel_seed(store)
    load = os.getloadavg()
    print(f"store {store.path}; novel data-set seed {seed}; median of {args.repeat} objects "
          f"per category after a warm-up; load average {load[0]:.1f} on {os.cpu_count()} cores")
    cloud = [] if args.only == "mesh" else bench_clouds(store, cats, args, seed)
    mesh = [] if args.only == "cloud" else bench_meshes(store, settings, cats, args, seed)
    for name, t in (("cloud", cloud), ("mesh", mesh)):
        if t:
            wall, cpu = np.array(t).T
            print(f"median answer time, {name} requests: {np.median(wall):.3f} s (n = {len(t)}, "
                  f"max {wall.max():.3f} s); CPU of this process {np.median(cpu):.3f} s")
    load = os.getloadavg()
    print(f"load average at the end {load[0]:.1f}")
    store.close()


if __name__ == "__main__":
    main()
