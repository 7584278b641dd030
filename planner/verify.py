"""Verified grasps on a novel object: check, adapt, plan (the online answer, section III-B).

A template is ranked by its transferability T, measured on the training
instances; whether it holds the object at hand is another matter. Before an
answer goes out, every candidate TCP pose is checked on the novel object's own
surface (:class:`planner.surfaces.ObjectSurface`), cheapest test first:

1. **collision**: the open hand (preshape) at the pose overlaps the object or
   lies inside it (one closest-point query and a ray-parity test);
2. **approach_collision**: the open hand, moved back along its approach
   direction to the pre-grasp distance (:attr:`VerifyParams.approach_length`),
   meets the object on the way (conservative advancement, a few queries);
3. the fingers close to contact (the planner's own closing,
   :func:`planner.grasp_planner.close_fingers`): **penetration** if the closed
   hand overlaps the object, **fewer_than_two_fingers** if fewer than two
   fingers touch;
4. **off_part**: no more than :attr:`VerifyParams.min_part_touch` of the
   contacts lie on the requested part's faces (:func:`planner.contacts.part_touch`);
5. **not_force_closure**: the contacts' grasp wrench space (Qhull, the costly
   step) does not contain the origin (:func:`planner.quality.grasp_quality`).

A candidate that passes all five is *verified*. When templates fail,
:func:`adapt` moves one along and turns it about its part's axis with NLopt's
Subplex (``LN_SBPLX``), the local optimisation of the paper's template
building run online on the novel object; :func:`plan` plans on the novel
object's part with the randomized planner (:func:`planner.grasp_planner.plan_grasps`)
and checks the result the same way.

A part wider than the hand's opening in every direction (:func:`part_width`
against :func:`hand_opening`) cannot be grasped across; :func:`too_wide` says so
and why, and only grasps at an edge of it (a mug's rim) can verify.

Frames: the object frame is the surface's frame (the object's canonical frame
for a mesh, the robot's frame for a cloud); ``T_obj_tcp`` is the TCP pose in it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path

import numpy as np

from planner.contacts import Contacts, part_touch
from planner.grasp_planner import (
    TOL as PLANNER_TOL,
)
from planner.grasp_planner import (
    close_fingers,
    closed_contacts,
    part_pca,
    plan_grasps,
    principal_axis,
)
from planner.hands import HandDescriptor
from planner.quality import DEFAULT_EDGES, DEFAULT_MU, GraspQuality, grasp_quality
from planner.sim import GraspSim
from planner.surfaces import ObjectSurface

log = logging.getLogger(__name__)

REASONS = ("collision", "approach_collision", "penetration", "fewer_than_two_fingers",
           "off_part", "not_force_closure")
"""Why a candidate is not verified, in the order the checks run (``""``: verified)."""

SOURCES = ("template", "adapted", "planned")
"""Where a grasp of the answer comes from: a template as stored, a template moved on the
novel object by :func:`adapt`, or a grasp planned on it by :func:`plan`."""


@dataclass(frozen=True)
class VerifyParams:
    """Thresholds (metres, radians) and budgets of verification, adaptation and planning."""

    min_part_touch: float = 0.5
    """A verified grasp has more than this share of its contacts on the requested part."""
    approach_length: float = 0.10
    """The approach is checked from this far back along it (the pre-grasp distance of
    :class:`planner.feasibility.FeasibilityParams`)."""
    approach_step: float = 0.003
    """Smallest advance of the approach sweep where the hand is in touch (a wall thinner
    than this could be stepped over)."""
    approach_range: float = 0.03
    """Largest clearance asked of one approach query (the cost of a query grows with it)."""
    adapt_shift: float = 0.03
    """:func:`adapt` moves a template at most this far along its part's axis, either way."""
    adapt_turn: float = math.pi
    """... and turns it at most this far about the axis, either way."""
    adapt_steps: tuple[float, float] = (0.01, 0.6)
    """Subplex's initial steps: metres along, radians about the axis."""
    adapt_evaluations: int = 40
    """Objective evaluations (each one check) per adapted template."""
    plan_candidates: int = 40
    """Planner candidates per part when no template can be made to verify."""
    patch_concavity: float = 5e-4
    """Concavity of the object's collision patches (:class:`planner.sim.GraspSim`): 0.5 mm
    instead of the planner's 0.2 mm builds a novel object's simulation in about three
    quarters of the time (fewer pieces); the verdicts of 186 template checks on ten
    generated objects were the same, and a finger stopping 0.5 mm early is still well
    inside the 1.5 mm contact window."""
    width_directions: int = 128
    """Directions a part's narrowest width is first searched along (:func:`part_width`)."""
    mu: float = DEFAULT_MU
    edges: int = DEFAULT_EDGES


