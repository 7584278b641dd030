"""Services of the template stage: read the store, run the core, store templates,
weights and evaluations. Each long operation is a job kind run by :mod:`server.jobs`.

Part labels (``labels``):

- ``"ground-truth"``: the generated objects' ground-truth part of every face
  (``ObjectRow.gt_face_part``), standing in for the tutor-corrected parts the
  paper assumes; the SDF is the current segmentation's, or computed
  (:func:`planner.sdf.compute_sdf`) when the object is not segmented;
- ``"stored"``: the parts of each object's current segmentation as labelled
  in the store (objects without that part are left out).

Job kinds (:data:`JOB_KINDS`): ``templates_build``, ``evaluate``,
``weights_fit``. Each class reads what it needs in ``__init__`` and exposes
``phases``, ``units(phase, done)`` (``(key, fn, (args, kwargs))``, or
``(key, None, thunk)`` for a cheap step computed in the runner),
``remaining_estimate(phase)`` and ``finish(store, done)`` (called inside the
transaction that marks the job done).
"""

from __future__ import annotations

import logging
import numbers
import reprlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from db import NotFound, Store
from planner import categories
from planner.contacts import touches_part
from planner.templates import on_its_part
from planner.transfer import TransferOutcomes, make_instance, transfer_measures, transfer_outcomes
from planner.transferability import (
    MIN_FIT_GRASPS,
    WeightsFitError,
    fit_weights,
    transferability,
)
from server.limits import (
    MAX_BOUND_M,
    MAX_EVALUATIONS,
    MAX_GRASPS_PER_INSTANCE,
    MAX_OPT_INSTANCES,
    MAX_PER_PART,
    MAX_SEED,
)

log = logging.getLogger(__name__)

LABELS = ("ground-truth", "stored")
"""Where part labels come from (module docstring)."""


# -- reading the store --------------------------------------------------------------------


def load_instances(store: Store, category: str, *, labels: str = "ground-truth",
                   min_instances: int = 2) -> dict[str, list]:
    """Instances of every graspable part of a category (``part -> [PartInstance]``).

    Parts with fewer than ``min_instances`` instances are left out.
    """
    from planner.sdf import compute_sdf
    from server import pipeline

    if labels not in LABELS:
        raise ValueError(f"labels must be one of {LABELS}, got {labels!r}")
    cat = categories.get(category)
    out: dict[str, list] = {p.name: [] for p in cat.parts if not p.grasp_prohibited}
    for obj in store.list_objects(category):
        vertices, faces = store.object_mesh(obj.id)
        seg = store.current_segmentation(obj.id)
        sdf = seg.face_sdf if seg is not None and seg.face_sdf is not None else None
        for part in out:
            if labels == "ground-truth":
                if obj.gt_face_part is None or part not in (obj.gt_part_names or ()):
                    continue
                idx = np.flatnonzero(obj.gt_face_part == obj.gt_part_names.index(part))
            else:
                if obj.status == "needs_review":
                    continue  # its named parts may hold the missing one: no complete instance
                try:
                    idx, seg, row = pipeline.part_faces(store, obj.id, part)
                except NotFound:
                    continue
                if row.grasp_prohibited:
                    continue
            if len(idx) == 0:
                continue
            if sdf is None:
                sdf = compute_sdf(vertices, faces)
            out[part].append(make_instance(obj.name, vertices, faces, idx, sdf))
    return {p: v for p, v in out.items() if len(v) >= min_instances}


def _categories(store: Store, which: str) -> list[str]:
    if which == "all":
        present = {o.category for o in store.list_objects()}
        return [c for c in categories.CATEGORIES if c in present]
    categories.get(which)
    return [which]


def _hand(store: Store, name: str):
    from server import pipeline

    return pipeline.load_hand(store, name)


def _stored_weights(store: Store, category: str | None):
    try:
        return store.get_weights(category)
    except NotFound:
        return None


# -- job parameters -------------------------------------------------------------------------


