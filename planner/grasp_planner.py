"""Part-based randomized grasp planner (Vahrenkamp et al. 2016, section III-A.3).

Simox's randomized planner, run on one labelled part, with the paper's two
extensions. For every candidate:

1. Pick a surface point ``x`` of the part, area-weighted, with its outward face
   normal ``n`` and the face's metric SDF value (from the segmentation stage).
2. Orientation: the hand's approach direction is ``-n``. If the part's first PCA
   eigenvalue is significant, ``lambda_1 > 2/3 (lambda_1 + lambda_2 + lambda_3)``
   (PCA of the part's vertices), the hand's designated axis is aligned with the
   first eigenvector projected onto the plane normal to ``n`` (sign at random);
   otherwise the wrist rotation about the approach direction is random.
3. Grasp centre target ``x_GCP = x - 1/2 SDF_x n``. The open hand starts at a
   stand-off along ``n`` (its front a few centimetres off the surface point; moved
   further out if that pose collides) and moves along ``-n`` until its GCP
   reaches ``x_GCP`` or it touches the object.
4. Every finger closes in its descriptor's step (Simox: 0.02 rad) until it
   touches the object or reaches its limit, coupled joints moving together.
5. Contacts are patches of points where the finger and palm surfaces are
   within :attr:`PlannerTolerances.contact_window` of the object
   (:meth:`planner.sim.GraspSim.surface_contacts`); a pad on a face gives
   several points.
6. Reject if the hand penetrates the object, fewer than two fingers touch,
   the contacts are not in force closure (:func:`planner.quality.grasp_quality`),
   or they lie mostly on another part than the one planned for
   (:func:`planner.contacts.touches_part`: a candidate drawn on a mug's body
   next to its handle may close on the handle, and is no body grasp). Parts
   marked grasp-prohibited are refused outright.

Query economy: motion is by *conservative advancement*. One closest-point query
gives every link's clearance ``d``; translating the hand by less than ``d`` cannot
make it collide, so the approach jumps by ``d`` at a time instead of stepping, and
a finger may skip ``floor(d / (step * b))`` closing steps at once, ``b`` being a
bound on how far any of its points moves per unit of its closing parameter. The
step in which a finger would first overlap the object is refined by three
bisections. A pose reached this way never overlaps the object, and since the
hand starts outside, it cannot slip wholly inside it either. The object is
collided as convex surface patches whose hulls cover the true surface
(:mod:`planner.sim`): their clearance is a lower bound of the true one, so the
advancement stays safe, and fingers stop at most ``patch_concavity`` (0.2 mm)
early in concave regions, well inside the contact window; contacts are rays on
the true mesh.

Cost per candidate (``bench/planner.py``, 15.7k-face handle): about 16 (Panda)
and 27 (BH8) closest-point queries of 0.15 / 0.6 ms each; the GWS hull (Qhull,
6-D, 48-80 wrenches) is now the larger share.

Frames (``T_to_from``, ``p_to = T_to_from @ p_from``): the object frame is the
category's canonical frame; the *part frame* is defined by :func:`part_frame`;
``T_obj_tcp`` is the hand's TCP frame in the object frame and
``T_part_tcp = inv(T_obj_part) @ T_obj_tcp``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner.contacts import Contacts, part_touch, touches_part
from planner.hands import HandDescriptor, get_hand
from planner.quality import DEFAULT_EDGES, DEFAULT_MU, GraspQuality, grasp_quality
from planner.sim import GraspSim, farthest_points, invert

log = logging.getLogger(__name__)

PCA_SIGNIFICANCE = 2.0 / 3.0
"""The first principal axis is significant if ``lambda_1 > PCA_SIGNIFICANCE * sum(lambda)``."""

REJECTIONS = ("start_collision", "penetration", "fewer_than_two_fingers", "not_force_closure",
              "off_part")
"""Reasons a candidate does not become a grasp, as counted in :class:`PlanStats`."""


@dataclass(frozen=True)
class PlannerTolerances:
    """Lengths (metres) and counts that steer the planner, gathered in one place."""

    standoff: float = 0.02
    """Gap between the open hand's front and the surface point at the start of the approach."""
    backoff: float = 0.05
    """Extra distance along ``n`` tried when the start pose collides."""
    max_backoffs: int = 3
    """How often the start is moved back before the candidate is rejected."""
    approach_clearance: float = 0.001
    """The approach stops (the hand touches) when a link is this close to the object."""
    query_range: float = 0.02
    """Largest distance asked of one approach query: pybullet returns one pair per
    triangle in range, so the cost of a query grows with it."""
    closing_steps_per_query: float = 6.0
    """A closing query looks this many of the largest finger steps ahead."""
    max_approach_queries: int = 40
    """Approach queries before a grazing approach is taken as touching."""
    penetration: float = 1e-5
    """Overlap a link may show and still count as not penetrating (numerical slack)."""
    close_margin: float = 2e-4
    """Clearance conservative advancement keeps while skipping closing steps."""
    bisections: int = 3
    """Bisections of the closing step in which a finger first touches."""
    contact_window: float = 0.0015
    """Surface samples of the hand within this distance of the object are contacts."""
    max_contacts_per_finger: int = 3
    """Contacts kept per finger and per touching non-finger link (farthest-point
    sampled). Three points spanning a patch resist torsion about its normal; more
    mostly slow down the 6-D hull, whose cost grows steeply with the number of
    wrenches (measured: 6 contacts x 8 edges ~ 20 ms, 24 contacts ~ 160 ms)."""


