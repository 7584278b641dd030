"""A simulated robot that picks up novel objects, asking a PartGrasp server over HTTP only.

This is ``partgrasp demo robot`` as a robot would run it: the robot is the
pybullet scene of ``planner.robot_sim`` (a table, a Panda arm and a depth
camera; it stands in for the hardware and is the only local use of the
project's code). For each trial a novel object (data-set seed outside the
training set) is put on the table, the camera's noisy cloud is uploaded as a
binary PLY to ``POST /api/v1/transfer/upload`` (``kind=cloud``), and the arm
executes the grasp the server chose (its pre-grasp and grasp arm joints come
with the answer) by the protocol of ``planner.dynamics``: the open hand at the
grasp is checked against the true object (a collision if it reaches more than
1 mm in), then pre-grasp, approach, close, lift 10 cm, shake and hold, and the
object is held if the grasped point stayed within 2 cm of the hand::

    partgrasp templates build --category hammer     # once, if the store has none
    partgrasp keys create --role robot              # prints a key once
    partgrasp serve &
    PARTGRASP_API_KEY=pg_... python examples/robot_loop.py --category hammer --trials 5
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import urllib.error
import urllib.request
import uuid

import numpy as np

NOVEL_SEED = 1_000_003
"""Data-set seed of the novel objects; the training set uses small seeds."""


def cloud_ply(points: np.ndarray) -> bytes:
    """Binary little-endian PLY of an (N, 3) point cloud, float32 metres."""
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n")
    return head.encode("ascii") + np.ascontiguousarray(points, dtype="<f4").tobytes()


def ask_for_grasp(url: str, key: str, *, category: str, cloud: bytes, viewpoint,
                  task: str | None = None, timeout_s: float = 120.0) -> dict:
    """Upload the cloud (robot frame) to ``POST /api/v1/transfer/upload``; the JSON answer.

    Raises ``RuntimeError`` with the server's message on a 4xx/5xx answer.
    """
    meta = {"category": category, "hand": "panda", "task": task, "max_grasps": 20,
            "object": {"viewpoint": dict(zip("xyz", map(float, viewpoint), strict=True)),
                       "up": {"x": 0.0, "y": 0.0, "z": 1.0}}}
    boundary = uuid.uuid4().hex
    parts = []
    for name, value in (("request", json.dumps(meta)), ("kind", "cloud")):
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'
                     f"{value}\r\n".encode())
    parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="file"; '
                 'filename="cloud.ply"\r\nContent-Type: application/octet-stream\r\n\r\n'
                 .encode() + cloud + b"\r\n")
    parts.append(f"--{boundary}--\r\n".encode())
    request = urllib.request.Request(
        url.rstrip("/") + "/api/v1/transfer/upload", data=b"".join(parts), method="POST",
        headers={"Content-Type": f"multipart/form-data; boundary={boundary}", "X-API-Key": key})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError as exc:
        raise RuntimeError(f"server answered {exc.code}: "
                           f"{exc.read().decode(errors='replace')}") from None


def run_trial(url: str, key: str, category: str, index: int, *, seed: int = NOVEL_SEED,
              task: str | None = None) -> tuple[str, str]:
    """One pick of novel object ``index``: ``(outcome, message)``; outcome is
    ``success``, ``slipped``, ``collision`` or the server's failure (perception,
    matching, ...)."""
    from planner.dataset import generate_object
    from planner.feasibility import ArmModel, Feasibility
    from planner.geometry import matrix_from_pose
    from planner.robot_sim import RobotScene

    obj = generate_object(category, index, seed)
    rng = np.random.default_rng([seed, index, 7])
    with RobotScene() as robot, ArmModel() as arm:
        robot.add_object(obj.vertices, obj.faces, rng=rng)
        cap = robot.capture(rng)
        answer = ask_for_grasp(url, key, category=category, cloud=cloud_ply(cap.points),
                               viewpoint=cap.viewpoint, task=task)
        if answer["chosen"] is None:
            return answer["failure"], answer["message"]
        g = answer["grasps"][answer["chosen"] - 1]
        p, q = g["pose"]["position"], g["pose"]["orientation"]
        T = matrix_from_pose([p["x"], p["y"], p["z"]], [q["x"], q["y"], q["z"], q["w"]])
        plan = Feasibility(True, "", np.array(g["arm_joints"]), np.array(g["pregrasp_arm_joints"]),
                           T, 0.0)
        out = robot.execute(plan, arm)
    what = (f"{g['part']} grasp {g['rank']} (planned on the object)"
            if g["template_id"] is None else
            f"{g['part']} grasp {g['rank']} ({g.get('source', 'template')} "
            f"{g['template_id']}, T {g['transferability']:.2f})")
    if out.outcome == "collision":
        return "collision", (f"{what}: the open hand reaches {1000 * out.penetration:.1f} mm "
                             "into the object")
    if out.held:
        return "success", f"{what}: held {100 * out.lift:.1f} cm up"
    return "slipped", f"{what}: slipped {100 * out.slip:.1f} cm in the hand"


def main() -> int:
    """Run ``--trials`` picks of novel objects of ``--category`` through the REST API."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--key", default=os.environ.get("PARTGRASP_API_KEY"),
                    help="robot API key (default $PARTGRASP_API_KEY)")
    ap.add_argument("--category", default="hammer")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--task", default=None)
    ap.add_argument("--seed", type=int, default=NOVEL_SEED)
    args = ap.parse_args()
    if not args.key:
        print("give a robot key with --key or PARTGRASP_API_KEY "
              "(partgrasp keys create --role robot)", file=sys.stderr)
        return 2
    wins = 0
    for i in range(args.trials):
        outcome, message = run_trial(args.url, args.key, args.category, i, seed=args.seed,
                                     task=args.task)
        wins += outcome == "success"
        print(f"{args.category} #{i}: {outcome:<18} {message}")
    print(f"{wins}/{args.trials} picked up ({100 * wins / max(args.trials, 1):.0f}%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
