"""Time the online phase: perception plus transfer for a 30k-point cloud (goal: < 1 s).

Run: ``python bench/online.py [--home DIR] [--points 30000] [--repeat 5]``.

For each category a novel object (data-set seed outside the store's) is put on
the simulated table and captured by a depth camera zoomed on the workspace
(224 x 168 pixels, 30 degrees: about 35k points, cut to ``--points`` at random),
or with ``--full`` by the demo's 640 x 480 camera (about 217k points, all
used); the cloud is handed to
:func:`server.online.transfer_from_cloud` (perception, matching, template
lookup and mapping, Panda IK and collision checks until the first feasible
grasp). Prints the median time of each stage over ``--repeat`` runs after one
warm-up run. The store must hold the categories' templates (``partgrasp
templates build`` or ``partgrasp demo robot``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

# bench/planner.py would shadow the planner package when run as a script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]


def main() -> None:
    """Capture one cloud per category and time perception + transfer on it."""
    from db import open_store
    from planner import feasibility
    from planner.dataset import generate_object
    from planner.robot_sim import PARAMS, RobotScene, RobotSimParams
    from server import online

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--home", default=None, help="store folder (default $PARTGRASP_HOME)")
    ap.add_argument("--category", action="append", default=None)
    ap.add_argument("--points", type=int, default=30_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--index", type=int, default=0, help="novel object index")
    ap.add_argument("--full", action="store_true", help="the demo's 640 x 480 camera")
    args = ap.parse_args()
    cats = args.category or ["hammer", "screwdriver", "mug"]
    store = open_store(args.home)
    seed = online.novel_seed(store)
    up = np.array([0.0, 0.0, 1.0])
    print(f"store {store.path}; novel data-set seed {seed}; median of {args.repeat} after a "
          "warm-up")
    print(f"{'category':<12} {'points':>7} {'perceive':>9} {'match':>7} {'feasible':>9} "
          f"{'total':>7} {'checked':>7}  result")
    with feasibility.ArmModel() as arm:
        for cat in cats:
            if not store.query_templates(category=cat, hand="panda", limit=1):
                print(f"{cat:<12} no templates in the store (partgrasp templates build "
                      f"--category {cat})")
                continue
            obj = generate_object(cat, args.index, seed)
            rng = np.random.default_rng([seed, args.index, 7])
            cam = PARAMS if args.full else RobotSimParams(image_size=(224, 168),
                                                          camera_fov_deg=30.0)
            with RobotScene(params=cam) as scene:
                scene.add_object(obj.vertices, obj.faces, rng=rng)
                cap = scene.capture(rng)
            pts = cap.points
            if not args.full and len(pts) > args.points:
                pts = pts[rng.choice(len(pts), args.points, replace=False)]
            times, res = [], None
            for _ in range(args.repeat + 1):
                t0 = time.perf_counter()
                res = online.transfer_from_cloud(store, pts, category=cat,
                                                 viewpoint=cap.viewpoint, up=up, arm=arm)
                times.append({**res.seconds, "total": time.perf_counter() - t0})
            med = {k: float(np.median([t.get(k, 0.0) for t in times[1:]]))
                   for k in ("perception", "matching", "feasibility", "total")}
            checked = sum(g.feasible is not None for g in res.grasps)
            what = (f"grasp {res.chosen + 1} ({res.grasp.part})" if res.chosen >= 0
                    else f"{res.failure}: {res.message}")
            print(f"{cat:<12} {len(pts):>7} {med['perception']:>8.3f}s {med['matching']:>6.3f}s "
                  f"{med['feasibility']:>8.3f}s {med['total']:>6.3f}s {checked:>7}  {what}")
    store.close()


if __name__ == "__main__":
    main()