PARAMS = VerifyParams()


@dataclass(frozen=True, eq=False)
class Verdict:
    """The outcome of checking one TCP pose on the object.

    Attributes:
        T_obj_tcp: (4, 4) float64, the pose checked, object frame.
        part: the part the grasp is meant for.
        reason: ``""`` if verified, else the first failed check of :data:`REASONS`.
        collision: the open hand, its approach or the closed hand overlaps the object.
        clearance: smallest distance (m) of the open hand from the object at the
            pose (negative: overlap; ``-inf`` when a link lies wholly inside).
        fingers: fingers touching after closing (0 if not closed).
        part_touch: share of the contacts on ``part`` (0 if not closed).
        force_closure, epsilon: of the contacts (False, 0 unless computed).
        joints: (J,) finger joints after closing (the preshape if not closed).
        contacts: the contacts after closing, object frame.
        gap: distance (m) of the hand's grasp centre from the part's surface (its
            nearest vertex): how far a grasp that closes on nothing is off the part.
    """

    T_obj_tcp: np.ndarray
    part: str
    reason: str
    collision: bool
    clearance: float
    fingers: int = 0
    part_touch: float = 0.0
    force_closure: bool = False
    epsilon: float = 0.0
    joints: np.ndarray | None = None
    contacts: Contacts = field(default_factory=Contacts.empty)
    gap: float = 0.0

    @property
    def verified(self) -> bool:
        """Every check passed."""
        return not self.reason

    def score(self) -> float:
        """What :func:`adapt` maximises: ``1 + epsilon`` when verified; below 0
        otherwise, rising with the overlap's shrinking depth, the checks passed, the
        share of contacts on the part and the grasp centre's nearness to the part."""
        if self.verified:
            return 1.0 + self.epsilon
        if self.reason == "collision":
            depth = 1.0 if not np.isfinite(self.clearance) else min(-self.clearance / 0.01, 1.0)
            return -2.0 - depth
        step = REASONS.index(self.reason)  # 1 .. 5: how far the checks got
        return -1.0 + 0.2 * step + 0.1 * self.part_touch - 0.1 * min(self.gap / 0.05, 1.0)


