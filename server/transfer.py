"""The transfer use case: template grasps for a perceived object, verified on its surface.

:func:`answer_on_surface` is the one service behind every online answer: REST's
mesh and primitives requests (:func:`transfer_mesh`, :func:`transfer_primitives`,
called by :mod:`server.api.transfer`) and point clouds
(:func:`server.online.transfer_from_cloud`, called by REST and by ``partgrasp demo
robot``). Given the object's surface with its per-face parts
(:class:`planner.surfaces.ObjectSurface`) and its part frames, it takes the
templates of the wanted parts ordered by T, maps them onto the object,

    ``T_obj_tcp = T_obj_part @ T_part_tcp``,

and checks them in that order on the surface (:func:`planner.verify.select`):
verified grasps come first, templates as stored, then templates adapted on the
object, then grasps planned on it; unverified ones follow only on request, each
with the reason it failed.

Frames: ``obj`` is the surface's frame (the object's canonical frame for a mesh
or primitives, the robot's frame for a cloud).
"""

from __future__ import annotations

import heapq
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from db import Store
from planner import categories
from planner.perception import Primitive
from planner.surfaces import ObjectSurface, primitives_surface
from planner.verify import (
    PARAMS,
    Accept,
    Candidate,
    Checked,
    PartGeometry,
    Verdict,
    Verifier,
    VerifyParams,
    part_axis,
    part_width,
    select,
    too_wide,
)

log = logging.getLogger(__name__)

TEMPLATE_POOL = 50
"""Templates looked up per part: more than an answer shows, since some fail on the object."""

MAX_CHECKS = 200
"""Template checks per answer at most (a colliding one costs one query, a verified one a
grasp wrench space hull)."""

Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class AnswerGrasp:
    """One grasp of an answer, in the surface's frame.

    Attributes:
        rank: 1-based position in the answer.
        part, source: the part and where the grasp came from (``template``,
            ``adapted``, ``planned``).
        template_id, transferability: of the template (None for a planned grasp).
        T_obj_tcp: (4, 4) TCP pose, surface frame.
        verdict: the check on the surface (None when verification was off).
        rotation: rad a round part's template was turned about the axis.
        feasible, feasibility_reason, feasibility: the arm's check (cloud; None if
            not checked).
        source_grasp_id: the stored grasp the template was planned from (None: unknown).
    """

    rank: int
    part: str
    source: str
    template_id: int | None
    transferability: float | None
    T_obj_tcp: np.ndarray
    verdict: Verdict | None = None
    rotation: float = 0.0
    feasible: bool | None = None
    feasibility_reason: str = ""
    feasibility: object = None
    source_grasp_id: int | None = None

    @property
    def verified(self) -> bool | None:
        return None if self.verdict is None else self.verdict.verified


@dataclass(frozen=True, eq=False)
class SurfaceAnswer:
    """What :func:`answer_on_surface` found.

    Attributes:
        grasps: verified first, then (on request) unverified, at most the asked number
            (and the chosen one).
        chosen: index into ``grasps`` of the first verified grasp the arm accepted (-1).
        too_wide: part -> why the hand cannot close across it.
        surface: the surface's kind (:data:`planner.surfaces.KINDS`), None if not verified.
        n_verified, n_failed: verified and failed checks, templates adapted, grasps
            planned (``checks`` verifications in all).
        seconds: wall time per stage.
    """

    grasps: tuple[AnswerGrasp, ...]
    chosen: int = -1
    too_wide: dict[str, str] = field(default_factory=dict)
    surface: str | None = None
    n_verified: int = 0
    n_failed: int = 0
    adapted: int = 0
    planned: int = 0
    checks: int = 0
    seconds: dict[str, float] = field(default_factory=dict)