TOL = PlannerTolerances()


@dataclass(frozen=True, eq=False)
class Grasp:
    """A stable grasp planned on one object part.

    Attributes:
        T_part_tcp: (4, 4) float64, TCP frame in the part frame (:func:`part_frame`).
        T_obj_tcp: (4, 4) float64, TCP frame in the object frame.
        joints: (J,) float64, joint values in ``hand.joint_names`` order.
        contacts: contact points and outward normals, object frame
            (``contacts.link`` = pybullet link index of the hand, -1 = base).
        epsilon: Ferrari-Canny epsilon (:mod:`planner.quality`, from the origin).
        force_closure: whether the contacts are in force closure.
        seed: the run seed; with ``candidate`` it reproduces the grasp.
        candidate: index of the candidate within the run (its generator is
            ``numpy.random.default_rng([seed, candidate])``).
        part: part name.
        hand: hand name.
        fingers: number of fingers that touch.
        volume: GWS hull volume (GraspIt's second measure).
    """

    T_part_tcp: np.ndarray
    T_obj_tcp: np.ndarray
    joints: np.ndarray
    contacts: Contacts
    epsilon: float
    force_closure: bool
    seed: int
    candidate: int
    part: str
    hand: str
    fingers: int
    volume: float


@dataclass(frozen=True)
class PlanStats:
    """What a planning run cost and why candidates failed.

    Attributes:
        candidates: candidates evaluated.
        grasps: stable grasps found.
        rejections: reason (see :data:`REJECTIONS`) -> count.
        queries: closest-point queries issued.
        rays: contact rays cast.
        seconds: wall time of the run.
    """

    candidates: int
    grasps: int
    rejections: dict[str, int]
    queries: int
    rays: int
    seconds: float

    @property
    def success_rate(self) -> float:
        """Fraction of evaluated candidates that became stable grasps."""
        return self.grasps / self.candidates if self.candidates else 0.0


@dataclass(frozen=True)
class PlanResult:
    """Grasps of one run (at most ``n_grasps``) and its statistics."""

    grasps: tuple[Grasp, ...]
    stats: PlanStats


@dataclass(frozen=True, eq=False)
class GraspOutcome:
    """Result of closing the hand at one given pose (:func:`execute_grasp_at`).

    Attributes:
        T_obj_tcp: (4, 4) float64, the pose tried.
        joints: (J,) float64, joint values after closing (preshape if ``collision``).
        contacts: contacts after closing, object frame.
        collision: the open hand collides with (or lies inside) the object at
            the pose, or penetrates it after closing.
        fingers: number of fingers that touch.
        quality: epsilon, force closure, contact count and GWS volume.
        queries: closest-point queries spent.
    """

    T_obj_tcp: np.ndarray
    joints: np.ndarray
    contacts: Contacts
    collision: bool
    fingers: int
    quality: GraspQuality
    queries: int

    @property
    def success(self) -> bool:
        """Collision-free, two or more fingers touching, and force closure."""
        return (not self.collision) and self.fingers >= 2 and self.quality.force_closure


