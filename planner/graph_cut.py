"""Potts-model graph cuts: s-t minimum cuts and alpha expansion.

The segmentation's last step labels faces by minimising

    ``E(l) = sum_i U[i, l_i] + sum_(i,j) w_ij [l_i != l_j]``

with alpha-expansion moves (Boykov, Veksler and Zabih, "Fast approximate energy
minimization via graph cuts", PAMI 2001): for one label ``alpha`` at a time,
every face either keeps its label or takes ``alpha``, and the best such move is
one s-t minimum cut. Faces on the sink side of the cut take ``alpha``.

The cuts are computed by OR-Tools' ``SimpleMaxFlow`` (push-relabel,
Apache-2.0), after the nodes whose side is decided anyway are fixed
(:func:`min_cut`). OR-Tools needs integer capacities: they are scaled so that
the total flow (bounded by the sum of the source capacities) stays below
:data:`FLOW_LIMIT`, and every move is accepted only if its energy, recomputed
in float64, is lower, so rounding can never make the labelling worse. This
replaced gco (GCO v3.0, research use only) and PyMaxflow (GPL); on every graph
cut of the generated data set the energies and labels are the same
(``python -m bench.graph_cut --against-gco``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FLOW_LIMIT = float(1 << 52)
"""Largest total flow of one cut in scaled integer units: OR-Tools counts flow in
int64; 2^52 keeps the scaled capacities as fine as float64 relative to the largest."""


@dataclass(frozen=True)
class Cut:
    """An s-t minimum cut of a graph with ``n`` inner nodes.

    Attributes:
        sink: (n,) bool, inner nodes on the sink side.
        value: the cut's capacity (float64 sum of the capacities it cuts).
    """

    sink: np.ndarray
    value: float


def min_cut(source_cap: np.ndarray, sink_cap: np.ndarray, edges: np.ndarray,
            edge_cap: np.ndarray, reverse_cap: np.ndarray | None = None) -> Cut:
    """Minimum s-t cut of a graph of ``n`` inner nodes plus a source and a sink.

    Nodes whose side no cut can change are fixed first (:func:`_fix_persistent`),
    the rest is cut by OR-Tools' max-flow.

    Args:
        source_cap: (n,) float >= 0, capacity of the edge source -> i.
        sink_cap: (n,) float >= 0 or ``inf``, capacity of the edge i -> sink;
            ``inf`` ties the node to the sink side.
        edges: (E, 2) int, inner edges ``a -> b``.
        edge_cap: (E,) float >= 0, capacity of ``a -> b``.
        reverse_cap: (E,) float >= 0, capacity of ``b -> a`` (default: ``edge_cap``).

    Returns:
        The :class:`Cut`; its ``value`` is summed in float64 over the cut edges.
    """
    src = np.asarray(source_cap, dtype=np.float64).copy()
    snk = np.asarray(sink_cap, dtype=np.float64).copy()
    n = len(src)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    fwd = np.asarray(edge_cap, dtype=np.float64)
    bwd = fwd if reverse_cap is None else np.asarray(reverse_cap, dtype=np.float64)
    side, _, s_free, t_free, e_free, f_free, b_free = _fix_persistent(
        src.copy(), snk.copy(), e, fwd, bwd)
    free = np.flatnonzero(side == 0)
    sink = side > 0
    if free.size:
        local = np.full(n, -1, dtype=np.int64)
        local[free] = np.arange(free.size)
        sink[free] = _max_flow_cut(s_free[free], t_free[free], local[e_free], f_free, b_free)
    # the value of the cut found, in float64 (not the rounded flow)
    a, b = e[:, 0], e[:, 1]
    value = (src[sink].sum() + snk[~sink].sum() + fwd[~sink[a] & sink[b]].sum()
             + bwd[~sink[b] & sink[a]].sum())
    return Cut(sink, float(value))


def _fix_persistent(src, snk, e, fwd, bwd):
    """Fix the nodes whose side is decided whatever the others do; contract them.

    With ``d = source - sink`` capacity, a node with ``d`` at least the sum of
    its outgoing edge capacities is on the source side of some minimum cut
    (moving it there never costs more), and one with ``-d`` at least the sum
    of its incoming ones on the sink side. A node fixed to the source turns
    its outgoing edges into source capacities of their heads (its incoming
    edges can no longer be cut); a node fixed to the sink its incoming edges
    into sink capacities of their tails. Repeated until no node is fixed: on
    the expansion moves of a segmentation, where data costs outweigh most
    edges, this leaves a thin band of faces around the labels' borders.

    Returns ``(side (n,) int8: -1 source, +1 sink, 0 free; constant (cut
    capacity already paid); src, snk; and the remaining edges and capacities)``.
    """
    n = len(src)
    side = np.zeros(n, dtype=np.int8)
    tied = np.isinf(snk)
    side[tied] = 1
    snk[tied] = 0.0
    constant = float(src[tied].sum())  # a node tied to the sink has its source edge cut
    src[tied] = 0.0
    fixed = tied
    while True:
        a, b = e[:, 0], e[:, 1]
        if fixed.any():
            for tail, head, cap in ((a, b, fwd), (b, a, bwd)):
                st, sh = side[tail], side[head]
                m = (st < 0) & (sh == 0)  # source side -> free: cut if the head ends at the sink
                src += np.bincount(head[m], cap[m], n)
                m = (st == 0) & (sh > 0)  # free -> sink side: cut if the tail ends at the source
                snk += np.bincount(tail[m], cap[m], n)
                m = (st < 0) & (sh > 0)  # source side -> sink side: always cut
                constant += float(cap[m].sum())
            live = (side[a] == 0) & (side[b] == 0)
            e, fwd, bwd = e[live], fwd[live], bwd[live]
            a, b = e[:, 0], e[:, 1]
        free = side == 0
        low = np.where(free, np.minimum(src, snk), 0.0)
        constant += float(low.sum())
        src -= low
        snk -= low
        d = src - snk
        out = np.bincount(a, fwd, n) + np.bincount(b, bwd, n)
        into = np.bincount(b, fwd, n) + np.bincount(a, bwd, n)
        to_source = free & (d >= out)
        to_sink = free & ~to_source & (-d >= into)
        fixed = to_source | to_sink
        if not fixed.any():
            return side, constant, src, snk, e, fwd, bwd
        constant += float(snk[to_source].sum() + src[to_sink].sum())
        side[to_source] = -1
        side[to_sink] = 1
        src[fixed] = 0.0
        snk[fixed] = 0.0


def _max_flow_cut(src, snk, edges, fwd, bwd) -> np.ndarray:
    """Sink-side mask (n,) of a minimum cut, by OR-Tools' max-flow (push-relabel)."""
    from ortools.graph.python import max_flow

    n = len(src)
    finite = np.r_[src, snk, fwd, bwd]
    top = float(finite.max()) if finite.size else 0.0
    total = float(src.sum())
    if top <= 0.0 or total <= 0.0:  # nothing leaves the source: it is alone on its side
        return np.ones(n, dtype=bool)
    scale = FLOW_LIMIT / max(total, top)  # total flow <= sum(src); so is every capacity
    s, t = n, n + 1
    tails = np.concatenate([np.full(n, s), np.arange(n), edges[:, 0], edges[:, 1]])
    heads = np.concatenate([np.arange(n), np.full(n, t), edges[:, 1], edges[:, 0]])
    caps = np.rint(np.concatenate([src, snk, fwd, bwd]) * scale).astype(np.int64)
    keep = caps > 0
    solver = max_flow.SimpleMaxFlow()
    solver.add_arc_with_capacity(t, s, 0)  # both terminals exist even without arcs of their own
    solver.add_arcs_with_capacity(tails[keep], heads[keep], caps[keep])
    status = solver.solve(s, t)
    if status != solver.OPTIMAL:
        raise RuntimeError(f"max-flow failed with status {status}")
    sink = np.ones(n + 2, dtype=bool)
    sink[np.asarray(solver.get_source_side_min_cut(), dtype=np.int64)] = False
    return sink[:n]


