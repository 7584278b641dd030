"""Solid primitives for the object generator, built on manifold3d.

Every function returns a :class:`manifold3d.Manifold` (a closed, oriented
2-manifold solid) in metres. Profiles are given in the ``(r, z)`` half plane
and revolved about ``+z``; sweeps run a 2-D section along a 3-D polyline.
:func:`to_arrays` converts a union of labelled solids back to numpy arrays and
recovers, for every output triangle, the solid it came from through manifold3d's
provenance (``run_original_id`` / ``run_index`` of the output mesh), so part
labels never have to be guessed from geometry.

manifold3d is imported lazily so ``import planner.shapes`` stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from manifold3d import Manifold


@dataclass(frozen=True)
class Tolerances:
    """Geometric tolerances of the generator, in metres unless noted."""

    embed: float = 1.5e-3
    """How deep one part is pushed into the part it attaches to, so unions weld."""
    min_radius: float = 2e-4
    """Smallest radius a profile may take off the axis (avoids degenerate fans)."""
    min_segments: int = 12
    """Fewest segments around a circle whatever the requested resolution."""
    position: float = 1e-7
    """Accuracy of vertex positions: manifold3d's CrossSection (Clipper2) rounds
    2-D coordinates to 1e-8, so revolved and extruded vertices sit within this of
    their nominal place."""


TOL = Tolerances()


def _mf():
    import manifold3d

    return manifold3d


def segments(resolution: int, fraction: float = 1.0) -> int:
    """Circle segment count for ``resolution`` scaled by ``fraction`` (>= TOL.min_segments)."""
    return max(TOL.min_segments, int(round(resolution * fraction)))


def revolve(r: np.ndarray, z: np.ndarray, *, n_segments: int) -> Manifold:
    """Solid of revolution about ``+z`` of the region under a profile.

    Parameters
    ----------
    r : (n,) float
        Radius of the profile at each sample, metres, > 0.
    z : (n,) float
        Height of each sample, strictly increasing, metres.
    n_segments : int
        Segments around the axis.

    The region bounded by the axis, the profile and the two horizontal end
    lines ``z = z[0]`` and ``z = z[-1]`` is revolved.
    """
    r = np.maximum(np.asarray(r, dtype=np.float64), TOL.min_radius)
    z = np.asarray(z, dtype=np.float64)
    poly = np.concatenate([[[0.0, z[0]]], np.column_stack([r, z]), [[0.0, z[-1]]]], axis=0)
    return revolve_polygon(poly, n_segments=n_segments)


def revolve_polygon(poly: np.ndarray, *, n_segments: int) -> Manifold:
    """Revolve a simple polygon in the ``(r, z)`` half plane (r >= 0) about ``+z``.

    Parameters
    ----------
    poly : (n, 2) float
        Polygon vertices ``(r, z)`` in metres, either orientation.
    """
    mf = _mf()
    poly = np.ascontiguousarray(poly, dtype=np.float64)
    if _signed_area(poly) < 0:
        poly = poly[::-1].copy()
    section = mf.CrossSection([poly])
    return mf.Manifold.revolve(section, n_segments)


def extrude_xz(poly: np.ndarray, thickness: float) -> Manifold:
    """Prism from a polygon drawn in the ``x-z`` plane, centred on ``y = 0``.

    Parameters
    ----------
    poly : (n, 2) float
        Polygon vertices ``(x, z)`` in metres, either orientation.
    thickness : float
        Extent along ``y``, metres.
    """
    mf = _mf()
    poly = np.ascontiguousarray(poly, dtype=np.float64)
    if _signed_area(poly) < 0:
        poly = poly[::-1].copy()
    prism = mf.Manifold.extrude(mf.CrossSection([poly]), thickness)
    # (x, y, z) -> (x, -z, y): the drawing's second axis becomes z and the
    # extrusion direction becomes -y; det = +1 keeps the orientation.
    T = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.5 * thickness], [0.0, 1.0, 0.0, 0.0]])
    return prism.transform(T)


def along_x(solid: Manifold) -> Manifold:
    """Rotate a solid built along ``+z`` so that its axis points along ``+x``."""
    return solid.rotate((0.0, 90.0, 0.0))


def hull(points: np.ndarray) -> Manifold:
    """Convex hull of points ``(n, 3)`` float, metres."""
    return _mf().Manifold.hull_points(np.ascontiguousarray(points, dtype=np.float64))


def circle(n: int, radius: float | tuple[float, float] = 1.0) -> np.ndarray:
    """``(n, 2)`` float points of a counter-clockwise circle or axis-aligned ellipse."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    rx, ry = (radius, radius) if np.isscalar(radius) else radius
    return np.column_stack([rx * np.cos(t), ry * np.sin(t)])


def superellipse(n: int, a: float, b: float, p: float) -> np.ndarray:
    """``(n, 2)`` float counter-clockwise superellipse ``|x/a|^p + |y/b|^p = 1``.

    ``p = 2`` is an ellipse; larger ``p`` approaches a rectangle with rounded
    corners.
    """
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    return np.column_stack(
        [a * np.sign(c) * np.abs(c) ** (2.0 / p), b * np.sign(s) * np.abs(s) ** (2.0 / p)]
    )


def resample_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """Resample an open polyline ``(m, d)`` to ``n`` points equally spaced in arc length."""
    points = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-12])
    s, points = s[keep], points[keep]
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, k]) for k in range(points.shape[1])])


