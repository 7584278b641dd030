"""Leave-one-out evaluation of grasp transfer (paper, section IV-A, Fig. 6 and Fig. 7).

Every object of a category is left out once; templates are built from the
others and applied to it. Shared work makes this affordable without changing
what each fold sees:

1. *Pool* (:func:`pool_unit`): on every instance ``j`` of a part,
   ``grasps_per_instance`` grasps are planned and each is transferred to every
   other instance, giving the outcome matrix ``(G, m)``. Fold ``o``'s templates
   are the pool grasps planned on instances other than ``o``; their T is
   computed from their transfers to the instances other than their source and
   ``o``, and their observed success is their transfer to ``o``. Transfers do
   not depend on the fold, so every fold reads the same matrix. As a template
   build does, a fold rejects the grasps whose transfers (without ``o``) touch
   mostly another part (:func:`planner.templates.on_its_part`).
2. *Optimisation* (:func:`optimise_part_unit`): in each fold the top
   ``top_fraction`` of the templates by T are optimised with Subplex
   (:mod:`planner.templates`), the objective being T over up to
   ``opt_instances`` instances other than the source and ``o`` (a seeded
   choice per grasp, so folds that do not touch that choice share one run);
   the optimised pose is then applied to ``o``.
3. *Summary* (:func:`summarise`): per category and part, the success rate over
   all templates, over the 5 % best by T, and over the 5 % best optimised
   (Fig. 6); the success rate of the top p % by T (Fig. 7); Spearman's rank
   correlation between T and observed success; and the part touch of the
   templates on the left-out object (the share of the closed hand's contacts
   on its part, which the paper's success does not check).

Beyond the paper, ``EvalSettings.physics`` executes every collision-free
transfer in pybullet's dynamics by the protocol of :mod:`planner.dynamics`
(the hand alone: close with force, lift, shake, held if the grasped point stays
with the hand), so that its success rate can be set beside the force-closure
one, with a confusion count of the two verdicts (:func:`summarise`).

The units take and return plain arrays / JSON-able dicts so that jobs can run
them in worker processes and checkpoint their results.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from planner.dynamics import DYNAMICS, DynamicsSettings, GraspTrial, hand_trial
from planner.hands import HandDescriptor, get_hand
from planner.templates import (
    OptimiserSettings,
    TransferEvaluator,
    on_its_part,
    optimise_candidate,
)
from planner.transfer import (
    PartInstance,
    SimCache,
    TransferOutcomes,
    transfer_measures,
    transfer_outcomes,
)
from planner.transferability import transferability

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalSettings:
    """Sizes of the leave-one-out evaluation."""

    grasps_per_instance: int = 2
    """Pool grasps planned on each instance of a part."""
    max_candidates: int = 60
    """Planner candidates per instance before giving up."""
    top_fraction: float = 0.05
    """Fraction of templates (by T) reported as "best" and optimised; at least one."""
    percentages: tuple[int, ...] = (5, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100)
    """Top percentages of the Fig. 7 curve."""
    opt_instances: int = 6
    """Instances in the optimisation objective (all of them when fewer)."""
    optimiser: OptimiserSettings = field(default_factory=lambda: OptimiserSettings(maxeval=16))
    """Subplex settings used in the folds."""
    physics: bool = False
    """Also execute every collision-free transfer in pybullet's dynamics
    (:func:`dynamics_trial`)."""
    dynamics: DynamicsSettings = DYNAMICS
    """The dynamics protocol's settings (:mod:`planner.dynamics`)."""

    def to_json_dict(self) -> dict:
        return {"grasps_per_instance": self.grasps_per_instance,
                "max_candidates": self.max_candidates, "top_fraction": self.top_fraction,
                "percentages": list(self.percentages), "opt_instances": self.opt_instances,
                "optimiser": {"bound": self.optimiser.bound,
                              "initial_step": self.optimiser.initial_step,
                              "maxeval": self.optimiser.maxeval, "xtol": self.optimiser.xtol},
                "physics": self.physics,
                **({"dynamics": asdict(self.dynamics)} if self.physics else {})}