class Verifier:
    """Checks TCP poses of one hand on one object surface (:data:`REASONS`, in order).

    Owns a :class:`planner.sim.GraspSim` of the surface (built once, reused by
    every check, by :func:`adapt` and by :func:`plan`).

    Args:
        surface: the object's surface with its per-face parts.
        hand: the hand.
        params: thresholds and budgets.
        cache_dir: the simulation's patch cache (None: the process's).
        complete: close the fingers and score the contacts whatever the earlier
            checks found (the reason stays the first failed check), as a client
            asking for the simulated grasp needs; otherwise stop at the first failure.
    """

    def __init__(self, surface: ObjectSurface, hand: HandDescriptor, *,
                 params: VerifyParams = PARAMS, cache_dir: str | Path | None = None,
                 complete: bool = False) -> None:
        self.surface = surface
        self.hand = hand
        self.params = params
        self.complete = complete
        self.sim = GraspSim(surface.vertices, surface.faces, hand, cache_dir=cache_dir,
                            patch_concavity=params.patch_concavity)
        self.checks = 0
        self._balls: tuple[object, np.ndarray] | None = None
        self._trees: dict[str, object] = {}
        self._thickness: np.ndarray | None = None

    def close(self) -> None:
        """Release the simulation (idempotent)."""
        self.sim.close()

    def __enter__(self) -> Verifier:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def check(self, T_obj_tcp: np.ndarray, part: str) -> Verdict:
        """Verify one pose for ``part`` (see the module docstring)."""
        sim, hand, tol = self.sim, self.hand, PLANNER_TOL
        T = np.array(T_obj_tcp, dtype=np.float64)
        self.checks += 1
        sim.set_hand(T, hand.preshape)
        clear = float(sim.link_clearance(tol.approach_clearance).min())
        if sim.links_inside().any():
            clear = -np.inf
        if clear < -tol.penetration:
            return Verdict(T, part, "collision", True, clear, joints=hand.preshape.copy())
        blocked = self._approach_blocked(T)
        if blocked and not self.complete:
            return Verdict(T, part, "approach_collision", True, clear,
                           joints=hand.preshape.copy())
        sim.set_hand(T, hand.preshape)
        joints, _ = close_fingers(sim, tol)
        contacts, fingers, penetrates = closed_contacts(sim, tol)
        early = blocked or penetrates  # failed already: only a complete check goes on
        touch = (self.part_touch(contacts.points, part)
                 if fingers >= 2 and (self.complete or not early) else 0.0)
        reason = ("approach_collision" if blocked else "penetration" if penetrates
                  else "fewer_than_two_fingers" if fingers < 2
                  else "off_part" if touch <= self.params.min_part_touch else "")
        q = GraspQuality(0.0, False, len(contacts), 0.0)
        gap = self.gap(T, part) if reason in ("fewer_than_two_fingers", "off_part") else 0.0
        if fingers >= 2 and not penetrates and (not reason or self.complete):
            centre, radius = sim.centre_radius
            q = grasp_quality(contacts.points, contacts.normals, center=centre, radius=radius,
                              mu=self.params.mu, edges=self.params.edges)
        if not reason and not q.force_closure:
            reason = "not_force_closure"
        return Verdict(T, part, reason, blocked or penetrates, clear, fingers, touch,
                       bool(q.force_closure), float(q.epsilon), joints, contacts, gap)

    def part_touch(self, points: np.ndarray, part: str) -> float:
        """Share of ``points`` (N, 3) on ``part``'s faces (:func:`planner.contacts.part_touch`).

        Contacts lie on the surface, so the face nearest to each is one whose
        bounding ball holds it: the search runs on those faces only, which saves
        building a face tree of the whole object per request.
        """
        import trimesh

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return 0.0
        tree, radii = self._face_balls()
        # the faces whose bounding ball holds a point (the point's own face does)
        hits = tree.query_ball_point(pts, float(radii.max()) + 1e-6, return_sorted=False)
        near = np.unique(np.fromiter(chain.from_iterable(hits), dtype=np.int64))
        d = np.linalg.norm(tree.data[near][None] - pts[:, None], axis=2)
        near = near[(d <= radii[near][None] + 1e-6).any(axis=0)]
        used, local = np.unique(self.surface.faces[near], return_inverse=True)
        sub = trimesh.Trimesh(self.surface.vertices[used], local.reshape(-1, 3), process=False)
        return part_touch(pts, sub, self.surface.part_mask(part)[near])

    def gap(self, T_obj_tcp: np.ndarray, part: str) -> float:
        """Distance (m) of the hand's grasp centre at ``T_obj_tcp`` from ``part``'s nearest
        vertex (inf for a part the surface lacks)."""
        if part not in self._trees:
            from scipy.spatial import cKDTree

            s = self.surface
            vi = np.unique(s.faces[s.part_mask(part)])
            self._trees[part] = cKDTree(s.vertices[vi]) if len(vi) else None
        tree = self._trees[part]
        if tree is None:
            return np.inf
        gcp = T_obj_tcp[:3, :3] @ self.hand.gcp_tcp + T_obj_tcp[:3, 3]
        return float(tree.query(gcp)[0])

    def thickness(self) -> np.ndarray:
        """(F,) local thickness (m) of the surface for the planner's grasp centre: its own
        SDF if it has one, else the raw SDF of its faces (:func:`planner.sdf.compute_sdf`;
        faces no ray measured get the median)."""
        if self.surface.sdf is not None:
            return self.surface.sdf
        if self._thickness is None:
            from planner.sdf import compute_sdf

            raw = compute_sdf(self.surface.vertices, self.surface.faces, workers=1)
            ok = np.isfinite(raw) & (raw > 0)
            self._thickness = np.where(ok, raw, np.median(raw[ok]) if ok.any() else np.nan)
        return self._thickness

    def _face_balls(self):
        """A k-d tree of the face centroids and (F,) radii of the balls about them that
        hold the faces."""
        if self._balls is None:
            from scipy.spatial import cKDTree

            tri = self.surface.vertices[self.surface.faces]
            centres = tri.mean(axis=1)
            radii = np.linalg.norm(tri - centres[:, None], axis=2).max(axis=1)
            self._balls = (cKDTree(centres), radii)
        return self._balls

    def _approach_blocked(self, T_obj_tcp: np.ndarray) -> bool:
        """Whether the open hand meets the object moving back from ``T_obj_tcp`` along
        its approach by ``approach_length`` (conservative advancement)."""
        sim, p, tol = self.sim, self.params, PLANNER_TOL
        back = -(T_obj_tcp[:3, :3] @ self.hand.approach_tcp)
        s = 0.0
        while s < p.approach_length:
            reach = min(p.approach_range, p.approach_length - s)
            d = float(sim.link_clearance(reach).min())
            if d < -tol.penetration:
                return True
            s += max(d if np.isfinite(d) else reach, p.approach_step)
            T = T_obj_tcp.copy()
            T[:3, 3] += back * min(s, p.approach_length)
            sim.set_hand(T)
        # no ray-parity test: a link (over 1 cm) cannot get wholly inside without
        # overlapping the surface at one of the poses, at most approach_step apart
        return False

    @property
    def opening(self) -> float:
        """The hand's opening (m): :func:`hand_opening` of this simulation's hand."""
        if not hasattr(self, "_opening"):
            self._opening = hand_opening(self.sim)
        return self._opening