class GraspProhibitedError(ValueError):
    """Planning was asked for a part the tutor marked grasp-prohibited."""


# -- part geometry ------------------------------------------------------------------------


def _part_face_index(faces: np.ndarray, part_faces: np.ndarray) -> np.ndarray:
    pf = np.asarray(part_faces)
    if pf.dtype == bool:
        if pf.shape != (len(faces),):
            raise ValueError(f"boolean part mask must have shape ({len(faces)},), got {pf.shape}")
        idx = np.flatnonzero(pf)
    else:
        idx = np.unique(pf.astype(np.int64).ravel())
        if len(idx) and (idx[0] < 0 or idx[-1] >= len(faces)):
            raise ValueError("part face indices out of range")
    if len(idx) == 0:
        raise ValueError("the part has no faces")
    return idx


def _triangle_areas_normals(vertices: np.ndarray, faces: np.ndarray):
    tri = vertices[faces]  # (F, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = cross / double_area[:, None]
    return 0.5 * double_area, normals


def part_frame(vertices: np.ndarray, faces: np.ndarray, part_faces: np.ndarray) -> np.ndarray:
    """The part frame: origin at the part's area-weighted surface centroid, axes
    those of the object (canonical) frame.

    Keeping the object's axes (rather than the part's PCA axes, whose signs and
    order flip between instances) lets a grasp stored relative to a handle mean
    the same on every hammer of a category.

    Args:
        vertices: (V, 3) float, metres, object frame.
        faces: (F, 3) int.
        part_faces: (F,) bool mask or (K,) int indices of the part's faces.

    Returns:
        (4, 4) float64 ``T_obj_part``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    idx = _part_face_index(f, part_faces)
    area, _ = _triangle_areas_normals(v, f[idx])
    centres = v[f[idx]].mean(axis=1)
    T = np.eye(4)
    T[:3, 3] = (area[:, None] * centres).sum(axis=0) / area.sum()
    return T


def part_pca(vertices: np.ndarray, faces: np.ndarray,
             part_faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PCA of the part's vertices (as the paper does).

    Returns:
        ``(eigenvalues (3,), eigenvectors (3, 3))``, eigenvalues in decreasing
        order, eigenvector ``k`` in column ``k`` (object frame).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    idx = _part_face_index(f, part_faces)
    pts = v[np.unique(f[idx])]
    cov = np.cov((pts - pts.mean(axis=0)).T) if len(pts) > 1 else np.zeros((3, 3))
    w, vec = np.linalg.eigh(cov)
    order = np.argsort(w)[::-1]
    return w[order], vec[:, order]


def principal_axis(eigenvalues: np.ndarray, eigenvectors: np.ndarray) -> np.ndarray | None:
    """The first eigenvector if significant (``lambda_1 > 2/3 sum``), else None."""
    total = float(np.sum(eigenvalues))
    if total > 0 and eigenvalues[0] > PCA_SIGNIFICANCE * total:
        return eigenvectors[:, 0].copy()
    return None


def hand_pose(hand: HandDescriptor, approach: np.ndarray, axis: np.ndarray,
              gcp_target: np.ndarray) -> np.ndarray:
    """TCP pose that puts the hand's GCP at a point with given approach and axis.

    Args:
        hand: the hand.
        approach: (3,) unit vector, object frame, direction the hand moves.
        axis: (3,) unit vector perpendicular to ``approach``, where the hand's
            ``principal_axis_tcp`` should point.
        gcp_target: (3,) where the GCP goes, object frame, metres.

    Returns:
        (4, 4) float64 ``T_obj_tcp``.
    """
    def frame(a, h):
        return np.column_stack([a, h, np.cross(a, h)])

    R = frame(approach, axis) @ frame(hand.approach_tcp, hand.principal_axis_tcp).T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = gcp_target - R @ hand.gcp_tcp
    return T


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to unit vector ``a`` (deterministic)."""
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = e - (e @ a) * a
    return u / np.linalg.norm(u)


# -- motion --------------------------------------------------------------------------------