def potts_energy(unary: np.ndarray, edges: np.ndarray, edge_weights: np.ndarray,
                 labels: np.ndarray) -> float:
    """``sum_i U[i, l_i] + sum_(i,j) w_ij [l_i != l_j]`` of ``labels`` (F,)."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    cut = np.asarray(edge_weights, dtype=np.float64)[labels[e[:, 0]] != labels[e[:, 1]]].sum()
    return float(unary[np.arange(len(labels)), labels].sum() + cut)


def expansion_move(unary: np.ndarray, edges: np.ndarray, edge_weights: np.ndarray,
                   labels: np.ndarray, alpha: int) -> np.ndarray:
    """The best alpha-expansion move from ``labels``: (F,) int64 new labels.

    One node per face that does not have ``alpha`` yet (sink side = takes
    ``alpha``). Its source capacity is its cost with ``alpha``, its sink
    capacity its cost with its own label. A Potts edge between two such faces
    with equal labels is a symmetric link ``w``; with different labels its
    cost ``w [not both take alpha]`` is ``w (1 - x_q) + w (1 - x_p) x_q``
    (Kolmogorov and Zabih's construction, PAMI 2004): ``w`` on ``q``'s sink
    capacity and one arc ``p -> q`` of capacity ``w``, with no auxiliary node.
    An edge to a face that already has ``alpha`` adds ``w`` to the free face's
    cost of keeping its label.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(edge_weights, dtype=np.float64)
    free = labels != alpha
    idx = np.flatnonzero(free)
    if idx.size == 0:
        return labels.copy()
    node = np.full(len(labels), -1, dtype=np.int64)
    node[idx] = np.arange(idx.size)
    src = unary[idx, alpha].copy()  # cut when the face takes alpha
    snk = unary[idx, labels[idx]].copy()  # cut when the face keeps its label
    a, b = e[:, 0], e[:, 1]
    fa, fb = free[a], free[b]
    both = fa & fb
    diff = both & (labels[a] != labels[b])
    # one end fixed at alpha, or the second end of a mixed edge: w unless it takes alpha
    for mine, m in ((a, fa & ~fb), (b, (fb & ~fa) | diff)):
        snk += np.bincount(node[mine[m]], w[m], idx.size)
    inner = np.column_stack([node[a[both]], node[b[both]]])
    fwd = w[both]
    bwd = np.where(diff[both], 0.0, fwd)
    cut = min_cut(src, snk, inner, fwd, bwd)
    out = labels.copy()
    out[idx[cut.sink]] = alpha
    return out


def alpha_expansion(unary: np.ndarray, edges: np.ndarray, edge_weights: np.ndarray,
                    init_labels: np.ndarray, *, sweeps: int = -1) -> np.ndarray:
    """Potts alpha expansion from ``init_labels``, labels in order ``0..k-1`` per sweep.

    A move is kept when it lowers the energy (float64); the sweeps stop when a
    whole sweep keeps none, or after ``sweeps`` sweeps (-1: until then).

    Args:
        unary: (F, k) float, data cost of each face and label.
        edges: (E, 2) int, face pairs.
        edge_weights: (E,) float >= 0, Potts cost of cutting each edge.
        init_labels: (F,) int, the starting labelling.
        sweeps: at most this many sweeps over the labels (-1: to convergence).

    Returns:
        (F,) int64 labels, of energy never above the start's.
    """
    u = np.asarray(unary, dtype=np.float64)
    f, k = u.shape
    lab = np.asarray(init_labels, dtype=np.int64).copy()
    if k == 1 or f == 0:
        return np.zeros(f, dtype=np.int64)
    energy = potts_energy(u, edges, edge_weights, lab)
    # A move is optimal for its label when made: repeating it before another
    # label's move has changed the labelling cannot lower the energy, so it is
    # skipped (same result, fewer cuts).
    version = 0
    seen = np.full(k, -1)
    done = 0
    while sweeps < 0 or done < sweeps:
        improved = False
        for alpha in range(k):
            if seen[alpha] == version:
                continue
            cand = expansion_move(u, edges, edge_weights, lab, alpha)
            e_cand = potts_energy(u, edges, edge_weights, cand)
            if e_cand < energy - 1e-12 * max(1.0, abs(energy)):
                lab, energy, improved = cand, e_cand, True
                version += 1
            seen[alpha] = version
        done += 1
        if not improved:
            break
    return lab
