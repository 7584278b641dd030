"""Throughput of the part-based grasp planner on a 10k-face part, per hand, one core.

Prints, for each built-in hand: candidates evaluated per second, closest-point
queries and contact rays per candidate, the share of time spent in the GWS
quality (Qhull), the fraction of candidates that became stable grasps, and the
raw rate of pybullet closest-point queries at a grasp pose for comparison.

    python bench/planner.py [--candidates 100] [--seed 0]
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    """Run the benchmark and print one line per hand."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    part = handle_part()
    sdf = np.full(len(part.faces), 0.03)
    mask = np.ones(len(part.faces), dtype=bool)
    print(f"part: cylinder handle, {len(part.faces)} faces; {args.candidates} candidates per hand")

    quality_time = [0.0]
    inner = gp.grasp_quality

    def timed_quality(*a, **k):
        t = time.perf_counter()
        try:
            return inner(*a, **k)
        finally:
            quality_time[0] += time.perf_counter() - t

    gp.grasp_quality = timed_quality
    for name in BUILTIN_HANDS:
        hand = get_hand(name)
        with GraspSim(part.vertices, part.faces, hand) as sim:
            quality_time[0] = 0.0
            res = gp.plan_grasps(part.vertices, part.faces, mask, sdf, hand,
                                 n_grasps=args.candidates, max_candidates=args.candidates,
                                 seed=args.seed, sim=sim)
            s = res.stats
            # Raw pybullet rate at the first grasp pose (fingers in contact).
            if res.grasps:
                sim.set_hand(res.grasps[0].T_obj_tcp, res.grasps[0].joints)
            n_raw = 2000
            t = time.perf_counter()
            for _ in range(n_raw):
                sim.closest(0.005)
            raw = n_raw / (time.perf_counter() - t)
        print(f"{name:12s} {s.candidates / s.seconds:7.1f} candidates/s/core  "
              f"{s.queries / s.candidates:5.1f} queries/cand  "
              f"{s.rays / s.candidates:6.0f} rays/cand  "
              f"quality {100 * quality_time[0] / s.seconds:4.1f}% of time  "
              f"stable {s.grasps}/{s.candidates} = {s.success_rate:.2f}  "
              f"rejections {s.rejections}  raw closest-point queries {raw:,.0f}/s")


if __name__ == "__main__":
    main()
