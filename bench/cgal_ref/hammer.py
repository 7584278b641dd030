"""The reference hammer: one watertight handle-plus-head solid, refined to about N faces.

    python -m bench.cgal_ref.hammer OUT.off [--faces 10000]

A cylinder handle (0.30 m long, radius 0.016 m, 48 sections, axis z, centred on the origin)
and a box head (0.12 x 0.04 x 0.045 m) over its top end, unioned by manifold3d, then refined
flat (``refine_to_length`` splits edges; the shape stays the same) with the edge length that
bisection finds for the face count. Coordinates are rounded to 1e-10 m, as the team's
first hammer files had them, so ``--faces 2000 / 10000 / 50000`` give the very meshes (1,944 /
9,778 / 48,272 faces, the same doubles) the README's CGAL figures are measured on: the raw SDF
of rays grazing an edge moves with the last digits, and with unrounded coordinates CGAL's
boost-back-end energy at 10k faces is 21,319 instead of 21,352.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from bench.cgal_ref import write_off

HANDLE_LENGTH, HANDLE_RADIUS, HANDLE_SECTIONS = 0.30, 0.016, 48
HEAD_EXTENTS = (0.12, 0.04, 0.045)
HEAD_CENTRE = (0.02, 0.0, HANDLE_LENGTH / 2 - 0.010)
SHORTEST_EDGE = 1e-4
"""Bisection's lower bound on the refining edge length (m); the upper one is the mesh's size."""
BISECTION_STEPS = 30
FACE_TOLERANCE = 0.05
"""Bisection stops once the face count is within this fraction of the one asked for."""
COORDINATES = "%.10f"
"""Rounding of the coordinates (m), decimal as in the files the README's figures used."""


def solid() -> trimesh.Trimesh:
    """The unrefined hammer (about 500 faces), metres."""
    handle = trimesh.creation.cylinder(
        radius=HANDLE_RADIUS, height=HANDLE_LENGTH, sections=HANDLE_SECTIONS
    )
    head = trimesh.creation.box(extents=HEAD_EXTENTS)
    head.apply_translation(HEAD_CENTRE)
    mesh = trimesh.boolean.union([handle, head], engine="manifold")
    if not (mesh.is_watertight and mesh.body_count == 1):
        raise RuntimeError("the handle and the head did not union into one watertight solid")
    return mesh


def hammer(faces: int = 10000) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 in metres and faces (F, 3) int64 of the hammer nearest ``faces``.

    The face count is within 5 % of ``faces`` wherever the bisection reaches it; a count
    under the unrefined solid's gives the solid itself. Coordinates are rounded to
    :data:`COORDINATES`.
    """
    best = solid()
    if len(best.faces) < faces:
        exact = manifold3d.Manifold(
            manifold3d.Mesh(
                vert_properties=np.asarray(best.vertices, dtype=np.float32),
                tri_verts=np.asarray(best.faces, dtype=np.uint32),
            )
        )
        short, long = SHORTEST_EDGE, float(np.max(best.extents))
        for _ in range(BISECTION_STEPS):
            edge = np.sqrt(short * long)
            out = exact.refine_to_length(edge).to_mesh()
            mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], out.tri_verts)
            miss = abs(len(mesh.faces) - faces)
            if miss < abs(len(best.faces) - faces):
                best = mesh
            if miss <= FACE_TOLERANCE * faces:
                break
            short, long = (edge, long) if len(mesh.faces) > faces else (short, edge)
    vertices = np.char.mod(COORDINATES, best.vertices).astype(np.float64)
    return vertices, np.asarray(best.faces, dtype=np.int64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("out", type=Path, help="OFF file to write")
    ap.add_argument("--faces", type=int, default=10000, help="face count to aim at (default 10000)")
    a = ap.parse_args()
    if a.faces <= 0:
        ap.error("--faces must be positive")
    v, f = hammer(a.faces)
    write_off(a.out, v, f)
    print(f"{a.out}: {len(f)} faces, {len(v)} vertices")


if __name__ == "__main__":
    main()
