"""Split SDF segments where the category's geometry says, then name them.

The SDF graph cut (:mod:`planner.segmentation`) separates parts that differ
in thickness. Where a category's parts do not (a claw hammer's head is
thinner than its handle, a thin cross-peen head may come out with the
handle, a mug's handle can be as thick as its wall), one segment spans two
parts and a majority vote (:func:`planner.part_mapping.map_segments_to_parts`)
can only give it one name, or none. This step runs after the graph cut:

1. every face gets a *zone* from the category's rule
   (:func:`planner.part_mapping.face_zones`: the cross-section profile along
   the tool axis in the canonical frame, the body's revolved profile),
2. a segment holding a substantial piece of two or more zones (at least
   :attr:`NamingParams.split_share` of a zone's area over the whole object,
   or :attr:`NamingParams.split_segment_share` of the segment) is split along
   the zone boundary; pieces of a split smaller than
   :attr:`NamingParams.min_piece` of the surface go back to the neighbouring
   piece they share most edges with,
3. every segment (split or not) is named by its majority zone when that holds
   at least ``min_share`` of its area,
4. a part name covering an implausible share of the surface for its category
   (:data:`AREA_SHARE`) is withheld: its segments are left to the tutor, and
   the reason is returned.

A naming that leaves a part of the category without faces, or withholds one,
is incomplete (:attr:`PartNaming.review`): such an object needs a tutor's
review before it can stand as a complete instance of its category.

The SDF segmentation itself is not changed: the split only refines it, and
segments that lie in one zone keep their id.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from planner import categories
from planner import part_mapping as pm

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NamingParams:
    """Thresholds of the split and naming step, in one place.

    ``split_share``: a segment is split when it holds at least this share of
    the area of two or more zones (each over the whole object).
    ``split_segment_share``: ... or a piece holding this share of the
    segment's own area. ``split_min_area``: each such piece is at least this
    share of the surface. ``min_piece``: connected pieces of a split below this share of
    the surface join their neighbour. ``split``: False keeps the segments as
    they are (only names them; ``--cgal-compatible`` results stay CGAL's).
    ``mapping``: the zone rules' thresholds.
    """

    split_share: float = 0.25
    split_segment_share: float = 0.1
    split_min_area: float = 0.01
    min_piece: float = 0.002
    split: bool = True
    mapping: pm.MappingParams = field(default_factory=pm.MappingParams)


PARAMS = NamingParams()

AREA_SHARE: dict[str, dict[str, tuple[float, float]]] = {
    "hammer": {"head": (0.05, 0.75), "handle": (0.25, 0.95)},
    "screwdriver": {"shaft": (0.03, 0.6), "handle": (0.4, 0.97)},
    "flashlight": {"head": (0.08, 0.75), "body": (0.25, 0.92)},
    "spray_bottle": {"trigger_head": (0.08, 0.6), "bottle": (0.4, 0.92)},
    "mug": {"body": (0.7, 0.99), "handle": (0.01, 0.25)},
}
"""``(lo, hi)`` share of an instance's surface each part plausibly covers, per category.

The generated data set's ground truth (seed 0) spans hammer head 22-53 %,
screwdriver shaft 10-44 %, flashlight head 24-50 %, trigger head 23-29 %,
mug handle 4-9 %; the ranges leave a wide margin for novel shapes. A part
without an entry is not checked.
"""


@dataclass(frozen=True)
class PartNaming:
    """Result of :func:`name_parts`; row ``i`` of ``segment`` is face ``i``.

    ``segment``: (F,) int64 segment id per face, ``0..n_segments-1``; an
    input segment that was not split keeps its id, the pieces of a split one
    take its id (the largest piece) and new ids after the input's.
    ``part_of_segment``: part name or ``None`` (left to the tutor) per id.
    ``split``: input segment ids that were split. ``part_share``: share of
    the surface named with each part (0 for a part no face is named with).
    ``withheld``: part name -> why its name was withheld.
    """

    segment: np.ndarray
    n_segments: int
    part_of_segment: dict[int, str | None]
    split: tuple[int, ...]
    part_share: dict[str, float]
    withheld: dict[str, str]

    def apply(self, segmentation):
        """``segmentation`` (a ``planner.segmentation.Segmentation``) with these segments."""
        return replace(segmentation, segment=self.segment, n_segments=self.n_segments)

    @property
    def review(self) -> tuple[str, ...]:
        """Why the naming is incomplete (empty when every category part is named)."""
        named = {n for n in self.part_of_segment.values() if n is not None}
        out = [f"{p}: {why}" for p, why in self.withheld.items()]
        out += [missing_part_reason(p) for p in self.part_share
                if p not in named and p not in self.withheld]
        return tuple(out)


def missing_part_reason(part: str) -> str:
    """The review reason of a category part that no face is named with."""
    return f"no face is named {part!r}"


def _face_area(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _adjacency(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    from planner.sdf import face_adjacency
    from planner.segmentation import merged_faces

    return face_adjacency(merged_faces(vertices, faces))


def _components(label: np.ndarray, adjacency: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected components of equal ``label`` (F,) over face pairs ``adjacency`` (E, 2)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(label)
    same = adjacency[label[adjacency[:, 0]] == label[adjacency[:, 1]]]
    g = sp.coo_matrix((np.ones(len(same)), (same[:, 0], same[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[::-1]


def _absorb_small(comp: np.ndarray, n_comp: int, area: np.ndarray, adjacency: np.ndarray,
                  movable: np.ndarray, min_area: float) -> np.ndarray:
    """Merge components below ``min_area`` into the neighbour sharing most edges with them.

    ``comp`` (F,) component per face, ``adjacency`` (E, 2) the face pairs
    along which pieces may join, ``movable`` (n_comp,) bool: only these may be
    absorbed. Smallest first; a component without neighbours stays. Returns
    the new ``comp``.
    """
    parent = np.arange(n_comp)
    comp_area = np.bincount(comp, area, n_comp)
    pairs = comp[adjacency]
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    for c in np.argsort(comp_area):
        c = int(c)
        if not movable[c] or parent[c] != c or comp_area[c] >= min_area:
            continue
        mine = pairs[:, 0] == c
        other = np.r_[pairs[mine, 1], pairs[pairs[:, 1] == c, 0]]
        if len(other) == 0:
            continue
        target = int(np.bincount(other).argmax())
        parent[c] = target
        comp_area[target] += comp_area[c]
        pairs[pairs == c] = target
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    # follow the chains of merges to their ends
    for _ in range(n_comp):
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    return parent[comp]


def split_segments(segment: np.ndarray, zone: np.ndarray, area: np.ndarray,
                   adjacency: np.ndarray, params: NamingParams = PARAMS
                   ) -> tuple[np.ndarray, tuple[int, ...]]:
    """Split segments holding substantial pieces of two or more zones.

    Parameters
    ----------
    segment : (F,) int
      Segment id per face, ``0..n-1``.
    zone : (F,) int
      Zone per face (part index or :data:`planner.part_mapping.UNKNOWN`).
    area : (F,) float
      Face areas, m^2.
    adjacency : (E, 2) int
      Face pairs sharing an edge.

    Returns
    -------
    (segment (F,) int64, split ids)
      Unsplit segments keep their id; a split segment's largest piece keeps
      its id and the other pieces get new ids from ``n`` on.
    """
    seg = np.asarray(segment, dtype=np.int64)
    zone = np.asarray(zone, dtype=np.int64)
    n_seg = int(seg.max()) + 1 if len(seg) else 0
    total = float(area.sum())
    if n_seg == 0 or total <= 0:
        return seg.copy(), ()
    n_zone = int(zone.max()) + 1 if np.any(zone >= 0) else 0
    known = zone >= 0
    inside = np.zeros((n_seg, max(n_zone, 1)))
    np.add.at(inside, (seg[known], zone[known]), area[known])
    zone_total = inside.sum(axis=0)
    seg_total = np.bincount(seg, area, n_seg)[:, None]
    substantial = (((inside >= params.split_share * np.maximum(zone_total, 1e-300))
                    | (inside >= params.split_segment_share * seg_total))
                   & (inside >= params.split_min_area * total))
    to_split = np.flatnonzero(substantial.sum(axis=1) >= 2)
    if len(to_split) == 0:
        return seg.copy(), ()
    # provisional label: (segment, zone) for the substantial zones of a split
    # segment; its other faces go with its largest substantial zone
    label = seg * (n_zone + 1)
    for s in to_split:
        faces = seg == s
        keep = substantial[s]
        main = int(np.argmax(np.where(keep, inside[s], -1.0)))
        z = np.where(known & keep[np.maximum(zone, 0)], zone, main)
        label[faces] = s * (n_zone + 1) + 1 + z[faces]
    comp, n_comp = _components(label, adjacency)
    movable = np.zeros(n_comp, dtype=bool)
    movable[np.unique(comp[np.isin(seg, to_split)])] = True
    # pieces join pieces of their own input segment only
    within = adjacency[seg[adjacency[:, 0]] == seg[adjacency[:, 1]]]
    comp = _absorb_small(comp, n_comp, area, within, movable, params.min_piece * total)
    # ids: every unsplit segment keeps its own; a split one's largest piece
    # keeps it, its other pieces are numbered after the input's segments
    out = seg.copy()
    next_id = n_seg
    for s in to_split:
        faces = np.flatnonzero(seg == s)
        pieces, piece_of = np.unique(comp[faces], return_inverse=True)
        piece_area = np.bincount(piece_of, area[faces], len(pieces))
        order = np.argsort(-piece_area, kind="stable")
        new = np.empty(len(pieces), dtype=np.int64)
        new[order[0]] = s
        new[order[1:]] = np.arange(next_id, next_id + len(pieces) - 1)
        next_id += len(pieces) - 1
        out[faces] = new[piece_of]
    split = tuple(int(s) for s in to_split if np.any(out[seg == s] != s))
    return out, split


def _names_by_majority(segment: np.ndarray, n_segments: int, zone: np.ndarray,
                       area: np.ndarray, names: tuple[str, ...], min_share: float
                       ) -> dict[int, str | None]:
    known = zone >= 0
    share = np.zeros((n_segments, len(names)))
    np.add.at(share, (segment[known], zone[known]), area[known])
    total = np.bincount(segment, area, n_segments)
    out: dict[int, str | None] = {}
    for s in range(n_segments):
        b = int(np.argmax(share[s]))
        out[s] = names[b] if total[s] > 0 and share[s, b] >= min_share * total[s] else None
    return out


def name_parts(vertices: np.ndarray, faces: np.ndarray, segmentation, category: str,
               params: NamingParams = PARAMS) -> PartNaming:
    """Split the segments of a segmentation where the category's zones say, and name them.

    Takes what :func:`planner.part_mapping.map_segments_to_parts` takes
    (vertices (V, 3) metres in the canonical frame, faces (F, 3), a
    ``Segmentation`` with ``segment`` and ``sdf``, a category name); a
    category without a zone rule keeps its segments, all left to the tutor.

    Returns
    -------
    PartNaming
    """
    cat = categories.get(category)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    seg = np.asarray(segmentation.segment, dtype=np.int64)
    if len(seg) != len(f):
        raise ValueError(f"segmentation has {len(seg)} faces, mesh has {len(f)}")
    n_in = max(int(segmentation.n_segments), int(seg.max()) + 1 if len(seg) else 0)
    if len(f) == 0 or category not in pm.RULES:
        return PartNaming(seg.copy(), n_in, {s: None for s in range(n_in)}, (),
                          {p: 0.0 for p in cat.part_names}, {})
    zone = pm.face_zones(v, f, segmentation.sdf, category, params.mapping)
    area = _face_area(v, f)
    if params.split:
        new, split = split_segments(seg, zone, area, _adjacency(v, f), params)
    else:
        new, split = seg.copy(), ()
    n_out = max(n_in, int(new.max()) + 1)
    names = _names_by_majority(new, n_out, zone, area, cat.part_names,
                               params.mapping.min_share)
    total = max(float(area.sum()), 1e-300)
    share = {p: float(sum(area[new == s].sum() for s, n in names.items() if n == p) / total)
             for p in cat.part_names}
    withheld = {}
    for part, (lo, hi) in AREA_SHARE.get(category, {}).items():
        s = share.get(part, 0.0)
        if s > 0 and not lo <= s <= hi:
            withheld[part] = (f"named on {s:.1%} of the surface, outside the plausible "
                              f"{lo:.0%}-{hi:.0%} for a {category}")
    for s, n in names.items():
        if n in withheld:
            names[s] = None
    if split:
        log.info("%s: split segments %s along the category's part zones", category, split)
    for p, why in withheld.items():
        log.info("%s: %s withheld (%s)", category, p, why)
    return PartNaming(new, n_out, names, split, share, withheld)