def _candidates(store: Store, frames: dict[str, np.ndarray], *, category: str, hand: str,
                task: str | None, round_parts: Sequence[str], turns: int,
                ) -> tuple[list[Candidate], dict[int, int | None]]:
    """The templates of the framed parts mapped onto the object, T descending, and the
    stored grasp each template was planned from. A round part's templates are also tried
    turned about ``z`` of its frame in ``turns`` steps (as stored first, then each turn,
    the smallest first)."""
    per_part = [store.query_templates(category=category, part=p, task=task, hand=hand,
                                      limit=TEMPLATE_POOL) for p in frames]
    rows = list(heapq.merge(*per_part, key=lambda r: (-r.transferability, r.id)))
    steps = [0.0]
    for k in range(1, turns // 2 + 1):
        steps += [2 * np.pi * k / turns, -2 * np.pi * k / turns]
    steps = steps[:max(1, turns)]
    cands = []  # (turn rank, -T, id, row, angle)
    for r in rows:
        for j, a in enumerate(steps if r.part_name in round_parts else [0.0]):
            cands.append((j, -r.transferability, r.id, r, a))
    cands.sort(key=lambda c: c[:3])
    out = []
    for _, _, _, r, a in cands:
        Rz = np.eye(4)
        Rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        out.append(Candidate(frames[r.part_name] @ Rz @ r.T_part_tcp, r.part_name, r.id,
                             float(r.transferability), float(a)))
    return out, {r.id: r.source_grasp_id for r in rows}


def _part_geometry(verifier: Verifier, frames: dict[str, np.ndarray],
                   axis: np.ndarray) -> dict[str, PartGeometry]:
    """Origin, axis, width and the too-wide verdict of every framed part on the surface."""
    s = verifier.surface
    out = {}
    for p, T in frames.items():
        mask = s.part_mask(p)
        if not mask.any():  # a part framed but absent from the surface: its frame only
            out[p] = PartGeometry(p, T[:3, 3], np.asarray(axis, float), 0.0)
            continue
        w = part_width(s.vertices, s.faces, mask)
        out[p] = PartGeometry(p, T[:3, 3], part_axis(s, p, axis), w,
                              too_wide(w, verifier.opening, verifier.hand.name))
    return out


def _grasp(rank: int, c: Checked | Candidate, grasp_of: dict[int, int | None]) -> AnswerGrasp:
    """A candidate (unverified) or a checked grasp as a grasp of the answer."""
    if isinstance(c, Candidate):
        return AnswerGrasp(rank, c.part, "template", c.template_id, c.transferability,
                           c.T_obj_tcp, None, c.rotation,
                           source_grasp_id=grasp_of.get(c.template_id))
    k = c.candidate
    planned = c.source == "planned"
    return AnswerGrasp(rank, k.part, c.source, None if planned else k.template_id,
                       None if planned else k.transferability, c.verdict.T_obj_tcp, c.verdict,
                       k.rotation if c.source == "template" else 0.0, c.feasible,
                       c.feasibility_reason, c.payload,
                       None if planned else grasp_of.get(k.template_id))


def answer_on_surface(store: Store, surface: ObjectSurface, frames: dict[str, np.ndarray], *,
                      category: str, hand, task: str | None, max_grasps: int,
                      include_unverified: bool = False, verify: bool = True,
                      round_parts: Sequence[str] = (), turns: int = 1,
                      axis: np.ndarray = Z, accept: Accept | None = None,
                      max_checks: int = MAX_CHECKS, seed: int = 0,
                      params: VerifyParams = PARAMS, cache_dir=None,
                      complete: bool = False) -> SurfaceAnswer:
    """Grasps for an object with known surface and part frames, verified ones first.

    Args:
        store: the store with the category's templates.
        surface: the object's surface and per-face parts (surface frame).
        frames: part -> (4, 4) ``T_obj_part`` of every wanted part found.
        category, task: select the templates; hand: the ``HandDescriptor``.
        max_grasps: grasps in the answer (the chosen one is always kept).
        include_unverified: append the candidates that failed, with their verdicts.
        verify: False ranks the templates by T only, as before verification existed.
        round_parts, turns: round parts' templates are tried turned (see
            :func:`_candidates`).
        axis: (3,) the object's canonical ``z`` in the surface frame (the axis of a
            part without a significant principal axis).
        accept: the arm's check of verified grasps (cloud); the first it takes is chosen.
        max_checks: template checks at most.
        seed: planner seed.
        params: verification thresholds and budgets.
        cache_dir: patch cache of the surface's simulation.
        complete: close and score every checked grasp fully (a client's ``simulate``,
            :class:`planner.verify.Verifier`).
    """
    sec: dict[str, float] = {}
    cands, grasp_of = _candidates(store, frames, category=category, hand=hand.name, task=task,
                                  round_parts=round_parts, turns=turns)
    if not verify or not cands:
        return _unverified(cands, grasp_of, max_grasps, accept)
    t0 = time.perf_counter()
    with Verifier(surface, hand, params=params, cache_dir=cache_dir,
                  complete=complete) as verifier:
        geometry = _part_geometry(verifier, frames, axis)
        sec["simulation"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        sel = select(verifier, cands, geometry, wanted=max_grasps, max_checks=max_checks,
                     accept=accept, seed=seed)
        sec["verification"] = time.perf_counter() - t1
    shown = list(sel.verified)
    if include_unverified:
        shown += list(sel.failed)[:max(0, max_grasps - len(shown))]
    grasps = tuple(_grasp(k + 1, c, grasp_of) for k, c in enumerate(shown))
    wide = {p: g.too_wide for p, g in geometry.items() if g.too_wide}
    log.info("%s: %d of %d checks verified (%d adapted, %d planned) on its %s surface",
             category, len(sel.verified), sel.checks, sel.adapted, sel.planned, surface.kind)
    return SurfaceAnswer(grasps, sel.chosen, wide, surface.kind, len(sel.verified),
                         len(sel.failed), sel.adapted, sel.planned, sel.checks, sec)


def _unverified(cands: list[Candidate], grasp_of: dict[int, int | None], max_grasps: int,
                accept: Accept | None) -> SurfaceAnswer:
    """The templates ranked by T alone; with ``accept``, offered to the arm in that order
    until it takes one (as answers were before verification)."""
    grasps = [_grasp(k + 1, c, grasp_of) for k, c in enumerate(cands)]
    chosen = -1
    for k, c in enumerate(cands if accept is not None else []):
        ok, why, T_used, res = accept(c.T_obj_tcp)
        if res is None:
            break
        grasps[k] = AnswerGrasp(k + 1, c.part, "template", c.template_id, c.transferability,
                                T_used, None, c.rotation, ok, why, res,
                                grasp_of.get(c.template_id))
        if ok:
            chosen = k
            break
    return SurfaceAnswer(tuple(grasps[:max(max_grasps, chosen + 1)]), chosen)


# -- meshes and primitives ---------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ObjectAnswer:
    """An answer for a mesh or primitives: the part frames found (part -> ``(T_obj_part,
    faces of the part or None)``), what gave them (``segmentation``, ``primitive``) and
    the grasps."""

    frames: dict[str, tuple[np.ndarray, int | None]]
    frame_source: str
    answer: SurfaceAnswer
    surface: ObjectSurface | None = None


def segmented_surface(vertices: np.ndarray, faces: np.ndarray, category: str) -> ObjectSurface:
    """Segment a mesh (SDF), map its segments to the category's parts, and label every
    face with its part (:class:`planner.surfaces.ObjectSurface`, object frame)."""
    from planner.part_mapping import map_segments_to_parts
    from planner.segmentation import SegmentationParams, segment_mesh

    names = tuple(categories.get(category).part_names)
    seg = segment_mesh(vertices, faces, SegmentationParams())
    mapping = map_segments_to_parts(vertices, faces, seg, category)
    label = np.array([names.index(mapping[s]) if mapping.get(s) in names else -1
                      for s in range(int(seg.segment.max()) + 1)], dtype=np.int64)
    return ObjectSurface(np.asarray(vertices, np.float64), np.asarray(faces, np.int64),
                         label[seg.segment], names, "mesh", sdf=seg.sdf)


def transfer_mesh(store: Store, vertices: np.ndarray, faces: np.ndarray, *, category: str,
                  hand, task: str | None, parts: Sequence[str], max_grasps: int,
                  include_unverified: bool = False, verify: bool = True,
                  complete: bool = False, cache_dir=None) -> ObjectAnswer:
    """Grasps for a perceived mesh (object frame): segment it, frame its parts, answer.

    ``parts`` are the wanted parts (allowed for the task); the others are not framed.
    """
    from planner.grasp_planner import part_frame

    t0 = time.perf_counter()
    surface = segmented_surface(vertices, faces, category)
    seconds = {"segmentation": time.perf_counter() - t0}
    frames = {}
    for p in parts:
        mask = surface.part_mask(p)
        if mask.any():
            frames[p] = (part_frame(surface.vertices, surface.faces, mask), int(mask.sum()))
    ans = answer_on_surface(store, surface, {p: T for p, (T, _) in frames.items()},
                            category=category, hand=hand, task=task, max_grasps=max_grasps,
                            include_unverified=include_unverified, verify=verify,
                            complete=complete, cache_dir=cache_dir)
    ans.seconds.update(seconds)
    return ObjectAnswer(frames, "segmentation", ans, surface)


def transfer_primitives(store: Store, primitives: Sequence[tuple[str, Primitive]], *,
                        category: str, hand, task: str | None, parts: Sequence[str],
                        max_grasps: int, include_unverified: bool = False,
                        verify: bool = True, complete: bool = False) -> ObjectAnswer:
    """Grasps for fitted primitives ``(part, primitive)`` (object frame, one per part):
    each part's frame is its primitive's centre with the object's axes."""
    names = categories.get(category).part_names
    frames = {}
    for p, prim in primitives:
        if p in parts:
            T = np.eye(4)
            T[:3, 3] = prim.center
            frames[p] = (T, None)
    surface = primitives_surface([pr for _, pr in primitives], [p for p, _ in primitives],
                                 names) if verify and frames else None
    ans = answer_on_surface(store, surface, {p: T for p, (T, _) in frames.items()},
                            category=category, hand=hand, task=task, max_grasps=max_grasps,
                            include_unverified=include_unverified, verify=verify,
                            complete=complete)
    return ObjectAnswer(frames, "primitive", ans, surface)
