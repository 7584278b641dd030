"""Time generating (and optionally writing) the default familiar-object data set.

Run: ``python bench/dataset.py [--seed 0] [--resolution 48] [--repeat 1] [--write]``.
Prints wall time for the whole set, per category, and face-count statistics.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# Run as a file, bench/ is first on sys.path and bench/planner.py would shadow the
# planner package: drop it (python -m bench.<name> needs nothing).
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner import dataset  # noqa: E402


def main() -> None:
    """Generate the 68-object default set and print how long it took."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resolution", type=int, default=48)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--write", action="store_true", help="also time write_dataset (PLY)")
    args = ap.parse_args()

    best = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        objs = dataset.generate_dataset(seed=args.seed, resolution=args.resolution)
        best = min(best, time.perf_counter() - t0)
    faces = np.array([len(o.faces) for o in objs])
    print(
        f"generate_dataset: {len(objs)} objects in {best:.2f} s "
        f"({1e3 * best / len(objs):.0f} ms/object; resolution {args.resolution}, "
        f"best of {args.repeat})"
    )
    print(f"faces per object: min {faces.min()}, median {int(np.median(faces))}, max {faces.max()}")

    for category, n in dataset.default_counts().items():
        t0 = time.perf_counter()
        for i in range(n):
            dataset.generate_object(category, i, args.seed, resolution=args.resolution)
        dt = time.perf_counter() - t0
        print(f"  {category:13s} {n:3d} objects {dt:6.2f} s  ({1e3 * dt / n:5.0f} ms/object)")

    if args.write:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            dataset.write_dataset(objs, Path(tmp))
            dt = time.perf_counter() - t0
            size = sum(p.stat().st_size for p in Path(tmp).rglob("*"))
        print(f"write_dataset (ply): {dt:.2f} s, {size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