def n_top(n: int, fraction: float) -> int:
    """How many of ``n`` templates the top ``fraction`` holds (ceil, at least 1 if n > 0)."""
    return 0 if n == 0 else max(1, min(n, math.ceil(fraction * n - 1e-9)))


# -- 1. pool ------------------------------------------------------------------------------


def pool_unit(instances: Sequence[PartInstance], source: int, hand: HandDescriptor | str, *,
              seed: int, settings: EvalSettings = EvalSettings(),
              sims: SimCache | None = None) -> dict:
    """Plan the pool grasps on ``instances[source]`` and transfer them to the others.

    Returns a JSON-able dict: ``source``, ``T`` (G, 4, 4) lists, ``epsilon`` (G,)
    planned epsilon and ``outcomes`` (:meth:`TransferOutcomes.to_json_dict`, (G, m));
    with ``settings.physics`` also ``physics`` (G, m) held and ``physics_outcome``
    (G, m) the dynamics outcome (``""`` where not run: not attempted or a collision).
    """
    from planner.grasp_planner import plan_grasps

    hand = get_hand(hand) if isinstance(hand, str) else hand
    inst = instances[source]
    plan_seed = int(np.random.default_rng([seed, source]).integers(2**31))
    res = plan_grasps(inst.vertices, inst.faces, inst.part_faces, inst.sdf, hand,
                      n_grasps=settings.grasps_per_instance, seed=plan_seed,
                      max_candidates=settings.max_candidates)
    T = np.array([g.T_part_tcp for g in res.grasps], dtype=np.float64).reshape(-1, 4, 4)
    attempt = np.arange(len(instances)) != source
    out = transfer_outcomes(T, instances, hand, attempt=attempt, sims=sims)
    unit = {"source": int(source), "T": T.tolist(),
            "epsilon": [float(g.epsilon) for g in res.grasps], "outcomes": out.to_json_dict()}
    if settings.physics:
        outcome = np.full(out.attempted.shape, "", dtype=object)
        own = sims is None
        cache = SimCache() if own else sims
        try:
            for g, k in zip(*np.nonzero(out.attempted & ~out.collision), strict=True):
                outcome[g, k] = dynamics_trial(instances[k], hand, T[g], sims=cache,
                                               settings=settings.dynamics).outcome
        finally:
            if own:
                cache.close()
        unit["physics"] = (outcome == "held").tolist()
        unit["physics_outcome"] = outcome.tolist()
    return unit


@dataclass(frozen=True, eq=False)
class Pool:
    """The pool grasps of one part and their transfer outcomes.

    Attributes:
        T: (G, 4, 4) float64 ``T_part_tcp``.
        source: (G,) int64 instance each was planned on.
        outcomes: (G, m) transfer outcomes (the source column not attempted).
        physics: (G, m) bool, held in the dynamics check (None if not run).
    """

    T: np.ndarray
    source: np.ndarray
    outcomes: TransferOutcomes
    physics: np.ndarray | None = None


def assemble_pool(units: Sequence[dict], m: int) -> Pool:
    """Stack :func:`pool_unit` results (any order) into a :class:`Pool`, by source."""
    T, src, outs, phys = [], [], [], []
    for u in sorted(units, key=lambda u: u["source"]):
        g = len(u["T"])
        if g == 0:
            continue
        if "physics" in u:
            phys.append(np.asarray(u["physics"], dtype=bool).reshape(g, m))
        outs.append(TransferOutcomes.from_json_dict(u["outcomes"]))
        T.append(np.asarray(u["T"], dtype=np.float64).reshape(g, 4, 4))
        src.append(np.full(g, u["source"], dtype=np.int64))
    if not T:
        z = np.zeros((0, m), dtype=bool)
        return Pool(np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64),
                    TransferOutcomes(z, z, z, np.zeros((0, m)), np.zeros((0, m)),
                                     np.zeros((0, m), dtype=np.int64)))
    stacked = TransferOutcomes(*(np.concatenate([getattr(o, f) for o in outs])
                                 for f in ("attempted", "collision", "force_closure", "epsilon",
                                           "part_touch", "contacts")))
    return Pool(np.concatenate(T), np.concatenate(src), stacked,
                np.concatenate(phys) if len(phys) == len(T) else None)


