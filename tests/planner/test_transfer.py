"""Grasp transfer: known outcomes (identical copy, moved copy, far larger part) and measures."""

from __future__ import annotations

import numpy as np
import pytest

from planner.dataset import generate_object
from planner.hands import get_hand
from planner.templates import plan_candidate
from planner.transfer import (
    SimCache,
    TransferOutcomes,
    make_instance,
    transfer_measures,
    transfer_outcomes,
)


def _instance(obj, part, *, scale=1.0, shift=(0.0, 0.0, 0.0), name=None):
    idx = np.flatnonzero(obj.face_part == obj.part_names.index(part))
    v = obj.vertices * scale + np.asarray(shift)
    return make_instance(name or obj.name, v, obj.faces, idx, np.full(len(obj.faces), 0.03 * scale))


@pytest.fixture(scope="module")
def handle_case():
    hand = get_hand("panda")
    obj = generate_object("hammer", 0, 0, resolution=24)
    src = _instance(obj, "handle")
    copy = _instance(obj, "handle", name="copy")
    moved = _instance(obj, "handle", shift=(0.2, -0.1, 0.3), name="moved")
    big = _instance(obj, "handle", scale=6.0, name="big")
    cand = plan_candidate([src], hand, seed=3, candidate=0, source=0)
    assert cand.T_part_tcp is not None
    with SimCache() as sims:
        out = transfer_outcomes(cand.T_part_tcp, [src, copy, moved, big], hand, sims=sims)
    return cand, out


def test_transfer_to_identical_copy_succeeds(handle_case):
    cand, out = handle_case
    assert out.success[0, 0] and out.success[0, 1]
    # Same mesh, same part frame: the planner's own epsilon comes back.
    assert out.epsilon[0, 1] == pytest.approx(cand.epsilon, rel=1e-6)


def test_transfer_is_invariant_to_moving_the_object(handle_case):
    _, out = handle_case
    assert out.success[0, 2]
    assert out.epsilon[0, 2] == pytest.approx(out.epsilon[0, 1], rel=1e-3)


def test_transfer_to_part_far_larger_than_the_opening_collides(handle_case):
    _, out = handle_case
    assert out.collision[0, 3]
    assert not out.success[0, 3]


def test_measures_known_numbers():
    att = np.array([[False, True, True, True], [True, True, False, True]])
    col = np.array([[False, True, False, False], [False, False, False, True]])
    fc = np.array([[False, True, True, False], [True, True, False, True]])
    eps = np.array([[0.0, 0.3, 0.1, 0.0], [0.2, 0.4, 0.0, 0.6]])
    touch = np.array([[0.0, 1.0, 0.8, 0.0], [1.0, 0.25, 0.0, 0.5]])
    n_contacts = np.array([[0, 6, 5, 0], [6, 4, 0, 4]])
    out = TransferOutcomes(att, col, fc, eps, touch, n_contacts)
    m = transfer_measures(out)
    np.testing.assert_array_equal(m.n, [3, 3])
    # Collision-free, force closure and on the part: grasp 1's force closure on
    # instance 1 has a quarter of its contacts on the part, so it is no success.
    np.testing.assert_allclose(m.sc, [1 / 3, 1 / 3])
    np.testing.assert_allclose(m.q0, [1 / 3, 1 / 3])
    np.testing.assert_allclose(m.q1, [0.4 / 3, 1.2 / 3])
    np.testing.assert_allclose(m.q2, [2 / 3, 1.0])
    # Mean over the transfers that touch at all (grasp 0 touched nothing on instance 3).
    np.testing.assert_allclose(m.part_touch, [0.9, 1.75 / 3])
    # Masking instance 3 out (a left-out object).
    m2 = transfer_measures(out, np.array([True, True, True, False]))
    np.testing.assert_array_equal(m2.n, [2, 2])
    np.testing.assert_allclose(m2.sc, [0.5, 0.5])
    np.testing.assert_allclose(m2.part_touch, [0.9, 0.625])
    back = TransferOutcomes.from_json_dict(out.to_json_dict())
    for field in ("attempted", "collision", "force_closure", "epsilon", "part_touch",
                  "contacts"):
        np.testing.assert_array_equal(getattr(back, field), getattr(out, field))
    # A checkpoint written before the part touch was recorded reads as on the part.
    old = {k: v for k, v in out.to_json_dict().items() if k not in ("part_touch", "contacts")}
    legacy = TransferOutcomes.from_json_dict(old)
    np.testing.assert_array_equal(legacy.success, att & ~col & fc)
