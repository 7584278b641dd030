"""Why CGAL's default segmentation stops early: graph-cut energies, CGAL vs the project.

    python bench/cgal_energy.py [--faces 10000 50000]

Builds ``bench/cgal_ref/cgal_partition_dump.cpp`` (CGAL's ``partition()`` step by step,
with every intermediate written out) and runs it on the reference hammers
(``bench/cgal_ref/hammer.py``).
With CGAL's own data and edge costs it prints the energy
``sum_i U[i, l_i] + sum_(i,j) w_ij [l_i != l_j]`` of

- the initial labelling (most likely mixture component),
- CGAL's result with its default MaxFlow back-end (what cgal-ref returns),
- CGAL's result with its boost Boykov-Kolmogorov back-end,
- ``planner.segmentation.alpha_expansion_cgal`` (MaxFlow behaviour and boost
  behaviour) and the default mode's alpha expansion on the same costs,

and checks the explanation: CGAL's bundled MaxFlow ``Graph::clear()`` does not
reset the accumulated ``flow``, so every move after the first reports a cut
above the last kept one and is rejected; CGAL's labels differ from the initial
ones only where they became label 0. It also runs the project's whole
``--cgal-compatible`` pipeline and compares its clusters with CGAL's.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench import cgal_ref  # noqa: E402
from bench.cgal_ref.hammer import hammer  # noqa: E402
from planner import segmentation as seg  # noqa: E402


def read_dump(path: Path) -> dict[str, np.ndarray]:
    tokens = path.read_text().split()
    out, i = {}, 0
    while i < len(tokens):
        name, n = tokens[i], int(tokens[i + 1])
        out[name] = np.array(tokens[i + 2 : i + 2 + n], dtype=np.float64)
        i += 2 + n
    f = len(out["sdf"])
    out["prob"] = out["prob"].reshape(-1, f).T.copy()
    out["edges"] = out["edges"].reshape(-1, 2).astype(np.int64)
    for k in ("init", "labels_maxflow", "labels_boost", "labels_cgal"):
        out[k] = out[k].astype(np.int64)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--faces", type=int, nargs="+", default=[10000, 50000])
    a = ap.parse_args()
    exe = cgal_ref.build("cgal_partition_dump")
    with tempfile.TemporaryDirectory() as td:
        for n in a.faces:
            off = Path(td) / f"hammer{n}.off"
            v, f = hammer(n)
            cgal_ref.write_off(off, v, f)
            dump = Path(td) / "dump.txt"
            subprocess.run([str(exe), str(off), str(dump)], check=True, capture_output=True)
            d = read_dump(dump)
            u, e, w = d["prob"], d["edges"], d["weights"]

            def energy(lab, u=u, e=e, w=w):
                cut = w[lab[e[:, 0]] != lab[e[:, 1]]].sum()
                return float(u[np.arange(len(lab)), lab].sum() + cut)

            ours_mf = seg.alpha_expansion_cgal(u, e, w, d["init"])
            ours_bk = seg.alpha_expansion_cgal(u, e, w, d["init"], maxflow_backend=False)
            full_lab = seg.alpha_expansion(u, e, w, d["init"])
            changed = d["labels_cgal"] != d["init"]
            print(f"hammer, {len(d['sdf'])} faces, {len(e)} edges, k={u.shape[1]}")
            rows = [
                ("initial labels (EM argmax)", d["init"]),
                ("CGAL, MaxFlow back-end (default, = cgal-ref)", d["labels_cgal"]),
                ("CGAL, boost BK back-end", d["labels_boost"]),
                ("ours, alpha_expansion_cgal (MaxFlow behaviour)", ours_mf),
                ("ours, alpha_expansion_cgal(maxflow_backend=False)", ours_bk),
                ("ours, alpha expansion (default mode's solver)", full_lab),
            ]
            for name, lab in rows:
                same = np.mean(lab == d["labels_cgal"])
                print(f"  {name:52s} energy {energy(lab):12.2f}  same labels as CGAL {same:6.1%}")
            print(
                f"  CGAL reported min cut: MaxFlow {d['energy_maxflow'][0]:.2f}, "
                f"boost {d['energy_boost'][0]:.2f}"
            )
            print(
                f"  CGAL (MaxFlow) changed {changed.sum()} labels, all to label 0: "
                f"{bool(np.all(d['labels_cgal'][changed] == 0))}"
            )
            s = seg.segment_mesh(v, f, seg.SegmentationParams(cgal_compatible=True))
            proba, _ = seg.em_cgal(seg.log_normalize(d["sdf"]), u.shape[1])
            print(
                f"  whole --cgal-compatible pipeline: clusters equal to CGAL's on "
                f"{np.mean(s.cluster == d['labels_cgal']):.2%} of faces; em_cgal data costs "
                f"within {np.abs(seg.data_cost(proba) - u).max():.1e} of CGAL's"
            )


if __name__ == "__main__":
    main()