# -- hand and part size --------------------------------------------------------------------


def hand_opening(sim: GraspSim) -> float:
    """Widest object (m) the open hand can close across: the largest gap between two
    fingers' geometry, measured across the approach direction along the line joining
    the fingers' centres (a Panda: 0.08 m). The hand pose is restored."""
    hand = sim.hand
    T_keep, q_keep = sim.T_obj_tcp, sim.joints
    sim.set_hand(np.eye(4), hand.preshape)
    links = sim.finger_links()
    geo = [np.concatenate(sim.link_vertices(lk)) for lk in links]
    sim.set_hand(T_keep, q_keep)
    a = hand.approach_tcp
    best = 0.0
    for i in range(len(geo)):
        for j in range(i + 1, len(geo)):
            d = geo[j].mean(axis=0) - geo[i].mean(axis=0)
            d -= (d @ a) * a
            if np.linalg.norm(d) < 1e-9:
                continue
            d /= np.linalg.norm(d)
            best = max(best, float((geo[j] @ d).min() - (geo[i] @ d).max()))
    return best


def part_width(vertices: np.ndarray, faces: np.ndarray, part_faces: np.ndarray, *,
               directions: int = PARAMS.width_directions) -> float:
    """Smallest width (m) of a part over all directions: what a hand closing across it
    must span at least.

    The width along a unit direction is the extent of the part's convex hull along
    it. Candidates are ``directions`` directions spread over the half sphere, the
    coordinate axes and the normals of the hull's 32 largest facets (a flat base is
    often the narrowest way across); a pattern search in the tangent plane of the
    three best (its step halved whenever no neighbour is narrower) refines them: a
    long, thin part's width grows fast with the angle off its narrowest direction.

    Args:
        vertices: (V, 3) float, metres. faces: (F, 3) int.
        part_faces: (F,) bool mask or (K,) int indices of the part's faces.
    """
    from scipy.spatial import ConvexHull, QhullError

    f = np.asarray(faces, dtype=np.int64)
    pf = np.asarray(part_faces)
    idx = np.flatnonzero(pf) if pf.dtype == bool else pf.astype(np.int64)
    pts = np.asarray(vertices, dtype=np.float64)[np.unique(f[idx])]
    if len(pts) < 4:
        return 0.0
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):  # flat or degenerate: its thinnest direction is ~0
        return 0.0
    # facets: Qhull's triangles grouped by their plane's normal, with their total area
    tri = pts[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    key, group = np.unique(np.round(hull.equations[:, :3], 4), axis=0, return_inverse=True)
    normals = key[np.argsort(np.bincount(group.ravel(), weights=area))[-32:]]
    pts = pts[hull.vertices]

    def width(d: np.ndarray) -> np.ndarray:
        proj = pts @ d.reshape(-1, 3).T
        return (proj.max(axis=0) - proj.min(axis=0)).reshape(d.shape[:-1])

    k = np.arange(directions) + 0.5
    z = 1.0 - k / directions  # the upper half sphere, evenly
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    rho = np.sqrt(1.0 - z * z)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    cand = np.concatenate([np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z]),
                           np.eye(3), normals])
    w = width(cand)
    best = np.argsort(w)[:3]
    d, wb = cand[best], w[best]
    step = np.full(len(d), math.sqrt(2.0 * math.pi / directions))
    moves = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)],
                     dtype=np.float64)
    for _ in range(24):
        e = np.eye(3)[np.argmin(np.abs(d), axis=1)]
        u = np.cross(d, e)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(d, u)
        dd = d[:, None] + step[:, None, None] * (moves[None, :, :1] * u[:, None]
                                                 + moves[None, :, 1:] * v[:, None])
        dd /= np.linalg.norm(dd, axis=2, keepdims=True)
        ww = width(dd)
        j = np.argmin(ww, axis=1)
        better = ww[np.arange(len(d)), j] < wb
        r = np.flatnonzero(better)
        d[r], wb[r] = dd[r, j[r]], ww[r, j[r]]
        step[~better] *= 0.5
    return float(wb.min())


