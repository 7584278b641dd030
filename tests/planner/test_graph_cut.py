"""s-t minimum cuts and alpha expansion on SciPy's max-flow, against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner import graph_cut as gc


def cut_value(sink, src, snk, edges, fwd, bwd):
    s = ~sink
    a, b = edges[:, 0], edges[:, 1]
    return (src[sink].sum() + snk[s].sum() + fwd[s[a] & sink[b]].sum()
            + bwd[s[b] & sink[a]].sum())


def random_graph(rng, n):
    e = rng.integers(0, n, (rng.integers(1, 3 * n), 2))
    e = e[e[:, 0] != e[:, 1]]
    src = rng.random(n) * rng.choice([0.0, 1.0, 3.0], n)
    snk = rng.random(n) * rng.choice([0.0, 1.0, 3.0], n)
    return src, snk, e, rng.random(len(e)), rng.random(len(e)) * rng.choice([0.0, 1.0], len(e))


@pytest.mark.parametrize("seed", range(40))
def test_min_cut_is_the_brute_force_minimum(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 11))
    src, snk, e, fwd, bwd = random_graph(rng, n)
    best = min(cut_value(np.array(bits, bool), src, snk, e, fwd, bwd)
               for bits in itertools.product([False, True], repeat=n))
    cut = gc.min_cut(src, snk, e, fwd, bwd)
    assert cut.value == pytest.approx(best, rel=1e-6, abs=1e-9)
    assert cut_value(cut.sink, src, snk, e, fwd, bwd) == pytest.approx(cut.value, abs=1e-12)


def test_min_cut_ties_infinite_sink_capacities_to_the_sink():
    # node 0 would rather be on the source side, but it is tied to the sink
    cut = gc.min_cut(np.array([5.0, 0.0]), np.array([np.inf, 1.0]), np.array([[0, 1]]),
                     np.array([10.0]))
    assert cut.sink.tolist() == [True, True]
    assert cut.value == pytest.approx(5.0)


def test_min_cut_is_exact_with_capacities_far_beyond_int32():
    # SciPy counts flow in int32: the scaling must keep a 1e12 graph exact in its choice
    src = np.array([3e12, 1e12, 0.0])
    snk = np.array([0.0, 2e12, 4e12])
    e = np.array([[0, 1], [1, 2]])
    cut = gc.min_cut(src, snk, e, np.array([2.5e12, 1.5e12]))
    best = min(cut_value(np.array(b, bool), src, snk, e, np.array([2.5e12, 1.5e12]),
                         np.array([2.5e12, 1.5e12])) for b in itertools.product([0, 1], repeat=3))
    assert cut.value == pytest.approx(best, rel=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_two_label_expansion_is_the_global_minimum(seed):
    # with two labels one expansion move is an exact binary graph cut
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 11))
    e = np.unique(np.sort(rng.integers(0, n, (2 * n, 2)), axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    w = rng.random(len(e))
    u = rng.random((n, 2)) * 2
    lab = gc.alpha_expansion(u, e, w, rng.integers(0, 2, n))
    best = min(gc.potts_energy(u, e, w, np.array(b)) for b in itertools.product([0, 1], repeat=n))
    assert gc.potts_energy(u, e, w, lab) == pytest.approx(best)


@pytest.mark.parametrize("seed", range(10))
def test_expansion_ends_in_a_local_minimum_of_every_move(seed):
    rng = np.random.default_rng(200 + seed)
    n, k = 60, 4
    e = np.unique(np.sort(rng.integers(0, n, (3 * n, 2)), axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    w = rng.random(len(e)) * 0.5
    u = rng.random((n, k)) * 2
    init = np.argmin(u, axis=1)
    lab = gc.alpha_expansion(u, e, w, init)
    energy = gc.potts_energy(u, e, w, lab)
    assert energy <= gc.potts_energy(u, e, w, init) + 1e-12
    for alpha in range(k):
        moved = gc.expansion_move(u, e, w, lab, alpha)
        assert gc.potts_energy(u, e, w, moved) >= energy - 1e-9


def test_one_sweep_stops_after_one_pass():
    u = np.array([[0.0, 1.0], [1.0, 0.0], [0.2, 0.0]])
    e = np.array([[0, 1], [1, 2]])
    lab = gc.alpha_expansion(u, e, np.array([0.1, 5.0]), np.array([0, 0, 0]), sweeps=1)
    assert lab.tolist() == [0, 1, 1]


def test_min_cut_without_sink_arcs_keeps_every_node_at_the_source():
    cut = gc.min_cut(np.array([1.0, 2.0, 0.5]), np.zeros(3), np.array([[0, 1], [1, 2]]),
                     np.array([0.3, 0.4]))
    assert cut.sink.tolist() == [False, False, False]
    assert cut.value == 0.0
