"""Grasp wrench space quality: Ferrari-Canny epsilon and force closure.

The measure is the L1 grasp wrench space of Ferrari and Canny (1992), the
``epsilon`` quality of GraspIt!:

1. Every contact's Coulomb friction cone (coefficient ``mu``, half-angle
   ``atan(mu)``, axis along the *inward* normal) is linearised by ``edges``
   force vectors, each with a unit normal component and a tangential
   component of length ``mu``. Bounding the sum of the contacts' normal forces
   by one is what makes the hull below the L1 wrench space.
2. A force ``f`` at contact ``p`` gives the wrench ``(f, (p - c) x f / r)``
   where ``c`` is the object's centre of mass and ``r`` a length that makes
   the six coordinates commensurate (unit-free). Use :func:`object_radius`:
   the largest distance from ``c`` to the object's surface (its vertices), as
   GraspIt! does, so that ``|torque| <= |force|`` for any surface contact.
3. The GWS is the convex hull (Qhull through :class:`scipy.spatial.ConvexHull`)
   of all edge wrenches. ``epsilon`` is the distance from the wrench-space
   **origin** to the nearest hull facet if the origin lies strictly inside
   the hull, else 0: the largest disturbance wrench, in every direction, that
   the grasp resists with unit total normal force. The grasp is in force
   closure iff the origin is strictly inside (``epsilon > TOL.interior``).

Two deliberate differences from Simox (GraspStudio's ``GraspQualityMeasure
WrenchSpace``), whose numbers are therefore not comparable with these:
Simox's ``ContactConeGenerator`` builds a 45 degree cone whatever ``mu`` is
(i.e. it always uses ``mu = 1``), and its epsilon is the distance from the
hull's *centroid* to the nearest facet, which is positive for grasps that are
not in force closure. Here the cone follows ``mu`` and the distance is taken
from the origin.

Degenerate inputs (no contacts, a wrench set of affine rank below 6, such as
one contact, two antipodal point contacts or coplanar contacts with coplanar
normals) give ``epsilon = 0``, ``force_closure = False``, ``volume = 0`` and
never raise.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

DEFAULT_MU: float = 0.5
"""Default Coulomb friction coefficient.