def sweep(
    path: np.ndarray,
    section: np.ndarray,
    *,
    scale: np.ndarray | None = None,
    binormal: Sequence[float] = (0.0, 1.0, 0.0),
) -> Manifold:
    """Sweep a closed 2-D section along an open, planar 3-D path, with end caps.

    Parameters
    ----------
    path : (n, 3) float
        Path points, metres. The path must lie in a plane whose normal is
        ``binormal`` and turn slowly compared to the section size, otherwise
        the swept surface self-intersects.
    section : (m, 2) float
        Counter-clockwise section ``(u, v)`` in metres; ``u`` runs along the
        in-plane normal of the path, ``v`` along ``binormal``.
    scale : (n, 2) float, optional
        Per-path-point scale of ``(u, v)``; default 1.
    binormal : (3,) float
        Unit normal of the path's plane.
    """
    mf = _mf()
    path = np.asarray(path, dtype=np.float64)
    section = np.asarray(section, dtype=np.float64)
    n, m = len(path), len(section)
    B = np.asarray(binormal, dtype=np.float64)
    B = B / np.linalg.norm(B)
    T = np.gradient(path, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    N = np.cross(B, T)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    if scale is None:
        scale = np.ones((n, 2))
    u = section[None, :, 0] * scale[:, 0:1]  # (n, m)
    v = section[None, :, 1] * scale[:, 1:2]
    rings = path[:, None, :] + u[..., None] * N[:, None, :] + v[..., None] * B[None, None, :]
    verts = np.concatenate([rings.reshape(-1, 3), path[[0, -1]]], axis=0)

    i = np.arange(n - 1)[:, None]
    j = np.arange(m)[None, :]
    a = i * m + j
    b = i * m + (j + 1) % m
    c = a + m
    d = b + m
    side = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )
    c0, c1 = n * m, n * m + 1
    jj = np.arange(m)
    cap0 = np.column_stack([np.full(m, c0), (jj + 1) % m, jj])
    cap1 = np.column_stack([np.full(m, c1), (n - 1) * m + jj, (n - 1) * m + (jj + 1) % m])
    tris = np.concatenate([side, cap0, cap1]).astype(np.int64)
    if _volume(verts, tris) < 0:
        tris = tris[:, ::-1]
    mesh = mf.Mesh64(
        vert_properties=np.ascontiguousarray(verts),
        tri_verts=np.ascontiguousarray(tris, dtype=np.uint64),
    )
    return mf.Manifold(mesh)


def radial_warp(
    solid: Manifold, factor: Callable[[np.ndarray, np.ndarray], np.ndarray]
) -> Manifold:
    """Scale each vertex's distance from the ``z`` axis by ``factor(theta, z)``.

    ``factor`` takes ``theta (n,)`` (radians, from ``+x`` towards ``+y``) and
    ``z (n,)`` (metres) and returns ``(n,)`` float factors; used for flutes and
    knurling. Topology is kept; keep factors positive and smooth.
    """

    def warp(p: np.ndarray) -> np.ndarray:
        p = np.array(p, dtype=np.float64)
        theta = np.arctan2(p[:, 1], p[:, 0])
        f = factor(theta, p[:, 2])
        p[:, :2] *= f[:, None]
        return p

    return solid.warp_batch(warp)


def to_arrays(
    pieces: Sequence[tuple[int, Manifold]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Union labelled solids and return the mesh with a label for every face.

    Parameters
    ----------
    pieces : sequence of (label, Manifold)
        Solids to union; several solids may share a label.

    Returns
    -------
    vertices : (V, 3) float64
        Vertex positions, same frame and units as the input.
    faces : (F, 3) int64
        Counter-clockwise (outward) triangles.
    face_label : (F,) int64
        Label of the input solid that produced each face, read from the
        output's run provenance (each input is re-marked as an original first,
        so its triangles keep its id through the boolean).
    """
    mf = _mf()
    marked = [(label, solid.as_original()) for label, solid in pieces]
    id_to_label = {solid.original_id(): label for label, solid in marked}
    union = mf.Manifold.batch_boolean([s for _, s in marked], mf.OpType.Add)
    if union.status() != mf.Error.NoError or union.is_empty():
        raise RuntimeError(f"union failed: {union.status()}")
    mesh = union.to_mesh64()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    tris = np.asarray(mesh.tri_verts, dtype=np.int64)
    # Vertices split only for property seams are welded back via the merge vectors.
    remap = np.arange(len(verts))
    merge_from = np.asarray(mesh.merge_from_vert, dtype=np.int64)
    if len(merge_from):
        remap[merge_from] = np.asarray(mesh.merge_to_vert, dtype=np.int64)
    tris = remap[tris]
    used, tris = np.unique(tris.ravel(), return_inverse=True)
    verts = verts[used]
    tris = tris.reshape(-1, 3).astype(np.int64)

    run_index = np.asarray(mesh.run_index, dtype=np.int64) // 3
    run_ids = np.asarray(mesh.run_original_id, dtype=np.int64)
    unknown = set(run_ids.tolist()) - set(id_to_label)
    if unknown:
        raise RuntimeError(f"output runs with unknown original ids {sorted(unknown)}")
    run_label = np.array([id_to_label[i] for i in run_ids.tolist()], dtype=np.int64)
    face_label = np.repeat(run_label, np.diff(run_index))
    if len(face_label) != len(tris):
        raise RuntimeError("run provenance does not cover every triangle")
    return verts, tris, face_label


def n_components(faces: np.ndarray) -> int:
    """Number of edge-connected components of a triangle mesh ``faces (F, 3) int``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    nv = int(f.max()) + 1
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(nv, nv))
    used = np.unique(f)
    _, labels = connected_components(graph, directed=False)
    return len(np.unique(labels[used]))


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _volume(verts: np.ndarray, tris: np.ndarray) -> float:
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
