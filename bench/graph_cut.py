"""The default mode's two-level graph cut against a converged expansion on all faces.

    python bench/graph_cut.py [--seed 0] [--count N] [--min-faces 6000] [--against-gco]

For every object of the generated data set (``planner.dataset``) it segments the
mesh in the default mode and, on the same data and edge costs, also runs
``alpha_expansion`` (converged, on every face). It prints per object and
in total the energy ``sum_i U[i, l_i] + sum_(i,j) w_ij [l_i != l_j]`` of both
labellings, the share of faces with the same label and both solvers' times.
``--min-faces`` raises the subdivision target (e.g. 50000) to compare on
finer triangulations of the same shapes.

``--against-gco`` instead compares the project's alpha expansion
(:mod:`planner.graph_cut`, SciPy's max-flow) with gco's, the solver it replaced,
on every graph cut the segmentations make: energies, labels and times. gco is
not a dependency (GCO v3.0 is licensed for research use only): install it by
hand for the comparison, ``pip install gco-wrapper==3.0.9``.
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
    ap.add_argument("--against-gco", action="store_true",
                    help="compare planner.graph_cut with gco (needs gco-wrapper installed)")
    a = ap.parse_args()
    if a.against_gco:
        return against_gco(a)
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


def gco_expansion(unary: np.ndarray, edges: np.ndarray, w: np.ndarray,
                  init: np.ndarray) -> np.ndarray:
    """gco's converged Potts alpha expansion on int32 terms (largest term 2^18)."""
    import gco

    f, k = unary.shape
    top = max(float(unary.max()), float(w.max()) if len(w) else 0.0)
    scale = (1 << 18) / max(top, 1e-300)
    order = np.argsort(-np.bincount(init, minlength=k), kind="stable")
    rank = np.empty(k, dtype=np.int64)
    rank[order] = np.arange(k)
    start = rank[init]
    g = gco.GCO()
    g.create_general_graph(f, k, False)
    try:
        g.set_data_cost(np.ascontiguousarray(np.rint(unary[:, order] * scale), dtype=np.intc))
        if len(edges):
            g.set_all_neighbors(edges[:, 0].astype(np.intc), edges[:, 1].astype(np.intc),
                                np.ascontiguousarray(np.rint(w * scale), dtype=np.intc))
        g.set_smooth_cost((1 - np.eye(k)).astype(np.intc))
        for i in np.flatnonzero(start != 0):
            g.init_label_at_site(int(i), int(start[i]))
        g.expansion(-1)
        return order[np.asarray(g.get_labels(), dtype=np.int64)]
    finally:
        g.destroy_graph()


def against_gco(a) -> None:
    """Every alpha expansion of the data set's segmentations, ours against gco's."""
    try:
        import gco  # noqa: F401
    except ImportError:
        sys.exit("--against-gco needs gco: pip install gco-wrapper==3.0.9 (research-use licence; "
                 "not a PartGrasp dependency)")
    counts = None if a.count is None else {c: a.count for c in categories.CATEGORIES}
    objs = dataset.generate_dataset(counts, seed=a.seed)
    ours = seg.alpha_expansion
    rows = []

    def both(unary, edges, w, init, tol=seg.TOL):
        init = np.asarray(init, dtype=np.int64)
        t = time.perf_counter()
        lab = ours(unary, edges, w, init, tol)
        t_ours = time.perf_counter() - t
        t = time.perf_counter()
        ref = gco_expansion(unary, np.asarray(edges), np.asarray(w, dtype=np.float64), init)
        t_gco = time.perf_counter() - t
        rows.append((energy(unary, edges, w, lab), energy(unary, edges, w, ref),
                     float(np.mean(lab == ref)), t_ours, t_gco))
        return lab

    seg.alpha_expansion = both
    try:
        for o in objs:
            seg.segment_mesh(o.vertices, o.faces, seg.SegmentationParams(min_faces=a.min_faces))
    finally:
        seg.alpha_expansion = ours
    r = np.array(rows)
    rel = r[:, 0] / r[:, 1] - 1
    print(f"{len(objs)} objects (seed {a.seed}), {len(r)} graph cuts: energy ours vs gco: "
          f"equal (1e-9) on {np.count_nonzero(np.abs(rel) <= 1e-9)}, lower on "
          f"{np.count_nonzero(rel < -1e-9)}, higher on {np.count_nonzero(rel > 1e-9)} "
          f"(worst {rel.max():+.4%}); same labels {r[:, 2].mean():.2%} (min {r[:, 2].min():.2%}); "
          f"time {r[:, 3].sum():.3f} s vs gco {r[:, 4].sum():.3f} s "
          f"({r[:, 3].sum() / r[:, 4].sum():.2f}x)")


if __name__ == "__main__":
    main()
