"""Match a perceived object's segments to its category's parts (paper, section III-B).

Statistics are learned from the category's labelled training meshes
(:func:`learn_statistics`): for every part, the distribution of a few
frame-invariant features of its points in the canonical frame, normalised by
the object's length ``L`` along its ``z`` axis,

- ``t``: middle of the part's extent along the axis, ``z / L``;
- ``w``: width, the largest extent perpendicular to the axis, ``/ L``;
- ``r``: radial reach, how far the part extends from the axis, ``/ L``;
- ``c``: ``|cos|`` of the angle between the part's principal axis and ``z``
  (NaN, and left out, when the part is too squat to have one);

(extents and reaches rather than means, so that the half of a part one camera
sees gives about the same numbers as the whole surface), plus the frequencies
of the primitive types (:func:`planner.perception.fit_primitive`)
fitted to the part, the object's length, and which part fixes the canonical
``+x`` axis (the symmetry-breaking feature of :mod:`planner.categories`).

:func:`match_parts` tries the axis hypotheses a tabletop object allows: lying
(``z`` along its longest horizontal extent, either way), standing (``z`` along
the support normal) and upside down. Under each it places the object's axis, computes every
segment's features and gives each segment the part under which they are most
likely; the hypothesis whose segments and length are most likely wins. Each
matched part's frame follows :func:`planner.grasp_planner.part_frame`: the
estimated object axes, the origin at the part's estimated centre.

Frames: perceived points are in the robot frame; ``T_robot_obj`` is the
estimated canonical frame of the object, ``T_robot_part`` a part frame.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from planner.perception import PRIMITIVE_KINDS, PerceivedObject, Plane, fit_primitive

log = logging.getLogger(__name__)

FEATURES = ("t", "w", "r", "c")
"""Segment features, in the order of :attr:`PartStats.mean`."""

POSES = ("lying", "standing", "upside_down")
"""How an object can rest on the table: the axis hypotheses of :func:`match_parts`."""


@dataclass(frozen=True)
class MatchingParams:
    """Floors and thresholds of the matching (dimensionless unless noted)."""

    std_floor: tuple[float, float, float, float] = (0.06, 0.03, 0.04, 0.25)
    """Smallest standard deviation of each feature: partial, noisy views spread
    the features more than the training meshes do."""
    length_rel_std_floor: float = 0.12
    """Smallest standard deviation of the object length, relative to its mean."""
    kind_weight: float = 0.5
    """Weight of the primitive-type log-probability against the features."""
    max_part_z: float = 2.5
    """A part is found only if its best segment's RMS z-score is below this."""
    max_unexplained: float = 0.25
    """At most this fraction of the object's points may lie in segments whose
    features are more than ``max_part_z`` from the part they were given."""
    max_length_z: float = 3.5
    """The object's length may be this many standard deviations from the category's."""
    min_part_points: int = 20
    """A matched part needs at least this many points."""
    slice: float = 0.01
    """Slice length (metres) along a lying object's axis when placing the axis."""
    samples_per_part: int = 1500
    """Surface samples per training part."""
    pose_smoothing: float = 0.05
    """Smallest prior probability of a resting pose, so none is ruled out."""


PARAMS = MatchingParams()


class MatchError(ValueError):
    """The object does not look like the category (the message says which part or size)."""


@dataclass(frozen=True)
class PartStats:
    """Feature statistics of one part over the training meshes.

    ``mean``, ``std``: (4,) float64 in :data:`FEATURES` order. ``kinds``:
    probability of each primitive type. ``on_axis``: the part's frame origin
    (its surface centroid) lies on the object axis (radial offset < 5% of L).
    """

    part: str
    mean: np.ndarray
    std: np.ndarray
    kinds: dict[str, float]
    on_axis: bool
    n: int
    span: np.ndarray | None = None
    """(2,) mean normalised extent ``(z_lo, z_hi) / L`` of the part along the axis."""

    @property
    def round(self) -> bool:
        """Nearly a solid of revolution about the object axis: centred on it, mostly
        fitted by cylinders, principal axis along ``z`` (a handle, a mug's body)."""
        return bool(self.on_axis and self.kinds.get("cylinder", 0.0) >= 0.5
                    and self.mean[3] >= 0.8)