class ParamsError(ValueError, KeyError):
    """Bad job parameters; the message names the parameter and the value given.

    A ``ValueError`` (bad input, shown as one line). It is also a ``KeyError``
    because an unknown category used to surface as one and callers catch that,
    as numpy's ``AxisError`` is also an ``IndexError``.
    """

    __str__ = BaseException.__str__  # the message as it is, not quoted like a KeyError's


def _shown(value: Any) -> str:
    """``repr(value)`` for a message, cut short (a parameter may be a 12 MB list)."""
    short = reprlib.Repr()
    short.maxstring = short.maxother = 60
    short.maxlist = short.maxdict = 6
    return short.repr(value)


Check = Callable[[str, Any], None]
"""Checks parameter ``(name, value)``; raises :class:`ParamsError` naming both."""


def _whole(lo: int, hi: int) -> Check:
    """A whole number (not a bool) from ``lo`` to ``hi``."""

    def check(key: str, value: Any) -> None:
        if (isinstance(value, bool) or not isinstance(value, numbers.Integral)
                or not lo <= value <= hi):
            raise ParamsError(f"{key} must be a whole number from {lo} to {hi}, "
                              f"got {_shown(value)}")

    return check


def _fraction(key: str, value: Any) -> None:
    """A number in (0, 1]."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not 0 < value <= 1):
        raise ParamsError(f"{key} must be a number in (0, 1], got {_shown(value)}")


def _length(key: str, value: Any) -> None:
    """A finite length in (0, :data:`MAX_BOUND_M`] metres."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not 0 < value <= MAX_BOUND_M):
        raise ParamsError(f"{key} must be a length > 0 in metres, at most {MAX_BOUND_M:g}, "
                          f"got {_shown(value)}")