def too_wide(width: float, opening: float, hand: str) -> str:
    """Why a part of ``width`` (m) is not grasped across by a hand of ``opening`` (m),
    or ``""`` if it fits."""
    if width <= opening:
        return ""
    return (f"{100 * width:.1f} cm wide in every direction, wider than the {hand} hand's "
            f"{100 * opening:.1f} cm opening: not grasped across (only at an edge such as a rim)")


# -- adaptation ------------------------------------------------------------------------------


def part_axis(surface: ObjectSurface, part: str, default: np.ndarray) -> np.ndarray:
    """(3,) unit axis of a part: its first principal axis if significant
    (:func:`planner.grasp_planner.principal_axis`), else ``default`` (the object's
    canonical ``z``)."""
    w, vec = part_pca(surface.vertices, surface.faces, surface.part_mask(part))
    a = principal_axis(w, vec)
    a = np.asarray(default, dtype=np.float64) if a is None else a
    return a / np.linalg.norm(a)


def about_axis(point: np.ndarray, axis: np.ndarray, shift: float, angle: float) -> np.ndarray:
    """(4, 4) rigid motion: turn by ``angle`` rad about the line through ``point`` (3,)
    along unit ``axis`` (3,), then move ``shift`` m along it (object frame)."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    R = Rotation.from_rotvec(a * angle).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = point - R @ point + shift * a
    return T


@dataclass(frozen=True, eq=False)
class Adaptation:
    """Result of :func:`adapt`: the best pose's verdict, the move that gave it, the cost."""

    verdict: Verdict
    shift: float
    angle: float
    evaluations: int


