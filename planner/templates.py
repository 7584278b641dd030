"""Template grasps of a category part: plan, transfer, score, optimise (section III-A.4).

For one part of a category with instances ``s_0 .. s_{m-1}``:

1. candidate ``c`` draws a random instance ``j`` (``default_rng([seed, c])``)
   and plans one grasp on it (:func:`planner.grasp_planner.plan_grasps`);
2. the grasp's ``T_part_tcp`` is transferred to the other ``m - 1`` instances
   (:mod:`planner.transfer`), giving ``sc, q0, q1, q2`` and
   ``T = w . (q0, q1, q2)`` (:mod:`planner.transferability`);
3. a candidate whose transfers touch mostly another part than the one it is
   for (:func:`on_its_part`: mean part touch below
   :data:`planner.contacts.MIN_PART_TOUCH`) is rejected: a mug body grasp that
   closes on the handle of the other mugs is no body template;
4. optionally NLopt's Subplex (``LN_SBPLX``) moves the translation of
   ``T_part_tcp`` within ``+-OPT.bound`` metres per axis (part frame) to
   maximise T over the same instances; the rotation is kept. Both transforms
   are kept; the optimised one is used only if its T is higher and it stays on
   the part, so the optimisation never lowers T nor moves a grasp off its part.

The functions are split in units (:func:`plan_candidate`, :func:`score_candidate`,
:func:`optimise_candidate`) so that jobs can run and checkpoint them one by one;
:func:`build_part_templates` chains them in one process.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from planner.contacts import touches_part
from planner.hands import HandDescriptor, get_hand
from planner.transfer import (
    PartInstance,
    SimCache,
    TransferMeasures,
    TransferOutcomes,
    transfer_measures,
    transfer_outcomes,
)
from planner.transferability import transferability

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OptimiserSettings:
    """Subplex settings (lengths in metres, part frame)."""

    bound: float = 0.01
    """Largest translation offset per axis from the planned pose (a 2 cm cube)."""
    initial_step: float = 0.003
    """Initial step of Subplex on every axis."""
    maxeval: int = 24
    """Objective evaluations per optimisation (each transfers to every instance)."""
    xtol: float = 2e-4
    """Stop when the translation changes by less than this."""


OPT = OptimiserSettings()


@dataclass(frozen=True, eq=False)
class Template:
    """A template grasp of a category part.

    Attributes:
        category, part, functional_label, tasks: meta information S.
        hand: hand name.
        T_part_tcp: (4, 4) float64, the pose used (optimised if that raised T).
        T_part_tcp_initial: (4, 4) float64, the planned pose R_j.
        transferability: T of ``T_part_tcp``.
        transferability_initial: T of ``T_part_tcp_initial``.
        sc, q0, q1, q2: measures of ``T_part_tcp``.
        part_touch: mean share of the contacts of ``T_part_tcp``'s transfers that
            lie on the target instances' part (:mod:`planner.transfer`).
        optimised: whether the optimisation ran (``T_part_tcp`` is then its best
            pose, which is the planned one when nothing raised T).
        seed, candidate: reproduce the candidate (``default_rng([seed, candidate])``).
        source: name of the instance it was planned on.
        n_instances: instances it was transferred to.
    """

    category: str
    part: str
    functional_label: str
    tasks: tuple[str, ...]
    hand: str
    T_part_tcp: np.ndarray
    T_part_tcp_initial: np.ndarray
    transferability: float
    transferability_initial: float
    sc: float
    q0: float
    q1: float
    q2: float
    part_touch: float
    optimised: bool
    seed: int
    candidate: int
    source: str
    n_instances: int


@dataclass(frozen=True, eq=False)
class Candidate:
    """A grasp planned on one instance (step 1); ``T_part_tcp`` None if planning failed."""

    candidate: int
    source: int
    T_part_tcp: np.ndarray | None
    epsilon: float


def plan_candidate(instances: Sequence[PartInstance], hand: HandDescriptor | str, *, seed: int,
                   candidate: int, source: int | None = None, exclude: Sequence[int] = (),
                   max_candidates: int = 50) -> Candidate:
    """Plan one grasp on a random instance (step 1).

    Args:
        instances: the part's instances.
        hand: the hand.
        seed, candidate: the candidate draws from ``default_rng([seed, candidate])``.
        source: plan on this instance instead of a random one.
        exclude: instance indices never chosen (e.g. a left-out object).
        max_candidates: planner candidates before giving up.
    """
    hand = get_hand(hand) if isinstance(hand, str) else hand
    from planner.grasp_planner import plan_grasps

    rng = np.random.default_rng([seed, candidate])
    allowed = np.setdiff1d(np.arange(len(instances)), np.asarray(exclude, dtype=np.int64))
    j = int(rng.choice(allowed)) if source is None else int(source)
    inst = instances[j]
    plan_seed = int(rng.integers(2**31))
    res = plan_grasps(inst.vertices, inst.faces, inst.part_faces, inst.sdf, hand, n_grasps=1,
                      seed=plan_seed, max_candidates=max_candidates)
    if not res.grasps:
        return Candidate(candidate, j, None, 0.0)
    g = res.grasps[0]
    return Candidate(candidate, j, np.asarray(g.T_part_tcp, dtype=np.float64), float(g.epsilon))


class TransferEvaluator:
    """Measures of a grasp pose over a set of instances, with a cache of outcomes.

    The cache is keyed by the target instance and the exact pose, so Subplex
    runs that revisit a pose (or runs from the same start) cost nothing.
    """

    def __init__(self, instances: Sequence[PartInstance], hand: HandDescriptor,
                 sims: SimCache | None = None) -> None:
        self.instances = list(instances)
        self.hand = hand
        self.sims = sims if sims is not None else SimCache()
        self._cache: dict[tuple[int, bytes], tuple[bool, bool, float, float, int]] = {}
        self.transfers = 0

    def measures(self, T_part_tcp: np.ndarray, targets: Sequence[int]) -> TransferMeasures:
        """(1,)-sized :class:`TransferMeasures` of one pose (4, 4) over ``targets``."""
        return transfer_measures(self.outcomes(T_part_tcp, targets))

    def outcomes(self, T_part_tcp: np.ndarray, targets: Sequence[int]) -> TransferOutcomes:
        """(1, K) :class:`TransferOutcomes` of one pose (4, 4), attempted on ``targets`` only."""
        T = np.ascontiguousarray(T_part_tcp, dtype=np.float64)
        key = T.tobytes()
        targets = [int(k) for k in targets]
        todo = [k for k in targets if (k, key) not in self._cache]
        if todo:
            att = np.zeros(len(self.instances), dtype=bool)
            att[todo] = True
            out = transfer_outcomes(T, self.instances, self.hand, attempt=att, sims=self.sims)
            self.transfers += len(todo)
            for k in todo:
                self._cache[(k, key)] = (bool(out.collision[0, k]),
                                         bool(out.force_closure[0, k]),
                                         float(out.epsilon[0, k]), float(out.part_touch[0, k]),
                                         int(out.contacts[0, k]))
        K = len(self.instances)
        att = np.zeros((1, K), dtype=bool)
        col = np.zeros((1, K), dtype=bool)
        fc = np.zeros((1, K), dtype=bool)
        eps = np.zeros((1, K))
        touch = np.zeros((1, K))
        n_contacts = np.zeros((1, K), dtype=np.int64)
        for k in targets:
            att[0, k] = True
            col[0, k], fc[0, k], eps[0, k], touch[0, k], n_contacts[0, k] = \
                self._cache[(k, key)]
        return TransferOutcomes(att, col, fc, eps, touch, n_contacts)

    def close(self) -> None:
        self.sims.close()


@dataclass(frozen=True, eq=False)
class OptimisationResult:
    """Subplex result: the best pose found and its T, and the start's T."""

    T_part_tcp: np.ndarray
    value: float
    value_initial: float
    evaluations: int


