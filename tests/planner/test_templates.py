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
from planner.transferability import (
    MIN_FIT_GRASPS,
    FitSettings,
    WeightsFitError,
    correlations,
    fit_weights,
    transferability,
)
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
    # Exact data: a resample gives these weights unless it flips a weak correlation's
    # sign (q1's and q2's are about +0.24), so each interval has them at one end.
    for (lo, hi), true in zip(fit.interval, (-0.5, 2.0, 0.3), strict=True):
        assert true in (pytest.approx(lo), pytest.approx(hi))
    assert fit_weights(q, sc) == fit


def test_fit_of_noisy_data_reports_r2_below_one():
    rng = np.random.default_rng(1)
    q = rng.random((200, 3))
    sc = np.clip(1 - q[:, 0] + 0.2 * rng.standard_normal(200), 0, 1)
    fit = fit_weights(q, sc)
    assert fit.w[0] < -0.5 and abs(fit.w[2]) < 0.2
    assert 0.3 < fit.r2 < 1.0


def _collinear(n: int, seed: int):
    """Data on which least squares gives epsilon a negative weight.

    The success rate follows the force-closure rate ``q2`` with noise ``e``;
    epsilon ``q1`` rises with ``q2`` (so it correlates positively with ``sc``) but
    carries ``e`` with the other sign. Then ``sc = 1.25 q2 - 12.5 q1`` exactly.
    """
    rng = np.random.default_rng(seed)
    q2 = rng.random(n)
    e = rng.standard_normal(n)
    q1 = 0.02 * q2 + 0.004 * e
    q0 = 0.2 * rng.random(n)
    return np.column_stack([q0, q1, q2]), q2 - 0.05 * e


def test_least_squares_flips_epsilons_sign_and_the_fit_does_not():
    q, sc = _collinear(300, 0)
    r = correlations(q, sc)
    assert r[1] > 0.2  # epsilon goes with success...
    A = np.column_stack([q, np.ones(len(sc))])
    ols = np.linalg.lstsq(A, sc, rcond=None)[0]
    assert ols[1] == pytest.approx(-12.5, rel=1e-6)  # ...but least squares weighs it -12.5
    fit = fit_weights(q, sc)
    assert fit.w[1] >= 0.0 and fit.w[2] > 0.0
    # Of two grasps as transferable (same q0, q2), the more robust is not ranked lower.
    T = transferability(np.array([[0.1, 0.02, 0.9], [0.1, 0.01, 0.9]]), fit.w)
    assert T[0] >= T[1]
    assert np.dot(ols[:3], [0, 0.02, 0]) < np.dot(ols[:3], [0, 0.01, 0])  # OLS had them swapped


@pytest.mark.parametrize("seed", range(20))
def test_no_weight_has_the_sign_opposite_to_its_correlation(seed):
    rng = np.random.default_rng(seed)
    q, sc = _collinear(int(rng.integers(MIN_FIT_GRASPS, 400)), seed)
    q = q * rng.choice([-1.0, 1.0], 3)  # every sign pattern of correlations
    fit = fit_weights(q, sc, settings=FitSettings(resamples=50))
    w, r = np.array(fit.w), np.array(fit.correlations)
    assert np.all(w * r >= 0)
    assert np.all(np.sign(w)[w != 0] == np.sign(r)[w != 0])
    lo, hi = np.array(fit.interval).T
    assert np.all(lo <= w + 1e-12) and np.all(w <= hi + 1e-12)


def test_bootstrap_intervals_cover_the_true_weights_and_narrow_with_more_grasps():
    def data(n):
        rng = np.random.default_rng(n)
        q = np.column_stack([rng.random(n), 0.05 * rng.random(n), rng.random(n)])
        return q, -0.4 * q[:, 0] + 2.0 * q[:, 1] + 0.5 * q[:, 2] + 0.05 * rng.standard_normal(n)

    small, large = fit_weights(*data(40)), fit_weights(*data(1000))
    for fit in (small, large):
        for (lo, hi), true in zip(fit.interval, (-0.4, 2.0, 0.5), strict=True):
            assert lo <= true <= hi
        assert fit.resamples == 1000 and fit.confidence == 0.95 and fit.seed == 0
    width = np.diff(small.interval, axis=1).ravel(), np.diff(large.interval, axis=1).ravel()
    assert np.all(width[1] < 0.5 * width[0])
    # Seeded: the same seed gives the same intervals, another seed others.
    again = fit_weights(*data(40), settings=FitSettings(seed=0))
    other = fit_weights(*data(40), settings=FitSettings(seed=1))
    assert again.interval == small.interval and other.interval != small.interval
    assert other.w == small.w  # the weights themselves do not depend on the bootstrap


def test_fit_refuses_too_few_grasps_a_constant_sc_and_uncorrelated_measures():
    q, sc = _collinear(MIN_FIT_GRASPS, 3)
    assert fit_weights(q, sc).n_samples == MIN_FIT_GRASPS
    with pytest.raises(WeightsFitError, match=f"at least {MIN_FIT_GRASPS} grasps"):
        fit_weights(q[:-1], sc[:-1])
    with pytest.raises(WeightsFitError, match="same success rate sc = 0.8"):
        fit_weights(q, np.full(len(sc), 0.8))
    with pytest.raises(WeightsFitError, match="no measure correlates"):
        fit_weights(np.tile([0.1, 0.01, 0.9], (len(sc), 1)), sc)
    with pytest.raises(ValueError, match="finite"):
        fit_weights(np.where(np.eye(len(sc), 3, dtype=bool), np.nan, q), sc)
    with pytest.raises(ValueError, match="rows"):
        fit_weights(q, sc[:-1])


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