@dataclass(frozen=True)
class CategoryStats:
    """What matching knows about a category, learned from its labelled meshes.

    Attributes:
        category: category name.
        parts: one :class:`PartStats` per part, category order.
        length_mean, length_std: object length along ``z``, metres.
        x_rule: ``"offset"`` (``+x`` points from the axis to ``x_part``'s
            centroid), ``"spread"`` (``x`` is ``x_part``'s widest perpendicular
            direction, sign undetermined) or ``"free"`` (symmetric about ``z``).
        x_part: the part that fixes ``x`` (None for ``"free"``).
        n_objects: training meshes used.
    """

    category: str
    parts: tuple[PartStats, ...]
    length_mean: float
    length_std: float
    x_rule: str
    x_part: str | None
    n_objects: int
    x_far_sign: float = 1.0
    """For ``"spread"``: +1 if ``x_part`` reaches farther from the axis towards ``+x``
    than towards ``-x`` on the training meshes (on average), -1 otherwise."""
    pose_prior: dict[str, float] | None = None
    """Prior probability of each of :data:`POSES`: objects whose training meshes
    stand upright (:func:`stands_upright`) are expected standing, others lying;
    None = uniform."""

    def part(self, name: str) -> PartStats:
        for p in self.parts:
            if p.part == name:
                return p
        raise KeyError(f"no statistics for part {name!r} of {self.category!r}")

    def to_json_dict(self) -> dict:
        return {
            "category": self.category, "length_mean": self.length_mean,
            "length_std": self.length_std, "x_rule": self.x_rule, "x_part": self.x_part,
            "n_objects": self.n_objects, "x_far_sign": self.x_far_sign,
            "pose_prior": self.pose_prior,
            "parts": [{"part": p.part, "mean": p.mean.tolist(), "std": p.std.tolist(),
                       "kinds": dict(p.kinds), "on_axis": p.on_axis, "n": p.n,
                       "span": None if p.span is None else p.span.tolist()}
                      for p in self.parts],
        }

    @classmethod
    def from_json_dict(cls, d: dict) -> CategoryStats:
        parts = tuple(PartStats(p["part"], np.asarray(p["mean"], float),
                                np.asarray(p["std"], float), dict(p["kinds"]),
                                bool(p["on_axis"]), int(p["n"]),
                                None if p.get("span") is None else np.asarray(p["span"], float))
                      for p in d["parts"])
        return cls(d["category"], parts, float(d["length_mean"]), float(d["length_std"]),
                   d["x_rule"], d["x_part"], int(d["n_objects"]),
                   float(d.get("x_far_sign", 1.0)), d.get("pose_prior"))


@dataclass(frozen=True)
class MatchedPart:
    """A category part found on the perceived object.

    ``T_robot_part``: (4, 4) part frame in the robot frame; ``segments``: the
    perceived segments assigned to it; ``points``: (K, 3) its points;
    ``z_score``: RMS z-score of its best segment's features.
    """

    part: str
    T_robot_part: np.ndarray
    segments: tuple[int, ...]
    points: np.ndarray
    z_score: float


@dataclass(frozen=True)
class Match:
    """Result of :func:`match_parts`.

    Attributes:
        category: the category matched against.
        T_robot_obj: (4, 4) estimated canonical object frame, robot frame.
        parts: part name -> :class:`MatchedPart`, for every part found.
        segment_part: (S,) part name of each segment of ``segment``.
        hypothesis: ``"lying"``, ``"standing"`` or ``"upside_down"``.
        length: estimated object length along ``z``, metres.
        score: mean per-point log-likelihood of the winning hypothesis.
        segment: (N,) int64 segment of each perceived point as matched: the
            perceived segments, or those cut where the category's parts meet.
    """

    category: str
    T_robot_obj: np.ndarray
    parts: dict[str, MatchedPart]
    segment_part: tuple[str, ...]
    hypothesis: str
    length: float
    score: float
    segment: np.ndarray | None = None


