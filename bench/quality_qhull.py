"""Qhull options for the 6-D grasp wrench space hull: scipy's default vs ``"Qt"``.

    python bench/quality_qhull.py [--sets 20] [--repeat 5]

scipy's ``ConvexHull`` runs Qhull with ``Qt`` always and adds ``Qx`` (exact
pre-merges) in 5 or more dimensions unless ``qhull_options`` is given; passing
``"Qt"`` drops ``Qx``. For random contact sets of 3, 4, 6 and 9 contacts on a
cylinder (8 cone edges, mu 0.5), this prints the CPU time per hull of both
option sets, checks that epsilon and volume agree, and prints the load average.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# bench/planner.py would shadow the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

from planner.quality import contact_wrenches  # noqa: E402


def main() -> None:
    """Time both option sets on the same wrench sets."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} "
          "cores; CPU ms per hull")
    rng = np.random.default_rng(0)
    for n in (3, 4, 6, 9):
        sets = []
        for _ in range(args.sets):
            th = rng.uniform(0.0, 2.0 * np.pi, n)
            z = rng.uniform(-0.02, 0.02, n)
            p = np.c_[0.02 * np.cos(th), 0.02 * np.sin(th), z]
            normals = np.c_[np.cos(th), np.sin(th), np.zeros(n)]
            sets.append(contact_wrenches(p, normals, center=np.zeros(3), radius=0.08))
        cpu = {None: 0.0, "Qt": 0.0}
        for _ in range(args.repeat):
            for opt in cpu:  # interleaved, so load changes hit both alike
                t = time.process_time()
                for w in sets:
                    ConvexHull(w, qhull_options=opt)
                cpu[opt] += time.process_time() - t
        for w in sets:
            a, b = ConvexHull(w), ConvexHull(w, qhull_options="Qt")
            assert abs(a.equations[:, -1].max() - b.equations[:, -1].max()) < 1e-12
            assert abs(a.volume - b.volume) <= 1e-9 * max(a.volume, 1e-300)
        per = {k: 1e3 * v / (args.sets * args.repeat) for k, v in cpu.items()}
        print(f"{n} contacts ({8 * n} wrenches): default (Qt Qx) {per[None]:6.2f} ms, "
              f"'Qt' {per['Qt']:6.2f} ms, ratio {per[None] / per['Qt']:.2f}")


if __name__ == "__main__":
    main()
