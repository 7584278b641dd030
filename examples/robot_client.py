"""Ask a running PartGrasp server for grasps on a novel object, over HTTP only.

A robot that has perceived an object of a known category (here: a hammer it
has never seen) sends the object's mesh, in the object's canonical frame, and
the object's pose in the robot's frame to ``POST /api/v1/transfer``; it gets
back ranked grasps in its own frame (position in metres, orientation as a
quaternion x, y, z, w, as ROS messages have them), each verified on the mesh it
sent, with the template's transferability T, the part, the finger joint values,
the template id and where the grasp came from (a template, a template adapted on
the object, or a grasp planned on it: then without template and T).

Without ``--mesh`` a novel instance is generated with ``planner.dataset`` and a
seed outside the training set; that stands in for the robot's perception and
is the only local use of the project's code. Everything else is HTTP (the
standard library's ``urllib``)::

    partgrasp keys create --role robot              # prints a key once
    PARTGRASP_API_KEY=pg_... python examples/robot_client.py --url http://127.0.0.1:8000
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import os
import sys
import urllib.error
import urllib.request

NOVEL_SEED = 1_000_003
"""Seed of the generated object; the data set uses small seeds."""


def novel_mesh(category: str, seed: int = NOVEL_SEED) -> bytes:
    """A binary PLY of a generated instance of ``category`` (canonical frame, metres)."""
    from planner import dataset
    from planner.mesh_io import mesh_to_ply_bytes

    (obj,) = dataset.generate_dataset({category: 1}, seed=seed)
    return mesh_to_ply_bytes(obj.vertices, obj.faces)


def ask_for_grasps(url: str, key: str, *, category: str, mesh: bytes, mesh_format: str = "ply",
                   position=(0.6, 0.0, 0.1), yaw_deg: float = 30.0, task: str | None = None,
                   hand: str = "panda", max_grasps: int = 5, include_unverified: bool = False,
                   timeout_s: float = 120.0) -> dict:
    """``POST /api/v1/transfer`` and return the decoded JSON answer.

    The object stands at ``position`` (metres, robot frame), turned ``yaw_deg``
    about the robot's z axis. Raises ``RuntimeError`` with the server's
    message on a 4xx/5xx answer.
    """
    half = math.radians(yaw_deg) / 2
    body = {
        "category": category, "hand": hand, "task": task, "max_grasps": max_grasps,
        "include_unverified": include_unverified,
        "object": {"kind": "mesh", "format": mesh_format,
                   "data_base64": base64.b64encode(mesh).decode("ascii")},
        "pose": {"position": dict(zip("xyz", map(float, position), strict=True)),
                 "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}},
    }
    request = urllib.request.Request(
        url.rstrip("/") + "/api/v1/transfer", data=json.dumps(body).encode(), method="POST",
        headers={"Content-Type": "application/json", "X-API-Key": key})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError as exc:
        detail = exc.read().decode(errors="replace")
        raise RuntimeError(f"server answered {exc.code}: {detail}") from None


def format_grasps(answer: dict) -> str:
    """The answer as a table, one grasp a line, best first."""
    lines = [f"{len(answer['grasps'])} grasps for a {answer['category']} "
             f"({answer['hand']}, task {answer['task'] or 'any'}), robot frame:"]
    if answer["unmatched_parts"]:
        lines.append(f"  parts not found on the object: {', '.join(answer['unmatched_parts'])}")
    for e in answer["excluded_parts"]:
        lines.append(f"  part {e['part']} left out: {e['reason']}")
    for e in answer.get("too_wide_parts", []):
        lines.append(f"  part {e['part']}: {e['reason']}")
    lines.append(f"  {'#':>2} {'template':>8} {'source':<8} {'part':<10} {'T':>6}  "
                 f"{'position (m)':<26} {'orientation (x y z w)':<30} {'joints':<11} verified")
    for g in answer["grasps"]:
        p, q = g["pose"]["position"], g["pose"]["orientation"]
        pos = " ".join(f"{p[k]:+.3f}" for k in "xyz")
        ori = " ".join(f"{q[k]:+.3f}" for k in "xyzw")
        joints = " ".join(f"{v:.3f}" for v in g["joints"])
        tid = "-" if g["template_id"] is None else g["template_id"]
        t = "-" if g["transferability"] is None else f"{g['transferability']:.3f}"
        check = g.get("verification") or {}
        ok = "yes" if g.get("verified") else check.get("reason") or "-"
        lines.append(f"  {g['rank']:>2} {tid:>8} {g.get('source', 'template'):<8} "
                     f"{g['part']:<10} {t:>6}  {pos:<26} {ori:<30} {joints:<11} {ok}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Parse the options, ask the server, print the grasps."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the server's address")
    p.add_argument("--key", default=os.environ.get("PARTGRASP_API_KEY"),
                   help="robot API key (default: $PARTGRASP_API_KEY)")
    p.add_argument("--category", default="hammer")
    p.add_argument("--mesh", help="mesh file of the perceived object (default: a novel one)")
    p.add_argument("--task", default=None, help="e.g. handover or use")
    p.add_argument("--hand", default="panda")
    p.add_argument("--max-grasps", type=int, default=5)
    p.add_argument("--include-unverified", action="store_true",
                   help="also list the grasps that fail on the object, with the reason")
    args = p.parse_args(argv)
    if not args.key:
        p.error("give --key or set PARTGRASP_API_KEY (partgrasp keys create --role robot)")
    if args.mesh:
        with open(args.mesh, "rb") as f:
            mesh, fmt = f.read(), args.mesh.rsplit(".", 1)[-1].lower()
    else:
        mesh, fmt = novel_mesh(args.category), "ply"
    try:
        answer = ask_for_grasps(args.url, args.key, category=args.category, mesh=mesh,
                                mesh_format=fmt, task=args.task, hand=args.hand,
                                max_grasps=args.max_grasps,
                                include_unverified=args.include_unverified)
    except (RuntimeError, urllib.error.URLError) as exc:
        print(f"robot_client: {exc}", file=sys.stderr)
        return 1
    print(format_grasps(answer))
    return 0


if __name__ == "__main__":
    sys.exit(main())