def _shifted(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, 3] += d
    return out


def _in_collision(sim: GraspSim, tol: PlannerTolerances) -> bool:
    """Any hand link overlaps the object or lies wholly inside it (one query + a ray test)."""
    clear = sim.link_clearance(tol.approach_clearance)
    return bool(clear.min() < tol.approach_clearance) or bool(sim.links_inside().any())


def _approach(sim: GraspSim, T_start: np.ndarray, direction: np.ndarray, length: float,
              tol: PlannerTolerances) -> tuple[np.ndarray, bool]:
    """Move the hand from ``T_start`` along ``direction`` by up to ``length`` metres.

    Conservative advancement: with clearance ``d`` the hand may move ``d`` without
    touching. Stops when the path is done or a link is within
    ``tol.approach_clearance``; the final pose keeps at least half of that.

    Returns:
        ``(T_obj_tcp, touched)``; the hand is left at that pose.
    """
    s = 0.0
    for _ in range(tol.max_approach_queries):
        rem = length - s
        if rem <= 0.0:
            sim.set_hand(_shifted(T_start, direction * length))
            return sim.T_obj_tcp, False
        sim.set_hand(_shifted(T_start, direction * s))
        reach = min(rem, tol.query_range)
        d = float(sim.link_clearance(reach + tol.approach_clearance).min())
        if d <= tol.approach_clearance:
            return sim.T_obj_tcp, True
        s += reach if not np.isfinite(d) else min(d - 0.5 * tol.approach_clearance, rem)
    sim.set_hand(_shifted(T_start, direction * min(s, length)))
    return sim.T_obj_tcp, True


def close_fingers(sim: GraspSim, tol: PlannerTolerances = TOL) -> tuple[np.ndarray, np.ndarray]:
    """Close every finger from the preshape at the current hand pose.

    Each finger's parameter ``t`` advances in its descriptor step until the next
    step would make one of its links overlap the object (it touches; the
    touching step is then bisected ``tol.bisections`` times) or it reaches its
    joint limit. Steps that conservative advancement proves free are skipped in
    one jump. Fingers only see the object, not each other.

    Returns:
        ``(joints (J,), touched (n_fingers,) bool)``; the hand is left closed.
    """
    hand = sim.hand
    n_f = len(hand.fingers)
    step = np.array([f.step for f in hand.fingers])
    t_max = hand.finger_limits()
    bound = sim.finger_motion_bounds() * step  # metres per step, at most
    links = sim.finger_links()
    k_max = np.ceil(t_max / step - 1e-9).astype(np.int64)

    def t_of(k):
        return np.minimum(k * step, t_max)

    def finger_clearance(clear):
        return np.array([clear[np.array(lk) + 1].min() for lk in links])

    k = np.zeros(n_f, dtype=np.int64)
    touched = np.zeros(n_f, dtype=bool)
    active = k_max > 0
    sim.set_hand(q=hand.finger_joint_values(t_of(k)))
    reach = float(tol.closing_steps_per_query * bound.max())
    clear_f = finger_clearance(sim.link_clearance(reach))
    single = np.zeros(n_f, dtype=bool)  # a jump overlapped: retry one step at a time
    while active.any():
        safe = np.floor((np.minimum(clear_f, reach) - tol.close_margin) / bound).astype(np.int64)
        dk = np.where(single, 1, np.maximum(1, safe))
        k_new = np.where(active, np.minimum(k + dk, k_max), k)
        sim.set_hand(q=hand.finger_joint_values(t_of(k_new)))
        new_f = finger_clearance(sim.link_clearance(reach))
        hit = active & (new_f < -tol.penetration)
        jumped = hit & (k_new - k > 1)
        single |= jumped
        stop = hit & ~jumped
        touched |= stop
        moved = active & ~hit
        k = np.where(moved, k_new, k)
        clear_f = np.where(moved, new_f, clear_f)
        active &= ~stop & ~(moved & (k >= k_max))
    t = t_of(k)
    if touched.any():
        lo, hi = t.copy(), t_of(k + 1)
        for _ in range(tol.bisections):
            mid = np.where(touched, 0.5 * (lo + hi), lo)
            sim.set_hand(q=hand.finger_joint_values(mid))
            ok = finger_clearance(sim.link_clearance(reach)) >= -tol.penetration
            lo = np.where(touched & ok, mid, lo)
            hi = np.where(touched & ~ok, mid, hi)
        t = lo
    q = hand.finger_joint_values(t)
    sim.set_hand(q=q)
    return q, touched


