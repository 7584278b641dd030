"""Grasp transfer between instances of one category part (paper, section III-A.4).

A grasp planned on one instance is stored as ``T_part_tcp``, the TCP in that
instance's part frame (:func:`planner.grasp_planner.part_frame`). Transferring
it to another instance ``k`` places the open hand at
``T_obj_tcp = T_obj_part[k] @ T_part_tcp`` and closes it until the fingers
touch; there is no approach search (:func:`planner.grasp_planner.execute_grasp_at`).

Outcome of one transfer:

- ``collision``: the open hand overlaps (or lies inside) the instance at the
  placed pose, or penetrates it after closing;
- ``force_closure`` and ``epsilon`` of the closed hand's contacts. As in
  Simox, these are evaluated whether or not the pose collided, so the
  force-closure rate ``q2`` and the collision rate ``q0`` are two different
  measures (were force closure zeroed on collision, ``sc`` would equal ``q2``
  and the weight fit of :mod:`planner.transferability` would be degenerate);
- ``part_touch``: the share of the closed hand's contacts that lie on the
  target instance's part faces (:func:`planner.contacts.part_touch`), and
  ``contacts``, how many contacts there are;
- ``success``: no collision *and* force closure (the paper's definition) *and*
  on the part (:func:`planner.contacts.touches_part`): a body grasp of a mug
  that closes on the handle is no body grasp, whatever its force closure.

Per grasp over the instances it was transferred to (``n`` of them, the paper's
``m - 1``): ``sc`` success rate, ``q0`` collision rate, ``q1`` mean epsilon
(0 for a transfer without force closure), ``q2`` force-closure rate, and
``part_touch`` the mean part-touch share of the transfers that touch the
instance at all (a hand that closes on air touches no part, neither its own
nor another; it fails for want of force closure).

Frames follow ``T_to_from`` (``p_to = T_to_from @ p_from``); metres.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.contacts import part_touch, touches_part
from planner.grasp_planner import TOL as PLANNER_TOL
from planner.grasp_planner import close_fingers, execute_grasp_at, part_frame
from planner.hands import HandDescriptor
from planner.quality import DEFAULT_EDGES, DEFAULT_MU, grasp_quality
from planner.sim import GraspSim, farthest_points

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class PartInstance:
    """One instance of a category part: its object's mesh and the part's faces.

    Attributes:
        name: object name (unique within a category).
        vertices: (V, 3) float64, metres, object (canonical) frame.
        faces: (F, 3) int64.
        part_faces: (K,) int64 indices of the part's faces.
        sdf: (F,) float64 per-face SDF in metres (NaN where unknown).
        T_obj_part: (4, 4) float64 part frame in the object frame.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    part_faces: np.ndarray
    sdf: np.ndarray
    T_obj_part: np.ndarray


def make_instance(name: str, vertices: np.ndarray, faces: np.ndarray, part_faces: np.ndarray,
                  sdf: np.ndarray | None = None) -> PartInstance:
    """Build a :class:`PartInstance`, computing its part frame.

    Args:
        name: object name.
        vertices: (V, 3) float, metres.
        faces: (F, 3) int.
        part_faces: (F,) bool mask or (K,) int face indices of the part.
        sdf: (F,) float per-face SDF, metres; None = unknown (NaN).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    pf = np.asarray(part_faces)
    idx = np.flatnonzero(pf) if pf.dtype == bool else np.unique(pf.astype(np.int64))
    s = np.full(len(f), np.nan) if sdf is None else np.asarray(sdf, dtype=np.float64).ravel()
    if s.shape != (len(f),):
        raise ValueError(f"sdf must have shape ({len(f)},), got {s.shape}")
    return PartInstance(str(name), v, f, idx, s, part_frame(v, f, idx))


@dataclass(frozen=True)
class TransferResult:
    """Outcome of transferring one grasp to one instance (see the module docstring)."""

    collision: bool
    force_closure: bool
    epsilon: float
    part_touch: float
    """Share of the closed hand's contacts on the target's part (0.0 without contacts)."""
    contacts: int
    """Contacts of the closed hand."""

    @property
    def success(self) -> bool:
        """Collision-free, force closure and on the target's part."""
        return (not self.collision) and self.force_closure and touches_part(self.part_touch)


