"""Several shells of one imported mesh: drop debris, close open ends, unite what overlaps.

A *shell* is a set of faces connected through shared edges. Real meshes often
come as several: a mug whose handle was modelled on its own with its ends
sunk into the wall (pybullet_data's ``objects/mug.obj``), a tool whose grip
is a separate sleeve, loose specks left by a scanner. :func:`unite_shells`
makes one object of them:

- *debris*: shells holding less than ``ShellTolerances.debris_area_share``
  of the surface area are dropped (:func:`drop_debris`);
- closed shells that overlap or touch are united by a manifold3d boolean
  union (:func:`manifold3d.Manifold.batch_boolean`), so the object's surface
  is the outside of the union and no face lies inside another body;
- an open shell whose every boundary loop is simple is closed for the union
  by a fan of triangles over each loop (its *caps*); it is united only when
  its caps end up inside the others (a handle's open ends sunk into a mug's
  wall), so that no surface the file does not have is added. Otherwise it is
  kept as it is, open, and the report says why;
- shells that stay apart are kept face for face: the result is one mesh of
  several bodies.

Shells wholly inside another closed shell vanish in the union (a duplicate, or
an internal void the grasp planner cannot reach); the report counts them.
Input shells must be wound consistently and face outward (as
:func:`planner.mesh_io` leaves them before calling this).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # manifold3d is imported lazily: only meshes of several shells need it
    from manifold3d import Manifold


@dataclass(frozen=True)
class ShellTolerances:
    """Thresholds of the shell stage, in one place.

    ``debris_area_share``: a shell with less than this share of the total
    surface area is debris and is dropped (a 1 mm^2 speck on a 10 cm^2 mug).
    ``cap_visible_share``: an open shell closed by caps is united only if at
    most this share of the caps' area is left on the outside of the union.
    """

    debris_area_share: float = 1e-3
    cap_visible_share: float = 0.01


TOL = ShellTolerances()


@dataclass(frozen=True)
class UnitedShells:
    """The result of :func:`unite_shells`.

    vertices : (V, 3) float64, as given (unused ones dropped), then the
        vertices the union made
    faces : (F, 3) int64: the faces of each body in the order of its first
        input shell; untouched shells keep their faces and face order
    n_bodies : shells left after the union (separate bodies of one object)
    report : what was dropped, closed, united or kept, one line each
    """

    vertices: np.ndarray
    faces: np.ndarray
    n_bodies: int
    report: tuple[str, ...]


def shell_labels(faces: np.ndarray) -> np.ndarray:
    """(F,) int64 shell index of each face of ``faces`` (F, 3) int; edge neighbours share one."""
    from trimesh.graph import connected_component_labels, face_adjacency

    faces = np.asarray(faces, dtype=np.int64)
    return np.asarray(
        connected_component_labels(face_adjacency(faces), node_count=len(faces)), dtype=np.int64
    )


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 area of each face, m^2, of ``vertices`` (V, 3) and ``faces`` (F, 3)."""
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def shell_areas(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(S,) float64 surface area of each shell, m^2, for ``labels`` from :func:`shell_labels`."""
    return np.bincount(labels, weights=face_areas(vertices, faces), minlength=labels.max() + 1)


def debris(areas: np.ndarray, tol: ShellTolerances = TOL) -> np.ndarray:
    """(S,) bool: which shells of ``areas`` (S,) m^2 are debris (below the area share)."""
    return areas < tol.debris_area_share * areas.sum()


def drop_debris(
    vertices: np.ndarray, faces: np.ndarray, tol: ShellTolerances = TOL
) -> tuple[np.ndarray, str]:
    """Which faces to keep when debris shells are dropped.

    Returns ``(keep (F,) bool, note)``: ``note`` is the report line, empty
    when no shell is debris.
    """
    labels = shell_labels(faces)
    if len(labels) == 0 or labels.max() == 0:
        return np.ones(len(labels), dtype=bool), ""
    areas = shell_areas(vertices, faces, labels)
    small = debris(areas, tol)
    keep = ~small[labels]
    if keep.all():
        return keep, ""
    note = (f"dropped {_count(int(small.sum()), 'debris shell')} below "
            f"{100 * tol.debris_area_share:g}% of the surface area each "
            f"({100 * areas[small].sum() / areas.sum():.2g}% in all, "
            f"{_count(int((~keep).sum()), 'face')})")
    return keep, note


def cap_loops(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Close each boundary loop of a consistently wound shell with a fan.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int, wound consistently

    Returns
    -------
    ``(centres, caps)``: (L, 3) float64 one new vertex per loop, at the mean of
    the loop's vertices, numbered ``V, V + 1, ...``; (C, 3) int64 cap faces
    wound to agree with ``faces`` (each boundary edge ``a -> b`` gets the cap
    face ``b, a, centre``). Both are empty for a closed shell. None when a
    loop cannot be capped this way: a vertex starts two boundary edges (the
    loop touches itself) or an edge is shared by three faces.
    """
    directed = np.asarray(faces, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, inverse, counts = np.unique(
        np.sort(directed, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    if np.any(counts > 2):
        return None
    boundary = directed[counts[inverse.ravel()] == 1]
    if len(boundary) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    if len(np.unique(boundary[:, 0])) < len(boundary):
        return None
    successor = dict(zip(boundary[:, 0].tolist(), boundary[:, 1].tolist(), strict=True))
    centres, caps = [], []
    remaining = set(successor)
    n_vertices = len(vertices)
    while remaining:
        loop = [remaining.pop()]
        while (nxt := successor.get(loop[-1])) != loop[0]:
            if nxt is None or nxt not in remaining:
                return None  # the walk left the boundary or met another loop
            remaining.discard(nxt)
            loop.append(nxt)
        ring = np.asarray(loop, dtype=np.int64)
        centre = n_vertices + len(centres)
        centres.append(np.asarray(vertices, dtype=np.float64)[ring].mean(axis=0))
        caps.append(np.column_stack([np.roll(ring, -1), ring, np.full(len(ring), centre)]))
    return np.asarray(centres), np.concatenate(caps)


def unite_shells(
    vertices: np.ndarray, faces: np.ndarray, tol: ShellTolerances = TOL
) -> UnitedShells:
    """Make one object of a mesh of several shells (see the module docstring).

    Parameters
    ----------
    vertices : (V, 3) float64 metres, duplicates merged
    faces : (F, 3) int64, wound consistently and facing outward per shell

    Returns
    -------
    :class:`UnitedShells`; a mesh of one shell comes back as it is.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    labels = shell_labels(faces)
    n_shells = int(labels.max()) + 1 if len(labels) else 0
    if n_shells <= 1:
        return UnitedShells(vertices, faces, n_shells, ())
    order = np.argsort(labels, kind="stable")
    members = np.split(order, np.cumsum(np.bincount(labels, minlength=n_shells))[:-1])
    solids, unclosable = _solids(vertices, faces, members)
    out = _unite(solids, tol)
    # one body per shell kept as it is, one per group of united shells
    inner = {k for sources, _ in out.united.values() for k in sources[1:]}
    firsts = [k for k in range(n_shells) if k not in inner and k not in out.absorbed]
    bodies = [out.united[k][1] if k in out.united else faces[members[k]] for k in firsts]
    at_union = {i for i, k in enumerate(firsts) if k in out.united}
    v, f = _concatenate(vertices, bodies, out.vertices, at_union)
    return UnitedShells(v, f, len(firsts), tuple(_notes(out, unclosable, solids)))


@dataclass(frozen=True)
class _Solid:
    """A shell as a manifold3d solid: its ``n_own`` faces, then caps of ``cap_area`` m^2."""

    shell: int
    original_id: int
    solid: Manifold
    n_own: int
    cap_area: float


def _solids(vertices, faces, members) -> tuple[list[_Solid], list[int]]:
    """Each shell (``members[k]``: its face indices) as a solid; the shells that cannot be."""
    import manifold3d as mf

    first_id = mf.Manifold.reserve_ids(len(members))
    solids, unclosable = [], []
    for k, idx in enumerate(members):
        s = _solid(vertices, faces[idx], k, first_id + k)
        if s is None:
            unclosable.append(k)
        else:
            solids.append(s)
    return solids, unclosable


def _solid(vertices: np.ndarray, faces: np.ndarray, shell: int, original_id: int) -> _Solid | None:
    """The shell ``faces`` (k, 3) as a closed solid (capped if open), or None if it cannot be."""
    import manifold3d as mf

    used, local = np.unique(faces, return_inverse=True)
    v = np.asarray(vertices, dtype=np.float64)[used]
    f = local.reshape(-1, 3).astype(np.int64)
    capped = cap_loops(v, f)
    if capped is None:
        return None
    centres, caps = capped
    v = np.vstack([v, centres])
    cap_area = float(face_areas(v, caps).sum()) if len(caps) else 0.0
    f = np.vstack([f, caps])
    tri = v[f]
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() < 0:
        f = f[:, ::-1]  # an open shell judged inward: the union needs positive volume
    n = len(f)
    mesh = mf.Mesh64(
        vert_properties=np.ascontiguousarray(v),
        tri_verts=np.ascontiguousarray(f, dtype=np.uint64),
        face_id=np.arange(n, dtype=np.uint64),  # provenance: the input face of each output face
        run_index=np.array([0, 3 * n], dtype=np.uint64),
        run_original_id=np.array([original_id], dtype=np.uint32),
    )
    solid = mf.Manifold(mesh)
    if solid.status() != mf.Error.NoError or solid.is_empty():
        return None
    return _Solid(shell=shell, original_id=original_id, solid=solid, n_own=len(faces),
                  cap_area=cap_area)


@dataclass(frozen=True)
class _Union:
    """A union's mesh with, per face, its source shell and its face index in that solid."""

    vertices: np.ndarray
    faces: np.ndarray
    shell: np.ndarray
    face: np.ndarray


def _union(solids: list[_Solid]) -> _Union:
    """Unite ``solids`` with manifold3d and read back where each output face came from."""
    import manifold3d as mf

    union = mf.Manifold.batch_boolean([s.solid for s in solids], mf.OpType.Add)
    if union.status() != mf.Error.NoError:
        raise RuntimeError(f"manifold3d union failed: {union.status()}")
    mesh = union.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64).reshape(-1, 3)
    merge_from = np.asarray(mesh.merge_from_vert, dtype=np.int64)
    if len(merge_from):  # property seams only; positions are shared
        remap = np.arange(len(vertices))
        remap[merge_from] = np.asarray(mesh.merge_to_vert, dtype=np.int64)
        faces = remap[faces]
    shell_of = {s.original_id: s.shell for s in solids}
    runs = np.diff(np.asarray(mesh.run_index, dtype=np.int64)) // 3
    shell = [shell_of[int(i)] for i in np.asarray(mesh.run_original_id)]
    return _Union(vertices=vertices, faces=faces, shell=np.repeat(shell, runs).astype(np.int64),
                  face=np.asarray(mesh.face_id, dtype=np.int64))


@dataclass(frozen=True)
class _Outcome:
    """What :func:`_unite` made.

    ``united`` maps the first source shell of each body made of several to
    ``(source shells, (k, 3) faces into vertices)``; ``alone`` shells touch no
    other; ``refused`` open shells are kept as they are; ``absorbed`` shells
    left no face in the union.
    """

    vertices: np.ndarray
    united: dict[int, tuple[list[int], np.ndarray]]
    alone: list[int]
    refused: list[int]
    absorbed: list[int]


def _unite(solids: list[_Solid], tol: ShellTolerances) -> _Outcome:
    """Union of the solids, refusing capped shells whose caps would stay visible."""
    refused: list[int] = []
    live = solids
    while len(live) > 1:
        union = _union(live)
        bad = _visible_caps(union, live, tol)
        if not bad:
            break
        refused += bad
        live = [s for s in live if s.shell not in refused]
    if len(live) <= 1:  # nothing left to unite with: kept as it is
        return _Outcome(np.zeros((0, 3)), {}, [], refused, [])
    body = shell_labels(union.faces)
    united, alone = {}, []
    for b in range(int(body.max()) + 1):
        idx = np.flatnonzero(body == b)
        sources = sorted(set(union.shell[idx].tolist()))
        if len(sources) == 1:
            alone.append(sources[0])  # untouched: its own faces are kept, in file order
        else:
            united[sources[0]] = (sources, union.faces[idx])
    present = set(alone) | {k for sources, _ in united.values() for k in sources}
    absorbed = [s.shell for s in live if s.shell not in present]
    return _Outcome(union.vertices, united, alone, refused, absorbed)


def _visible_caps(union: _Union, live: list[_Solid], tol: ShellTolerances) -> list[int]:
    """Capped shells whose caps keep more than ``cap_visible_share`` of their area outside."""
    area = face_areas(union.vertices, union.faces)
    bad = []
    for s in live:
        if s.cap_area <= 0:
            continue
        cap = (union.shell == s.shell) & (union.face >= s.n_own)
        if area[cap].sum() > tol.cap_visible_share * s.cap_area:
            bad.append(s.shell)
    return bad


def _concatenate(vertices: np.ndarray, bodies: list[np.ndarray], union_vertices: np.ndarray,
                 at_union: set[int]) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of ``bodies`` ((k, 3) faces into ``vertices``, or for the positions in
    ``at_union`` into ``union_vertices``); vertices no face uses are dropped."""
    offset = len(vertices)
    faces = [b + offset if i in at_union else b for i, b in enumerate(bodies)]
    v = np.vstack([vertices, union_vertices])
    used, local = np.unique(np.vstack(faces), return_inverse=True)
    return v[used], local.reshape(-1, 3).astype(np.int64)


def _notes(out: _Outcome, unclosable: list[int], solids: list[_Solid]) -> list[str]:
    """Report lines of the union, one per kind of outcome."""
    notes = []
    groups = list(out.united.values())
    if groups:
        in_groups = {k for sources, _ in groups for k in sources}
        capped = [s.shell for s in solids if s.cap_area > 0 and s.shell in in_groups]
        closed = (f" (after closing the open ends of {_count(len(capped), 'shell')} inside "
                  "the other shells)") if capped else ""
        notes.append(f"united {len(in_groups)} overlapping or touching shells into "
                     f"{_count(len(groups), 'body', 'bodies')}{closed}")
    if len(out.alone) == 1:
        notes.append("kept 1 shell that touches no other as a separate body")
    elif out.alone:
        notes.append(f"kept {len(out.alone)} shells that touch no other as "
                     f"{len(out.alone)} separate bodies")
    if out.absorbed:
        notes.append(f"removed {_count(len(out.absorbed), 'shell')} lying wholly inside another")
    if unclosable:
        notes.append(f"kept {_as_they_are(len(unclosable))}: the boundary cannot be closed "
                     "(a loop touches itself or an edge has three faces)")
    if out.refused:
        notes.append(f"kept {_as_they_are(len(out.refused))}: closing the open ends would add "
                     "surface outside the other shells")
    return notes


def _as_they_are(n: int) -> str:
    """``"1 open shell as it is"``, ``"2 open shells as they are"``."""
    return "1 open shell as it is" if n == 1 else f"{n} open shells as they are"


def _count(n: int, noun: str, plural: str | None = None) -> str:
    """``"1 shell"``, ``"2 shells"``."""
    return f"1 {noun}" if n == 1 else f"{n} {plural or noun + 's'}"
