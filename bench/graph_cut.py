"""The default mode's two-level graph cut against gco's converged expansion on all faces.

    python bench/graph_cut.py [--seed 0] [--count N] [--min-faces 6000]

For every object of the generated data set (``planner.dataset``) it segments the
mesh in the default mode and, on the same data and edge costs, also runs
``alpha_expansion`` (gco, converged, on every face). It prints per object and
in total the energy ``sum_i U[i, l_i] + sum_(i,j) w_ij [l_i != l_j]`` of both
labellings, the share of faces with the same label and both solvers' times.
``--min-faces`` raises the subdivision target (e.g. 50000) to compare on
finer triangulations of the same shapes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from planner import categories, dataset  # noqa: E402
from planner import segmentation as seg  # noqa: E402


def energy(unary: np.ndarray, edges: np.ndarray, w: np.ndarray, lab: np.ndarray) -> float:
    """Potts energy of ``lab`` (F,) under data costs (F, k) and edge weights (E,)."""
    cut = w[lab[edges[:, 0]] != lab[edges[:, 1]]].sum()
    return float(unary[np.arange(len(lab)), lab].sum() + cut)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--count", type=int, default=None, help="objects per category")
    ap.add_argument("--min-faces", type=int, default=seg.SegmentationParams().min_faces)
    a = ap.parse_args()
    counts = None if a.count is None else {c: a.count for c in categories.CATEGORIES}
    objs = dataset.generate_dataset(counts, seed=a.seed)
    params = seg.SegmentationParams(min_faces=a.min_faces)
    two_level = seg.alpha_expansion_two_level
    rows = []

    def both(unary, edges, w, **kw):
        t = time.perf_counter()
        lab = two_level(unary, edges, w, **kw)
        t_two = time.perf_counter() - t
        t = time.perf_counter()
        full = seg.alpha_expansion(unary, edges, w, np.argmax(-unary, axis=1))
        t_full = time.perf_counter() - t
        rows.append(
            dict(
                faces=len(unary),
                e_two=energy(unary, edges, w, lab),
                e_full=energy(unary, edges, w, full),
                same=float(np.mean(lab == full)),
                t_two=t_two,
                t_full=t_full,
            )
        )
        return lab

    seg.alpha_expansion_two_level = both
    try:
        for o in objs:
            seg.segment_mesh(o.vertices, o.faces, params)
            r = rows[-1] if rows and rows[-1].get("name") is None else None
            if r is None:  # below coarse_min_faces: gco on all faces, nothing to compare
                print(f"{o.name:18s} {len(o.faces):6d} faces: single-level graph cut")
                continue
            r["name"] = o.name
            print(
                f"{o.name:18s} {r['faces']:6d} faces  energy two-level {r['e_two']:10.2f}  "
                f"all faces {r['e_full']:10.2f}  ({r['e_two'] / r['e_full'] - 1:+.3%})  "
                f"same labels {r['same']:6.1%}  time {r['t_two']:.3f} s vs {r['t_full']:.3f} s",
                flush=True,
            )
    finally:
        seg.alpha_expansion_two_level = two_level
    m = {k: np.array([r[k] for r in rows]) for k in ("e_two", "e_full", "same", "t_two", "t_full")}
    rel = m["e_two"] / m["e_full"] - 1
    print(
        f"\n{len(rows)} objects (seed {a.seed}, min_faces {a.min_faces}): energy two-level vs all "
        f"faces: mean {rel.mean():+.3%}, worst {rel.max():+.3%}, lower on "
        f"{np.count_nonzero(rel < -1e-9)}, equal on {np.count_nonzero(np.abs(rel) <= 1e-9)}, "
        f"higher on {np.count_nonzero(rel > 1e-9)}; same labels {m['same'].mean():.2%}; "
        f"graph cut {m['t_two'].sum():.2f} s vs {m['t_full'].sum():.2f} s"
    )


if __name__ == "__main__":
    main()