@dataclass(frozen=True, eq=False)
class TransferOutcomes:
    """Outcomes of G grasps on K instances.

    Attributes:
        attempted: (G, K) bool, the pair was transferred (False: the grasp's own
            source instance, or excluded).
        collision: (G, K) bool.
        force_closure: (G, K) bool.
        epsilon: (G, K) float64, 0 where not force closure or not attempted.
        part_touch: (G, K) float64, share of the closed hand's contacts on the
            target's part (0 where no contact or not attempted).
        contacts: (G, K) int64, contacts of the closed hand (0 where not attempted).
    """

    attempted: np.ndarray
    collision: np.ndarray
    force_closure: np.ndarray
    epsilon: np.ndarray
    part_touch: np.ndarray
    contacts: np.ndarray

    @property
    def on_part(self) -> np.ndarray:
        """(G, K) bool: the closed hand touches mostly the target's part."""
        return touches_part(self.part_touch)

    @property
    def success(self) -> np.ndarray:
        """(G, K) bool: attempted, collision-free, force closure and on the part."""
        return self.attempted & ~self.collision & self.force_closure & self.on_part

    def rows(self, g: np.ndarray) -> TransferOutcomes:
        """The outcomes of grasps ``g`` ((n,) int indices or (G,) bool mask)."""
        return TransferOutcomes(self.attempted[g], self.collision[g], self.force_closure[g],
                                self.epsilon[g], self.part_touch[g], self.contacts[g])

    def to_json_dict(self) -> dict:
        """JSON-able lists (exact float round trip)."""
        return {"attempted": self.attempted.tolist(), "collision": self.collision.tolist(),
                "force_closure": self.force_closure.tolist(), "epsilon": self.epsilon.tolist(),
                "part_touch": self.part_touch.tolist(), "contacts": self.contacts.tolist()}

    @classmethod
    def from_json_dict(cls, d: dict) -> TransferOutcomes:
        """Inverse of :meth:`to_json_dict`.

        Outcomes recorded before the part touch was (checkpoints of older jobs)
        lack ``part_touch`` and ``contacts``: they are read as on the part with
        one contact, which is what their success then assumed.
        """
        def arr(key: str, dtype: type) -> np.ndarray:
            return np.asarray(d[key], dtype=dtype).reshape(len(d["attempted"]), -1)

        att = arr("attempted", bool)
        legacy = "part_touch" not in d
        return cls(att, arr("collision", bool), arr("force_closure", bool),
                   arr("epsilon", np.float64),
                   np.ones(att.shape) if legacy else arr("part_touch", np.float64),
                   att.astype(np.int64) if legacy else arr("contacts", np.int64))


@dataclass(frozen=True, eq=False)
class TransferMeasures:
    """Per-grasp transfer measures over the instances counted.

    Attributes:
        n: (G,) int64, instances counted (the paper's ``m - 1``).
        sc: (G,) float64, success rate.
        q0: (G,) float64, collision rate.
        q1: (G,) float64, mean epsilon (0 for transfers without force closure).
        q2: (G,) float64, force-closure rate.
        part_touch: (G,) float64, mean part-touch share over the counted
            transfers with contacts (0 when none has any).
    """

    n: np.ndarray
    sc: np.ndarray
    q0: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    part_touch: np.ndarray

    @property
    def q(self) -> np.ndarray:
        """(G, 3) float64 columns ``q0, q1, q2``."""
        return np.column_stack([self.q0, self.q1, self.q2])


def transfer_measures(outcomes: TransferOutcomes,
                      mask: np.ndarray | None = None) -> TransferMeasures:
    """sc, q0, q1, q2 and part touch of every grasp over its attempted instances (and ``mask``).

    Args:
        outcomes: (G, K) outcomes.
        mask: (G, K) or (K,) bool, instances to count besides ``attempted``;
            None counts all attempted ones.

    Returns:
        :class:`TransferMeasures`; a grasp with no instance counted gets zeros.
    """
    use = outcomes.attempted.copy()
    if mask is not None:
        use &= np.broadcast_to(np.asarray(mask, dtype=bool), use.shape)
    n = use.sum(axis=1)
    d = np.maximum(n, 1).astype(np.float64)

    def rate(a: np.ndarray) -> np.ndarray:
        return (a & use).sum(axis=1) / d

    q1 = np.where(use & outcomes.force_closure, outcomes.epsilon, 0.0).sum(axis=1) / d
    touched = use & (outcomes.contacts > 0)
    touch = (np.where(touched, outcomes.part_touch, 0.0).sum(axis=1)
             / np.maximum(touched.sum(axis=1), 1))
    return TransferMeasures(n.astype(np.int64), rate(outcomes.success), rate(outcomes.collision),
                            q1, rate(outcomes.force_closure), touch)


