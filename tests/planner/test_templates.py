"""Weights fit, T, Subplex and template building."""

from __future__ import annotations

import numpy as np
import pytest

from planner.dataset import generate_object
from planner.hands import get_hand
from planner.templates import (
    OptimiserSettings,
    TransferEvaluator,
    build_part_templates,
    on_its_part,
    optimise_translation,
    plan_candidate,
)
from planner.transfer import make_instance
from planner.transferability import fit_weights, transferability
from tests.planner.bars import ringed_bar


def test_fit_recovers_exact_linear_weights_and_is_reproducible():
    rng = np.random.default_rng(0)
    q = np.column_stack([rng.random(50), 0.05 * rng.random(50), rng.random(50)])
    sc = 0.1 - 0.5 * q[:, 0] + 2.0 * q[:, 1] + 0.3 * q[:, 2]
    fit = fit_weights(q, sc)
    np.testing.assert_allclose(fit.w, [-0.5, 2.0, 0.3], atol=1e-10)
    assert fit.intercept == pytest.approx(0.1)
    assert fit.r2 == pytest.approx(1.0)
    assert fit.n_samples == 50
    assert fit.correlations[0] < 0 < fit.correlations[2]
    assert fit_weights(q, sc) == fit


def test_fit_of_noisy_data_reports_r2_below_one():
    rng = np.random.default_rng(1)
    q = rng.random((200, 3))
    sc = np.clip(1 - q[:, 0] + 0.2 * rng.standard_normal(200), 0, 1)
    fit = fit_weights(q, sc)
    assert fit.w[0] < -0.5 and abs(fit.w[2]) < 0.2
    assert 0.3 < fit.r2 < 1.0
    with pytest.raises(ValueError):
        fit_weights(q[:1], sc[:1])


def test_transferability_orders_by_weighted_sum():
    q = np.array([[0.0, 0.01, 1.0], [1.0, 0.0, 0.0], [0.5, 0.02, 0.5]])
    T = transferability(q, (-1.0, 10.0, 1.0))
    np.testing.assert_allclose(T, [1.1, -1.0, 0.2])
    assert list(np.argsort(-T)) == [0, 2, 1]


def test_subplex_finds_a_bounded_optimum_and_never_lowers_the_objective():
    T0 = np.eye(4)
    T0[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    T0[:3, 3] = [0.1, 0.2, 0.3]
    target = np.array([0.104, 0.197, 0.301])

    def objective(T):
        return -float(np.linalg.norm(T[:3, 3] - target))

    r = optimise_translation(objective, T0, settings=OptimiserSettings(maxeval=200, xtol=1e-6))
    np.testing.assert_allclose(r.T_part_tcp[:3, 3], target, atol=1e-4)
    np.testing.assert_array_equal(r.T_part_tcp[:3, :3], T0[:3, :3])  # rotation kept
    assert r.value >= r.value_initial
    # Optimum outside the bound: the result stays on the bound.
    far = optimise_translation(lambda T: float(T[0, 3]), T0,
                               settings=OptimiserSettings(bound=0.005, maxeval=100))
    assert far.T_part_tcp[0, 3] == pytest.approx(0.105, abs=1e-9)
    # A flat objective: nothing beats the start, which is returned.
    flat = optimise_translation(lambda T: 1.0, T0, settings=OptimiserSettings(maxeval=20))
    np.testing.assert_array_equal(flat.T_part_tcp, T0)


def test_build_templates_keeps_both_transforms_and_never_lowers_T():
    hand = get_hand("panda")
    inst = []
    for i in range(3):
        o = generate_object("screwdriver", i, 0, resolution=24)
        idx = np.flatnonzero(o.face_part == o.part_names.index("handle"))
        inst.append(make_instance(o.name, o.vertices, o.faces, idx, np.full(len(o.faces), 0.02)))
    ts = build_part_templates(inst, hand, np.array([-1.0, 10.0, 1.0]), category="screwdriver",
                              part="handle", functional_label="handle", n_templates=2, seed=5,
                              optimize=True, settings=OptimiserSettings(maxeval=8))
    assert len(ts) == 2
    assert ts[0].transferability >= ts[1].transferability
    for t in ts:
        assert t.optimised and t.n_instances == 2
        assert t.transferability >= t.transferability_initial
        np.testing.assert_array_equal(t.T_part_tcp[:3, :3], t.T_part_tcp_initial[:3, :3])
        assert np.abs(t.T_part_tcp[:3, 3] - t.T_part_tcp_initial[:3, 3]).max() <= 0.01 + 1e-12
        assert t.transferability == pytest.approx(
            transferability(np.array([t.q0, t.q1, t.q2]), (-1.0, 10.0, 1.0)))


def _bar_instance(name, part):
    bar = ringed_bar()
    z = bar.triangles_center[:, 2]
    faces = {"middle": np.abs(z - 0.15) < 0.03, "ends": (z < 0.03) | (z > 0.27)}[part]
    return make_instance(name, bar.vertices, bar.faces, faces, np.full(len(bar.faces), 0.03))


@pytest.fixture(scope="module")
def swapped_bars():
    """Two instances of one bar whose "head" is its middle on one and its two ends on the other.

    Both parts are centred on z = 0.15, so their part frames coincide and a grasp
    of one instance's head lands, in force closure, on the other's remaining part.
    """
    return _bar_instance("middle_head", "middle"), _bar_instance("ends_head", "ends")


def test_a_candidate_that_closes_on_the_other_part_is_no_success(swapped_bars):
    hand = get_hand("panda")
    ev = TransferEvaluator(list(swapped_bars), hand)
    try:
        for source in (0, 1):
            cand = plan_candidate(swapped_bars, hand, seed=0, candidate=0, source=source)
            m = ev.measures(cand.T_part_tcp, [1 - source])
            # Collision-free force closure, as the paper's success would count it...
            assert (m.q0[0], m.q2[0]) == (0.0, 1.0)
            # ...but none of its contacts on the target's head: no success, rejected.
            assert (m.part_touch[0], m.sc[0]) == (0.0, 0.0)
            assert not on_its_part(m)[0]
    finally:
        ev.close()


def test_build_rejects_templates_that_land_on_another_part(swapped_bars):
    w = np.array([-1.0, 1.0, 1.0])
    kw = dict(category="hammer", part="head", functional_label="action", n_templates=2,
              seed=0, max_attempts=4)
    assert build_part_templates(list(swapped_bars), "panda", w, **kw) == []
    same = [swapped_bars[0], _bar_instance("middle_head_2", "middle")]
    kept = build_part_templates(same, "panda", w, **kw)
    assert len(kept) == 2
    for t in kept:
        assert t.part_touch >= 0.5 and t.sc == 1.0
