"""Peak memory of importing mesh bombs (issue 14) and the largest meshes the limits accept.

Run: ``python -m bench.mesh_bombs [--cap-gb 3] [--code DIR] [--only NAME ...]``.

Each case is written to a temporary file and imported by
:func:`planner.mesh_io.load_mesh` in a fresh child process under an
address-space cap (``--cap-gb``, so that code without the checks fails with a
MemoryError instead of taking the machine). The child prints its resident set
before the import (Python, numpy, trimesh and the file's bytes loaded) and
its peak during the import (``VmHWM``), the time taken and the outcome.
``--code DIR`` runs the children on another checkout (e.g. ``/work/main``) to
compare. The bombs are the ones of ``tests/planner/mesh_bombs.py`` at the
sizes of the issue; the accepted cases are closed tori just under the default
face limits of the CLI (500,000) and of the REST upload (200,000), in each
format and as STL with a fifth of the faces wound inward (the slowest repair),
and a GLB placing one mesh 64 times (the shell limit), apart and overlapping.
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

# bench/planner.py would shadow the planner package when run as a script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

ROOT = Path(__file__).resolve().parent.parent


def _torus(faces: int):
    """A closed torus of about ``faces`` faces (2 per grid cell), 20 cm across."""
    import trimesh

    n = int((faces / 2) ** 0.5)
    return trimesh.creation.torus(major_radius=0.07, minor_radius=0.03, major_sections=n,
                                  minor_sections=n)


def _export(mesh, file_type: str) -> bytes:
    data = mesh.export(file_type=file_type)
    return data.encode() if isinstance(data, str) else data


def _placed_copies(copies: int, faces_each: int, spacing: float) -> bytes:
    """A GLB placing one torus of ``faces_each`` faces ``copies`` times on an 8-wide grid
    ``spacing`` metres apart (the torus is 20 cm across)."""
    from tests.planner import mesh_bombs

    t = _torus(faces_each)
    nodes = [{"mesh": 0, "translation": [spacing * (i % 8), spacing * (i // 8), 0.0]}
             for i in range(copies)]
    return mesh_bombs.gltf_mesh(t.vertices, t.faces, nodes, list(range(copies)))


def cases() -> dict[str, tuple[bytes, str]]:
    """Every case by name: ``(file bytes, file type)``."""
    from tests.planner import mesh_bombs

    out = {f"bomb: {name}": build() for name, build in mesh_bombs.BOMBS.items()}
    # bombs within the simple counts, caught by the deeper checks
    out["bomb: GLB 400 nodes placing 512,000 faces (under the nodes limit)"] = (
        mesh_bombs.glb_instancing(400)[0], "glb")
    out["bomb: glTF nodes nested 5,000 deep"] = (mesh_bombs.glb_nested(5_000)[0], "glb")
    out["bomb: PLY binary declaring 400,000 faces, holding 1"] = mesh_bombs.ply_binary_lie(400_000)
    empty = b'{"asset":{"version":"2.0"},"nodes":[' + b"{}," * (4 * 2**20 // 3 - 20) + b"{}]}"
    out["bomb: GLB of a 4 MiB JSON chunk of empty nodes"] = (mesh_bombs.glb_raw(empty), "glb")
    for limit in (500_000, 200_000):
        torus = _torus(limit)
        for file_type in ("ply", "stl", "obj", "off", "glb"):
            out[f"accepted: torus {len(torus.faces)} faces .{file_type}"] = (
                _export(torus, file_type), file_type)
        out[f"accepted: torus {len(torus.faces)} faces .ply (ascii)"] = (
            torus.export(file_type="ply", encoding="ascii"), "ply")
    placed = _placed_copies(64, 7_800, spacing=0.25)
    out["accepted: GLB placing one 7,688-face torus 64 times"] = (placed, "glb")
    overlapping = _placed_copies(64, 7_800, spacing=0.05)
    out["accepted: the same, the 64 copies overlapping (united)"] = (overlapping, "glb")
    for limit in (500_000, 200_000):  # the costliest repair on the costliest format to read
        torus = _torus(limit)
        torus.faces[::5] = torus.faces[::5, ::-1]
        out[f"accepted: torus {len(torus.faces)} faces .stl, a fifth wound inward"] = (
            _export(torus, "stl"), "stl")
    return out


def _rss_mib(field: str) -> float:
    """``VmRSS`` (now) or ``VmHWM`` (peak) of this process in MiB. Not ``ru_maxrss``: Linux
    keeps that across exec, so a child would report its parent's peak."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def child(path: str, file_type: str) -> None:
    """Import one file and print one JSON line: RSS before and at peak (MiB), time, outcome."""
    import trimesh  # noqa: F401 - loaded before "before": the import's own cost is not a bomb's

    from planner import mesh_io

    assert Path(mesh_io.__file__).resolve().is_relative_to(Path.cwd().resolve()), mesh_io.__file__

    data = Path(path).read_bytes()
    before = _rss_mib("VmHWM")
    t0 = time.perf_counter()
    try:
        mesh = mesh_io.load_mesh(path, limits=mesh_io.ImportLimits())
        outcome = f"accepted, {len(mesh.faces)} faces"
    except MemoryError as exc:
        outcome = f"MemoryError {str(exc)[:60]}"
    except Exception as exc:  # noqa: BLE001 - the outcome is what is measured
        outcome = f"refused: {str(exc)[:90]}"
    seconds = time.perf_counter() - t0
    peak = _rss_mib("VmHWM")
    print(json.dumps({"bytes": len(data), "before": before, "peak": peak, "s": seconds,
                      "outcome": outcome, "type": file_type}))


def main() -> None:
    """Measure every case in a child process and print one line per case."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cap-gb", type=float, default=3.0, help="address-space cap of a child")
    ap.add_argument("--code", default=str(ROOT), help="checkout whose planner the children run")
    ap.add_argument("--only", action="append", default=None, help="cases whose name has this")
    ap.add_argument("--child", nargs=2, metavar=("PATH", "TYPE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    cap = int(args.cap_gb * 2**30)
    env = {**os.environ, "PYTHONPATH": args.code}
    print(f"planner from {args.code}; child address space capped at {args.cap_gb:g} GiB; "
          "RSS in MiB")
    print(f"{'case':<58} {'MiB file':>8} {'before':>7} {'peak':>7} {'time s':>7}  outcome")
    with tempfile.TemporaryDirectory() as tmp:
        for name, (data, file_type) in cases().items():
            if args.only and not any(o in name for o in args.only):
                continue
            path = Path(tmp) / f"case.{file_type}"
            path.write_bytes(data)
            run = subprocess.run(  # as a script: its folder, not the cwd, leads sys.path
                [sys.executable, str(Path(__file__).resolve()), "--child", str(path), file_type],
                cwd=args.code, env=env, capture_output=True, text=True, timeout=900,
                preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (cap, cap)))
            lines = run.stdout.strip().splitlines()
            if run.returncode != 0 or not lines:
                tail = (run.stderr.strip().splitlines() or ["?"])[-1][:80]
                print(f"{name:<58} {len(data) / 2**20:>8.2f} child failed: {tail}")
                continue
            r = json.loads(lines[-1])
            print(f"{name:<58} {r['bytes'] / 2**20:>8.2f} {r['before']:>7.0f} {r['peak']:>7.0f} "
                  f"{r['s']:>7.2f}  {r['outcome']}")


if __name__ == "__main__":
    main()
