"""Which surface of a cloud verifies grasps most faithfully? Measured against the true mesh.

Run: ``python -m bench.verify_surface [--home DIR] [--objects 4] [--candidates 30]``.

For each category, novel objects (a data-set seed the store does not hold) are put
on the simulated table and captured by the demo robot's depth camera. The cloud is
perceived and matched as ``partgrasp demo robot`` does
(:func:`server.online.transfer_from_cloud`, unverified, no arm), giving the
ranked template poses in the robot frame. The first ``--candidates`` of them
are verified (:class:`planner.verify.Verifier`) on

- the object's **true** mesh where the simulator put it (ground-truth parts):
  the reference;
- each cloud surface of :data:`server.online.SURFACES`: the matched segments'
  hulls completed by symmetry, and the fitted primitives
  (:func:`planner.surfaces.cloud_surface`).

Per surface it prints the agreement with the true verdicts, the precision (of the
poses it verifies, the share that verify on the true mesh), the recall, **first**
(how often the first pose it verifies verifies on the true mesh: what a robot
taking the first grasp gets) and its build-plus-check time; ``by T`` is the
first pose without verification. The store must hold the categories' templates.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

# bench/planner.py would shadow the planner package when run as a script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]


def _verdicts(surface, hand, poses) -> tuple[np.ndarray, float]:
    """(N,) bool verified of ``poses`` [(T, part)] on ``surface``, and the seconds taken."""
    from planner.verify import Verifier

    t0 = time.perf_counter()
    with Verifier(surface, hand) as v:
        ok = np.array([v.check(T, part).verified for T, part in poses])
    return ok, time.perf_counter() - t0


def main() -> None:
    """Capture novel objects, verify their ranked template poses on every surface."""
    from db import open_store
    from planner import categories
    from planner.dataset import generate_object
    from planner.robot_sim import RobotScene
    from planner.surfaces import ObjectSurface, cloud_surface
    from server import online, pipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--home", default=None, help="store folder (default $PARTGRASP_HOME)")
    ap.add_argument("--category", action="append", default=None)
    ap.add_argument("--objects", type=int, default=4, help="novel objects per category")
    ap.add_argument("--candidates", type=int, default=30, help="template poses per object")
    args = ap.parse_args()
    cats = args.category or ["hammer", "screwdriver", "flashlight", "spray_bottle", "mug"]
    store = open_store(args.home)
    hand = pipeline.load_hand(store, "panda")
    seed = online.novel_seed(store)
    kinds = list(online.SURFACES)
    print(f"store {store.path}; novel data-set seed {seed}; {args.objects} objects per "
          f"category, first {args.candidates} template poses each")
    total = {k: np.zeros(6) for k in kinds}  # agree, n, tp, pred, true, first ok
    firsts = {k: [0, 0] for k in [*kinds, "by T"]}
    for cat in cats:
        names = categories.get(cat).part_names
        for i in range(args.objects):
            obj = generate_object(cat, i, seed)
            rng = np.random.default_rng([seed, i, 7])
            with RobotScene() as scene:
                T_wo = scene.add_object(obj.vertices, obj.faces, rng=rng)
                cap = scene.capture(rng)
            res = online.transfer_from_cloud(store, cap.points, category=cat,
                                             viewpoint=cap.viewpoint, up=np.array([0, 0, 1.0]),
                                             check=False, verify=False, max_grasps=10_000)
            if res.failure or not res.grasps:
                print(f"{cat} #{i}: {res.failure} {res.message}")
                continue
            poses = [(g.T_robot_tcp, g.part) for g in res.grasps[:args.candidates]]
            v_true = obj.vertices @ T_wo[:3, :3].T + T_wo[:3, 3]
            truth, t_true = _verdicts(ObjectSurface(v_true, obj.faces, obj.face_part,
                                                    tuple(obj.part_names), "mesh"), hand, poses)
            firsts["by T"][0] += bool(truth[0])
            firsts["by T"][1] += 1
            perceived = res.scene.objects[res.object_index]
            m = res.match
            stats = online.part_statistics(store, cat)
            rounds = [p.part for p in stats.parts if p.round]
            line = [f"{cat:<12} #{i}: {int(truth.sum()):>2}/{len(truth)} verify on the true "
                    f"mesh ({t_true:.2f} s)"]
            for k in kinds:
                t0 = time.perf_counter()
                surf = cloud_surface(perceived.points, m.segment if m.segment is not None
                                     else perceived.segment, m.segment_part, m.T_robot_obj,
                                     names, rounds, kind=k)
                got, t_check = _verdicts(surf, hand, poses)
                dt = time.perf_counter() - t0
                first = int(np.argmax(got)) if got.any() else -1
                total[k] += [(got == truth).sum(), len(truth), (got & truth).sum(), got.sum(),
                             truth.sum(), 0]
                if first >= 0:
                    firsts[k][0] += bool(truth[first])
                    firsts[k][1] += 1
                verdict = "none" if first < 0 else "ok" if truth[first] else "bad"
                line.append(f"{k} {int((got == truth).sum())}/{len(truth)} agree, first "
                            f"{verdict} ({dt:.2f} s, {len(surf.faces)} faces)")
            print("; ".join(line))
    print(f"{'surface':<11} {'agree':>7} {'precision':>9} {'recall':>7} {'first':>9}")
    for k in kinds:
        a, n, tp, pred, true, _ = total[k]
        f_ok, f_n = firsts[k]
        print(f"{k:<11} {a / max(n, 1):>7.1%} {tp / max(pred, 1):>9.1%} {tp / max(true, 1):>7.1%}"
              f" {f_ok:>4}/{f_n:<4}")
    print(f"{'by T':<11} {'':>7} {'':>9} {'':>7} {firsts['by T'][0]:>4}/{firsts['by T'][1]:<4}")
    store.close()


if __name__ == "__main__":
    main()