def _grasp_contacts(sim: GraspSim, tol: PlannerTolerances) -> tuple[Contacts, int, float]:
    """Contacts at the current pose, number of fingers touching, smallest clearance."""
    clear = sim.link_clearance(tol.contact_window)
    near = [int(i) - 1 for i in np.flatnonzero(clear <= tol.contact_window)]
    k = tol.max_contacts_per_finger
    c = sim.surface_contacts(near, tol.contact_window, k)
    groups = [np.isin(c.link, lk) for lk in sim.finger_links()]
    in_finger = np.any(groups, axis=0) if groups else np.zeros(len(c), dtype=bool)
    groups += [c.link == lk for lk in np.unique(c.link[~in_finger])]
    keep = [np.flatnonzero(g)[farthest_points(c.points[g], k)] for g in groups if g.any()]
    fingers = sum(1 for g in groups[: len(sim.hand.fingers)] if g.any())
    if not keep:
        return Contacts.empty(), 0, float(clear.min())
    s = np.concatenate(keep)
    return Contacts(c.points[s], c.normals[s], c.link[s]), fingers, float(clear.min())


def closed_contacts(sim: GraspSim, tol: PlannerTolerances = TOL) -> tuple[Contacts, int, bool]:
    """Contacts of the hand as it is (closed), fingers touching, and whether it penetrates.

    The planner's own contact model (``tol.contact_window``, at most
    ``tol.max_contacts_per_finger`` per finger); contacts in the object frame.
    """
    contacts, fingers, min_clear = _grasp_contacts(sim, tol)
    return contacts, fingers, min_clear < -tol.penetration or bool(sim.links_inside().any())


def _evaluate_closed(sim: GraspSim, mu: float, edges: int, tol: PlannerTolerances):
    """Contacts, finger count, penetration flag and quality of the current closed hand."""
    contacts, fingers, penetrates = closed_contacts(sim, tol)
    centre, radius = sim.centre_radius
    if fingers >= 2 and not penetrates:
        quality = grasp_quality(contacts.points, contacts.normals, center=centre, radius=radius,
                                mu=mu, edges=edges)
    else:
        quality = GraspQuality(0.0, False, len(contacts), 0.0)
    return contacts, fingers, penetrates, quality


# -- public entry points ----------------------------------------------------------------


def execute_grasp_at(sim_or_object: GraspSim | tuple[np.ndarray, np.ndarray],
                     hand: HandDescriptor | str, T_obj_tcp: np.ndarray, *,
                     mu: float = DEFAULT_MU, edges: int = DEFAULT_EDGES,
                     tol: PlannerTolerances = TOL,
                     cache_dir: str | Path | None = None) -> GraspOutcome:
    """Place the open hand at ``T_obj_tcp``, close it, and evaluate the grasp.

    No approach search: this is what grasp transfer needs to test a template
    grasp on another object. Closing is the planner's own, so executing a
    planned grasp's ``T_obj_tcp`` on the same object reproduces its contacts.

    Args:
        sim_or_object: a :class:`GraspSim` for this hand, or ``(vertices (V, 3),
            faces (F, 3))`` of the object (a temporary simulation is made).
        hand: descriptor or built-in hand name.
        T_obj_tcp: (4, 4) float, TCP pose in the object frame.
        mu, edges: friction model of the quality measure.
        tol: planner tolerances.
        cache_dir: patch-decomposition cache of a temporary simulation
            (:class:`planner.sim.GraspSim`); unused when a simulation is given.

    Returns:
        The :class:`GraspOutcome`.
    """
    hand = get_hand(hand) if isinstance(hand, str) else hand
    own = not isinstance(sim_or_object, GraspSim)
    sim = GraspSim(*sim_or_object, hand, cache_dir=cache_dir) if own else sim_or_object
    if sim.hand.name != hand.name:
        raise ValueError(f"simulation holds hand {sim.hand.name!r}, not {hand.name!r}")
    try:
        q0 = sim.queries
        T = np.asarray(T_obj_tcp, dtype=np.float64)
        sim.set_hand(T, hand.preshape)
        clear = sim.link_clearance(tol.approach_clearance)
        if clear.min() < -tol.penetration or sim.links_inside().any():
            return GraspOutcome(T, hand.preshape.copy(), Contacts.empty(), True, 0,
                                GraspQuality(0.0, False, 0, 0.0), sim.queries - q0)
        q, _ = close_fingers(sim, tol)
        contacts, fingers, penetrates, quality = _evaluate_closed(sim, mu, edges, tol)
        return GraspOutcome(T, q, contacts, penetrates, fingers, quality, sim.queries - q0)
    finally:
        if own:
            sim.close()


