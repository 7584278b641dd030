"""The template stage, run as jobs: ``templates build|list``, ``evaluate``, ``weights fit``."""

from __future__ import annotations

import argparse

from server.commands.common import (
    Subparsers,
    add_json_option,
    bounded,
    checked_category,
    checked_name,
    command,
    group,
    open_store,
    write_json,
)
from server.commands.jobs import add_job_options, job_params, run_job
from server.limits import MAX_GRASPS_PER_INSTANCE, MAX_PAGE, MAX_PER_PART


def cmd_templates_build(args: argparse.Namespace) -> int:
    params = job_params(args, per_part=args.per_part, optimize=args.optimize)
    r, status = run_job(args, "templates_build", params, f"templates {args.category}")
    if r is None:
        return status
    w = ", ".join(f"{x:+.3f}" for x in r["weights"])
    print(f"stored {r['templates']} templates of {args.category} with {args.hand} "
          f"(weights w = [{w}], optimised: {r['optimised']})")
    for part, n in r["per_part"].items():
        best = r["best_T"][part]
        print(f"  {part:<14} {n:>4} templates from {r['instances'][part]} instances, best T "
              + ("n/a" if best is None else f"{best:.3f}")
              + f", {r['rejected_off_part'][part]} rejected off the part")
    return 0


def cmd_templates_list(args: argparse.Namespace) -> int:
    checked_category(args.category)
    for option, value in (("--part", args.part), ("--hand", args.hand), ("--task", args.task)):
        checked_name(value, option, f"{option[2:]} name")
    bounded(args.limit, "--limit", 1, MAX_PAGE)
    with open_store(args) as store:
        rows = store.query_templates(category=args.category, part=args.part, hand=args.hand,
                                     task=args.task, limit=args.limit)
    print(f"{'id':>6} {'part':<14} {'hand':<12} {'T':>7} {'sc':>5} {'q0':>5} {'q1':>7} "
          f"{'q2':>5} {'touch':>5} opt")
    for t in rows:
        touch = "n/a" if t.part_touch is None else f"{t.part_touch:.2f}"
        print(f"{t.id:>6} {t.part_name:<14} {t.hand:<12} {t.transferability:>7.3f} {t.sc:>5.2f} "
              f"{t.q0:>5.2f} {t.q1:>7.4f} {t.q2:>5.2f} {touch:>5} "
              f"{'yes' if t.optimised else 'no'}")
    return 0


def _pct(x: float | None) -> str:
    """A fraction as a percentage five characters wide; ``n/a`` for none."""
    return "  n/a" if x is None else f"{100 * x:5.1f}"


def cmd_evaluate(args: argparse.Namespace) -> int:
    params = job_params(args, grasps_per_instance=args.grasps_per_instance,
                        physics=args.physics)
    s, status = run_job(args, "evaluate", params, f"evaluate {args.category}")
    if s is None:
        return status
    if args.json:
        write_json(args.json, s)
    if args.report:
        from planner.report import write_report

        page = write_report(s, args.report, title=f"Leave-one-out evaluation: {args.category}",
                            info={"hand": s["hand"], "labels": s["labels"], "seed": s["seed"],
                                  "weights": s["weights"]["w"], "settings": s["settings"]})
        print(f"report: {page}")

    print(f"{'category':<13} {'part':<13} {'inst':>4} {'all %':>6} {'top5 %':>6} "
          f"{'opt5 %':>6} {'rho':>6} {'touch %':>7} {'touch5 %':>8} {'rej':>4}")
    for p in s["parts"]:
        rho = p.get("spearman_T_success")
        rejected = p.get("rejected_off_part")
        print(f"{p['category']:<13} {p['part']:<13} {p['instances']:>4} "
              f"{_pct(p.get('success_all')):>6} {_pct(p.get('success_top5')):>6} "
              f"{_pct(p.get('success_top5_optimised')):>6} "
              f"{'n/a' if rho is None else f'{rho:.3f}':>6} "
              f"{_pct(p.get('part_touch')):>7} {_pct(p.get('part_touch_top5')):>8} "
              f"{'n/a' if rejected is None else f'{rejected:.1f}':>4}")
        if "physics_all" in p:
            print(f"{'':<13} {'  physics':<13} {'':>4} {_pct(p['physics_all']):>6} "
                  f"{_pct(p['physics_top5']):>6} {_pct(p['physics_top5_optimised']):>6} "
                  f"agree {_pct(p['physics_agreement']).strip()}")
    o = s["overall"]
    if "physics_confusion" in o:
        print("force closure vs dynamics over the collision-free transfers:")
        print(f"{'category':<13} {'part':<13} {'fc+held':>7} {'fc+drop':>7} {'nofc+held':>9} "
              f"{'nofc+drop':>9} {'agree %':>7}")
        for p in [*s["parts"], {"category": "all", "part": "", **o}]:
            c = p.get("physics_confusion")
            if c is not None:
                print(f"{p['category']:<13} {p['part']:<13} {c['force_closure_held']:>7} "
                      f"{c['force_closure_dropped']:>7} {c['no_force_closure_held']:>9} "
                      f"{c['no_force_closure_dropped']:>9} {_pct(c['agreement']):>7}")
    curve = "  ".join(f"{p}%:{_pct(v).strip()}" for p, v in zip(s["percentages"], o["curve"],
                                                                  strict=False))
    print(f"top-p% curve (all): {curve}")
    rho = o.get("spearman_T_success")
    print(f"Spearman(T, success) overall: {'n/a' if rho is None else f'{rho:.3f}'}; "
          f"weights {s['weights']['source']} w = {s['weights']['w']}")
    return 0