def adapt(verifier: Verifier, T_obj_tcp: np.ndarray, part: str, *, point: np.ndarray,
          axis: np.ndarray, first: Verdict | None = None) -> Adaptation:
    """Move a failing grasp along and turn it about its part's axis until it verifies.

    NLopt's Subplex (``LN_SBPLX``, as the offline template optimisation) maximises
    :meth:`Verdict.score` over ``(shift, angle)`` within
    ``+-params.adapt_shift`` and ``+-params.adapt_turn``, starting at the
    given pose and stopping at the first verified pose or after
    ``params.adapt_evaluations`` checks.

    Args:
        verifier: the object's verifier.
        T_obj_tcp: (4, 4) the failing pose, object frame.
        part: the part it is meant for.
        point, axis: (3,) a point on the part's axis and its unit direction (object frame).
        first: the verdict of ``T_obj_tcp`` if already known.

    Returns:
        :class:`Adaptation` with the best verdict seen (verified if any was).
    """
    import nlopt

    p = verifier.params
    T0 = np.asarray(T_obj_tcp, dtype=np.float64)
    best = {"v": first if first is not None else verifier.check(T0, part), "x": (0.0, 0.0)}
    count = [0]

    def f(x, grad):  # noqa: ARG001 - derivative-free
        count[0] += 1
        v = verifier.check(about_axis(point, axis, float(x[0]), float(x[1])) @ T0, part)
        if v.score() > best["v"].score():
            best["v"], best["x"] = v, (float(x[0]), float(x[1]))
        return v.score()

    if not best["v"].verified:
        opt = nlopt.opt(nlopt.LN_SBPLX, 2)
        opt.set_max_objective(f)
        opt.set_lower_bounds([-p.adapt_shift, -p.adapt_turn])
        opt.set_upper_bounds([p.adapt_shift, p.adapt_turn])
        opt.set_initial_step(list(p.adapt_steps))
        opt.set_maxeval(int(p.adapt_evaluations))
        opt.set_stopval(1.0)  # any verified pose will do
        try:
            opt.optimize([0.0, 0.0])
        except (nlopt.RoundoffLimited, RuntimeError) as exc:  # keep the best point seen
            log.debug("subplex stopped early: %s", exc)
    return Adaptation(best["v"], best["x"][0], best["x"][1], count[0])


# -- planning --------------------------------------------------------------------------------


def plan(verifier: Verifier, part: str, *, n_grasps: int, seed: int,
         max_candidates: int | None = None) -> list[Verdict]:
    """Plan grasps on the novel object's part and verify them (planned grasps are
    collision-free, touch with two fingers and hold in force closure by
    construction; the approach and the part touch are checked here).

    Args:
        verifier: the object's verifier (its simulation is reused).
        part: the part to plan on.
        n_grasps: stop after this many planned grasps.
        seed: planner seed.
        max_candidates: planner candidates (default ``params.plan_candidates``).

    Returns:
        The verdicts of the planned grasps, verified or not, in the order found.
    """
    s = verifier.surface
    mask = s.part_mask(part)
    if not mask.any():
        return []
    sdf = s.sdf if s.sdf is not None else verifier.thickness()
    res = plan_grasps(s.vertices, s.faces, mask, sdf, verifier.hand, n_grasps=n_grasps,
                      seed=seed, part=part, sim=verifier.sim,
                      max_candidates=max_candidates or verifier.params.plan_candidates,
                      mu=verifier.params.mu, edges=verifier.params.edges)
    return [verifier.check(g.T_obj_tcp, part) for g in res.grasps]


# -- the answer ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Candidate:
    """A grasp to check: a template mapped onto the object.

    ``T_obj_tcp``: (4, 4) TCP pose, object frame; ``template_id`` and
    ``transferability`` of its template; ``rotation``: rad it was turned about its
    part's axis before checking (a round part's turns, 0 otherwise).
    """

    T_obj_tcp: np.ndarray
    part: str
    template_id: int | None
    transferability: float | None
    rotation: float = 0.0


@dataclass(frozen=True, eq=False)
class PartGeometry:
    """What adaptation and planning need of a part: its frame origin and axis (object
    frame) and why it is too wide for the hand (``""`` if it is not)."""

    part: str
    origin: np.ndarray
    axis: np.ndarray
    width: float
    too_wide: str = ""


@dataclass(frozen=True, eq=False)
class Checked:
    """A grasp of the answer: where it came from, its verdict and (if asked) whether
    the arm can execute it.

    ``source`` is one of :data:`SOURCES`; ``feasible`` is None when not asked;
    ``payload`` is what the ``accept`` callback of :func:`select` returned for it.
    """

    candidate: Candidate
    source: str
    verdict: Verdict
    feasible: bool | None = None
    feasibility_reason: str = ""
    payload: object = None

    @property
    def T_obj_tcp(self) -> np.ndarray:
        return self.verdict.T_obj_tcp


Accept = Callable[[np.ndarray], tuple[bool, str, np.ndarray, object]]
"""``accept(T_obj_tcp) -> (ok, reason, T_obj_tcp checked, payload)``: the arm's check
of a verified grasp; a changed pose (backed off, flipped) is verified again."""


