"""``demo`` (the offline pipeline, then the servers) and ``demo robot`` (the online phase)."""

from __future__ import annotations

import argparse

from server.commands.common import (
    Subparsers,
    UsageError,
    add_json_option,
    bounded,
    checked_category,
    checked_name,
    command,
    open_store,
    progress_bar,
    write_json,
)
from server.commands.serve import add_serve_options, cmd_serve
from server.limits import MAX_PER_PART, MAX_SEED


def cmd_demo(args: argparse.Namespace) -> int:
    from server import pipeline

    if not 1 <= args.grasps <= 100:
        raise UsageError("--grasps must be between 1 and 100")
    checked_name(args.hand, "--hand", "hand name")
    with open_store(args) as store:
        print(f"store: {store.path}")
        summary = pipeline.run_demo(
            store, hand=args.hand, grasps_per_part=args.grasps, progress=progress_bar,
            say=print,
        )
    print(f"{'category':<13} {'objects':>7} {'segmented':>9} {'segments':>8} {'parts':>5} "
          f"{'grasps':>6} {'templates':>9} {'review':>6}")
    for name, row in summary.items():
        print(f"{name:<13} {row['objects']:>7} {row['segmented']:>9} {row['segments']:>8} "
              f"{row['parts']:>5} {row['grasps']:>6} {row['templates']:>9} "
              f"{row['needs_review']:>6}")
    review = sum(row["needs_review"] for row in summary.values())
    if review:
        print(f"{review} object(s) need review (a category part is not named): skipped by "
              "template builds and part statistics; see: partgrasp objects list")
    if args.no_serve:
        return 0
    print("the REST API and the UI need a key: partgrasp keys create --role tutor "
          "(or robot, admin)")
    return cmd_serve(args)


def cmd_demo_robot(args: argparse.Namespace) -> int:
    import time

    from server import online, pipeline

    if not 1 <= args.trials <= 1000:
        raise UsageError("--trials must be between 1 and 1000")
    for c in args.category:
        checked_category(c)
    checked_name(args.task, "--task", "task name")
    bounded(args.per_part, "--per-part", 1, MAX_PER_PART)
    if args.seed is not None:
        bounded(args.seed, "--seed", 0, MAX_SEED)
    viewer = None
    if args.gui_port is not None:
        if not 0 <= args.gui_port <= 65535:
            raise UsageError("--gui-port must be between 0 and 65535 (0 = any free port)")
        viewer = trial_viewer(args.gui_host, args.gui_port)
        print(f"trials are shown at http://{args.gui_host}:{viewer.get_port()}")
    results = []
    with open_store(args) as store:
        hand = pipeline.load_hand(store, "panda")
        seed = online.novel_seed(store) if args.seed is None else args.seed
        used = {o.params.get("dataset_seed") for o in store.list_objects()
                if isinstance(o.params, dict)}
        if seed in used:
            raise UsageError(f"--seed {seed} is the seed of stored (training) objects")
        print(f"novel objects: data-set seed {seed} (training objects use {sorted(used)})")
        for cat in args.category:
            n = online.ensure_templates(store, cat, "panda", per_part=args.per_part, say=print)
            print(f"{cat}: {n} templates")

            def show(scene, cap, res):
                if viewer is not None:
                    online.show_trial(viewer, cap, res, hand=hand)

            for i in range(args.trials):
                r = online.run_trial(store, cat, i, dataset_seed=seed, task=args.task,
                                     on_result=show, verify=not args.no_verify)
                results.append(r)
                err = ("" if r.frame_error is None
                       else f", part frame off {100 * r.frame_error:.1f} cm")
                print(f"  {cat} #{i:<3} {r.outcome:<18} {r.message}"
                      + (f" (part {r.part}, rank {r.rank}, {r.source}{err})" if r.part else ""))
    summary = online.summarize_trials(results)
    print(f"{'category':<13} {'trials':>6} {'success':>8} {'rate':>6} {'percept.':>8} "
          f"{'matching':>8} {'no tmpl':>7} {'no verif.':>9} {'no feas.':>8} {'slipped':>7} "
          f"{'collision':>9}")
    for cat, row in summary.items():
        print(f"{cat:<13} {row['trials']:>6} {row['success']:>8} {row['success_rate']:>6.0%} "
              f"{row['perception']:>8} {row['matching']:>8} {row['no_templates']:>7} "
              f"{row['no_verified_grasp']:>9} {row['no_feasible_grasp']:>8} {row['slipped']:>7} "
              f"{row['collision']:>9}")
    if args.json:
        write_json(args.json, {"seed": seed, "summary": summary, "trials": [
            {"category": r.category, "index": r.index, "outcome": r.outcome,
             "message": r.message, "part": r.part, "rank": r.rank, "lift": r.lift,
             "frame_error": r.frame_error, "seconds": r.seconds, "source": r.source,
             "template_id": r.template_id,
             **_execution_fields(r.execution)} for r in results]})
    if viewer is not None:
        print("serving the last trial; Ctrl-C to stop")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def trial_viewer(host: str, port: int):
    """The viser server that shows the robot trials, on ``host:port`` (default loopback).

    It shows simulated trials only and has no controls; share-URL requests are ignored.
    """
    import viser

    from annotator.gate import drop_share_requests

    viewer = viser.ViserServer(host=host, port=port)
    drop_share_requests(viewer)
    viewer.initial_camera.position = (1.0, 0.45, 0.45)  # behind the depth camera
    viewer.initial_camera.look_at = (0.55, 0.0, 0.03)  # the table's object region
    return viewer


