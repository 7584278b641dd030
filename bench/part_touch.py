"""Which part do a store's grasps and templates touch?

    python -m bench.part_touch --home DIR [--hand panda] [--categories mug hammer ...]

Two counts, read from a store (e.g. a copy of the demo's):

1. stored planned grasps whose contacts lie mostly on a part other than the one
   they are stored for (:func:`planner.contacts.part_touch` of the stored
   contacts against the part's faces of the grasp's segmentation);
2. stored templates, each transferred to every instance of its part (the
   stored labels, as the demo builds them): the mean part touch, and on how many
   instances the closed hand lands mostly off the part.

It reads the store and writes nothing. Stored measures are not trusted: the
part touch of every template is measured again by transferring it.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

from db import NotFound, Store
from planner.contacts import part_touch, touches_part
from planner.transfer import SimCache, transfer_outcomes
from server import pipeline
from server.templates import load_instances


def grasps_off_part(store: Store, hand: str) -> tuple[int, int, dict[str, int]]:
    """``(off, total, off per category/part)`` of the stored planned grasps of ``hand``."""
    off, total, per = 0, 0, {}
    meshes: dict[int, trimesh.Trimesh] = {}
    for g in store.list_grasps(hand=hand):
        obj = store.get_object(g.object_id)
        try:
            faces, seg, _ = pipeline.part_faces(store, g.object_id, g.part_name)
        except NotFound:
            continue
        if seg.id != g.segmentation_id or g.T_object_part is None:
            continue  # planned on an older segmentation: its part faces are gone
        if g.object_id not in meshes:
            meshes[g.object_id] = trimesh.Trimesh(*store.object_mesh(g.object_id), process=False)
        T = g.T_object_part
        points = g.contact_points @ T[:3, :3].T + T[:3, 3]
        total += 1
        if not touches_part(part_touch(points, meshes[g.object_id], faces)):
            off += 1
            key = f"{obj.category}/{g.part_name}"
            per[key] = per.get(key, 0) + 1
    return off, total, per


def templates_off_part(store: Store, hand_name: str, categories: list[str]) -> list[dict]:
    """Per stored template: category, part, id, mean part touch, instances landed off part."""
    hand = pipeline.load_hand(store, hand_name)
    out = []
    for cat in categories:
        parts = load_instances(store, cat, labels="stored")
        with SimCache() as sims:
            for part, inst in parts.items():
                names = [i.name for i in inst]
                for t in store.query_templates(category=cat, part=part, hand=hand_name,
                                               limit=10_000):
                    o = transfer_outcomes(t.T_part_tcp, inst, hand, sims=sims)
                    touched = o.contacts[0] > 0
                    mean = float(o.part_touch[0][touched].mean()) if touched.any() else 0.0
                    landed_off = int((touched & ~o.on_part[0]).sum())
                    out.append({"category": cat, "part": part, "id": t.id, "mean": mean,
                                "off": landed_off, "touched": int(touched.sum()),
                                "instances": len(names)})
    return out


def main() -> None:
    """Print both counts for the store at ``--home``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--home", required=True, help="the store's folder (PARTGRASP_HOME)")
    ap.add_argument("--hand", default="panda")
    ap.add_argument("--categories", nargs="+",
                    default=["hammer", "screwdriver", "flashlight", "spray_bottle", "mug"])
    args = ap.parse_args()
    with Store(f"{args.home}/partgrasp.sqlite") as store:
        t0 = time.perf_counter()
        off, total, per = grasps_off_part(store, args.hand)
        print(f"planned grasps touching mostly another part: {off} of {total} {per} "
              f"({time.perf_counter() - t0:.1f} s)")
        t0 = time.perf_counter()
        rows = templates_off_part(store, args.hand, args.categories)
    print(f"templates transferred to every instance of their part "
          f"({time.perf_counter() - t0:.1f} s):")
    print("| category | part | templates | mean part touch | off the part (mean < 0.5) "
          "| worst: instances landed off the part |")
    print("|---|---|---:|---:|---:|---|")
    for key in sorted({(r["category"], r["part"]) for r in rows}):
        rs = [r for r in rows if (r["category"], r["part"]) == key]
        worst = max(rs, key=lambda r: r["off"])
        print(f"| {key[0]} | {key[1]} | {len(rs)} | {np.mean([r['mean'] for r in rs]):.2f} | "
              f"{sum(1 for r in rs if not touches_part(r['mean']))} | "
              f"template {worst['id']}: {worst['off']} of {worst['touched']} touched |")


if __name__ == "__main__":
    main()
