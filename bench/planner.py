"""Throughput of the part-based grasp planner on a 10k-face part, per hand, one core.

Prints, for each built-in hand and object shape in pybullet (``patches``: the
compound of convex surface patches, the default; ``trimesh``: the exact concave
triangle mesh, the reference and the previous default): candidates evaluated
per CPU second (= per core), closest-point queries and contact rays per
candidate, the time of one query, the shares of time spent in queries and in
the GWS quality (Qhull), the fraction of candidates that became stable grasps,
and the raw rate of closest-point queries at a grasp pose. The machine's load
average is printed with the figures (the machine is shared).

    python bench/planner.py [--candidates 100] [--reference 10] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# This file is called planner.py: keep its folder off the path so that
# `import planner` finds the package, not this script.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

import planner.grasp_planner as gp  # noqa: E402
from planner.hands import BUILTIN_HANDS, get_hand  # noqa: E402
from planner.sim import GraspSim  # noqa: E402


def handle_part(target_faces: int = 10_000) -> trimesh.Trimesh:
    """A 0.03 m x 0.15 m cylinder handle refined to about ``target_faces`` triangles."""
    m = trimesh.creation.cylinder(radius=0.015, height=0.15, sections=96)
    edge = 0.02
    while True:
        v, f = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=edge)
        if len(f) >= target_faces:
            return trimesh.Trimesh(v, f)
        edge *= 0.8


class _Timer:
    """Wraps a function and adds up the CPU time spent in it."""

    def __init__(self, fn) -> None:
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *a, **k):
        t = time.process_time()
        try:
            return self.fn(*a, **k)
        finally:
            self.seconds += time.process_time() - t


def main() -> None:
    """Run the benchmark and print one line per hand and object shape."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--reference", type=int, default=10,
                    help="candidates with the exact concave mesh (0: skip)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    part = handle_part()
    sdf = np.full(len(part.faces), 0.03)
    mask = np.ones(len(part.faces), dtype=bool)
    load = os.getloadavg()
    print(f"part: cylinder handle, {len(part.faces)} faces; load average {load[0]:.1f} / "
          f"{load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} cores; rates per CPU second")

    quality = _Timer(gp.grasp_quality)
    gp.grasp_quality = quality
    for name in BUILTIN_HANDS:
        hand = get_hand(name)
        for shape, n in (("patches", args.candidates), ("trimesh", args.reference)):
            if n <= 0:
                continue
            t_build = time.process_time()
            with GraspSim(part.vertices, part.faces, hand, object_shape=shape) as sim:
                t_build = time.process_time() - t_build
                query = _Timer(sim.link_clearance)
                sim.link_clearance = query
                quality.seconds = 0.0
                cpu = time.process_time()
                res = gp.plan_grasps(part.vertices, part.faces, mask, sdf, hand,
                                     n_grasps=n, max_candidates=n, seed=args.seed, sim=sim)
                cpu = time.process_time() - cpu
                s = res.stats
                # Raw pybullet rate at the first grasp pose (fingers in contact).
                if res.grasps:
                    sim.set_hand(res.grasps[0].T_obj_tcp, res.grasps[0].joints)
                n_raw = 2000 if shape == "patches" else 50
                t = time.process_time()
                for _ in range(n_raw):
                    query.fn(0.005)
                raw = n_raw / (time.process_time() - t)
                pieces = sim.pieces
            print(f"{name:12s} {shape:8s} ({pieces:4d} pieces, built in {t_build:4.2f} s) "
                  f"{s.candidates / cpu:6.1f} candidates/s/core  "
                  f"{s.queries / s.candidates:5.1f} queries/cand  "
                  f"{1e3 * query.seconds / max(s.queries, 1):6.2f} ms/query  "
                  f"{s.rays / s.candidates:5.0f} rays/cand  time in queries "
                  f"{100 * query.seconds / cpu:4.1f}%, quality {100 * quality.seconds / cpu:4.1f}%"
                  f"  stable {s.grasps}/{s.candidates} = {s.success_rate:.2f}  "
                  f"raw queries at a grasp {raw:,.0f}/s")


if __name__ == "__main__":
    main()