def _execution_fields(execution) -> dict:
    """``penetration`` (m), ``slip`` (m), ``rotation`` (rad) and ``contacts`` of an
    executed grasp (:class:`planner.dynamics.GraspTrial`); None when none was executed."""
    if execution is None:
        return dict.fromkeys(("penetration", "slip", "rotation", "contacts"))
    d = execution.to_json_dict()
    return {k: d[k] for k in ("penetration", "slip", "rotation", "contacts")}


def add_parsers(sub: Subparsers) -> None:
    """``demo`` and its optional action ``robot``."""
    p = command(
        sub, "demo", cmd_demo, help="run the whole offline pipeline on the generated data set",
        description=(
            "Generate the data set into the store if it is empty, segment every object and "
            "label its parts with the category defaults, plan grasps for every part, fit the "
            "transferability weights over all categories if none are stored, build every "
            "category's templates, then serve the REST API and the UI (see --no-serve)."
        ),
    )
    p.add_argument("--hand", default="panda", help="hand to plan with (default: panda)")
    p.add_argument("--grasps", type=int, default=5, help="stable grasps per part (default 5)")
    add_serve_options(p)
    p.add_argument("--no-serve", action="store_true",
                   help="run the offline steps only, do not start the servers")
    dsub = p.add_subparsers(dest="demo_action", metavar="ACTION", required=False)
    c = command(
        dsub, "robot", cmd_demo_robot,
        help="simulated robot: pick novel objects from a noisy depth cloud",
        description=(
            "The online phase in pybullet: a novel object of the category (generated with a "
            "data-set seed no stored object has) is dropped on a table, a depth camera gives a "
            "noisy partial cloud, perception and part matching find its parts, the templates "
            "of the wanted parts are verified in order of T on the primitives fitted to the "
            "object's segments (open hand and approach free, fingers closed to contact, "
            "contacts on the part, force closure; failing templates adapted, else grasps "
            "planned on the object), the verified ones checked for Panda IK and collisions, and "
            "the arm executes the first feasible one by the protocol of planner.dynamics: the "
            "open hand at the grasp is checked against the true object mesh (deeper than 1 mm: "
            "collision), then pre-grasp, approach, close, a 10 cm lift, a shake and a hold. "
            "A trial succeeds if the grasped point stayed within 2 cm of the hand. Builds "
            "the category's templates first if the store has none."
        ),
    )
    c.add_argument("--category", action="append", required=True, metavar="CATEGORY",
                   help="category to test (repeatable)")
    c.add_argument("--trials", type=int, default=20, help="novel objects per category (20)")
    c.add_argument("--task", default=None, help="task that selects the parts (default: any)")
    c.add_argument("--seed", type=int, default=None,
                   help="data-set seed of the novel objects (default: one not in the store)")
    c.add_argument("--per-part", type=int, default=30,
                   help="template candidates per part if templates must be built (30)")
    c.add_argument("--no-verify", action="store_true",
                   help="choose by T and the arm's check alone, without verifying grasps on "
                        "the object (as before verification; for comparison)")
    c.add_argument("--gui-port", type=int, default=None, metavar="P",
                   help="show each trial in the browser (viser) on this port")
    c.add_argument("--gui-host", default="127.0.0.1", metavar="H",
                   help="interface the trial viewer binds (default 127.0.0.1)")
    add_json_option(c, help="write every trial as JSON", metavar="FILE")