class SimCache:
    """Reuses one :class:`GraspSim` per (instance, hand); least recently used are closed.

    Args:
        capacity: most simulations kept open (each is a pybullet client).
    """

    def __init__(self, capacity: int = 32) -> None:
        self.capacity = int(capacity)
        self._sims: OrderedDict[tuple, GraspSim] = OrderedDict()

    def get(self, instance: PartInstance, hand: HandDescriptor) -> GraspSim:
        """The simulation of ``instance`` with ``hand`` (created on first use)."""
        key = (instance.name, len(instance.faces), float(instance.vertices.sum()), hand.name)
        sim = self._sims.get(key)
        if sim is None:
            sim = GraspSim(instance.vertices, instance.faces, hand)
            self._sims[key] = sim
            while len(self._sims) > self.capacity:
                self._sims.popitem(last=False)[1].close()
        else:
            self._sims.move_to_end(key)
        return sim

    def close(self) -> None:
        """Close every simulation."""
        while self._sims:
            self._sims.popitem()[1].close()

    def __enter__(self) -> SimCache:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _quality_ignoring_collision(sim: GraspSim, mu: float,
                                edges: int) -> tuple[bool, float, np.ndarray]:
    """Force closure, epsilon and (N, 3) contact points of the closed hand, whatever its overlap.

    Contacts as the planner finds them: the surface samples of links within the
    contact window, at most ``max_contacts_per_finger`` per finger (farthest points).
    """
    tol = PLANNER_TOL
    clear = sim.link_clearance(tol.contact_window)
    near = [int(i) - 1 for i in np.flatnonzero(clear <= tol.contact_window)]
    c = sim.surface_contacts(near, tol.contact_window, tol.max_contacts_per_finger)
    groups = [np.isin(c.link, lk) for lk in sim.finger_links()]
    fingers = sum(1 for g in groups if g.any())
    if fingers < 2:
        return False, 0.0, c.points
    keep = np.concatenate([np.flatnonzero(g)[farthest_points(c.points[g],
                                                             tol.max_contacts_per_finger)]
                           for g in groups if g.any()])
    centre, radius = sim.centre_radius
    q = grasp_quality(c.points[keep], c.normals[keep], center=centre, radius=radius, mu=mu,
                      edges=edges)
    return bool(q.force_closure), float(q.epsilon) if q.force_closure else 0.0, c.points[keep]


def transfer_grasp(sim: GraspSim, hand: HandDescriptor, T_obj_part: np.ndarray,
                   T_part_tcp: np.ndarray, *, part_faces: np.ndarray, mu: float = DEFAULT_MU,
                   edges: int = DEFAULT_EDGES) -> TransferResult:
    """Apply one grasp to one instance: place the open hand, close it, evaluate.

    Args:
        sim: simulation of the target instance with ``hand``.
        hand: the hand.
        T_obj_part: (4, 4) part frame of the target instance, object frame.
        T_part_tcp: (4, 4) the grasp's TCP in the part frame.
        part_faces: (F,) bool mask or (K,) int indices of the target's part faces.
        mu, edges: friction model of the quality measure.

    Returns:
        :class:`TransferResult`.
    """
    T_obj_tcp = np.asarray(T_obj_part, dtype=np.float64) @ np.asarray(T_part_tcp, np.float64)
    out = execute_grasp_at(sim, hand, T_obj_tcp, mu=mu, edges=edges)
    if not out.collision:
        fc = bool(out.quality.force_closure and out.fingers >= 2)
        points = out.contacts.points
        return TransferResult(False, fc, float(out.quality.epsilon) if fc else 0.0,
                              part_touch(points, sim.mesh, part_faces), len(points))
    # Colliding pose: close anyway and score the contacts (Simox does the same), so that
    # q2 measures force closure independently of q0.
    sim.set_hand(T_obj_tcp, hand.preshape)
    close_fingers(sim)
    fc, eps, points = _quality_ignoring_collision(sim, mu, edges)
    return TransferResult(True, fc, eps, part_touch(points, sim.mesh, part_faces), len(points))


def transfer_outcomes(T_part_tcp: np.ndarray, instances: Sequence[PartInstance],
                      hand: HandDescriptor | str, *, attempt: np.ndarray | None = None,
                      sims: SimCache | None = None, mu: float = DEFAULT_MU,
                      edges: int = DEFAULT_EDGES) -> TransferOutcomes:
    """Transfer G grasps to K instances.

    Args:
        T_part_tcp: (G, 4, 4) or (4, 4) float, grasps in the part frame.
        instances: the K target instances.
        hand: the hand (or a built-in hand's name).
        attempt: (G, K) or (K,) bool, pairs to transfer (default all); pass
            False for a grasp's own source instance.
        sims: simulations to reuse (default: a temporary cache, closed at the end).
        mu, edges: friction model.

    Returns:
        (G, K) :class:`TransferOutcomes`.
    """
    from planner.hands import get_hand

    hand = get_hand(hand) if isinstance(hand, str) else hand
    T = np.asarray(T_part_tcp, dtype=np.float64).reshape(-1, 4, 4)
    G, K = len(T), len(instances)
    att = np.ones((G, K), dtype=bool) if attempt is None else np.broadcast_to(
        np.asarray(attempt, dtype=bool), (G, K)).copy()
    col = np.zeros((G, K), dtype=bool)
    fc = np.zeros((G, K), dtype=bool)
    eps = np.zeros((G, K))
    touch = np.zeros((G, K))
    n_contacts = np.zeros((G, K), dtype=np.int64)
    own = sims is None
    cache = SimCache() if own else sims
    try:
        for k, inst in enumerate(instances):
            rows = np.flatnonzero(att[:, k])
            if len(rows) == 0:
                continue
            sim = cache.get(inst, hand)
            for g in rows:
                r = transfer_grasp(sim, hand, inst.T_obj_part, T[g], part_faces=inst.part_faces,
                                   mu=mu, edges=edges)
                col[g, k], fc[g, k], eps[g, k] = r.collision, r.force_closure, r.epsilon
                touch[g, k], n_contacts[g, k] = r.part_touch, r.contacts
    finally:
        if own:
            cache.close()
    return TransferOutcomes(att, col, fc, eps, touch, n_contacts)