def _flag(key: str, value: Any) -> None:
    """``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ParamsError(f"{key} must be true or false, got {_shown(value)}")


def _name(key: str, value: Any) -> None:
    """A name by the API's rule (:func:`planner.categories.check_name`; a hand name: whether
    it is registered is checked on loading)."""
    if not isinstance(value, str):
        raise ParamsError(f"{key} must be a name, got {_shown(value)}")
    try:
        categories.check_name(value, f"{key} name")
    except ValueError as exc:
        raise ParamsError(f"{key} must be a name, got {_shown(value)} ({exc})") from None


def _labels(key: str, value: Any) -> None:
    """One of :data:`LABELS`."""
    if not isinstance(value, str) or value not in LABELS:
        raise ParamsError(f"{key} must be one of {LABELS}, got {_shown(value)}")


def _category(*, all_ok: bool) -> Check:
    """A known category name (or ``"all"`` when ``all_ok``)."""

    def check(key: str, value: Any) -> None:
        if not isinstance(value, str):
            raise ParamsError(f"{key} must be a category name, got {_shown(value)}")
        if all_ok and value == "all":
            return
        _name(key, value)  # before it is quoted in a message
        try:
            categories.get(value)
        except KeyError as exc:
            raise ParamsError(exc.args[0]) from None

    return check


_COMMON_CHECKS: dict[str, Check] = {"hand": _name, "seed": _whole(0, MAX_SEED),
                                    "labels": _labels}

_BUILD_CHECKS: dict[str, Check] = {
    "category": _category(all_ok=False), **_COMMON_CHECKS,
    "per_part": _whole(1, MAX_PER_PART), "optimize": _flag,
    "maxeval": _whole(1, MAX_EVALUATIONS), "bound": _length,
}
"""The parameters of ``templates_build`` and their checks."""


def _checked(kind: str, params: Any, defaults: dict, checks: dict[str, Check]) -> dict:
    """``params`` over ``defaults`` after checking every name and value against ``checks``.

    Raises :class:`ParamsError` for a ``params`` that is not a mapping, an
    unknown name (naming the known ones) or a bad value.
    """
    if not isinstance(params, Mapping):
        raise ParamsError(f"{kind} params must be a mapping of names to values, "
                          f"got {type(params).__name__}")
    unknown = [key for key in params if key not in checks]
    if unknown:
        raise ParamsError(f"unknown {kind} parameter {_shown(unknown[0])} "
                          f"(known: {', '.join(checks)})")
    p = {**defaults, **params}
    for key, check in checks.items():
        if key in p:
            check(key, p[key])
    return p


# -- units (run in worker processes; plain arguments, JSON-able results) ---------------------


def candidate_unit(instances, hand, *, seed: int, candidate: int, sims=None) -> dict:
    """Plan one template candidate and transfer it to every other instance."""
    from planner.templates import plan_candidate

    c = plan_candidate(instances, hand, seed=seed, candidate=candidate)
    if c.T_part_tcp is None:
        return {"source": c.source, "T": None}
    att = np.arange(len(instances)) != c.source
    out = transfer_outcomes(c.T_part_tcp, instances, hand, attempt=att, sims=sims)
    return {"source": c.source, "T": c.T_part_tcp.tolist(), "epsilon": c.epsilon,
            "outcomes": out.to_json_dict()}


def optimise_unit(instances, hand, *, T_part_tcp, targets, w, maxeval: int, bound: float,
                  sims=None) -> dict:
    """Subplex over the translation of one candidate, T over ``targets``."""
    from planner.templates import OptimiserSettings, TransferEvaluator, optimise_candidate

    ev = TransferEvaluator(instances, hand, sims=sims)
    r = optimise_candidate(ev, np.asarray(T_part_tcp), targets, np.asarray(w),
                           settings=OptimiserSettings(maxeval=maxeval, bound=bound))
    m = ev.measures(r.T_part_tcp, targets)
    return {"T": r.T_part_tcp.tolist(), "value": r.value, "value_initial": r.value_initial,
            "evaluations": r.evaluations, "sc": float(m.sc[0]), "q0": float(m.q0[0]),
            "q1": float(m.q1[0]), "q2": float(m.q2[0]), "part_touch": float(m.part_touch[0])}


def _pool_unit(instances, source, hand, *, seed, settings, sims=None):
    from planner.evaluation import pool_unit

    return pool_unit(instances, source, hand, seed=seed, settings=settings, sims=sims)


def _optimise_part_unit(instances, hand, pool_T, pool_source, tops, w, *, seed, settings,
                        sims=None):
    from planner.evaluation import optimise_part_unit

    return optimise_part_unit(instances, hand, pool_T, pool_source, tops, w, seed=seed,
                              settings=settings, sims=sims)


def _measures(unit: dict):
    """The transfer measures of a candidate or pool unit's outcomes."""
    return transfer_measures(TransferOutcomes.from_json_dict(unit["outcomes"]))


def _fit_record(q: np.ndarray, sc: np.ndarray, *, fallback: str | None = None) -> dict:
    """The weights fitted on ``q``, ``sc`` as a job records them.

    ``fallback`` names the job fitting its own weights because none are
    stored: a refused fit then says to run ``partgrasp weights fit``.
    """
    try:
        fit = fit_weights(q, sc)
    except WeightsFitError as exc:
        if fallback is None:
            raise
        raise WeightsFitError(f"no transferability weights stored and the {fallback} cannot "
                              f"give them ({exc}): run `partgrasp weights fit` first") from None
    return {"w": list(fit.w), "fit": fit.to_json_dict(), "source": "fitted"}


# -- job kinds ------------------------------------------------------------------------------


class _Kind:
    phases: tuple[str, ...] = ()

    @staticmethod
    def check_params(params: dict) -> dict:
        return params

    def remaining_estimate(self, phase: str) -> int:
        return 0