def cmd_weights_fit(args: argparse.Namespace) -> int:
    params = job_params(args, grasps_per_instance=args.grasps_per_instance)
    r, status = run_job(args, "weights_fit", params, "weights fit")
    if r is None:
        return status
    print(f"weights {r['weights_id']}: w = [{', '.join(f'{x:+.4f}' for x in r['w'])}] "
          f"(intercept {r['intercept']:+.4f}), R^2 {r['r2']:.3f} on {r['n_samples']} grasps "
          f"({r['transfers']} transfers); "
          f"corr(q_i, sc) = [{', '.join(f'{x:+.3f}' for x in r['correlations'])}]")
    print(f"{100 * r['confidence']:.0f} % bootstrap intervals ({r['resamples']} resamples, "
          f"seed {r['seed']}):")
    for name, w, (lo, hi) in zip(WEIGHT_NAMES, r["w"], r["interval"], strict=True):
        print(f"  {name:<24} {w:+.4f}  [{lo:+.4f}, {hi:+.4f}]")
    return 0


WEIGHT_NAMES = ("w0 (collision rate)", "w1 (mean epsilon)", "w2 (force-closure rate)")
"""What each weight of eq. (3) multiplies, in order."""


def add_parsers(sub: Subparsers) -> None:
    """``templates build|list``, ``evaluate``, ``weights fit``."""
    tsub = group(sub, "templates", help="build and list category template grasps")
    c = command(
        tsub, "build", cmd_templates_build,
        help="plan, transfer, optimise and store templates for every part of a category",
        description=(
            "For every part of the category: plan grasps on random instances, transfer each "
            "to the other instances, score it by the transferability T and (with --optimize) "
            "move its translation with Subplex to raise T; store the templates. Runs as a "
            "resumable job."),
    )
    c.add_argument("--category", required=True)
    c.add_argument("--per-part", type=int, default=10, help="template candidates per part "
                   f"(default 10, at most {MAX_PER_PART})")
    c.add_argument("--optimize", action="store_true", help="Subplex on the translation")
    add_job_options(c)
    c = command(tsub, "list", cmd_templates_list,
                help="stored templates of a category, best T first")
    c.add_argument("--category", required=True)
    c.add_argument("--part", default=None)
    c.add_argument("--hand", default=None)
    c.add_argument("--task", default=None)
    c.add_argument("--limit", type=int, default=20,
                   help=f"most templates listed (default 20, at most {MAX_PAGE})")

    p = command(
        sub, "evaluate", cmd_evaluate,
        help="leave-one-out evaluation of grasp transfer (paper Fig. 6 and 7)",
        description=(
            "Each object is left out once, templates are built from the others and applied "
            "to it. Reports per category and part the success rate over all templates, over "
            "the 5%% best by T, and over the 5%% best after Subplex; the success rate of the "
            "top p%% by T; and Spearman's rank correlation between T and success."),
    )
    p.add_argument("--category", required=True, help="a category name or 'all'")
    add_json_option(p, help="write the numbers as JSON")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="write PNG plots and an HTML page into DIR")
    p.add_argument("--grasps-per-instance", type=int, default=2,
                   help=f"grasps planned on every instance (default 2, at most "
                        f"{MAX_GRASPS_PER_INSTANCE})")
    p.add_argument("--physics", action="store_true",
                   help="also execute every collision-free transfer in pybullet's dynamics "
                        "(the protocol of planner.dynamics: close with force, lift, shake; "
                        "held if the grasped point stays within 2 cm of the hand) and report "
                        "that success rate beside the force-closure one, with a confusion "
                        "count of the two (slow: about 1 s per transfer)")
    add_job_options(p)

    wsub = group(sub, "weights", help="the transferability weights of eq. (3)")
    c = command(
        wsub, "fit", cmd_weights_fit,
        help="recompute the weights by a correlation analysis over the data set",
        description=(
            "Plan grasps on every instance of every part, transfer them to the part's other "
            "instances and fit sc ~ w0 q0 + w1 q1 + w2 q2 by least squares under the signs of "
            "the measures' correlations with sc (a weight is 0 or has its correlation's sign); "
            "store the weights with their data, R^2 and bootstrap intervals. Refuses too few "
            "grasps (planner.transferability.MIN_FIT_GRASPS), a constant sc and data no "
            "measure correlates with."),
    )
    c.add_argument("--category", default="all", help="a category, or 'all' (default)")
    c.add_argument("--grasps-per-instance", type=int, default=2,
                   help=f"grasps planned on every instance (default 2, at most "
                        f"{MAX_GRASPS_PER_INSTANCE})")
    add_job_options(c)
