"""Map SDF segments to a category's part vocabulary, from shape cues in the canonical frame.

The segmentation (:mod:`planner.segmentation`) knows nothing of part names.
This module proposes one for each segment from what the category registry
(:mod:`planner.categories`) says about the canonical frame (``+z`` long / up
axis from the butt or base at ``z = 0``, ``+x`` towards the symmetry-breaking
feature) and from the object's own geometry:

- **hammer**: the head is the top zone, from the lowest point near the axis
  where the cross-section becomes much wider than the handle,
- **screwdriver**: the shaft is the thin part towards ``+z``, above the
  highest point that is as wide as the handle,
- **flashlight**: the head is the top zone above the largest outward step
  of the radius profile (measured on the ``-x`` side, away from switches),
  down to where its flare starts,
- **spray bottle**: the trigger head is everything above the first outward
  step over the bottle's neck, plus what lies outside the bottle's revolved
  profile towards ``+x`` (the trigger reaching down over the shoulder),
- **mug**: the handle is the (thin) material outside the body's outer
  radius on the side of the farthest vertices (``+x`` in the canonical frame).

Each rule labels every face with a *zone* (a part, or unknown); a segment is
mapped to the part holding the largest share of its area when that share is
at least :attr:`MappingParams.min_share`, otherwise to ``None`` (left for the
tutor). Over-segmentation is welcome: several segments map to one part.

All lengths are metres in the object frame, which must be the category's
canonical frame (generated objects and imported meshes aligned to it).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner import categories

log = logging.getLogger(__name__)

UNKNOWN = -1
"""Zone of a face that no rule claims."""


@dataclass(frozen=True)
class MappingParams:
    """Thresholds of the part-mapping rules, in one place.

    ``min_share``: a segment is mapped to a part holding at least this share
    of its area, otherwise left to the tutor. ``profile_bins``: z slices of
    the radius profile. ``hammer_head_width``: the head starts where the
    radius exceeds this multiple of the handle's. ``shaft_width``: a
    screwdriver is handle where wider than this multiple of the shaft radius.
    ``step_window``: length fraction averaged on each side of a candidate
    radius step. ``mug_margin``: relative margin beyond the body's outer
    radius for handle faces. ``mug_tip``: vertices within this relative
    distance of a mug's largest radius show the side its handle is on.
    ``side_normal_z``: faces with ``|n_z|`` below this count as side walls for
    radius profiles. ``neck_step``: a spray bottle's trigger head starts where
    the radius first exceeds the neck's by this fraction. ``flare_rise``: a
    flashlight head reaches down its flare while the radius is above the
    narrowest below it by this fraction. ``profile_margin``: relative margin
    beyond a bottle's revolved profile for trigger faces.
    """

    min_share: float = 0.6
    profile_bins: int = 80
    hammer_head_width: float = 1.6
    shaft_width: float = 2.0
    step_window: float = 0.08
    mug_margin: float = 0.04
    mug_tip: float = 0.04
    side_normal_z: float = 0.7
    neck_step: float = 0.1
    flare_rise: float = 0.03
    profile_margin: float = 0.1


PARAMS = MappingParams()


@dataclass(frozen=True)
class FaceGeometry:
    """Per-face quantities the rules use, all (F,) float64 unless stated.

    ``centroid`` (F, 3) and ``normal`` (F, 3) in the object frame (metres,
    unit outward normals), ``area`` m^2, ``radius`` distance of the centroid
    from the z axis, ``sdf`` metric SDF (metres), ``length`` the object's
    extent along z from ``z = 0`` (its maximum vertex z, metres),
    ``vertices`` (V, 3) the mesh vertices and ``faces`` (F, 3) int64.
    ``points`` (S, 3) and ``point_normal`` (S, 3): points spread over the
    surface by area (a fixed seed) with their face's normal, so that profiles
    along z do not depend on how the surface is triangulated (a long face of
    an imported cylinder has one centroid but covers its whole height).
    """

    centroid: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    radius: np.ndarray
    sdf: np.ndarray
    length: float
    vertices: np.ndarray
    faces: np.ndarray
    points: np.ndarray
    point_normal: np.ndarray


def _surface_points(tri: np.ndarray, area: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points on triangles ``tri`` (F, 3, 3) by area; returns (points (n, 3), face (n,))."""
    rng = np.random.default_rng(0)  # fixed: the same mesh always gets the same zones
    total = float(area.sum())
    if total <= 0 or len(tri) == 0:
        return tri.mean(axis=1), np.arange(len(tri))
    face = np.searchsorted(np.cumsum(area) / total, rng.random(n), side="right")
    face = np.minimum(face, len(tri) - 1)
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1.0
    u[flip], w[flip] = 1.0 - u[flip], 1.0 - w[flip]
    t = tri[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0]), face