class TemplatesBuild(_Kind):
    """``templates_build``: plan, transfer, (optimise) and store templates of a category.

    Params: ``category``, ``hand`` (panda), ``per_part`` (10), ``optimize`` (False),
    ``seed`` (0), ``labels`` (ground-truth), ``maxeval`` (24), ``bound`` (0.01 m).
    Weights: the latest stored set for the category; without one they are fitted
    on the candidates' own transfers (:func:`planner.transferability.fit_weights`
    refuses too few). Candidates whose transfers touch mostly another part
    (:func:`planner.templates.on_its_part`) are neither optimised nor stored;
    an optimised pose that leaves the part is not used.
    """

    phases = ("plan", "weights", "optimise")

    @staticmethod
    def check_params(params: dict) -> dict:
        """``params`` with the defaults filled in; :class:`ParamsError` names a bad one."""
        from planner.templates import OPT

        defaults = {"hand": "panda", "per_part": 10, "optimize": False, "seed": 0,
                    "labels": "ground-truth", "maxeval": OPT.maxeval, "bound": OPT.bound}
        if isinstance(params, Mapping) and "category" not in params:
            raise ParamsError("templates_build needs a category")
        return _checked("templates_build", params, defaults, _BUILD_CHECKS)

    def __init__(self, store: Store, params: dict, *, job_id: int | None = None) -> None:
        self.p = self.check_params(params)
        self.hand = _hand(store, self.p["hand"])
        self.parts = load_instances(store, self.p["category"], labels=self.p["labels"])
        if not self.parts:
            raise ValueError(f"category {self.p['category']!r} has no part with two or more "
                             f"labelled instances ({self.p['labels']} labels)")
        self.stored = _stored_weights(store, self.p["category"])

    def remaining_estimate(self, phase: str) -> int:
        if phase == "plan" and self.p["optimize"]:
            return len(self.parts) * int(self.p["per_part"])
        return 0

    def _cands(self, done: dict, *, on_part_only: bool = True):
        """``(part, instances, candidate, unit)`` of the planned candidates (kept ones only)."""
        for part, inst in self.parts.items():
            for c in range(int(self.p["per_part"])):
                u = done.get(f"cand/{part}/{c}")
                if u is None or u["T"] is None:
                    continue
                if on_part_only and not on_its_part(_measures(u))[0]:
                    continue
                yield part, inst, c, u

    def units(self, phase: str, done: dict) -> list:
        seed = int(self.p["seed"])
        if phase == "plan":
            return [(f"cand/{part}/{c}", candidate_unit,
                     ((inst, self.hand), {"seed": seed, "candidate": c}))
                    for part, inst in self.parts.items() for c in range(int(self.p["per_part"]))]
        if phase == "weights":
            return [("weights", None, lambda: self._weights(done))]
        if phase == "optimise" and self.p["optimize"]:
            w = done["weights"]["w"]
            return [(f"opt/{part}/{c}", optimise_unit,
                     ((inst, self.hand), {"T_part_tcp": u["T"],
                                          "targets": [k for k in range(len(inst))
                                                      if k != u["source"]],
                                          "w": w, "maxeval": int(self.p["maxeval"]),
                                          "bound": float(self.p["bound"])}))
                    for part, inst, c, u in self._cands(done)]
        return []

    def _weights(self, done: dict) -> dict:
        if self.stored is not None:
            return {"w": self.stored.w.tolist(), "source": "stored", "id": self.stored.id}
        ms = [_measures(u) for *_, u in self._cands(done, on_part_only=False)]
        q = np.concatenate([m.q for m in ms]) if ms else np.zeros((0, 3))
        sc = np.concatenate([m.sc for m in ms]) if ms else np.zeros(0)
        return _fit_record(q, sc, fallback="build's candidates")

    def finish(self, store: Store, done: dict) -> dict:

        cat = categories.get(self.p["category"])
        w = np.asarray(done["weights"]["w"])
        rows = []
        for part, _inst, c, u in self._cands(done):
            m0 = _measures(u)
            v0 = float(transferability(m0.q, w)[0])
            row = dict(category=cat.name, part_name=part, hand=self.hand.name,
                       T_part_tcp=np.asarray(u["T"]), T_part_tcp_initial=np.asarray(u["T"]),
                       transferability=v0, q0=float(m0.q0[0]), q1=float(m0.q1[0]),
                       q2=float(m0.q2[0]), sc=float(m0.sc[0]),
                       part_touch=float(m0.part_touch[0]), optimised=False,
                       seed=int(self.p["seed"]), functional_label=cat.part(part).functional_label,
                       tasks=list(cat.part(part).tasks))
            o = done.get(f"opt/{part}/{c}")
            if o is not None:
                row["optimised"] = True
                # An optimised pose that left the part is not used (older units lack the touch).
                if o["value"] > v0 and touches_part(o.get("part_touch", 1.0)):
                    row.update(T_part_tcp=np.asarray(o["T"]), transferability=o["value"],
                               q0=o["q0"], q1=o["q1"], q2=o["q2"], sc=o["sc"],
                               part_touch=o.get("part_touch"))
            rows.append(row)
        if done["weights"]["source"] == "fitted":
            fit = done["weights"]["fit"]
            store.set_weights(w, fit_quality=fit["r2"], n_samples=fit["n_samples"],
                              category=cat.name,
                              data={**fit, "from": "templates_build candidates",
                                    "hand": self.hand.name, "seed": self.p["seed"]})
        for part in self.parts:
            store.delete_templates(category=cat.name, hand=self.hand.name, part=part)
        ids = store.add_templates(rows)
        per_part = {part: sum(1 for r in rows if r["part_name"] == part) for part in self.parts}
        planned = {part: sum(1 for p, *_ in self._cands(done, on_part_only=False) if p == part)
                   for part in self.parts}
        best = {part: max((r["transferability"] for r in rows if r["part_name"] == part),
                          default=None) for part in self.parts}
        return {"templates": len(ids), "per_part": per_part, "best_T": best,
                "rejected_off_part": {part: planned[part] - per_part[part]
                                      for part in self.parts},
                "weights": done["weights"]["w"], "optimised": bool(self.p["optimize"]),
                "instances": {part: len(v) for part, v in self.parts.items()}}