@dataclass
class _Part:
    faces: np.ndarray  # (K,) face indices
    cdf: np.ndarray  # (K,) cumulative area fractions
    tri: np.ndarray  # (K, 3, 3)
    normals: np.ndarray  # (K, 3)
    sdf: np.ndarray  # (K,)
    axis: np.ndarray | None
    T_obj_part: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)


def _sample_candidate(part: _Part, hand: HandDescriptor, rng: np.random.Generator):
    """Surface point, normal, SDF and approach-target TCP pose of one candidate."""
    i = int(np.searchsorted(part.cdf, rng.random() * part.cdf[-1], side="right"))
    i = min(i, len(part.cdf) - 1)
    r1, r2 = rng.random(2)
    s = np.sqrt(r1)
    a, b, c = part.tri[i]
    x = (1 - s) * a + s * (1 - r2) * b + s * r2 * c
    n = part.normals[i]
    sdf = float(part.sdf[i]) if np.isfinite(part.sdf[i]) and part.sdf[i] > 0 else 0.0
    approach = -n
    axis = None
    if part.axis is not None:
        h = part.axis - (part.axis @ approach) * approach
        if np.linalg.norm(h) > 1e-3:
            axis = h / np.linalg.norm(h) * (1.0 if rng.random() < 0.5 else -1.0)
    if axis is None:
        u = _perpendicular(approach)
        phi = rng.uniform(0.0, 2.0 * np.pi)
        axis = np.cos(phi) * u + np.sin(phi) * np.cross(approach, u)
    x_gcp = x - 0.5 * sdf * n
    return x, n, sdf, hand_pose(hand, approach, axis, x_gcp)


