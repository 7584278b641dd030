"""Part mapping: segments of generated objects get their ground-truth part names."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from planner import categories, dataset
from planner import part_mapping as pm
from planner import segmentation as seg


@cache
def objects(per_category: int = 4, seed: int = 0):
    counts = {c: per_category for c in categories.CATEGORIES}
    return tuple(dataset.generate_dataset(counts, seed=seed))


def _area(o):
    tri = o.vertices[o.faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _fake_segmentation(segment, sdf):
    segment = np.asarray(segment, dtype=np.int64)
    n = int(segment.max()) + 1
    return seg.Segmentation(
        sdf=sdf, sdf_raw=sdf, sdf_normalized=sdf, segment=segment, n_segments=n,
        params=seg.SegmentationParams(),
    )


def _mapped_accuracy(o, segmentation, mapping):
    """Share of the area whose mapped part name equals the ground truth."""
    idx = {p: i for i, p in enumerate(o.part_names)}
    lab = np.array([-1 if mapping[s] is None else idx[mapping[s]] for s in segmentation.segment])
    a = _area(o)
    return float(a[lab == o.face_part].sum() / a.sum())


@pytest.mark.parametrize("category", list(categories.CATEGORIES))
def test_face_zones_follow_ground_truth_parts(category):
    for o in objects():
        if o.category != category:
            continue
        zone = pm.face_zones(o.vertices, o.faces, np.zeros(len(o.faces)), category)
        a = _area(o)
        assert zone.shape == (len(o.faces),)
        assert a[zone == o.face_part].sum() / a.sum() > 0.88, o.name


@pytest.mark.parametrize("angle", [np.pi / 2, 2.5, -2.0])
def test_a_mug_turned_about_its_axis_still_has_its_handle_found(angle):
    """pybullet_data's mug.obj points its handle to +y: the rule finds the handle's side."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    for o in objects():
        if o.category != "mug":
            continue
        zone = pm.face_zones(o.vertices @ R.T, o.faces, np.zeros(len(o.faces)), "mug")
        a = _area(o)
        assert a[zone == o.face_part].sum() / a.sum() > 0.99, o.name


def test_over_segmented_ground_truth_maps_piece_by_piece():
    # each ground-truth part cut into three slices along z: every slice keeps its part name
    accs = []
    for o in objects():
        z = o.vertices[o.faces].mean(axis=1)[:, 2]
        third = np.digitize(z, np.quantile(z, [1 / 3, 2 / 3]))
        segment = np.unique(o.face_part * 3 + third, return_inverse=True)[1]
        s = _fake_segmentation(segment, np.zeros(len(o.faces)))
        mapping = pm.map_segments_to_parts(o.vertices, o.faces, s, o.category)
        assert set(mapping) == set(range(s.n_segments))
        assert set(mapping.values()) <= set(o.part_names) | {None}
        accs.append(_mapped_accuracy(o, s, mapping))
    accs = np.array(accs)
    assert np.mean(accs >= 0.95) >= 0.9, accs.round(3)
    assert accs.min() > 0.8


def test_sdf_segmentation_of_generated_objects_maps_to_ground_truth():
    accs = {}
    for o in objects():
        if int(o.name[-3:]) >= 2:  # two objects per category keep this test short
            continue
        s = seg.segment_mesh(o.vertices, o.faces)
        mapping = pm.map_segments_to_parts(o.vertices, o.faces, s, o.category)
        accs[o.name] = _mapped_accuracy(o, s, mapping)
    good = [n for n, a in accs.items() if a >= 0.9]
    assert len(good) >= 0.8 * len(accs), accs
    assert np.mean(list(accs.values())) > 0.9, accs


def test_a_segment_spanning_two_parts_is_left_to_the_tutor():
    o = next(o for o in objects() if o.category == "hammer")
    # segment 0: the whole head plus as much handle area, segment 1: the rest of the handle
    a = _area(o)
    is_head = o.face_part == o.part_names.index("head")
    handle = np.flatnonzero(~is_head)
    take = handle[np.cumsum(a[handle]) <= a[is_head].sum()]
    segment = np.ones(len(o.faces), dtype=np.int64)
    segment[is_head] = 0
    segment[take] = 0
    s = _fake_segmentation(segment, np.zeros(len(o.faces)))
    mapping = pm.map_segments_to_parts(o.vertices, o.faces, s, "hammer")
    assert mapping == {0: None, 1: "handle"}


def test_bad_input():
    o = objects()[0]
    s = _fake_segmentation(np.zeros(len(o.faces) - 1, dtype=np.int64), np.zeros(len(o.faces) - 1))
    with pytest.raises(ValueError):
        pm.map_segments_to_parts(o.vertices, o.faces, s, o.category)
    with pytest.raises(KeyError):
        pm.face_zones(o.vertices, o.faces, np.zeros(len(o.faces)), "teapot")
    assert pm.weighted_median(np.array([1.0, 2.0, 10.0]), np.array([1.0, 1.0, 5.0])) == 10.0
