"""SDF segmentation and part mapping against the generated data set's ground-truth parts.

    python bench/segmentation_gt.py [--seed 0] [--count N] [--first I] [--cgal-compatible]
                                    [--clusters K] [--smoothing L] [--reference-faces N]
                                    [--sdf-only]

For every object of the default data set (``planner.dataset``, 68 objects;
``--count`` objects per category instead, from index ``--first`` on) it
segments the mesh, splits and names the segments with the category's part
zones (``planner.part_naming``; ``--sdf-only``: the SDF segments as they
are, named by majority with ``planner.part_mapping``) and measures, per
category:

- **Rand index** between segments and ground-truth parts (per face),
- **clean parts**: share of ground-truth parts covered only by segments that
  lie inside them: at least 95% of the part's area lies in segments with at
  least 95% of their own area inside the part (over-segmentation into pieces
  is fine, a segment spanning two parts is the failure counted),
- **spanning**: segments with less than 95% of their area in any one part,
  per object,
- **mapping accuracy**: area share whose mapped part name equals the ground
  truth (unmapped segments count as wrong), mean and the share of objects
  with at least 90%,
- **all parts named**: objects on which every part of the category is named
  (the others are marked for review),
- segments per object and seconds per object (segmentation only).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from planner import categories, dataset  # noqa: E402
from planner import part_mapping as pm  # noqa: E402
from planner import part_naming as pn  # noqa: E402
from planner import segmentation as seg  # noqa: E402

PURE = 0.95
"""A segment lies inside a part when this share of its area does; a part is clean when
this share of its area lies in such segments."""


def face_area(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def evaluate(o, s, mapping) -> dict:
    """Metrics of one object's segmentation ``s`` and part mapping against its ground truth."""
    from sklearn.metrics import rand_score

    a = face_area(o.vertices, o.faces)
    gt = o.face_part
    n_parts = len(o.part_names)
    _, sid = np.unique(s.segment, return_inverse=True)
    n_seg = int(sid.max()) + 1
    # overlap[s, p]: area of segment s inside part p
    overlap = np.zeros((n_seg, n_parts))
    np.add.at(overlap, (sid, gt), a)
    seg_area = overlap.sum(axis=1)
    inside = overlap / np.maximum(seg_area, 1e-300)[:, None]
    pure = inside >= PURE  # (n_seg, n_parts)
    part_area = overlap.sum(axis=0)
    clean = (overlap * pure).sum(axis=0) / np.maximum(part_area, 1e-300) >= PURE
    idx = {p: i for i, p in enumerate(o.part_names)}
    lab = np.array([-1 if mapping[int(x)] is None else idx[mapping[int(x)]] for x in s.segment])
    return dict(
        rand=float(rand_score(gt, s.segment)),
        clean_parts=int(clean.sum()),
        n_parts=n_parts,
        spanning=int(np.count_nonzero(~pure.any(axis=1))),
        mapping=float(a[lab == gt].sum() / a.sum()),
        unmapped=float(a[lab < 0].sum() / a.sum()),
        n_segments=int(s.n_segments),
        complete=int(all(p in mapping.values() for p in o.part_names)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="data-set seed")
    ap.add_argument("--count", type=int, default=None, help="objects per category")
    ap.add_argument("--first", type=int, default=0,
                    help="index of the first object per category (with --count)")
    ap.add_argument("--sdf-only", action="store_true",
                    help="no category split: the SDF segments named by majority")
    ap.add_argument("--cgal-compatible", action="store_true")
    ap.add_argument("--clusters", type=int, default=5)
    ap.add_argument("--smoothing", type=float, default=0.26)
    ap.add_argument(
        "--reference-faces", type=int, default=seg.SegmentationParams().reference_faces,
        help="default mode: face count of the reference mesh its weights are relative to",
    )
    ap.add_argument("--verbose", action="store_true", help="one line per object")
    a = ap.parse_args()
    if a.count is None:
        objs = dataset.generate_dataset(None, seed=a.seed)
    else:
        objs = [dataset.generate_object(c, i, a.seed) for c in categories.CATEGORIES
                for i in range(a.first, a.first + a.count)]
    params = seg.SegmentationParams(
        clusters=a.clusters, smoothing=a.smoothing, cgal_compatible=a.cgal_compatible,
        reference_faces=a.reference_faces,
    )
    rows: dict[str, list[dict]] = {}
    for o in objs:
        t = time.perf_counter()
        s = seg.segment_mesh(o.vertices, o.faces, params)
        dt = time.perf_counter() - t
        if a.sdf_only:
            mapping = pm.map_segments_to_parts(o.vertices, o.faces, s, o.category)
        else:
            naming = pn.name_parts(o.vertices, o.faces, s, o.category)
            s = replace(s, segment=naming.segment, n_segments=naming.n_segments)
            mapping = naming.part_of_segment
        r = evaluate(o, s, mapping) | dict(time=dt, faces=len(o.faces))
        rows.setdefault(o.category, []).append(r)
        if a.verbose:
            print(
                f"{o.name:18s} {len(o.faces):6d} faces  {r['n_segments']:2d} segments  "
                f"Rand {r['rand']:.3f}  clean {r['clean_parts']}/{r['n_parts']}  "
                f"spanning {r['spanning']}  mapping {r['mapping']:.3f}  "
                f"{'all parts' if r['complete'] else 'REVIEW   '}  {dt:.2f} s",
                flush=True,
            )
    mode = "cgal-compatible" if a.cgal_compatible else "default (weighted)"
    head = (
        "| category | objects | segments / object | Rand index | clean GT parts "
        "| spanning segments / object | mapping accuracy (area) | objects mapped >= 90% "
        "| all parts named | s / object |"
    )
    ref = "" if a.cgal_compatible else f", reference_faces={a.reference_faces}"
    naming = "SDF segments only" if a.sdf_only else "category split"
    print(f"\nseed {a.seed}, {mode} mode, k={a.clusters}, lambda={a.smoothing}{ref}, "
          f"{naming}\n")
    print(head)
    print("|" + "---|" * 10)
    every = [r for rs in rows.values() for r in rs]
    for name, rs in [*rows.items(), ("all", every)]:
        m = {k: np.array([r[k] for r in rs]) for k in rs[0]}
        print(
            f"| {name} | {len(rs)} | {m['n_segments'].mean():.1f} | {m['rand'].mean():.3f} "
            f"| {m['clean_parts'].sum()}/{m['n_parts'].sum()} "
            f"({m['clean_parts'].sum() / m['n_parts'].sum():.0%}) "
            f"| {m['spanning'].mean():.2f} | {m['mapping'].mean():.3f} "
            f"| {np.count_nonzero(m['mapping'] >= 0.9)}/{len(rs)} "
            f"| {m['complete'].sum()}/{len(rs)} | {m['time'].mean():.2f} |"
        )


if __name__ == "__main__":
    main()
