"""Hands and grasps: ``hands list|add``, ``plan``, ``render``, ``quality``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from server.commands.common import (
    Subparsers,
    UsageError,
    add_json_option,
    add_object_option,
    bounded,
    checked_name,
    command,
    group,
    open_store,
    progress_bar,
    write_json,
)
from server.limits import MAX_COUNT, MAX_ID, MAX_SEED


def cmd_hands_list(args: argparse.Namespace) -> int:
    from server import pipeline

    with open_store(args) as store:
        hands = pipeline.list_hands(store)
    for h in hands:
        print(f"{h.name:<16} {h.n_fingers} fingers, {h.n_joints} joints  {h.urdf}")
    return 0


def cmd_hands_add(args: argparse.Namespace) -> int:
    from server import pipeline

    with open_store(args) as store:
        hand = pipeline.add_hand(store, Path(args.urdf), Path(args.descriptor))
    print(f"registered hand {hand.name!r} ({hand.n_fingers} fingers)")
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from server import pipeline

    bounded(args.grasps, "--grasps", 1, MAX_COUNT)
    bounded(args.seed, "--seed", 0, MAX_SEED)
    checked_name(args.part, "--part", "part name")
    checked_name(args.hand, "--hand", "hand name")
    with open_store(args) as store:
        obj = pipeline.resolve_object(store, args.object)
        update, close = progress_bar(args.grasps, f"planning {obj.name}/{args.part}")
        try:
            report = pipeline.plan_part(
                store, obj.id, args.part, args.hand, n_grasps=args.grasps, seed=args.seed,
                progress=update,
            )
        finally:
            close()
    if args.json:
        write_json(args.json, report)
    stats = report["stats"]
    print(
        f"{len(report['grasps'])} stable grasps from {stats['candidates']} candidates "
        f"({stats['success_rate']:.0%}) on {obj.name}/{args.part} with {args.hand}"
    )
    print("rejected: " + ", ".join(f"{k} {n}" for k, n in stats["rejections"].items()))
    for g in report["grasps"][:10]:
        print(f"  grasp {g['id']}: epsilon {g['epsilon']:.4f}  contacts {g['n_contacts']}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from server import pipeline

    bounded(args.grasp, "--grasp", 1, MAX_ID)
    with open_store(args) as store:
        path = pipeline.render_grasp(
            store, pipeline.resolve_object(store, args.object).id, args.grasp, Path(args.png),
            width=args.width, height=args.height,
        )
    print(f"wrote {path}")
    return 0


def cmd_quality(args: argparse.Namespace) -> int:
    from planner import quality

    try:
        data = json.loads(Path(args.contacts).read_text())
    except FileNotFoundError:
        raise UsageError(f"no such file: {args.contacts}") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{args.contacts} is not valid JSON: {exc}") from None
    q = quality.quality_from_json(data, mu=args.mu, edges=args.edges)
    print(json.dumps({"epsilon": q.epsilon, "force_closure": q.force_closure,
                      "n_contacts": q.n_contacts, "volume": q.volume}))
    return 0


def add_parsers(sub: Subparsers) -> None:
    """``hands list|add``, ``plan``, ``render``, ``quality``."""
    hsub = group(sub, "hands", help="list or register robot hands")
    command(hsub, "list", cmd_hands_list, help="the registered hands")
    c = command(hsub, "add", cmd_hands_add,
                help="register a hand from a URDF and a descriptor JSON")
    c.add_argument("urdf", metavar="URDF")
    c.add_argument("--descriptor", required=True, metavar="FILE", help="hand descriptor JSON")

    p = command(sub, "plan", cmd_plan, help="plan grasps on a labelled part of a stored object")
    add_object_option(p)
    p.add_argument("--part", required=True, metavar="NAME", help="part name, e.g. handle")
    p.add_argument("--hand", required=True, metavar="HAND", help="hand name (see hands list)")
    p.add_argument("--grasps", type=int, required=True, metavar="N",
                   help=f"stable grasps wanted (at most {MAX_COUNT})")
    p.add_argument("--seed", type=int, default=0, help="planning seed (default 0)")
    add_json_option(p, help="write the grasps and statistics as JSON")

    p = command(sub, "render", cmd_render, help="draw a stored grasp on its object as a PNG")
    add_object_option(p)
    p.add_argument("--grasp", required=True, type=int, metavar="ID", help="grasp id")
    p.add_argument("--png", required=True, metavar="OUT", help="output PNG")
    p.add_argument("--width", type=int, default=800)
    p.add_argument("--height", type=int, default=600)

    p = command(
        sub, "quality", cmd_quality, help="epsilon and force closure of given contacts",
        description=(
            "Ferrari-Canny epsilon (distance from the wrench-space origin to the hull) for "
            "contacts in a JSON file: points, outward normals, center_of_mass, radius."
        ),
    )
    p.add_argument("--contacts", required=True, metavar="FILE.json")
    p.add_argument("--mu", type=float, default=None, help="friction coefficient")
    p.add_argument("--edges", type=int, default=None,
                   help="friction cone edges (3 to 16, default 8)")
