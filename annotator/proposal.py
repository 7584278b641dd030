"""Propose which segment of a newly segmented instance is which named part.

The reference is the other labelled instances of the same category: every
labelled segment there is a sample with three features, all comparable
across instances because every object is in its category's canonical frame:

- ``z``: area-weighted centroid height along the canonical +z axis, as a
  fraction of the object's z extent (a hammer's head is near 1, its handle
  lower);
- ``sdf``: area-weighted mean shape diameter, as a fraction of the object's
  largest extent (thin shafts vs. thick heads and bodies);
- ``area``: the segment's share of the surface.

Each segment of the new instance takes the part name of its nearest sample
(features scaled by their spread over the samples). With no labelled
instance the proposal falls back to ``planner.part_mapping``.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

FEATURE_WEIGHTS = np.array([1.0, 0.7, 0.3])
"""Weights of (z, sdf, area) in the nearest-sample distance."""


def segment_features(vertices: np.ndarray, faces: np.ndarray, face_segment: np.ndarray,
                     face_sdf: np.ndarray | None, n_segments: int | None = None) -> np.ndarray:
    """Per-segment features (see the module docstring).

    Args:
        vertices: (V, 3) float, metres, canonical category frame.
        faces: (F, 3) int.
        face_segment: (F,) int segment id per face.
        face_sdf: (F,) float shape diameter per face in metres, or None (feature 0).
        n_segments: number of segments (default ``face_segment.max() + 1``).

    Returns:
        (n_segments, 3) float64 ``[z, sdf, area]``; rows of empty segments are NaN.
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    zc = tri[:, :, 2].mean(axis=1)
    seg = np.asarray(face_segment, dtype=np.int64)
    n = int(seg.max()) + 1 if n_segments is None else int(n_segments)
    lo, hi = v.min(axis=0), v.max(axis=0)
    z_ext = max(hi[2] - lo[2], 1e-12)
    size = max(float((hi - lo).max()), 1e-12)
    a = np.bincount(seg, weights=area, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = (np.bincount(seg, weights=area * (zc - lo[2]), minlength=n) / a) / z_ext
        if face_sdf is None:
            s = np.zeros(n)
        else:
            s = np.bincount(seg, weights=area * np.asarray(face_sdf), minlength=n) / a / size
    out = np.stack([z, s, a / max(area.sum(), 1e-18)], axis=1)
    out[a <= 0] = np.nan
    return out


def reference_samples(store, category: str, *, exclude: int | None = None
                      ) -> tuple[np.ndarray, list[str]]:
    """Labelled segments of a category's other instances as feature samples.

    Returns:
        ``(features (k, 3) float64, part name per sample)``.
    """
    feats, names = [], []
    for obj in store.list_objects(category):
        if obj.id == exclude or obj.status not in ("labelled", "templates_built"):
            continue
        seg = store.current_segmentation(obj.id)
        parts = store.list_parts(seg.id)
        v, f = store.object_mesh(obj.id)
        fe = segment_features(v, f, seg.face_segment, seg.face_sdf, seg.n_segments)
        for p in parts:
            for s in p.segment_ids:
                if np.isfinite(fe[s]).all():
                    feats.append(fe[s])
                    names.append(p.name)
    return np.array(feats, dtype=np.float64).reshape(-1, 3), names


def propose_parts(store, object_id: int, face_segment: np.ndarray | None = None,
                  face_sdf: np.ndarray | None = None) -> tuple[dict[int, str | None], str]:
    """Proposed part name per segment of an object.

    Args:
        store: the store.
        object_id: the new instance.
        face_segment, face_sdf: (F,) the segmentation to label; default the
            object's current one.

    Returns:
        ``({segment: part name or None}, source)`` where ``source`` is
        ``"instances"`` (nearest labelled sample) or ``"part_mapping"``.
    """
    obj = store.get_object(object_id)
    if face_segment is None:
        seg = store.current_segmentation(object_id)
        if seg is None:
            raise ValueError(f"object {object_id} is not segmented")
        face_segment, face_sdf = seg.face_segment, seg.face_sdf
    v, f = store.object_mesh(object_id)
    ref, names = reference_samples(store, obj.category, exclude=object_id)
    fe = segment_features(v, f, face_segment, face_sdf)
    if len(ref):
        scale = ref.std(axis=0)
        scale = np.where(scale > 1e-9, scale, 1.0)
        d = np.linalg.norm(((fe[:, None, :] - ref[None, :, :]) / scale) * FEATURE_WEIGHTS,
                           axis=2)
        best = np.argmin(np.where(np.isnan(d), np.inf, d), axis=1)
        return ({s: (names[int(best[s])] if np.isfinite(fe[s]).all() else None)
                 for s in range(len(fe))}, "instances")
    from planner.part_mapping import map_segments_to_parts
    from planner.segmentation import Segmentation, SegmentationParams

    sdf = np.zeros(len(f)) if face_sdf is None else np.asarray(face_sdf, dtype=np.float64)
    span = float(np.ptp(sdf)) or 1.0
    segmentation = Segmentation(
        sdf=sdf, sdf_raw=sdf, sdf_normalized=(sdf - sdf.min()) / span,
        segment=np.asarray(face_segment, dtype=np.int64),
        n_segments=int(np.max(face_segment)) + 1, params=SegmentationParams())
    mapping = map_segments_to_parts(v, f, segmentation, obj.category)
    return {int(k): val for k, val in mapping.items()}, "part_mapping"