def pool_weight_data(pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """``(q (G, 3), sc (G,))`` of the pool grasps over all their transfers (weights fit data)."""
    m = transfer_measures(pool.outcomes)
    keep = m.n > 0
    return m.q[keep], m.sc[keep]


# -- folds --------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Fold:
    """One left-out object ``o`` of one part.

    Attributes:
        left_out: index of the left-out instance.
        templates: (n,) int64 pool indices of the fold's templates, best T first.
        T: (n,) float64 their T (computed without ``o``).
        success: (n,) bool their transfer to ``o`` succeeded.
        part_touch: (n,) float64 part touch of their transfer to ``o`` (NaN where
            the closed hand touched nothing).
        rejected: pool grasps not planned on ``o`` that the build-time rule
            rejected (their transfers without ``o`` lie mostly off the part).
        physics: (n,) bool held on ``o`` in the dynamics check (None if not run).
        collision: (n,) bool their transfer to ``o`` collided (None if not known).
        force_closure: (n,) bool their transfer to ``o`` was force closure (None if
            not known).
    """

    left_out: int
    templates: np.ndarray
    T: np.ndarray
    success: np.ndarray
    part_touch: np.ndarray
    rejected: int = 0
    physics: np.ndarray | None = None
    collision: np.ndarray | None = None
    force_closure: np.ndarray | None = None


def folds(pool: Pool, m: int, w: np.ndarray) -> list[Fold]:
    """The m folds of a part: templates on their part, ranked by T without the left-out object."""
    out = []
    for o in range(m):
        g = np.flatnonzero(pool.source != o)
        mask = np.ones(m, dtype=bool)
        mask[o] = False
        meas = transfer_measures(pool.outcomes.rows(g), mask)
        keep = on_its_part(meas) if len(g) else np.zeros(0, dtype=bool)
        T = transferability(meas.q, w)[keep] if len(g) else np.zeros(0)
        kept = g[keep]
        order = np.lexsort((kept, -T))  # T descending, then pool index
        sel = kept[order]
        touch = np.where(pool.outcomes.contacts[sel, o] > 0, pool.outcomes.part_touch[sel, o],
                         np.nan)
        phys = None if pool.physics is None else pool.physics[sel, o]
        out.append(Fold(o, sel, T[order], pool.outcomes.success[sel, o], touch,
                        int(len(g) - len(kept)), phys, pool.outcomes.collision[sel, o],
                        pool.outcomes.force_closure[sel, o]))
    return out


def _objective_instances(g: int, source: int, left_out: int, m: int, n: int,
                         seed: int) -> list[int]:
    perm = np.random.default_rng([seed, 7919, g]).permutation(m)
    return [int(k) for k in perm if k != source and k != left_out][:n]


def optimise_part_unit(instances: Sequence[PartInstance], hand: HandDescriptor | str,
                       pool_T: np.ndarray, pool_source: np.ndarray,
                       tops: Sequence[Sequence[int]], w: np.ndarray, *, seed: int,
                       settings: EvalSettings = EvalSettings(),
                       sims: SimCache | None = None) -> dict:
    """Optimise each fold's top templates and apply them to the left-out object.

    The optimised pose replaces the planned one only if it stays on the part
    over the objective's instances (:func:`planner.templates.on_its_part`), as
    in a template build.

    Args:
        instances: the part's m instances.
        hand: the hand.
        pool_T: (G, 4, 4) pool poses; pool_source: (G,) their source instances.
        tops: per fold ``o`` (in order 0..m-1), the pool indices to optimise.
        w: (3,) weights.
        seed: seed of the objective's instance choice.
        settings: evaluation settings.

    Returns:
        JSON-able ``{"success": [[bool per top template] per fold], "part_touch":
        [[share, None without contacts] per fold], "T_initial": ..., "T_optimised": ...,
        "offsets": ..., "runs": distinct Subplex runs, "transfers": n}``.
    """
    hand = get_hand(hand) if isinstance(hand, str) else hand
    m = len(instances)
    w = np.asarray(w, dtype=np.float64)
    ev = TransferEvaluator(instances, hand, sims=sims)
    runs: dict[tuple[int, tuple[int, ...]], object] = {}
    res = {"success": [], "part_touch": [], "T_initial": [], "T_optimised": [], "offsets": [],
           "physics": []}
    for o, top in enumerate(tops):
        succ, touch, t0, t1, off, phys = [], [], [], [], [], []
        for g in top:
            g = int(g)
            S = tuple(_objective_instances(g, int(pool_source[g]), o, m,
                                           settings.opt_instances, seed))
            r = runs.get((g, S))
            if r is None:
                r = optimise_candidate(ev, pool_T[g], S, w, settings=settings.optimiser)
                runs[(g, S)] = r
            pose, value = r.T_part_tcp, r.value
            if not on_its_part(ev.measures(pose, S))[0]:
                pose, value = np.asarray(pool_T[g], dtype=np.float64), r.value_initial
            on_o = ev.outcomes(pose, [o])
            meas = transfer_measures(on_o)
            succ.append(bool(meas.sc[0] > 0.5))
            touch.append(float(on_o.part_touch[0, o]) if on_o.contacts[0, o] > 0 else None)
            if settings.physics:
                phys.append(bool(meas.q0[0] < 0.5) and dynamics_trial(
                    instances[o], hand, pose, sims=ev.sims, settings=settings.dynamics).held)
            t0.append(r.value_initial)
            t1.append(value)
            off.append((pose[:3, 3] - pool_T[g][:3, 3]).tolist())
        res["success"].append(succ)
        res["part_touch"].append(touch)
        res["T_initial"].append(t0)
        res["T_optimised"].append(t1)
        res["offsets"].append(off)
        res["physics"].append(phys)
    res["runs"] = len(runs)
    res["transfers"] = ev.transfers
    if sims is None:
        ev.close()
    return res


# -- dynamics (beyond the paper) -----------------------------------------------------------


def dynamics_trial(inst: PartInstance, hand: HandDescriptor, T_part_tcp: np.ndarray, *,
                   sims: SimCache, settings: DynamicsSettings = DYNAMICS) -> GraspTrial:
    """Execute one transfer with the hand alone by the protocol of :mod:`planner.dynamics`.

    Args:
        inst: the instance (its object frame is the world frame, ``+z`` up).
        hand: the hand.
        T_part_tcp: (4, 4) grasp pose in the part frame.
        sims: collision simulations to reuse for the open-hand check.
    """
    T_obj_tcp = inst.T_obj_part @ np.asarray(T_part_tcp, dtype=np.float64)
    return hand_trial(inst.vertices, inst.faces, hand, T_obj_tcp, settings=settings,
                      sim=sims.get(inst, hand))


# -- 3. summary ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PartEvaluation:
    """Everything the summary needs of one category part."""

    category: str
    part: str
    m: int
    folds: list[Fold]
    optimised_success: list[list[bool]]
    optimised_physics: list[list[bool]] | None = None
    optimised_part_touch: list[list[float | None]] | None = None
    """Per fold, the part touch of each optimised top template on ``o`` (None: no contact)."""


def _spearman(T: np.ndarray, s: np.ndarray) -> float | None:
    from scipy.stats import spearmanr

    if len(T) < 3 or np.ptp(T) == 0 or np.ptp(s.astype(float)) == 0:
        return None
    return float(spearmanr(T, s.astype(float)).statistic)


def _curve(fs: Sequence[Fold], percentages: Sequence[int]) -> list[float | None]:
    out = []
    for p in percentages:
        rates = [f.success[: n_top(len(f.success), p / 100.0)].mean()
                 for f in fs if len(f.success)]
        out.append(float(np.mean(rates)) if rates else None)
    return out


def _mean_touch(values: Sequence[np.ndarray]) -> float | None:
    """Mean over folds of the mean part touch of transfers with contacts (None if none)."""
    per_fold = [float(np.nanmean(v)) for v in values if np.isfinite(v).any()]
    return float(np.mean(per_fold)) if per_fold else None


def _touch_figures(parts: Sequence[PartEvaluation], fs: Sequence[Fold],
                   settings: EvalSettings) -> dict:
    """Part touch on the left-out objects: all kept templates, top 5 %, top 5 % optimised."""
    k = settings.top_fraction
    opt = [np.array([np.nan if x is None else x for x in t], dtype=np.float64)
           for p in parts for t in (p.optimised_part_touch or []) if len(t)]
    return {"part_touch": _mean_touch([f.part_touch for f in fs]),
            "part_touch_top5": _mean_touch([f.part_touch[: n_top(len(f.part_touch), k)]
                                            for f in fs]),
            "part_touch_top5_optimised": _mean_touch(opt),
            "rejected_off_part": float(np.mean([f.rejected for p in parts for f in p.folds]))}


def _confusion(fs: Sequence[Fold]) -> dict:
    """How force closure and the dynamics judged the same transfers.

    Over the collision-free transfers of the folds (each pool grasp's transfer
    to a left-out object counts once): the four counts of (force closure or
    not) x (held or not), their agreement rate, and the collisions not executed.
    """
    free = np.concatenate([~f.collision for f in fs])
    fc = np.concatenate([f.force_closure for f in fs])[free]
    held = np.concatenate([f.physics for f in fs])[free]
    n = int(free.sum())
    return {"force_closure_held": int((fc & held).sum()),
            "force_closure_dropped": int((fc & ~held).sum()),
            "no_force_closure_held": int((~fc & held).sum()),
            "no_force_closure_dropped": int((~fc & ~held).sum()),
            "agreement": float((fc == held).mean()) if n else None,
            "executed": n, "collisions": int((~free).sum())}


def _group(parts: Sequence[PartEvaluation], settings: EvalSettings) -> dict:
    fs = [f for p in parts for f in p.folds if len(f.success)]
    if not fs:
        return {"folds": 0}
    all_rate = float(np.mean([f.success.mean() for f in fs]))
    top = float(np.mean([f.success[: n_top(len(f.success), settings.top_fraction)].mean()
                         for f in fs]))
    opt = [np.mean(s) for p in parts for s in p.optimised_success if len(s)]
    T = np.concatenate([f.T for f in fs])
    s = np.concatenate([f.success for f in fs])
    physics = {}
    if all(f.physics is not None for f in fs):
        k = settings.top_fraction
        physics["physics_all"] = float(np.mean([f.physics.mean() for f in fs]))
        physics["physics_top5"] = float(np.mean([f.physics[: n_top(len(f.physics), k)].mean()
                                                 for f in fs]))
        po = [np.mean(x) for p in parts for x in (p.optimised_physics or []) if len(x)]
        physics["physics_top5_optimised"] = float(np.mean(po)) if po else None
        agree = np.concatenate([f.physics == f.success for f in fs])
        physics["physics_agreement"] = float(agree.mean())
        if all(f.collision is not None and f.force_closure is not None for f in fs):
            physics["physics_confusion"] = _confusion(fs)
    return {
        "folds": len(fs),
        "templates_per_fold": float(np.mean([len(f.success) for f in fs])),
        "success_all": all_rate,
        "success_top5": top,
        "success_top5_optimised": float(np.mean(opt)) if opt else None,
        "curve": _curve(fs, settings.percentages),
        "spearman_T_success": _spearman(T, s),
        "pairs": int(len(s)),
        **_touch_figures(parts, fs, settings),
        **physics,
    }


def summarise(parts: Sequence[PartEvaluation], settings: EvalSettings = EvalSettings()) -> dict:
    """Fig. 6 / Fig. 7 numbers per part, per category and over the whole data set.

    Rates are means over folds of the per-fold success rate on the left-out
    object; ``part_touch`` (and ``_top5``, ``_top5_optimised``) likewise of the
    per-fold mean part touch on it, over the transfers that touch it;
    ``rejected_off_part`` is the mean number of pool grasps a fold rejected
    for lying mostly off the part. Returns a JSON-able dict with ``parts``
    (list), ``categories`` and ``overall`` (each as produced for a group of
    parts) and ``percentages``.
    """
    out = {"percentages": list(settings.percentages), "parts": [], "categories": {}}
    for p in parts:
        out["parts"].append({"category": p.category, "part": p.part, "instances": p.m,
                             **_group([p], settings)})
    for cat in sorted({p.category for p in parts}):
        group = [p for p in parts if p.category == cat]
        out["categories"][cat] = {"instances": group[0].m, **_group(group, settings)}
    out["overall"] = _group(parts, settings)
    return out
