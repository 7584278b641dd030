"""Wall time of the full leave-one-out evaluation of the paper-sized data set.

Run: ``python bench/evaluate.py [--count hammer=20 ...] [--resolution 48] [--workers 2]
[--grasps-per-instance 2] [--json OUT] [--report DIR] [--home DIR]``.

Default data set: the paper's 58 objects (hammer 20, screwdriver 18, flashlight
15, spray bottle 5), generated into a fresh store; ground-truth part labels
(the paper's tutor-corrected parts). Times the generation and the evaluation
job (pool planning and transfers, weight fit, per-fold Subplex) separately
and prints the Fig. 6 and Fig. 7 numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

# bench/ holds scripts named like the packages (bench/planner.py): keep them from
# shadowing the real ones.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

def _cpu_seconds() -> float:
    """User + system CPU time of this process and its reaped children (the workers)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


PAPER_COUNTS = {"hammer": 20, "screwdriver": 18, "flashlight": 15, "spray_bottle": 5}


def main() -> None:
    """Generate the data set, run ``evaluate --category all`` as a job, print times and figures."""
    from db.store import open_store
    from planner import dataset
    from server import jobs, pipeline

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--count", action="append", default=[], metavar="CATEGORY=N")
    ap.add_argument("--resolution", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--grasps-per-instance", type=int, default=2)
    ap.add_argument("--hand", default="panda")
    ap.add_argument("--json", default=None)
    ap.add_argument("--report", default=None)
    ap.add_argument("--home", default=None, help="store folder (default: a temporary one)")
    ap.add_argument("--weights", default=None, metavar="W0,W1,W2",
                    help="store these transferability weights first (default: fit them on "
                         "the evaluation's pool)")
    args = ap.parse_args()

    counts = dict(PAPER_COUNTS)
    for item in args.count:
        name, _, n = item.partition("=")
        counts[name] = int(n)
    home = Path(args.home or tempfile.mkdtemp(prefix="partgrasp-bench-"))

    t0 = time.perf_counter()
    objs = dataset.generate_dataset(counts, seed=args.seed, resolution=args.resolution)
    with open_store(home) as store:
        pipeline.store_generated(store, objs)
        pipeline.ensure_hands(store)
        if args.weights:
            w = [float(x) for x in args.weights.split(",")]
            store.set_weights(w, fit_quality=0.0, n_samples=0,
                              data={"from": "bench/evaluate.py --weights"})
    t_gen = time.perf_counter() - t0
    print(f"data set: {len(objs)} objects {counts} (resolution {args.resolution}) "
          f"generated and stored in {t_gen:.1f} s; store {home}")

    params = {"category": "all", "hand": args.hand, "seed": args.seed,
              "labels": "ground-truth", "grasps_per_instance": args.grasps_per_instance}
    job_id = jobs.create_job(home, "evaluate", params)
    t0 = time.perf_counter()
    cpu0 = _cpu_seconds()
    st = jobs.run_job(home, job_id, settings=jobs.JobSettings(workers=args.workers))
    t_eval = time.perf_counter() - t0
    cpu = _cpu_seconds() - cpu0
    if st["status"] != "done":
        raise SystemExit(f"evaluation job {st['status']}: {st['error']}")
    s = st["result"]
    print(f"leave-one-out evaluation: {t_eval:.1f} s wall ({t_eval / 60:.1f} min) with "
          f"{args.workers} workers ({cpu:.0f} CPU s, so {cpu / max(args.workers, 1) / 60:.1f} "
          f"min on {max(args.workers, 1)} otherwise idle cores); "
          f"weights {s['weights']['source']} w = "
          f"{[round(x, 4) for x in s['weights']['w']]}"
          + (f", R^2 {s['weights']['fit']['r2']:.3f}" if "fit" in s["weights"] else ""))

    def pct(x):
        return "  n/a" if x is None else f"{100 * x:5.1f}"

    print(f"{'category':<13} {'part':<13} {'inst':>4} {'tpl/fold':>8} {'all %':>6} "
          f"{'top5 %':>6} {'opt5 %':>6} {'rho':>6} {'touch %':>7} {'rej':>4}")
    for p in s["parts"]:
        rho = p.get("spearman_T_success")
        print(f"{p['category']:<13} {p['part']:<13} {p['instances']:>4} "
              f"{p['templates_per_fold']:>8.1f} {pct(p['success_all']):>6} "
              f"{pct(p['success_top5']):>6} {pct(p['success_top5_optimised']):>6} "
              f"{'n/a' if rho is None else f'{rho:.3f}':>6} {pct(p.get('part_touch')):>7} "
              f"{p.get('rejected_off_part', 0):>4.1f}")
    for name, group in [*s["categories"].items(), ("ALL", s["overall"])]:
        curve = " ".join(f"{v * 100:.0f}" for v in group["curve"])
        print(f"Fig. 7 {name:<13} top {s['percentages']} %: {curve}; "
              f"Spearman {group['spearman_T_success']}")
    print(f"Subplex runs per part: {s['subplex_runs']}")
    if args.json:
        Path(args.json).write_text(json.dumps({**s, "seconds": {
            "generate": t_gen, "evaluate": t_eval, "evaluate_cpu": cpu}}))
    if args.report:
        from planner.report import write_report

        write_report(s, args.report, title="Leave-one-out evaluation (bench)",
                     info={"counts": counts, "resolution": args.resolution,
                           "seconds": round(t_eval, 1), "weights": s["weights"]["w"]})


if __name__ == "__main__":
    main()