# -- features -----------------------------------------------------------------------------


def features(local: np.ndarray, length: float) -> np.ndarray:
    """(4,) features of points ``local`` (N, 3) given in an object frame (axis = z
    through x = y = 0, z = 0 at the bottom) for an object of ``length`` metres."""
    z = local[:, 2]
    xy = local[:, :2]
    c = xy.mean(axis=0)
    t = float(np.percentile(z, 5) + np.percentile(z, 95)) / 2 / length
    r = float(np.percentile(np.linalg.norm(xy, axis=1), 95)) / length
    if len(local) >= 3:
        d = xy - c
        w_eig, w_vec = np.linalg.eigh(d.T @ d)
        proj = d @ w_vec[:, -1]
        w = float(np.percentile(proj, 98) - np.percentile(proj, 2)) / length
        q = local - local.mean(axis=0)
        _, sv, vt = np.linalg.svd(q, full_matrices=False)
        # the direction of a squat segment is meaningless (and view dependent)
        cz = float(abs(vt[0, 2])) if sv[0] > 1.5 * sv[1] else np.nan
    else:
        w, cz = 0.0, np.nan
    return np.array([t, w, r, cz])


def _sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int,
                    rng: np.random.Generator) -> np.ndarray:
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if area.sum() <= 0:
        return tri.mean(axis=1)
    i = rng.choice(len(faces), size=n, p=area / area.sum())
    r1, r2 = rng.random((2, n))
    s = np.sqrt(r1)
    return (tri[i, 0] * (1 - s)[:, None] + tri[i, 1] * (s * (1 - r2))[:, None]
            + tri[i, 2] * (s * r2)[:, None])