def _eval_settings(p: dict):
    from planner.evaluation import EvalSettings
    from planner.templates import OptimiserSettings

    return EvalSettings(grasps_per_instance=int(p["grasps_per_instance"]),
                        top_fraction=float(p["top_fraction"]),
                        opt_instances=int(p["opt_instances"]),
                        optimiser=OptimiserSettings(maxeval=int(p["maxeval"]),
                                                    bound=float(p["bound"])),
                        physics=bool(p.get("physics", False)))


class _PoolKind(_Kind):
    """Shared by the evaluation and the weight fit: the per-instance pool units."""

    def _load(self, store: Store) -> None:
        self.hand = _hand(store, self.p["hand"])
        self.parts: dict[tuple[str, str], list] = {}
        for cat in _categories(store, self.p["category"]):
            for part, inst in load_instances(store, cat, labels=self.p["labels"],
                                             min_instances=self.min_instances).items():
                self.parts[(cat, part)] = inst
        if not self.parts:
            raise ValueError(f"no category part with {self.min_instances} or more labelled "
                             f"instances for {self.p['category']!r}")
        self.settings = _eval_settings(self.p)

    def pool_units(self) -> list:
        return [(f"pool/{cat}/{part}/{j}", _pool_unit,
                 ((inst, j, self.hand), {"seed": int(self.p["seed"]), "settings": self.settings}))
                for (cat, part), inst in self.parts.items() for j in range(len(inst))]

    def pool(self, done: dict, cat: str, part: str):
        from planner.evaluation import assemble_pool

        inst = self.parts[(cat, part)]
        return assemble_pool([done[f"pool/{cat}/{part}/{j}"] for j in range(len(inst))],
                             len(inst))

    def weight_data(self, done: dict) -> tuple[np.ndarray, np.ndarray]:
        from planner.evaluation import pool_weight_data

        qs, scs = [], []
        for cat, part in self.parts:
            q, sc = pool_weight_data(self.pool(done, cat, part))
            qs.append(q)
            scs.append(sc)
        return np.concatenate(qs), np.concatenate(scs)


_POOL_DEFAULTS = {"hand": "panda", "seed": 0, "labels": "ground-truth", "grasps_per_instance": 2,
                  "top_fraction": 0.05, "opt_instances": 6, "maxeval": 16, "bound": 0.01,
                  "physics": False}
