"""Contact sets: the share of contacts that lie on a part."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from planner.contacts import part_touch


@pytest.fixture(scope="module")
def box():
    return trimesh.creation.box(extents=(1.0, 1.0, 1.0))


def test_part_touch_counts_points_by_nearest_face(box):
    plus_x = box.face_normals[:, 0] > 0.9  # the +x side is the part
    pts = np.array([[0.5, 0.1, 0.1], [0.52, -0.2, 0.3], [-0.5, 0.0, 0.0], [0.0, 0.49, 0.0]])
    assert part_touch(pts, box, plus_x) == pytest.approx(0.5)
    assert part_touch(pts[:2], box, np.flatnonzero(plus_x)) == 1.0
    assert part_touch(pts[2:], box, plus_x) == 0.0


def test_part_touch_without_points_is_zero(box):
    assert part_touch(np.zeros((0, 3)), box, np.ones(len(box.faces), bool)) == 0.0


def test_part_touch_rejects_a_mask_of_another_mesh(box):
    with pytest.raises(ValueError, match="shape"):
        part_touch(np.zeros((1, 3)), box, np.ones(3, bool))