def learn_statistics(category: str, objects: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray,
                                                            Sequence[str]]], *,
                     seed: int = 0, params: MatchingParams = PARAMS) -> CategoryStats:
    """Learn a category's part statistics from labelled training meshes.

    Args:
        category: category name.
        objects: ``(vertices (V, 3) metres canonical frame, faces (F, 3),
            face_part (F,) int index into part_names (-1 = unlabelled),
            part_names)`` per training mesh.
        seed: seeds the surface sampling.

    Raises:
        ValueError: fewer than two meshes, or a part that no mesh has.
    """
    from planner import categories

    cat = categories.get(category)
    rng = np.random.default_rng(seed)
    feats: dict[str, list[np.ndarray]] = {p: [] for p in cat.part_names}
    kinds: dict[str, list[str]] = {p: [] for p in cat.part_names}
    offsets: dict[str, list[np.ndarray]] = {p: [] for p in cat.part_names}
    anis: dict[str, list[float]] = {p: [] for p in cat.part_names}
    origins: dict[str, list[float]] = {p: [] for p in cat.part_names}
    far: dict[str, list[float]] = {p: [] for p in cat.part_names}
    spans: dict[str, list[np.ndarray]] = {p: [] for p in cat.part_names}
    upright: list[bool] = []
    lengths = []
    for vertices, faces, face_part, names in objects:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        fp = np.asarray(face_part, dtype=np.int64)
        length = float(v[:, 2].max() - v[:, 2].min())
        z0 = float(v[:, 2].min())
        lengths.append(length)
        upright.append(stands_upright(v, f))
        for k, name in enumerate(names):
            if name not in feats:
                continue
            idx = np.flatnonzero(fp == k)
            if len(idx) == 0:
                continue
            pts = _sample_surface(v, f[idx], params.samples_per_part, rng)
            local = pts - [0.0, 0.0, z0]
            feats[name].append(features(local, length))
            spans[name].append(np.percentile(local[:, 2], [2, 98]) / length)
            kinds[name].append(fit_primitive(pts).kind)
            tri = v[f[idx]]
            area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                        axis=1)
            origin = (area[:, None] * tri.mean(axis=1)).sum(axis=0) / area.sum()
            offsets[name].append(origin[:2] / length)
            origins[name].append(float(np.linalg.norm(origin[:2])) / length)
            d = local[:, :2] - local[:, :2].mean(axis=0)
            ev = np.linalg.eigvalsh(d.T @ d)
            anis[name].append(float(np.sqrt(ev[1] / max(ev[0], 1e-12))))
            far[name].append(1.0 if abs(local[:, 0].max()) >= abs(local[:, 0].min()) else -1.0)
    if len(lengths) < 2:
        raise ValueError(f"need two or more labelled meshes of {category!r}, got {len(lengths)}")
    parts = []
    for name in cat.part_names:
        if not feats[name]:
            raise ValueError(f"no training mesh of {category!r} has part {name!r}")
        F = np.stack(feats[name])
        mean = np.array([np.nanmean(c) if np.isfinite(c).any() else 0.5 for c in F.T])
        std = np.array([np.nanstd(c) if np.isfinite(c).any() else 1.0 for c in F.T])
        counts = {k: (kinds[name].count(k) + 1) / (len(kinds[name]) + len(PRIMITIVE_KINDS))
                  for k in PRIMITIVE_KINDS}
        parts.append(PartStats(name, mean, std, counts,
                               bool(np.mean(origins[name]) < 0.05), len(F),
                               np.mean(spans[name], axis=0)))
    # +x: towards the part whose centroid sits off the axis along +x, else along the
    # widest perpendicular direction of the most anisotropic part, else free
    mean_off = {p: np.mean(offsets[p], axis=0) for p in cat.part_names}
    x_part = max(cat.part_names, key=lambda p: mean_off[p][0])
    if mean_off[x_part][0] > 0.1:
        rule = "offset"
    else:
        x_part = max(cat.part_names, key=lambda p: np.mean(anis[p]))
        rule = "spread" if np.mean(anis[x_part]) > 2.0 else "free"
        x_part = x_part if rule == "spread" else None
    sign = 1.0 if rule != "spread" or np.mean(far[x_part]) >= 0 else -1.0
    # objects that can stand are put down standing, the others lie on a side
    f_up = float(np.mean(upright))
    e = params.pose_smoothing
    pose_prior = {"lying": e + (1 - 3 * e) * (1 - f_up), "standing": e + (1 - 3 * e) * f_up,
                  "upside_down": e}
    return CategoryStats(category, tuple(parts), float(np.mean(lengths)), float(np.std(lengths)),
                         rule, x_part, len(lengths), sign, pose_prior)


def stands_upright(vertices: np.ndarray, faces: np.ndarray, *,
                   min_tip_deg: float = 12.0) -> bool:
    """Whether the object stands on its base (canonical ``z`` up) without tipping easily.

    The base is the set of vertices within 1 mm of the lowest ``z``; the object
    stands if the centre of mass projects inside the base's convex hull and
    tilting it over the nearest hull edge takes more than ``min_tip_deg``.
    A mug does (wide base, low centre), a hammer on its butt end does not.
    """
    import trimesh
    from scipy.spatial import ConvexHull, QhullError

    v = np.asarray(vertices, dtype=np.float64)
    mesh = trimesh.Trimesh(v, faces, process=False)
    com = np.asarray(mesh.center_mass if mesh.is_volume else v.mean(axis=0))
    z0 = v[:, 2].min()
    base = v[v[:, 2] < z0 + 1e-3, :2]
    try:
        hull = ConvexHull(base)
    except (QhullError, ValueError):
        return False
    # signed distance of the COM projection inside each hull edge (equations: n.x + d <= 0)
    inside = -(hull.equations[:, :2] @ com[:2] + hull.equations[:, 2])
    margin = float(inside.min())
    height = float(com[2] - z0)
    return bool(margin > 0 and np.degrees(np.arctan2(margin, max(height, 1e-9))) > min_tip_deg)


# -- hypotheses -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Hypothesis:
    name: str
    R: np.ndarray  # (3, 3) columns: provisional x, y, z of the object in the robot frame
    origin: np.ndarray  # (3,) axis point at the object's bottom, robot frame
    length: float