_POOL_CHECKS: dict[str, Check] = {
    "category": _category(all_ok=True), **_COMMON_CHECKS,
    "grasps_per_instance": _whole(1, MAX_GRASPS_PER_INSTANCE), "top_fraction": _fraction,
    "opt_instances": _whole(1, MAX_OPT_INSTANCES), "maxeval": _whole(1, MAX_EVALUATIONS),
    "bound": _length,
    "physics": _flag,
}
"""The parameters of ``evaluate`` and ``weights_fit`` and their checks."""


class WeightsFit(_PoolKind):
    """``weights_fit``: the correlation analysis of eq. (3) over the whole data set.

    Params: ``category`` ("all"), ``hand``, ``seed``, ``labels``,
    ``grasps_per_instance`` (2): that many grasps are planned on every instance
    of every part and transferred to the part's other instances; the weights
    are fitted on all of them (:func:`planner.transferability.fit_weights`) and
    stored with their bootstrap intervals (globally for "all"). A store that
    cannot give :data:`planner.transferability.MIN_FIT_GRASPS` grasps even if
    every planning succeeds is refused before any work.
    """

    phases = ("pool",)
    min_instances = 2

    @staticmethod
    def check_params(params: dict) -> dict:
        """``params`` with the defaults filled in; :class:`ParamsError` names a bad one."""
        return _checked("weights_fit", params, {**_POOL_DEFAULTS, "category": "all"},
                        _POOL_CHECKS)

    def __init__(self, store: Store, params: dict, *, job_id: int | None = None) -> None:
        self.p = self.check_params(params)
        self.job_id = job_id
        self._load(store)
        n = sum(len(v) for v in self.parts.values())
        most = n * int(self.p["grasps_per_instance"])
        if most < MIN_FIT_GRASPS:
            raise WeightsFitError(
                f"the weights fit needs at least {MIN_FIT_GRASPS} grasps (MIN_FIT_GRASPS) and "
                f"{self.p['category']!r} gives at most {most} ({n} part instances x "
                f"{self.p['grasps_per_instance']} grasps): raise --grasps-per-instance or "
                "label more objects")

    def units(self, phase: str, done: dict) -> list:
        return self.pool_units()

    def finish(self, store: Store, done: dict) -> dict:
        q, sc = self.weight_data(done)
        rec = _fit_record(q, sc)
        fit = rec["fit"]
        fit["transfers"] = sum(int(transfer_measures(self.pool(done, c, p).outcomes).n.sum())
                               for c, p in self.parts)
        counts = {f"{c}/{p}": len(v) for (c, p), v in self.parts.items()}
        data = {**fit, "q": q.tolist(), "sc": sc.tolist(), "instances": counts,
                "hand": self.hand.name, "seed": self.p["seed"], "labels": self.p["labels"],
                "grasps_per_instance": self.p["grasps_per_instance"], "job": self.job_id}
        wid = store.set_weights(rec["w"], fit_quality=fit["r2"], n_samples=fit["n_samples"],
                                data=data, category=None if self.p["category"] == "all"
                                else self.p["category"])
        return {"weights_id": wid, **fit, "instances": counts}


