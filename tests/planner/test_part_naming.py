"""Category split and naming (planner.part_naming) on shapes with known parts."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from planner import dataset
from planner import part_naming as pn
from planner import segmentation as seg
from tests.planner import novel_shapes


def _area(o):
    tri = o.vertices[o.faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _one_segment(o):
    """A segmentation that the SDF could not split at all: every face in segment 0."""
    zero = np.zeros(len(o.faces))
    return seg.Segmentation(sdf=zero, sdf_raw=zero, sdf_normalized=zero,
                            segment=np.zeros(len(o.faces), dtype=np.int64), n_segments=1,
                            params=seg.SegmentationParams())


def _named_accuracy(o, naming):
    """Share of the area whose name is the known part."""
    idx = {p: i for i, p in enumerate(o.part_names)}
    lab = np.array([-1 if naming.part_of_segment[s] is None else idx[naming.part_of_segment[s]]
                    for s in naming.segment])
    a = _area(o)
    return float(a[lab == o.face_part].sum() / a.sum())


@cache
def _novel(name):
    return getattr(novel_shapes, name)()


NOVEL = ("cross_peen_hammer", "barrel_mug", "wide_mug", "box_trigger_spray_bottle")


@pytest.mark.parametrize("name", NOVEL)
def test_one_segment_spanning_both_parts_is_split_and_both_are_named(name):
    # the SDF's worst case on a shape it has never seen: nothing separated
    o = _novel(name)
    naming = pn.name_parts(o.vertices, o.faces, _one_segment(o), o.category)
    assert naming.split == (0,)
    assert set(naming.part_of_segment.values()) >= set(o.part_names)
    assert naming.review == ()
    assert _named_accuracy(o, naming) > 0.95, name


@pytest.mark.parametrize("name", NOVEL)
def test_sdf_segmentation_then_naming_finds_every_part_of_a_novel_shape(name):
    o = _novel(name)
    s = seg.segment_mesh(o.vertices, o.faces)
    naming = pn.name_parts(o.vertices, o.faces, s, o.category)
    assert naming.review == (), naming.withheld
    assert _named_accuracy(o, naming) > 0.93, name


def test_thin_cross_peen_head_is_found_above_the_handle():
    o = _novel("cross_peen_hammer")
    naming = pn.name_parts(o.vertices, o.faces, _one_segment(o), "hammer")
    head = np.isin(naming.segment, [s for s, n in naming.part_of_segment.items() if n == "head"])
    z = o.vertices[o.faces].mean(axis=1)[:, 2]
    # the head is the 28 mm plate at the top of a 0.314 m hammer
    assert z[head].min() > 0.28
    assert 0.2 < naming.part_share["head"] < 0.45


def test_a_segment_in_one_zone_keeps_its_id_and_pieces_of_a_split_are_numbered_after():
    o = dataset.generate_object("mug", 0, 0)
    # three segments: the mug split at mid-height, and a third of just a few faces
    z = o.vertices[o.faces].mean(axis=1)[:, 2]
    segment = (z > 0.5 * z.max()).astype(np.int64)
    segment[np.argmin(z)] = 2
    zero = np.zeros(len(o.faces))
    s = seg.Segmentation(sdf=zero, sdf_raw=zero, sdf_normalized=zero, segment=segment,
                         n_segments=3, params=seg.SegmentationParams())
    naming = pn.name_parts(o.vertices, o.faces, s, "mug")
    # both halves hold a piece of the handle; the base face is untouched
    assert naming.split == (0, 1)
    assert naming.segment[np.argmin(z)] == 2 and naming.part_of_segment[2] == "body"
    assert naming.n_segments >= 5
    assert {naming.part_of_segment[0], naming.part_of_segment[1]} == {"body"}
    handle = [k for k, n in naming.part_of_segment.items() if n == "handle"]
    assert handle and min(handle) >= 3
    assert _named_accuracy(o, naming) > 0.97


def test_an_implausible_share_is_withheld_for_review():
    o = dataset.generate_object("mug", 1, 0)
    a = _area(o)
    # a segmentation where the "handle" zone is one segment with most of the body
    z = o.vertices[o.faces].mean(axis=1)[:, 2]
    is_handle = o.face_part == 1
    segment = np.where(is_handle | (z > 0.2 * z.max()), 0, 1)
    zero = np.zeros(len(o.faces))
    s = seg.Segmentation(sdf=zero, sdf_raw=zero, sdf_normalized=zero, segment=segment,
                         n_segments=2, params=seg.SegmentationParams())
    naming = pn.name_parts(o.vertices, o.faces, s, "mug")
    assert "handle" not in naming.withheld  # the split gives the handle its own segment
    assert a[o.face_part == 1].sum() / a.sum() == pytest.approx(naming.part_share["handle"],
                                                                abs=0.02)
    # a handle named on half the mug is not plausible: withheld, and the review says why
    half = seg.Segmentation(sdf=zero, sdf_raw=zero, sdf_normalized=zero,
                            segment=np.zeros(len(o.faces), dtype=np.int64), n_segments=1,
                            params=seg.SegmentationParams())
    wide = pn.NamingParams(mapping=pn.pm.MappingParams(mug_margin=-0.5))
    bad = pn.name_parts(o.vertices, o.faces, half, "mug", wide)
    assert "handle" in bad.withheld and "plausible" in bad.withheld["handle"]
    assert "handle" not in bad.part_of_segment.values()
    assert any(r.startswith("handle:") for r in bad.review)


def test_bad_input():
    o = _novel("barrel_mug")
    s = _one_segment(o)
    with pytest.raises(ValueError):
        pn.name_parts(o.vertices, o.faces[:-1], s, "mug")
    with pytest.raises(KeyError):
        pn.name_parts(o.vertices, o.faces, s, "teapot")
