"""Stable-grasp fractions of the part-based planner on the generated data set.

    python bench/planner_fractions.py [--count 3] [--candidates 40] [--seed 0]
                                      [--categories hammer screwdriver mug]

For ``--count`` generated objects of each category (``planner.dataset``,
ground-truth parts as the labelling, raw SDF from ``planner.sdf``), every part
and every built-in hand, it samples ``--candidates`` candidates with
``planner.grasp_planner.plan_grasps`` and reports the fraction that ended as
stable grasps (collision-free, two or more fingers touching, force closure),
pooled over the objects, with the share of each rejection reason, as a
README-ready markdown table. Candidate ``i`` of object ``k`` uses the run seed
``seed + k``, so every row is reproducible.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


from planner.dataset import generate_dataset  # noqa: E402
from planner.grasp_planner import REJECTIONS, plan_grasps  # noqa: E402
from planner.hands import BUILTIN_HANDS, get_hand  # noqa: E402
from planner.sdf import compute_sdf  # noqa: E402
from planner.sim import GraspSim  # noqa: E402

SHORT = {"start_collision": "start", "penetration": "penetr.",
         "fewer_than_two_fingers": "<2 fingers", "not_force_closure": "no FC",
         "off_part": "off part"}


def main() -> None:
    """Plan on every part of the generated objects and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=3, help="objects per category")
    ap.add_argument("--candidates", type=int, default=40, help="candidates per part and hand")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--categories", nargs="+", default=["hammer", "screwdriver", "mug"])
    args = ap.parse_args()

    objects = generate_dataset({c: args.count for c in args.categories}, seed=args.seed)
    hands = [get_hand(h) for h in BUILTIN_HANDS]
    # (category, part, hand) -> [candidates, grasps, rejection counts, cpu seconds]
    rows: dict[tuple[str, str, str], list] = {}
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for k, obj in enumerate(objects):
        sdf = compute_sdf(obj.vertices, obj.faces)
        for hand in hands:
            with GraspSim(obj.vertices, obj.faces, hand) as sim:
                for p, part in enumerate(obj.part_names):
                    mask = obj.face_part == p
                    t = time.process_time()
                    res = plan_grasps(obj.vertices, obj.faces, mask, sdf, hand,
                                      n_grasps=args.candidates, max_candidates=args.candidates,
                                      seed=args.seed + k, part=part, sim=sim)
                    row = rows.setdefault((obj.category, part, hand.name),
                                          [0, 0, dict.fromkeys(REJECTIONS, 0), 0.0])
                    row[0] += res.stats.candidates
                    row[1] += res.stats.grasps
                    for r, n in res.stats.rejections.items():
                        row[2][r] += n
                    row[3] += time.process_time() - t
        print(f"  {obj.name}: done", file=sys.stderr)

    load = os.getloadavg()
    print(f"Stable-grasp fraction of sampled candidates: {args.count} generated objects per "
          f"category (seed {args.seed}), {args.candidates} candidates per part and hand, "
          f"ground-truth parts, raw SDF; mu = 0.5, 8 cone edges.\n")
    print("| category | part | hand | candidates | stable | fraction | rejected: "
          + " / ".join(SHORT[r] for r in REJECTIONS) + " | candidates/CPU-s |")
    print("|---|---|---|---:|---:|---:|---|---:|")
    for (cat, part, hand), (n, g, rej, cpu) in sorted(rows.items()):
        shares = " / ".join(f"{rej[r] / n:.2f}" for r in REJECTIONS)
        print(f"| {cat} | {part} | {hand} | {n} | {g} | {g / n:.2f} | {shares} | "
              f"{n / cpu:.1f} |")
    print(f"\n`python bench/planner_fractions.py --count {args.count} --candidates "
          f"{args.candidates} --seed {args.seed}`: {time.perf_counter() - wall0:.0f} s wall, "
          f"{time.process_time() - cpu0:.0f} s CPU, load average "
          f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} cores.")


if __name__ == "__main__":
    main()