@dataclass(frozen=True, eq=False)
class Selection:
    """What :func:`select` found.

    Attributes:
        verified: verified grasps in answer order (templates by T, then adapted,
            then planned), at most ``wanted``.
        failed: checked candidates that failed, in the order checked.
        chosen: index into ``verified`` of the first one ``accept`` took (-1: none
            or no ``accept``).
        checks: verifications run; ``adapted``, ``planned``: templates adapted and
            grasps planned.
    """

    verified: tuple[Checked, ...]
    failed: tuple[Checked, ...]
    chosen: int
    checks: int
    adapted: int
    planned: int


def select(verifier: Verifier, candidates: Sequence[Candidate],
           parts: dict[str, PartGeometry], *, wanted: int, max_checks: int = 200,
           accept: Accept | None = None, adapt_templates: int = 3, plan_grasps_n: int = 3,
           seed: int = 0) -> Selection:
    """Check candidates in order until ``wanted`` are verified (and one accepted);
    if none is, adapt the best failing templates; if still none, plan.

    Args:
        verifier: the object's verifier.
        candidates: in the order to try (T descending).
        parts: geometry of every part the candidates may be on (and planning may use).
        wanted: verified grasps to find.
        max_checks: template checks at most (adaptation and planning have their own
            budgets in the verifier's params).
        accept: the arm's check (see :data:`Accept`); verified grasps are offered
            to it in order until it takes one.
        adapt_templates: failing templates adapted at most (with ``accept``, only those
            the arm reaches as they are, looked at among four times as many).
        plan_grasps_n: grasps planned per part at most.
        seed: planner seed.
    """
    verified: list[Checked] = []
    failed: list[Checked] = []
    chosen = [-1]
    checks0 = verifier.checks

    def take(c: Checked) -> None:
        if accept is not None and chosen[0] < 0:
            ok, why, T_used, payload = accept(c.T_obj_tcp)
            v = c.verdict
            if ok and not np.allclose(T_used, c.T_obj_tcp):
                v = verifier.check(T_used, c.candidate.part)
                if not v.verified:
                    ok, why = False, f"{v.reason} where the arm can reach"
                    v = c.verdict
            c = Checked(c.candidate, c.source, v, ok, why, payload)
            if ok:
                chosen[0] = len(verified)
        verified.append(c)

    def enough() -> bool:
        return len(verified) >= wanted and (accept is None or chosen[0] >= 0)

    for cand in candidates:
        if enough() or verifier.checks - checks0 >= max_checks:
            break
        v = verifier.check(cand.T_obj_tcp, cand.part)
        (take if v.verified else failed.append)(Checked(cand, "template", v))
    adapted = planned = 0
    if chosen[0] < 0 if accept is not None else not verified:
        # Without an arm: the templates of parts the hand can span first, the best T
        # first. With one: the best T first among those the arm reaches as they are
        # (moved a little to hold the object, they most likely still are).
        failed_t = [c for c in failed if c.source == "template"]
        order = sorted(failed_t, key=lambda c: (accept is None and
                                                bool(parts[c.candidate.part].too_wide),
                                                -(c.candidate.transferability or 0.0)))
        reach = 0
        for c in order:
            if adapted >= adapt_templates or reach >= 4 * adapt_templates:
                break
            if accept is not None:
                reach += 1
                if not accept(c.candidate.T_obj_tcp)[0]:
                    continue
            g = parts[c.candidate.part]
            a = adapt(verifier, c.candidate.T_obj_tcp, c.candidate.part, point=g.origin,
                      axis=g.axis, first=c.verdict)
            adapted += 1
            if a.verdict.verified:
                take(Checked(c.candidate, "adapted", a.verdict))
                if chosen[0] >= 0 or accept is None:
                    break
    if chosen[0] < 0 if accept is not None else not verified:
        for g in sorted(parts.values(), key=lambda g: bool(g.too_wide)):
            for v in plan(verifier, g.part, n_grasps=plan_grasps_n, seed=seed):
                planned += 1
                c = Checked(Candidate(v.T_obj_tcp, g.part, None, None), "planned", v)
                (take if v.verified else failed.append)(c)
            if chosen[0] >= 0 or (accept is None and verified):
                break
    return Selection(tuple(verified[:max(wanted, chosen[0] + 1)]), tuple(failed), chosen[0],
                     verifier.checks - checks0, adapted, planned)
