"""CGAL's own SDF segmentation, built from this folder: the oracle the project is compared with.

- ``cgal_sdf_seg.cpp``: CGAL's ``sdf_values`` (raw), ``sdf_values_postprocessing`` and
  ``segmentation_from_sdf_values`` on one mesh, per-face JSON out (usage at its top).
- ``cgal_partition_dump.cpp``: the inside of CGAL's graph-cut step, for ``bench/cgal_energy.py``.
- ``build.sh``: compiles them with g++ against Debian's libcgal-dev into ``build/cgal_ref/``
  (or ``$CGAL_REF_BUILD``), again only when a source changed.
- ``hammer.py``: the reference hammer meshes the CGAL figures are measured on.

The tests (``tests/planner/test_segmentation.py``) and the benches call :func:`build` and
:func:`run`. ``CGAL_SDF_SEG=PATH`` swaps in another build of the same command line (e.g. the
team's shared cgal-ref) for ``cgal_sdf_seg``.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


class BuildError(RuntimeError):
    """A CGAL tool did not compile (CGAL, GMP, MPFR or g++ missing, or a compile error)."""


def build(name: str = "cgal_sdf_seg") -> Path:
    """Path of the built tool ``name`` (``cgal_sdf_seg`` or ``cgal_partition_dump``).

    Compiles it first if its source changed since the last build (about 30 s of CPU).
    Raises :class:`BuildError` with the compiler's last words when it cannot.
    """
    override = os.environ.get("CGAL_SDF_SEG")
    if name == "cgal_sdf_seg" and override:
        return Path(override)
    p = subprocess.run(["sh", str(HERE / "build.sh"), name], capture_output=True, text=True)
    lines = p.stdout.splitlines() if p.returncode == 0 else []
    exe = Path(lines[-1]) if lines else None
    if exe is None or not exe.exists():
        raise BuildError(
            f"{name} did not build (apt-get install g++ libcgal-dev libgmp-dev libmpfr-dev): "
            + p.stderr.strip()[-400:]
        )
    return exe


def write_off(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a triangle mesh as OFF, coordinates in full precision (``%.17g``).

    ``vertices`` (V, 3) float, ``faces`` (F, 3) int. Rays that graze an edge change CGAL's raw
    SDF with the last digits of a coordinate, so CGAL must read the very doubles compared.
    """
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(vertices)} {len(faces)} 0\n")
        np.savetxt(fh, np.asarray(vertices, dtype=np.float64), fmt="%.17g")
        np.savetxt(fh, np.hstack([np.full((len(faces), 1), 3), faces]), fmt="%d")


def run(
    vertices: np.ndarray, faces: np.ndarray, workdir: Path, *options: str, exe: Path | None = None
) -> dict:
    """CGAL's segmentation of one mesh: ``cgal_sdf_seg``'s JSON (entry i is face i).

    ``options`` are the tool's own (``--k 5``, ``--cluster-ids``, ...); ``workdir`` holds
    the mesh and the output; ``exe`` defaults to :func:`build`'s. A failing run raises
    ``subprocess.CalledProcessError`` (exit 2 and one line on stderr for a bad mesh).
    """
    off, out = Path(workdir) / "mesh.off", Path(workdir) / "cgal.json"
    write_off(off, vertices, faces)
    cmd = [str(exe or build()), str(off), str(out), *options]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.read_text())