def with_offset(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``T`` (4, 4) with its translation moved by ``offset`` (3,) (same frame)."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] += offset
    return out


def optimise_translation(objective: Callable[[np.ndarray], float], T_part_tcp: np.ndarray, *,
                         settings: OptimiserSettings = OPT) -> OptimisationResult:
    """Maximise ``objective(T)`` over translation offsets of ``T_part_tcp`` with LN_SBPLX.

    Args:
        objective: pose (4, 4) -> value to maximise (e.g. T over some instances).
        T_part_tcp: (4, 4) start pose.
        settings: bound, initial step, evaluation budget and tolerance.

    Returns:
        :class:`OptimisationResult`; ``value >= value_initial`` always (the start
        is evaluated first and the best point seen is returned).
    """
    import nlopt

    T0 = np.asarray(T_part_tcp, dtype=np.float64)
    best = {"x": np.zeros(3), "v": -np.inf}
    count = [0]

    def f(x, grad):  # noqa: ARG001 - derivative-free
        v = float(objective(with_offset(T0, np.asarray(x))))
        count[0] += 1
        if v > best["v"]:
            best["x"], best["v"] = np.array(x, dtype=np.float64), v
        return v

    v0 = float(objective(T0))
    best["v"] = v0
    opt = nlopt.opt(nlopt.LN_SBPLX, 3)
    opt.set_max_objective(f)
    opt.set_lower_bounds([-settings.bound] * 3)
    opt.set_upper_bounds([settings.bound] * 3)
    opt.set_initial_step([settings.initial_step] * 3)
    opt.set_maxeval(int(settings.maxeval))
    opt.set_xtol_abs(settings.xtol)
    try:
        opt.optimize(np.zeros(3))
    except (nlopt.RoundoffLimited, RuntimeError) as exc:  # keep the best point seen
        log.debug("subplex stopped early: %s", exc)
    return OptimisationResult(with_offset(T0, best["x"]), float(best["v"]), v0, count[0] + 1)


def on_its_part(measures: TransferMeasures) -> np.ndarray:
    """(G,) bool: the grasps' transfers touch mostly the part they are for.

    The build-time rule of step 3: a candidate for which this is False is
    rejected (its mean part touch is below :data:`planner.contacts.MIN_PART_TOUCH`).
    """
    return np.atleast_1d(touches_part(measures.part_touch))


def score_candidate(evaluator: TransferEvaluator, T_part_tcp: np.ndarray, targets: Sequence[int],
                    w: np.ndarray) -> tuple[TransferMeasures, float]:
    """Measures and T of one pose over ``targets`` (step 2)."""
    m = evaluator.measures(T_part_tcp, targets)
    return m, float(transferability(m.q, w)[0])


def optimise_candidate(evaluator: TransferEvaluator, T_part_tcp: np.ndarray,
                       targets: Sequence[int], w: np.ndarray, *,
                       settings: OptimiserSettings = OPT) -> OptimisationResult:
    """Subplex on the translation maximising T over ``targets`` (step 3)."""
    return optimise_translation(lambda T: score_candidate(evaluator, T, targets, w)[1],
                                T_part_tcp, settings=settings)


def make_template(*, category: str, part: str, functional_label: str, tasks: Sequence[str],
                  hand: str, cand: Candidate, source_name: str, T_initial: np.ndarray,
                  m_initial: TransferMeasures, value_initial: float, T_final: np.ndarray,
                  m_final: TransferMeasures, value_final: float, optimised: bool,
                  seed: int) -> Template:
    """Assemble a :class:`Template` from the measures of its two poses."""
    return Template(category, part, functional_label, tuple(tasks), hand,
                    np.asarray(T_final, dtype=np.float64), np.asarray(T_initial, np.float64),
                    float(value_final), float(value_initial), float(m_final.sc[0]),
                    float(m_final.q0[0]), float(m_final.q1[0]), float(m_final.q2[0]),
                    float(m_final.part_touch[0]), bool(optimised), int(seed),
                    int(cand.candidate), source_name, int(m_final.n[0]))


def build_part_templates(instances: Sequence[PartInstance], hand: HandDescriptor | str,
                         w: np.ndarray, *, category: str, part: str, functional_label: str,
                         tasks: Sequence[str] = (), n_templates: int, seed: int,
                         optimize: bool = False, settings: OptimiserSettings = OPT,
                         max_attempts: int | None = None,
                         progress: Callable[[int, int], None] | None = None) -> list[Template]:
    """Plan, transfer, score (and optimise) ``n_templates`` template grasps of one part.

    Args:
        instances: the part's m >= 2 instances (metres, canonical frames).
        hand: the hand.
        w: (3,) weights of T.
        category, part, functional_label, tasks: meta information stored with them.
        n_templates: templates wanted; candidates whose planning fails or whose
            transfers lie mostly off the part (:func:`on_its_part`) are skipped.
        seed: run seed.
        optimize: run Subplex on each.
        settings: optimiser settings.
        max_attempts: candidates tried at most (default ``3 * n_templates``).
        progress: ``progress(done, n_templates)``.

    Returns:
        Templates ordered by T, best first.
    """
    hand = get_hand(hand) if isinstance(hand, str) else hand
    if len(instances) < 2:
        raise ValueError("templates need at least two instances of the part")
    w = np.asarray(w, dtype=np.float64)
    out: list[Template] = []
    ev = TransferEvaluator(instances, hand)
    try:
        c = 0
        while len(out) < n_templates and c < (max_attempts or 3 * n_templates):
            cand = plan_candidate(instances, hand, seed=seed, candidate=c)
            c += 1
            if cand.T_part_tcp is None:
                continue
            targets = [k for k in range(len(instances)) if k != cand.source]
            m0, v0 = score_candidate(ev, cand.T_part_tcp, targets, w)
            if not on_its_part(m0)[0]:
                log.info("candidate %d of %s/%s rejected: part touch %.2f", cand.candidate,
                         category, part, m0.part_touch[0])
                continue
            T1, m1, v1, opt = cand.T_part_tcp, m0, v0, False
            if optimize:
                r = optimise_candidate(ev, cand.T_part_tcp, targets, w, settings=settings)
                opt = True
                if r.value > v0:
                    m_opt = ev.measures(r.T_part_tcp, targets)
                    if on_its_part(m_opt)[0]:
                        T1, v1, m1 = r.T_part_tcp, r.value, m_opt
            out.append(make_template(
                category=category, part=part, functional_label=functional_label, tasks=tasks,
                hand=hand.name, cand=cand, source_name=instances[cand.source].name,
                T_initial=cand.T_part_tcp, m_initial=m0, value_initial=v0, T_final=T1,
                m_final=m1, value_final=v1, optimised=opt, seed=seed))
            if progress is not None:
                progress(len(out), n_templates)
    finally:
        ev.close()
    return sorted(out, key=lambda t: (-t.transferability, t.candidate))