def face_geometry(vertices: np.ndarray, faces: np.ndarray, sdf: np.ndarray,
                  n_points: int = 20000) -> FaceGeometry:
    """Collect :class:`FaceGeometry` of a mesh (vertices (V, 3), faces (F, 3), sdf (F,))."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    dbl = np.linalg.norm(cross, axis=1)
    normal = cross / np.where(dbl > 0, dbl, 1.0)[:, None]
    c = tri.mean(axis=1)
    zmax = float(v[np.unique(f), 2].max())
    points, point_face = _surface_points(tri, 0.5 * dbl, n_points)
    return FaceGeometry(
        centroid=c,
        normal=normal,
        area=0.5 * dbl,
        radius=np.hypot(c[:, 0], c[:, 1]),
        sdf=np.asarray(sdf, dtype=np.float64),
        length=max(zmax, 1e-9),
        vertices=v,
        faces=f,
        points=points,
        point_normal=normal[point_face],
    )


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """Median of ``values`` (n,) under non-negative ``weights`` (n,); NaN if empty."""
    x = np.asarray(values, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if len(x) == 0 or w.sum() <= 0:
        return float("nan")
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    return float(x[o][np.searchsorted(cw, 0.5 * cw[-1])])


def radius_profile(
    g: FaceGeometry, mask: np.ndarray, bins: int, *, reduce: str = "mean"
) -> tuple[np.ndarray, np.ndarray]:
    """Radius of the surface points in ``mask`` (S,) bool per z slice.

    Returns ``(z_centres (bins,), radius (bins,))`` over ``[0, length]``;
    slices without points are filled from the nearest slice that has some.
    ``reduce`` is ``"mean"`` (area-weighted mean, the points being spread by
    area) or ``"max"``.
    """
    z = g.points[mask, 2]
    r = np.hypot(g.points[mask, 0], g.points[mask, 1])
    edges = np.linspace(0.0, g.length, bins + 1)
    idx = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, bins - 1)
    if reduce == "max":
        prof = np.full(bins, -np.inf)
        np.maximum.at(prof, idx, r)
        has = np.isfinite(prof)
    else:
        cnt = np.bincount(idx, minlength=bins)
        prof = np.bincount(idx, r, bins) / np.maximum(cnt, 1)
        has = cnt > 0
    centres = 0.5 * (edges[1:] + edges[:-1])
    if not np.any(has):
        return centres, np.zeros(bins)
    prof = np.interp(centres, centres[has], prof[has])
    return centres, prof


def _side_points(g: FaceGeometry, p: MappingParams) -> np.ndarray:
    """(S,) bool: points on side walls on the ``-x`` half, away from handles and triggers."""
    return (np.abs(g.point_normal[:, 2]) < p.side_normal_z) & (g.points[:, 0] <= 0)


def largest_step(
    z: np.ndarray, profile: np.ndarray, lo: float, hi: float, window: int
) -> tuple[float, float]:
    """Largest outward step of a profile between z = ``lo`` and ``hi``.

    Score of a split between slices ``k - 1`` and ``k``: mean of the ``window``
    slices above minus mean of the ``window`` slices below. Returns
    ``(z of the split, step height)``; ``(nan, 0)`` if no split fits.
    """
    n = len(profile)
    c = np.r_[0.0, np.cumsum(profile)]
    k = np.arange(window, n - window + 1)
    if len(k) == 0:
        return float("nan"), 0.0
    above = (c[k + window] - c[k]) / window
    below = (c[k] - c[k - window]) / window
    dz = z[1] - z[0] if n > 1 else 0.0
    zsplit = z[k] - 0.5 * dz
    ok = (zsplit >= lo) & (zsplit <= hi)
    if not np.any(ok):
        return float("nan"), 0.0
    score = np.where(ok, above - below, -np.inf)
    best = int(np.argmax(score))
    return float(zsplit[best]), float(score[best])


def _vertex_radius(g: FaceGeometry) -> tuple[np.ndarray, np.ndarray]:
    used = np.unique(g.faces)
    v = g.vertices[used]
    return v, np.hypot(v[:, 0], v[:, 1])


# ----------------------------------------------------------------------------
# category rules: (F,) int64 zone per face, an index into the part names
# ----------------------------------------------------------------------------


def _hammer(g: FaceGeometry, names: tuple[str, ...], p: MappingParams) -> np.ndarray:
    head, handle = names.index("head"), names.index("handle")
    L = g.length
    band = (g.centroid[:, 2] > 0.2 * L) & (g.centroid[:, 2] < 0.6 * L)
    r_handle = weighted_median(g.radius[band], g.area[band]) if np.any(band) else np.nan
    if not np.isfinite(r_handle) or r_handle <= 0:
        r_handle = weighted_median(g.radius, g.area)
    thr = p.hammer_head_width * r_handle
    v, vr = _vertex_radius(g)
    # wide vertices near the axis: the underside of the head around the handle
    # (a claw curving down far out in -x must not pull the split down)
    wide = (v[:, 2] > 0.5 * L) & (vr > thr) & (np.abs(v[:, 0]) < 2.5 * thr)
    z_split = float(v[wide, 2].min()) if np.any(wide) else 0.85 * L
    zone = np.where(g.centroid[:, 2] >= z_split - 1e-6 * L, head, handle)
    zone[(g.radius > thr) & (g.centroid[:, 2] > 0.5 * L)] = head
    return zone


def _screwdriver(g: FaceGeometry, names: tuple[str, ...], p: MappingParams) -> np.ndarray:
    shaft, handle = names.index("shaft"), names.index("handle")
    L = g.length
    z = g.centroid[:, 2]
    band = (z > 0.8 * L) & (z < 0.95 * L) & (np.abs(g.normal[:, 2]) < p.side_normal_z)
    if not np.any(band):
        band = z > 0.8 * L
    r_shaft = weighted_median(g.radius[band], g.area[band])
    thr = p.shaft_width * r_shaft
    v, vr = _vertex_radius(g)
    wide = vr > thr
    z_split = float(v[wide, 2].max()) if np.any(wide) else 0.5 * L
    return np.where(z > z_split + 1e-6 * L, shaft, handle)


def _flashlight(g: FaceGeometry, names: tuple[str, ...], p: MappingParams) -> np.ndarray:
    head, body = names.index("head"), names.index("body")
    L = g.length
    z, prof = radius_profile(g, _side_points(g, p), p.profile_bins)
    window = max(2, int(round(p.step_window * p.profile_bins)))
    z_split, step = largest_step(z, prof, 0.5 * L, 0.95 * L, window)
    if not np.isfinite(z_split) or step <= 0:
        z_split = 0.75 * L
    else:
        # a flared head starts where its radius starts to rise: walk down from
        # the step while the slice below is still wider than the narrowest of
        # the window under it (a tapered body rises too, but more gently)
        dz = z[1] - z[0]
        k = int(np.searchsorted(z, z_split))
        while k > window and z[k - 1] > 0.5 * L:
            under = float(prof[k - 1 - window:k - 1].min())
            if prof[k - 1] <= (1.0 + p.flare_rise) * under or prof[k - 1] > prof[k] * 1.001:
                break
            k -= 1
        z_split = float(z[k] - 0.5 * dz)
    return np.where(g.centroid[:, 2] >= z_split, head, body)


def _spray_bottle(g: FaceGeometry, names: tuple[str, ...], p: MappingParams) -> np.ndarray:
    trig, bottle = names.index("trigger_head"), names.index("bottle")
    L = g.length
    zc = g.centroid[:, 2]
    z, prof = radius_profile(g, _side_points(g, p), p.profile_bins)
    body_r = float(np.median(prof[(z > 0.1 * L) & (z < 0.5 * L)]))
    # shoulder: the highest slice of the lower body still near its full radius
    full = np.flatnonzero((prof > 0.75 * body_r) & (z < 0.8 * L))
    z_shoulder = float(z[full.max()]) if len(full) else 0.5 * L
    # neck: the narrowest slice above the shoulder; the trigger head starts at
    # the first outward step above it (a collar, or the housing itself)
    upper = np.flatnonzero((z > z_shoulder) & (z < 0.95 * L))
    if len(upper):
        k_neck = int(upper[np.argmin(prof[upper])])
        r_neck = float(prof[k_neck])
        wider = np.flatnonzero(prof[k_neck:] > (1.0 + p.neck_step) * r_neck)
        dz = z[1] - z[0]
        z_split = float(z[k_neck + wider[0]] - 0.5 * dz) if len(wider) else float(z[k_neck])
    else:
        z_split, r_neck = z_shoulder, body_r
    zone = np.where(zc >= z_split, trig, bottle)
    # the trigger (and anything else of the head) reaching down towards +x lies
    # outside the bottle's revolved profile, measured on the side away from it
    _, outer = radius_profile(g, g.points[:, 0] <= 0, p.profile_bins, reduce="max")
    edges = np.linspace(0.0, L, p.profile_bins + 1)
    idx = np.clip(np.searchsorted(edges, zc, side="right") - 1, 0, len(z) - 1)
    limit = outer[idx] * (1.0 + p.profile_margin) + p.profile_margin * 0.1 * body_r
    zone[(g.centroid[:, 0] > 0) & (g.radius > limit) & (zc > 0.5 * z_split)] = trig
    return zone


def _mug(g: FaceGeometry, names: tuple[str, ...], p: MappingParams) -> np.ndarray:
    body, handle = names.index("body"), names.index("handle")
    # the handle's side: +x in the canonical frame, found from the farthest vertices so that
    # a mug turned about its axis (pybullet_data's mug.obj points its handle to +y) works too
    v, vr = _vertex_radius(g)
    tip = v[vr >= (1.0 - p.mug_tip) * vr.max(), :2].sum(axis=0)
    side = tip / np.linalg.norm(tip) if np.linalg.norm(tip) > 0 else np.array([1.0, 0.0])
    x = g.centroid[:, :2] @ side
    # outer radius of the body per slice, from the side facing away from the handle
    z, outer = radius_profile(g, g.points[:, :2] @ side <= 0, p.profile_bins, reduce="max")
    edges = np.linspace(0.0, g.length, p.profile_bins + 1)
    idx = np.clip(np.searchsorted(edges, g.centroid[:, 2], side="right") - 1, 0, len(z) - 1)
    r_body = float(np.max(outer))
    limit = np.maximum(outer[idx], 0.0) * (1.0 + p.mug_margin) + p.mug_margin * 0.1 * r_body
    zone = np.full(len(g.area), body, dtype=np.int64)
    zone[(x > 0) & (g.radius > limit)] = handle
    return zone


RULES: dict[str, Callable[[FaceGeometry, tuple[str, ...], MappingParams], np.ndarray]] = {
    "hammer": _hammer,
    "screwdriver": _screwdriver,
    "flashlight": _flashlight,
    "spray_bottle": _spray_bottle,
    "mug": _mug,
}
"""Zone rule per category name; a category without a rule leaves every segment to the tutor."""


# ----------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------


def face_zones(
    vertices: np.ndarray,
    faces: np.ndarray,
    sdf: np.ndarray,
    category: str,
    params: MappingParams = PARAMS,
) -> np.ndarray:
    """Part zone of every face from the category's rule.

    Parameters
    ----------
    vertices : (V, 3) float
      Metres, canonical category frame.
    faces : (F, 3) int
    sdf : (F,) float
      Metric SDF per face (metres).
    category : str
      Category name (:data:`planner.categories.CATEGORIES`).

    Returns
    -------
    zone : (F,) int64
      Index into the category's ``part_names``, or :data:`UNKNOWN`.
    """
    cat = categories.get(category)
    rule = RULES.get(category)
    f = np.asarray(faces, dtype=np.int64)
    if rule is None:
        return np.full(len(f), UNKNOWN, dtype=np.int64)
    g = face_geometry(vertices, f, sdf)
    return np.asarray(rule(g, cat.part_names, params), dtype=np.int64)


def map_segments_to_parts(
    vertices: np.ndarray,
    faces: np.ndarray,
    segmentation,
    category: str,
    params: MappingParams = PARAMS,
) -> dict[int, str | None]:
    """Part name (or ``None`` for the tutor) of every segment of a segmentation.

    Parameters
    ----------
    vertices : (V, 3) float
      Metres, in the category's canonical frame.
    faces : (F, 3) int
    segmentation : planner.segmentation.Segmentation
      Uses ``segment`` (F,) int and ``sdf`` (F,) metres, ``n_segments``.
    category : str
      Category name.

    Returns
    -------
    dict
      ``{segment id: part name | None}`` for every id in ``0..n_segments-1``
      and every id present in ``segment``. A segment gets the part holding at
      least ``params.min_share`` of its area (face count for zero-area
      segments), else ``None``.
    """
    cat = categories.get(category)
    seg = np.asarray(segmentation.segment, dtype=np.int64)
    f = np.asarray(faces, dtype=np.int64)
    if len(seg) != len(f):
        raise ValueError(f"segmentation has {len(seg)} faces, mesh has {len(f)}")
    ids = sorted(set(range(int(segmentation.n_segments))) | set(np.unique(seg).tolist()))
    out: dict[int, str | None] = {int(i): None for i in ids}
    if len(f) == 0 or category not in RULES:
        return out
    zone = face_zones(vertices, f, segmentation.sdf, category, params)
    tri = np.asarray(vertices, dtype=np.float64)[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    n_parts = len(cat.part_names)
    known = zone >= 0
    _, seg_idx = np.unique(seg, return_inverse=True)
    uniq = np.unique(seg)
    n_seg = len(uniq)
    share = np.zeros((n_seg, n_parts))
    np.add.at(share, (seg_idx[known], zone[known]), area[known])
    total = np.bincount(seg_idx, area, n_seg)
    count = np.zeros((n_seg, n_parts))
    np.add.at(count, (seg_idx[known], zone[known]), 1.0)
    # zero-area segments vote by face count
    flat = total <= 0
    share[flat] = count[flat]
    total = np.where(flat, np.bincount(seg_idx, minlength=n_seg), total)
    frac = share / np.maximum(total, 1e-300)[:, None]
    best = np.argmax(frac, axis=1)
    for s, b, fr in zip(uniq, best, frac[np.arange(n_seg), best], strict=True):
        if fr >= params.min_share:
            out[int(s)] = cat.part_names[int(b)]
    n_none = sum(v is None for v in out.values())
    log.info("mapped %d of %d segments to %s parts", len(out) - n_none, len(out), category)
    return out