class Evaluate(_PoolKind):
    """``evaluate``: the paper's leave-one-out cross-validation (:mod:`planner.evaluation`).

    Params: ``category`` (a name or "all"), ``hand``, ``seed``, ``labels``,
    ``grasps_per_instance`` (2), ``top_fraction`` (0.05), ``opt_instances`` (6),
    ``maxeval`` (16), ``bound`` (0.01 m), ``physics`` (False: also execute the
    transfers in the dynamics, :func:`planner.evaluation.dynamics_trial`). Weights:
    the latest stored set (the category's for one category, the global one for
    "all"); without one they are fitted on the pool and stored with their data.
    """

    phases = ("pool", "weights", "optimise")
    min_instances = 3

    @staticmethod
    def check_params(params: dict) -> dict:
        """``params`` with the defaults filled in; :class:`ParamsError` names a bad one."""
        if isinstance(params, Mapping) and "category" not in params:
            raise ParamsError("evaluate needs a category (or 'all')")
        return _checked("evaluate", params, _POOL_DEFAULTS, _POOL_CHECKS)

    def __init__(self, store: Store, params: dict, *, job_id: int | None = None) -> None:
        self.p = self.check_params(params)
        self.job_id = job_id
        self._load(store)
        self.stored = _stored_weights(store, None if self.p["category"] == "all"
                                      else self.p["category"])

    def remaining_estimate(self, phase: str) -> int:
        return len(self.parts) if phase == "pool" else 0

    def units(self, phase: str, done: dict) -> list:
        if phase == "pool":
            return self.pool_units()
        if phase == "weights":
            return [("weights", None, lambda: self._weights(done))]
        from planner.evaluation import folds, n_top

        w = np.asarray(done["weights"]["w"])
        out = []
        for (cat, part), inst in self.parts.items():
            pool = self.pool(done, cat, part)
            tops = [f.templates[: n_top(len(f.templates), self.settings.top_fraction)].tolist()
                    for f in folds(pool, len(inst), w)]
            out.append((f"opt/{cat}/{part}", _optimise_part_unit,
                        ((inst, self.hand, pool.T, pool.source, tops, w.tolist()),
                         {"seed": int(self.p["seed"]), "settings": self.settings})))
        return out

    def _weights(self, done: dict) -> dict:
        if self.stored is not None:
            return {"w": self.stored.w.tolist(), "source": "stored", "id": self.stored.id}
        q, sc = self.weight_data(done)
        return _fit_record(q, sc, fallback="evaluation's pool")

    def summary(self, done: dict) -> dict:
        from planner.evaluation import PartEvaluation, folds, summarise

        w = np.asarray(done["weights"]["w"])
        parts = []
        for (cat, part), inst in self.parts.items():
            fs = folds(self.pool(done, cat, part), len(inst), w)
            unit = done[f"opt/{cat}/{part}"]
            parts.append(PartEvaluation(cat, part, len(inst), fs, unit["success"],
                                        unit.get("physics") if self.settings.physics else None,
                                        unit.get("part_touch")))
        s = summarise(parts, self.settings)
        s["weights"] = done["weights"]
        s["settings"] = self.settings.to_json_dict()
        s["labels"] = self.p["labels"]
        s["hand"] = self.hand.name
        s["seed"] = self.p["seed"]
        s["subplex_runs"] = {f"{c}/{p}": done[f"opt/{c}/{p}"]["runs"] for c, p in self.parts}
        return s

    def finish(self, store: Store, done: dict) -> dict:
        s = self.summary(done)
        if done["weights"]["source"] == "fitted":
            fit = done["weights"]["fit"]
            q, sc = self.weight_data(done)
            s["weights"]["id"] = store.set_weights(
                fit["w"], fit_quality=fit["r2"], n_samples=fit["n_samples"],
                category=None if self.p["category"] == "all" else self.p["category"],
                data={**fit, "q": q.tolist(), "sc": sc.tolist(), "from": "evaluate pool",
                      "job": self.job_id, "hand": self.hand.name, "seed": self.p["seed"]})
        eid = store.add_evaluation(
            "leave_one_out", s, category=None if self.p["category"] == "all"
            else self.p["category"], hand=self.hand.name, params=self.p)
        s["evaluation_id"] = eid
        return s


JOB_KINDS: dict[str, type] = {"templates_build": TemplatesBuild, "evaluate": Evaluate,
                              "weights_fit": WeightsFit}
"""Job kind -> class (see the module docstring)."""


def query(store: Store, category: str, *, part: str | None = None, hand: str | None = None,
          task: str | None = None, limit: int = 50) -> Sequence[Any]:
    """Templates of a category (part), best T first (the robot's lookup)."""
    return store.query_templates(category=category, part=part, hand=hand, task=task,
                                 limit=limit)