def _frame(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    z = z / np.linalg.norm(z)
    x = x_hint - (x_hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _hypotheses(points: np.ndarray, plane: Plane, params: MatchingParams) -> list[_Hypothesis]:
    from planner.perception import _trimmed_cylinder

    up = plane.normal
    c = points.mean(axis=0)
    q = points - c
    flat = q - np.outer(q @ up, up)
    _, _, vt = np.linalg.svd(flat, full_matrices=False)
    h = vt[0] - (vt[0] @ up) * up
    h /= np.linalg.norm(h)
    out = []
    for sign in (1.0, -1.0):
        z = sign * h
        R = _frame(z, up)  # x = up (provisional), y = lateral
        loc = q @ R
        zs = loc[:, 2]
        z_lo, z_hi = np.percentile(zs, [0.5, 99.5])
        lat = float(np.median(loc[:, 1]))
        # axis height: per slice, the top minus half the slice's width (round sections);
        # the points beyond the percentiles are outliers (and would give negative slices)
        sl = loc[(zs >= z_lo) & (zs <= z_hi)]
        b = np.floor((sl[:, 2] - z_lo) / params.slice).astype(np.int64)
        nb = int(b.max()) + 1
        top = np.full(nb, -np.inf)
        np.maximum.at(top, b, sl[:, 0])
        lo_l = np.full(nb, np.inf)
        hi_l = np.full(nb, -np.inf)
        np.minimum.at(lo_l, b, sl[:, 1])
        np.maximum.at(hi_l, b, sl[:, 1])
        ok = np.bincount(b, minlength=nb) >= 5
        # a section resting on the plane has its centre at half its top's height; one
        # lifted off it (a handle propped up by a head) is better given by its width
        floor = -float(c @ up + plane.offset)  # the plane's height in these coordinates
        est = np.maximum(top - (hi_l - lo_l) / 2, (top + floor) / 2)
        ht = float(np.median(est[ok])) if ok.any() else 0.0
        origin = c + R @ np.array([ht, lat, z_lo])
        out.append(_Hypothesis("lying", R, origin, float(z_hi - z_lo)))
    centre, _, _ = _trimmed_cylinder(points, up)
    height = plane.distance(points)
    base = centre - (centre @ up + plane.offset) * up  # axis point on the plane
    top = float(np.percentile(height, 99.5))
    out.append(_Hypothesis("standing", _frame(up, h), base, top))
    # upside down (a mug on its rim): the bottom is the top
    out.append(_Hypothesis("upside_down", _frame(-up, h), base + top * up, top))
    return out


def _loglik(F: np.ndarray, kinds: Sequence[str], stats: CategoryStats,
            params: MatchingParams) -> tuple[np.ndarray, np.ndarray]:
    """(S, P) log-likelihood and (S, P) RMS z-score of each segment under each part."""
    floor = np.asarray(params.std_floor)
    mean = np.stack([p.mean for p in stats.parts])
    std = np.maximum(np.stack([p.std for p in stats.parts]), floor)
    z = (F[:, None, :] - mean[None]) / std[None]
    known = np.isfinite(z)
    z = np.where(known, z, 0.0)
    ll = -0.5 * (z ** 2).sum(axis=2) - (known * np.log(std)[None]).sum(axis=2)
    kp = np.array([[p.kinds.get(k, 1e-3) for p in stats.parts] for k in kinds])
    ll = ll + params.kind_weight * np.log(kp)
    return ll, np.sqrt((z ** 2).sum(axis=2) / np.maximum(known.sum(axis=2), 1))


def match_parts(obj: PerceivedObject, plane: Plane, stats: CategoryStats, *,
                required: Sequence[str] | None = None,
                params: MatchingParams = PARAMS) -> Match:
    """Assign the object's segments to the category's parts and estimate the part frames.

    Args:
        obj: perceived object (robot frame) with its segments and primitives.
        plane: the support plane it stands on.
        stats: the category's statistics (:func:`learn_statistics`).
        required: parts that must be found (default: every part centred on the
            axis). Other parts may be missing, e.g. a mug's handle hidden behind
            its body; if it is the part that fixes ``+x``, ``x`` is then left free.

    Returns:
        The best :class:`Match` (its ``parts`` hold the parts found).

    Raises:
        MatchError: no hypothesis finds every part, or the object's size is
            implausible for the category.
    """
    pts = obj.points
    names = [p.part for p in stats.parts]
    required = set([p.part for p in stats.parts if p.on_axis] if required is None
                   else required)
    len_std = max(stats.length_std, params.length_rel_std_floor * stats.length_mean)
    bounds = _part_bounds(stats)
    best = None
    problems = []
    for hyp in _hypotheses(pts, plane, params):
        L = hyp.length
        lz = (L - stats.length_mean) / len_std
        if abs(lz) > params.max_length_z:
            problems.append(f"{hyp.name}: length {100 * L:.1f} cm is implausible for "
                            f"{stats.category} ({100 * stats.length_mean:.0f} +- "
                            f"{100 * len_std:.0f} cm)")
            continue
        local = (pts - hyp.origin) @ hyp.R
        # the segments as perceived, and cut where the category's parts meet along
        # the axis (a flashlight's head flares out of its body without a concavity)
        variants = [obj.segment]
        cut = _axis_split(obj.segment, local[:, 2] / L, bounds, params)
        if cut is not None:
            variants.append(cut)
        for seg in variants:
            kinds = [p.kind for p in obj.primitives] if seg is obj.segment else [
                fit_primitive(pts[seg == k]).kind for k in range(int(seg.max()) + 1)]
            res = _evaluate(hyp, local, seg, kinds, stats, required, lz, params)
            if isinstance(res, str):
                problems.append(f"{hyp.name}{'' if seg is obj.segment else ' (cut)'}: {res}")
            elif best is None or res[0] > best[0]:
                best = (*res, hyp, local, seg)
    if best is None:
        raise MatchError(f"the object does not match category {stats.category!r}: "
                         + "; ".join(dict.fromkeys(problems)))
    score, assign, part_z, hyp, local, seg = best
    R = _x_axis(hyp, local, seg, assign, names, stats)
    T_robot_obj = np.eye(4)
    T_robot_obj[:3, :3] = R
    T_robot_obj[:3, 3] = hyp.origin
    parts = {}
    for k, name in enumerate(names):
        if name not in part_z:
            continue
        segs = tuple(int(s) for s in np.flatnonzero(assign == k))
        mask = np.isin(seg, segs)
        loc = (pts[mask] - hyp.origin) @ R
        zc = float(np.mean(np.percentile(loc[:, 2], [2, 98])))
        xy = np.zeros(2) if stats.part(name).on_axis else loc[:, :2].mean(axis=0)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = hyp.origin + R @ np.array([xy[0], xy[1], zc])
        parts[name] = MatchedPart(name, T, segs, pts[mask], part_z[name])
    log.info("matched %s (%s, L = %.3f m, score %.2f): %s", stats.category, hyp.name,
             hyp.length, score, {n: p.segments for n, p in parts.items()})
    return Match(stats.category, T_robot_obj, parts, tuple(names[a] for a in assign), hyp.name,
                 hyp.length, score, seg)


def _part_bounds(stats: CategoryStats) -> np.ndarray:
    """Normalised axis positions where parts stacked along the axis meet (training
    means); parts whose spans overlap (a mug's handle beside its body) give none."""
    on = sorted((p for p in stats.parts if p.span is not None), key=lambda p: p.mean[0])
    return np.array([(a.span[1] + b.span[0]) / 2 for a, b in zip(on, on[1:], strict=False)
                     if a.span[1] <= b.span[0] + 0.05])


def _axis_split(seg: np.ndarray, t: np.ndarray, bounds: np.ndarray,
                params: MatchingParams) -> np.ndarray | None:
    """Segments cut at the part boundaries ``bounds`` along the axis (``t`` (N,) = z / L).

    A segment is cut only where both sides keep ``min_part_points`` points.
    Returns new (N,) labels, or None if nothing was cut.
    """
    if len(bounds) == 0:
        return None
    out = seg.copy()
    nxt = int(seg.max()) + 1
    cut = False
    for s in range(int(seg.max()) + 1):
        idx = np.flatnonzero(seg == s)
        slot = np.searchsorted(bounds, t[idx])
        present = np.unique(slot)
        if len(present) < 2:
            continue
        counts = np.array([(slot == k).sum() for k in present])
        if (counts < params.min_part_points).any():
            continue
        for k in present[1:]:
            out[idx[slot == k]] = nxt
            nxt += 1
        cut = True
    return out if cut else None


def _evaluate(hyp: _Hypothesis, local: np.ndarray, seg: np.ndarray, kinds: list[str],
              stats: CategoryStats, required: set[str], lz: float, params: MatchingParams):
    """Assign segments to parts under one hypothesis: ``(score, assign (S,), part
    z-scores)`` or a string saying why the hypothesis fails."""
    L = hyp.length
    S = int(seg.max()) + 1
    n_seg = np.bincount(seg, minlength=S)
    names = [p.part for p in stats.parts]
    F = np.stack([features(local[seg == s], L) for s in range(S)])
    ll, zs = _loglik(F, kinds, stats, params)
    assign = np.argmax(ll, axis=1)
    score = float((n_seg * ll[np.arange(S), assign]).sum() / n_seg.sum()) - 0.5 * lz ** 2
    if stats.pose_prior:
        score += float(np.log(stats.pose_prior.get(hyp.name, 1.0 / len(POSES))))
    missing = []
    part_z = {}
    for k, name in enumerate(names):
        mine = np.flatnonzero(assign == k)
        # the part as a whole (the union of its segments: one view often breaks a
        # part into several convex patches) must look like the part
        z_part = np.inf
        if n_seg[mine].sum() >= params.min_part_points:
            Fu = features(local[np.isin(seg, mine)], L)[None]
            _, zu = _loglik(Fu, [kinds[int(mine[np.argmax(n_seg[mine])])]], stats, params)
            z_part = float(min(zu[0, k], zs[mine, k].min()))
        if z_part <= params.max_part_z:
            part_z[name] = z_part
        elif name in required:
            missing.append(name)
        else:
            score -= 1.0  # an optional part that is not seen costs a little
    if missing:
        return f"no segment looks like the {', '.join(missing)}"
    # points that look like no part at all, whichever part they were given
    lost = zs.min(axis=1) > params.max_part_z + 1.0
    bad = float(n_seg[lost].sum() / n_seg.sum())
    if bad > params.max_unexplained:
        return f"{100 * bad:.0f}% of the points look like no part of a {stats.category}"
    return score, assign, part_z


def _x_axis(hyp: _Hypothesis, local: np.ndarray, seg: np.ndarray, assign: np.ndarray,
            names: list[str], stats: CategoryStats) -> np.ndarray:
    """Object axes (3, 3) with ``+x`` fixed by the category's rule."""
    z = hyp.R[:, 2]
    x = hyp.R[:, 0]
    if stats.x_rule != "free" and stats.x_part in names:
        k = names.index(stats.x_part)
        if not (assign == k).any():
            return _frame(z, x)
        mask = np.isin(seg, np.flatnonzero(assign == k))
        xy = local[mask, :2]
        if len(xy) >= 3:
            if stats.x_rule == "offset":
                d = xy.mean(axis=0)
            else:
                c = xy - xy.mean(axis=0)
                _, vec = np.linalg.eigh(c.T @ c)
                d = vec[:, -1]
                # sign: towards the side where the part reaches farther from the axis
                proj = xy @ d
                if (abs(proj.max()) >= abs(proj.min())) != (stats.x_far_sign > 0):
                    d = -d
            if np.linalg.norm(d) > 1e-9:
                x = hyp.R[:, :2] @ (d / np.linalg.norm(d))
    return _frame(z, x)