GraspIt!'s static friction table (``material.cpp``, after the CRC handbook)
lists 0.2 for metal/metal, plastic/metal and glass/metal, 0.3 for wood/metal and
plastic/plastic, 0.4 for wood/wood and plastic/wood, and 1.0 for rubber on any
solid. The built-in hands have hard (plastic or metal) fingers with rubbery
pads at best, and the objects are wood, metal, plastic and ceramic tools and
mugs: 0.5 is a middle value between the hard pairs (0.2-0.4) and rubber (1.0),
and lower than the ``mu = 1`` implied by Simox's fixed 45 degree cone.
"""

DEFAULT_EDGES: int = 8
"""Default number of edges of the linearised friction cone (as in GraspIt!)."""


@dataclass(frozen=True)
class Tolerances:
    """Numeric tolerances of this module, gathered in one place.

    All lengths are in normalised wrench units (unit normal force, torque
    divided by the object radius), where hull vertices have norm of order one.
    """

    interior: float = 1e-9
    """The origin counts as strictly inside only if it is farther than this from every facet."""
    rank: float = 1e-9
    """Singular values below ``rank * largest`` make the wrench set rank-deficient."""
    unit: float = 1e-12
    """Vectors shorter than this are treated as zero (normals, tangent references)."""


TOL = Tolerances()


@dataclass(frozen=True)
class GraspQuality:
    """Wrench-space quality of one grasp.

    Attributes:
        epsilon: Ferrari-Canny L1 quality (GraspIt!'s epsilon): distance from
            the wrench-space origin to the nearest facet of the GWS hull if
            the origin is strictly inside, else 0. Unit-free.
        force_closure: the origin is strictly inside the hull
            (``epsilon > TOL.interior``).
        n_contacts: number of contact points that entered the measure.
        volume: 6-D volume of the GWS hull, 0 when degenerate. A second,
            coarser measure (GraspIt!'s ``volume`` quality).
    """

    epsilon: float
    force_closure: bool
    n_contacts: int
    volume: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict with plain Python scalars."""
        return asdict(self)


def _as_contacts(points: Any, normals: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert contact arrays; normals are rescaled to unit length."""
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    if p.size == 0 and n.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if n.shape != p.shape:
        raise ValueError(f"normals must have the same shape as points {p.shape}, got {n.shape}")
    if not (np.isfinite(p).all() and np.isfinite(n).all()):
        raise ValueError("points and normals must be finite")
    length = np.linalg.norm(n, axis=1)
    if (length < TOL.unit).any():
        bad = np.flatnonzero(length < TOL.unit).tolist()
        raise ValueError(f"normals must be non-zero (zero at contacts {bad})")
    return p, n / length[:, None]


def _check_cone(mu: float, edges: int) -> None:
    if not (math.isfinite(mu) and mu >= 0.0):
        raise ValueError(f"mu must be finite and >= 0, got {mu}")
    if isinstance(edges, bool) or int(edges) != edges or edges < 3:
        raise ValueError(f"edges must be an integer >= 3, got {edges!r}")


def _tangent_reference(
    points: np.ndarray, normals: np.ndarray, center: np.ndarray | None
) -> np.ndarray:
    """Per-contact reference direction in the tangent plane, (N, 3) unit vectors.

    The first cone edge points along it. It is built only from the contacts
    (and the centre of mass), so it moves with them: a rigid motion of object
    and contacts rotates every linearised cone with it, and epsilon does not
    change. In order of preference: towards the centre of mass, towards the
    contact farthest away in the tangent plane (lowest index among ties), a
    fixed axis (only when all contacts lie on the normal line, where the
    orientation of the polygonal cone is immaterial up to its symmetry).
    """
    n_contacts = len(points)
    proj = np.eye(3)[None] - normals[:, :, None] * normals[:, None, :]  # (N, 3, 3)

    ref = np.zeros((n_contacts, 3))
    ok = np.zeros(n_contacts, dtype=bool)
    if center is not None:
        ref = np.einsum("nij,nj->ni", proj, center[None] - points)
        scale = max(float(np.linalg.norm(points - center, axis=1).max()), 1.0)
        ok = np.linalg.norm(ref, axis=1) > 1e-9 * scale

    if not ok.all() and n_contacts > 1:
        diff = points[None, :, :] - points[:, None, :]  # (i, j, 3): p_j - p_i
        tang = np.einsum("iab,ijb->ija", proj, diff)
        dist = np.linalg.norm(tang, axis=2)  # (i, j)
        dmax = dist.max(axis=1)
        # Ties (symmetric grasps) are broken by index with a relative margin so
        # that rounding noise after a rigid motion cannot flip the choice.
        pick = np.argmax(dist >= dmax[:, None] * (1.0 - 1e-9), axis=1)
        far = tang[np.arange(n_contacts), pick]
        use = ~ok & (dmax > 1e-9 * max(float(np.abs(points).max()), 1.0))
        ref[use] = far[use]
        ok |= use

    if not ok.all():
        # Fixed axis least aligned with the normal.
        axis = np.eye(3)[np.argmin(np.abs(normals), axis=1)]
        ref[~ok] = np.einsum("nij,nj->ni", proj, axis)[~ok]
    return ref / np.linalg.norm(ref, axis=1, keepdims=True)


def friction_cone_edges(
    normals: np.ndarray,
    mu: float,
    edges: int = DEFAULT_EDGES,
    *,
    points: np.ndarray | None = None,
    center: np.ndarray | None = None,
) -> np.ndarray:
    """Unit force directions along the edges of linearised friction cones.

    Args:
        normals: (N, 3) float, OUTWARD object surface normals (any frame); they
            are rescaled to unit length.
        mu: Coulomb friction coefficient >= 0; the cone half-angle is ``atan(mu)``.
        edges: number of edges per cone, >= 3, spaced evenly in angle.
        points: (N, 3) float contact points, optional. With them (and
            ``center``) the edges' rotation about each normal is fixed by the
            grasp geometry (see ``_tangent_reference``), so the linearisation
            moves rigidly with the contacts; without them it follows a fixed
            axis of the frame.
        center: (3,) float centre of mass in the same frame, optional.

    Returns:
        (N, edges, 3) float64 unit vectors in the same frame: the directions of
        the forces the fingers can apply, ``-n`` tilted by ``atan(mu)``.
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.ndim != 2 or n.shape[1] != 3:
        raise ValueError(f"normals must have shape (N, 3), got {n.shape}")
    p = np.zeros_like(n) if points is None else np.asarray(points, dtype=np.float64)
    p, n = _as_contacts(p, n)
    _check_cone(mu, edges)
    c = None if center is None else np.asarray(center, dtype=np.float64).reshape(3)
    if points is None:
        # No geometry to anchor the edges: use a fixed axis of the frame.
        u = np.eye(3)[np.argmin(np.abs(n), axis=1)]
        u = u - np.sum(u * n, axis=1, keepdims=True) * n
        u /= np.linalg.norm(u, axis=1, keepdims=True)
    else:
        u = _tangent_reference(p, n, c)
    v = np.cross(n, u)
    angle = 2.0 * np.pi * np.arange(int(edges)) / int(edges)  # (E,)
    tangential = (
        np.cos(angle)[None, :, None] * u[:, None, :] + np.sin(angle)[None, :, None] * v[:, None, :]
    )  # (N, E, 3)
    force = -n[:, None, :] + mu * tangential
    return force / math.sqrt(1.0 + mu * mu)


def contact_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    center: np.ndarray,
    radius: float,
    mu: float = DEFAULT_MU,
    edges: int = DEFAULT_EDGES,
) -> np.ndarray:
    """Wrenches of all friction-cone edges of all contacts.

    Args:
        points: (N, 3) float, contact points, metres, any frame.
        normals: (N, 3) float, OUTWARD unit object normals at the points, same frame.
        center: (3,) float, the object's centre of mass, same frame.
        radius: torque scale in metres, > 0; see :func:`object_radius`.
        mu: friction coefficient >= 0.
        edges: friction-cone edges per contact, >= 3.

    Returns:
        (N * edges, 6) float64, rows ``(f, (p - c) x f / radius)`` ordered
        contact-major (rows ``i * edges .. (i + 1) * edges - 1`` belong to
        contact ``i``). Each force has a unit normal component and a
        tangential component of length ``mu`` (norm ``sqrt(1 + mu**2)``).
    """
    p, n = _as_contacts(points, normals)
    c = np.asarray(center, dtype=np.float64).reshape(3)
    if not np.isfinite(c).all():
        raise ValueError("center must be finite")
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius must be finite and > 0, got {radius}")
    _check_cone(mu, edges)
    if len(p) == 0:
        return np.zeros((0, 6))
    force = friction_cone_edges(n, mu, edges, points=p, center=c) * math.sqrt(1.0 + mu * mu)
    torque = np.cross((p - c)[:, None, :], force) / radius
    return np.concatenate([force, torque], axis=2).reshape(-1, 6)


def wrench_hull_quality(wrenches: np.ndarray, *, n_contacts: int | None = None) -> GraspQuality:
    """Epsilon, force closure and volume of the convex hull of given wrenches.

    Args:
        wrenches: (M, 6) float, normalised wrenches (force, torque / radius).
        n_contacts: reported in the result; defaults to ``M``.

    Returns:
        The :class:`GraspQuality`; ``epsilon`` is measured from the origin.
        Rank-deficient or otherwise degenerate sets give zeros, never raise.
    """
    from scipy.spatial import ConvexHull, QhullError

    w = np.asarray(wrenches, dtype=np.float64)
    count = len(w) if n_contacts is None else int(n_contacts)
    zero = GraspQuality(epsilon=0.0, force_closure=False, n_contacts=count, volume=0.0)
    if w.ndim != 2 or w.shape[1] != 6:
        raise ValueError(f"wrenches must have shape (M, 6), got {w.shape}")
    if len(w) < 7:
        return zero
    # A hull in 6-D needs seven affinely independent points; test that first so
    # that Qhull sees only full-dimensional input.
    s = np.linalg.svd(w - w.mean(axis=0), compute_uv=False)
    if s[0] <= 0.0 or s[-1] < TOL.rank * s[0]:
        return zero
    try:
        hull = ConvexHull(w)
    except (QhullError, ValueError) as err:
        log.debug("degenerate wrench set, epsilon 0: %s", err)
        return zero
    # equations: unit outward normal a and offset b, a.x + b <= 0 inside, so
    # the origin's distance to facet k is -b_k (positive when inside).
    dist = -hull.equations[:, -1]
    eps = float(dist.min())
    volume = float(hull.volume)
    if eps > TOL.interior:
        return GraspQuality(epsilon=eps, force_closure=True, n_contacts=count, volume=volume)
    return GraspQuality(epsilon=0.0, force_closure=False, n_contacts=count, volume=volume)


def grasp_quality(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    center: np.ndarray,
    radius: float,
    mu: float = DEFAULT_MU,
    edges: int = DEFAULT_EDGES,
) -> GraspQuality:
    """Ferrari-Canny L1 epsilon (distance from the origin) and force closure.

    Args:
        points: (N, 3) float, contact points, metres, any frame.
        normals: (N, 3) float, OUTWARD unit object normals at the points, same
            frame (the finger pushes along ``-normal``).
        center: (3,) float, the object's centre of mass, same frame.
        radius: torque scale in metres, > 0: the largest distance from
            ``center`` to the object's surface (:func:`object_radius`).
        mu: Coulomb friction coefficient >= 0 (default :data:`DEFAULT_MU`).
        edges: friction-cone edges per contact, >= 3 (default 8).

    Returns:
        The :class:`GraspQuality`. Degenerate contact sets give epsilon 0.

    Raises:
        ValueError: malformed input (shapes, non-finite values, zero normals,
            ``radius <= 0``, ``mu < 0``, ``edges < 3``).
    """
    w = contact_wrenches(points, normals, center=center, radius=radius, mu=mu, edges=edges)
    n_contacts = len(w) // int(edges)
    if mu == 0.0:
        # Frictionless cones collapse to one wrench per contact.
        w = w[:: int(edges)]
    return wrench_hull_quality(w, n_contacts=n_contacts)


def object_radius(vertices: np.ndarray, center: np.ndarray) -> float:
    """GraspIt!'s torque scale: the largest distance from ``center`` to a vertex.

    Args:
        vertices: (V, 3) float, the object's mesh vertices, metres.
        center: (3,) float, the centre of mass, same frame.

    Returns:
        The radius in metres (> 0 for any non-trivial mesh).
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(center, dtype=np.float64).reshape(3)
    return float(np.linalg.norm(v - c, axis=1).max())


_JSON_KEYS = ("points", "normals", "center_of_mass", "radius", "mu", "edges")
MAX_JSON_CONTACTS = 32
"""Most contacts a contacts file may give (the hands' grasps have fewer than 20)."""
MAX_JSON_EDGES = 16
"""Most friction-cone edges a contacts file (or ``--edges``) may ask for. The hull of
contacts x edges wrenches in 6-D grows fast: 32 x 16 takes seconds, 100 x 32 minutes."""


def quality_from_json(
    data: dict, *, mu: float | None = None, edges: int | None = None
) -> GraspQuality:
    """Quality of contacts given as JSON, the input of ``partgrasp quality``.

    Args:
        data: ``{"points": [[x, y, z], ...], "normals": [[nx, ny, nz], ...],
            "center_of_mass": [x, y, z], "radius": r}`` with optional ``"mu"``
            and ``"edges"``; metres, any one frame, outward normals.
        mu, edges: override the values in ``data`` (and the defaults) when given.

    Returns:
        The :class:`GraspQuality` of :func:`grasp_quality`.

    Raises:
        ValueError: with a message naming the offending field; also beyond
            :data:`MAX_JSON_CONTACTS` contacts or :data:`MAX_JSON_EDGES` edges.
    """
    if not isinstance(data, dict):
        raise ValueError(f"contacts JSON must be an object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_JSON_KEYS))
    if unknown:
        raise ValueError(f"unknown field(s) {unknown}; expected {list(_JSON_KEYS)}")
    missing = [k for k in _JSON_KEYS[:4] if k not in data]
    if missing:
        raise ValueError(f"missing field(s) {missing}")

    def vectors(key: str) -> np.ndarray:
        try:
            arr = np.asarray(data[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{key!r} must be a list of [x, y, z] numbers") from None
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
            raise ValueError(
                f"{key!r} must be a non-empty list of [x, y, z], got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            raise ValueError(f"{key!r} must contain finite numbers")
        return arr

    def number(key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{key!r} must be a number, got {value!r}")
        return float(value)

    points = vectors("points")
    if len(points) > MAX_JSON_CONTACTS:
        raise ValueError(f"'points' has {len(points)} contacts; at most {MAX_JSON_CONTACTS} "
                         "are allowed")
    normals = vectors("normals")
    if len(normals) != len(points):
        raise ValueError(f"'normals' has {len(normals)} rows but 'points' has {len(points)}")
    if (np.linalg.norm(normals, axis=1) < TOL.unit).any():
        raise ValueError("'normals' must be non-zero vectors")
    try:
        center = np.asarray(data["center_of_mass"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("'center_of_mass' must be [x, y, z]") from None
    if center.shape != (3,) or not np.isfinite(center).all():
        raise ValueError(f"'center_of_mass' must be [x, y, z], got {data['center_of_mass']!r}")
    radius = number("radius", data["radius"])
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"'radius' must be > 0, got {radius}")

    mu_value = mu if mu is not None else data.get("mu", DEFAULT_MU)
    mu_value = number("mu", mu_value)
    if not (math.isfinite(mu_value) and mu_value >= 0.0):
        raise ValueError(f"'mu' must be >= 0, got {mu_value}")
    edges_value = edges if edges is not None else data.get("edges", DEFAULT_EDGES)
    if (isinstance(edges_value, bool) or not isinstance(edges_value, int)
            or not 3 <= edges_value <= MAX_JSON_EDGES):
        raise ValueError(f"'edges' must be an integer from 3 to {MAX_JSON_EDGES}, "
                         f"got {str(edges_value)[:24]}")

    return grasp_quality(
        points, normals, center=center, radius=radius, mu=mu_value, edges=edges_value
    )