def plan_grasps(vertices: np.ndarray, faces: np.ndarray, part_faces: np.ndarray,
                sdf: np.ndarray, hand: HandDescriptor | str, *, n_grasps: int, seed: int,
                max_candidates: int | None = None, grasp_prohibited: bool = False,
                part: str = "", mu: float = DEFAULT_MU, edges: int = DEFAULT_EDGES,
                min_epsilon: float = 0.0, sim: GraspSim | None = None,
                progress: Callable[[int, int], None] | None = None,
                tol: PlannerTolerances = TOL,
                cache_dir: str | Path | None = None) -> PlanResult:
    """Plan up to ``n_grasps`` stable grasps of one object part.

    Args:
        vertices: (V, 3) float, metres, object (canonical) frame.
        faces: (F, 3) int, outward winding.
        part_faces: (F,) bool mask or (K,) int indices of the part's faces.
        sdf: (F,) float, per-face metric SDF (local thickness) in metres;
            non-finite or non-positive values put the GCP target on the surface.
        hand: descriptor or built-in hand name.
        n_grasps: stop after this many stable grasps.
        seed: run seed; candidate ``i`` draws from ``default_rng([seed, i])``.
        max_candidates: stop after this many candidates (default ``100 * n_grasps``).
        grasp_prohibited: the part is marked grasp-prohibited: refuse.
        part: part name stored in the grasps.
        mu, edges: friction model of the quality measure.
        min_epsilon: grasps need ``epsilon > min_epsilon`` besides force closure.
        sim: an existing :class:`GraspSim` of this object and hand to reuse.
        progress: called as ``progress(candidates_done, grasps_found)`` after
            each candidate.
        tol: planner tolerances.
        cache_dir: folder caching the object's convex-patch decomposition
            (e.g. ``$PARTGRASP_HOME/cache``) when no ``sim`` is given; None
            uses the process's temporary cache (:class:`planner.sim.GraspSim`).

    Returns:
        :class:`PlanResult` with the grasps (in the order found) and statistics.

    Raises:
        GraspProhibitedError: ``grasp_prohibited`` is true.
        ValueError: malformed inputs.
    """
    hand = get_hand(hand) if isinstance(hand, str) else hand
    if grasp_prohibited:
        raise GraspProhibitedError(
            f"part {part or '?'} is marked grasp-prohibited: no grasps are planned on it")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    sdf = np.asarray(sdf, dtype=np.float64).reshape(-1)
    if sdf.shape != (len(f),):
        raise ValueError(f"sdf must have shape ({len(f)},), got {sdf.shape}")
    if n_grasps < 0:
        raise ValueError("n_grasps must be >= 0")
    idx = _part_face_index(f, part_faces)
    on_part_faces = idx  # every face of the part, degenerate ones too, for the part touch
    area, normals = _triangle_areas_normals(v, f[idx])
    ok = area > 0
    idx, area, normals = idx[ok], area[ok], normals[ok]
    eigval, eigvec = part_pca(v, f, idx)
    geo = _Part(idx, np.cumsum(area), v[f[idx]], normals, sdf[idx],
                principal_axis(eigval, eigvec), part_frame(v, f, idx))
    T_part_obj = invert(geo.T_obj_part)
    max_candidates = 100 * n_grasps if max_candidates is None else int(max_candidates)

    own = sim is None
    sim = GraspSim(v, f, hand, cache_dir=cache_dir) if own else sim
    t0 = time.perf_counter()
    q0, r0 = sim.queries, sim.rays
    rejections = dict.fromkeys(REJECTIONS, 0)
    grasps: list[Grasp] = []
    tried = 0
    try:
        reach = sim.hand_reach()
        while len(grasps) < n_grasps and tried < max_candidates:
            rng = np.random.default_rng([seed, tried])
            x, n, sdf_x, T_target = _sample_candidate(geo, hand, rng)
            tried += 1
            # Start: GCP at x + (reach + standoff) n, i.e. the hand's front `standoff` off x.
            lead = 0.5 * sdf_x + reach + tol.standoff
            start = None
            for b in range(tol.max_backoffs + 1):
                T_start = _shifted(T_target, n * (lead + b * tol.backoff))
                sim.set_hand(T_start, hand.preshape)
                if not _in_collision(sim, tol):
                    start = (T_start, lead + b * tol.backoff)
                    break
            if start is None:
                rejections["start_collision"] += 1
            else:
                T_obj_tcp, _ = _approach(sim, start[0], -n, start[1], tol)
                joints, _ = close_fingers(sim, tol)
                contacts, fingers, penetrates, quality = _evaluate_closed(sim, mu, edges, tol)
                if penetrates:
                    rejections["penetration"] += 1
                elif fingers < 2:
                    rejections["fewer_than_two_fingers"] += 1
                elif not quality.force_closure or quality.epsilon <= min_epsilon:
                    rejections["not_force_closure"] += 1
                elif not touches_part(part_touch(contacts.points, sim.mesh, on_part_faces)):
                    rejections["off_part"] += 1
                else:
                    grasps.append(Grasp(
                        T_part_tcp=T_part_obj @ T_obj_tcp, T_obj_tcp=T_obj_tcp, joints=joints,
                        contacts=contacts, epsilon=quality.epsilon,
                        force_closure=quality.force_closure, seed=int(seed),
                        candidate=tried - 1, part=part, hand=hand.name, fingers=fingers,
                        volume=quality.volume))
            if progress is not None:
                progress(tried, len(grasps))
        stats = PlanStats(candidates=tried, grasps=len(grasps), rejections=rejections,
                          queries=sim.queries - q0, rays=sim.rays - r0,
                          seconds=time.perf_counter() - t0)
    finally:
        if own:
            sim.close()
    log.info("planned %d grasps on part %r with %s from %d candidates (%s)", len(grasps), part,
             hand.name, tried, rejections)
    return PlanResult(tuple(grasps), stats)
