"""Time the project's SDF segmentation against CGAL's (cgal-ref) on the same hammers.

    python bench/segmentation.py [--faces 10000 50000] [--repeat 3] [--workers N]

Builds the CGAL reference (``bench/cgal_ref``, needs Debian's libcgal-dev), makes each
reference hammer (``bench/cgal_ref/hammer.py``), runs cgal_sdf_seg and both modes of
``segment_mesh`` on the same mesh and prints per-mesh times (best of ``--repeat``, and the
medians), the CGAL / project time ratio (wall clock, and CPU time of all threads and child
processes), the per-face Pearson r of the raw SDF and the Rand index of the segmentations.
The stage times in brackets are those of the fastest run (they add up to its total), and the
load average is printed with every mesh, since the ratio means little on a busy machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench import cgal_ref  # noqa: E402
from bench.cgal_ref.hammer import hammer  # noqa: E402
from planner import sdf as sdf_mod  # noqa: E402
from planner import segmentation as seg  # noqa: E402


def children_cpu() -> float:
    """CPU seconds (user + system) of this process's waited-for children so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    from sklearn.metrics import rand_score

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--faces", type=int, nargs="+", default=[10000, 50000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--workers", type=int, default=None,
        help="processes for rays and smoothing (default 2; 1: no forked process)",
    )
    a = ap.parse_args()
    exe = cgal_ref.build()
    with tempfile.TemporaryDirectory() as td:
        for n in a.faces:
            off = Path(td) / f"hammer{n}.off"
            v, f = hammer(n)
            cgal_ref.write_off(off, v, f)
            out = Path(td) / "cgal.json"
            t_cgal, cpu_cgal = [], []
            for _ in range(a.repeat):
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t = time.perf_counter()
                subprocess.run([exe, str(off), str(out)], check=True, capture_output=True)
                t_cgal.append(time.perf_counter() - t)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu_cgal.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
            r = json.loads(out.read_text())
            cgal_in = min(t_cgal)  # wall time, as for ours
            raw_ref = np.array([np.nan if x is None or x < 0 else x for x in r["sdf_raw"]])
            load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
            print(
                f"mesh {n} target faces: {len(f)} faces (load average {load}); "
                f"cgal-ref wall {min(t_cgal):.3f} s (median {np.median(t_cgal):.3f} s) "
                f"(cpu {min(cpu_cgal):.3f} s, sdf {r['meta']['time_s']['sdf']:.3f} s), "
                f"{r['n_segments']} segments"
            )
            for cgal in (True, False):
                p = seg.SegmentationParams(cgal_compatible=cgal, workers=a.workers)
                best, best_cpu, s, stages, walls = None, None, None, None, []
                for _ in range(a.repeat):
                    t, c, k = time.perf_counter(), time.process_time(), children_cpu()
                    s = seg.segment_mesh(v, f, p)
                    dt = time.perf_counter() - t
                    walls.append(dt)
                    sdf_mod.reap_children(block=True)  # so that its CPU time is counted
                    # a forked process shares the rays: count its CPU too
                    dc = time.process_time() - c + children_cpu() - k
                    if best is None or dt < best:
                        best, stages = dt, s.time_s  # stage times of the fastest run
                    best_cpu = dc if best_cpu is None else min(best_cpu, dc)
                ok = np.isfinite(raw_ref) & np.isfinite(s.sdf_raw)
                pr = np.corrcoef(raw_ref[ok], s.sdf_raw[ok])[0, 1]
                ri = rand_score(np.asarray(r["segment"]), s.segment)
                med = float(np.median(walls))
                stages = ", ".join(f"{k} {x:.3f}" for k, x in stages.items() if k != "total")
                print(
                    f"  {'cgal-compatible' if cgal else 'default (weighted)':18s} "
                    f"{best:.3f} s  ratio cgal/ours {cgal_in / best:5.1f}x  "
                    f"(medians {med:.3f} s, {np.median(t_cgal) / med:4.1f}x)  "
                    f"(cpu {best_cpu:.3f} s, ratio {min(cpu_cgal) / best_cpu:4.1f}x)  "
                    f"raw-SDF r {pr:.4f}  Rand vs CGAL {ri:.3f}  segments {s.n_segments}  "
                    f"[{stages}]"
                )


if __name__ == "__main__":
    main()
