"""Known answers for the grasp wrench space quality (planner.quality)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planner import quality
from planner.contacts import Contacts
from planner.quality import (
    DEFAULT_EDGES,
    DEFAULT_MU,
    GraspQuality,
    contact_wrenches,
    friction_cone_edges,
    grasp_quality,
    object_radius,
    quality_from_json,
    wrench_hull_quality,
)

ORIGIN = np.zeros(3)


def equator_grasp(n: int = 3, r: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """``n`` contacts evenly spaced on the equator of a sphere of radius ``r`` at the origin."""
    a = 2.0 * np.pi * np.arange(n) / n
    normals = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
    return r * normals, normals


def pad_grasp(
    half: float = 0.02, pad: float = 0.01, tilt_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Two jaw pads, 4 corner points each, on the +-x faces of a cube of half-size ``half``.

    ``tilt_deg`` tilts both faces' normals towards +y (a wedge), so all normals lie
    in the half-space y > 0 when it is positive.
    """
    pts, nrm = [], []
    t = math.radians(tilt_deg)
    for s in (1.0, -1.0):
        for y, z in itertools.product((-pad, pad), repeat=2):
            pts.append([s * half, y, z])
            nrm.append([s * math.cos(t), math.sin(t), 0.0])
    return np.array(pts), np.array(nrm)


def cube_radius(half: float = 0.02) -> float:
    return math.sqrt(3.0) * half


# --- friction cones and wrenches ------------------------------------------------------------


def test_cone_edges_are_unit_and_at_the_friction_angle():
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(5, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for mu in (0.0, 0.3, 1.0, 2.5):
        d = friction_cone_edges(normals, mu, 8)
        assert d.shape == (5, 8, 3)
        np.testing.assert_allclose(np.linalg.norm(d, axis=2), 1.0, atol=1e-12)
        # Angle to the inward normal is atan(mu) for every edge, not Simox's fixed 45 degrees.
        cos = np.einsum("nek,nk->ne", d, -normals)
        np.testing.assert_allclose(np.arccos(np.clip(cos, -1, 1)), math.atan(mu), atol=1e-7)
    # Edges are evenly spaced: consecutive tangential parts 45 degrees apart for 8 edges.
    d = friction_cone_edges(normals, 1.0, 8)
    tang = d - np.einsum("nek,nk->ne", d, normals)[..., None] * normals[:, None, :]
    tang /= np.linalg.norm(tang, axis=2, keepdims=True)
    step = np.einsum("nek,nek->ne", tang, np.roll(tang, -1, axis=1))
    np.testing.assert_allclose(step, math.cos(math.pi / 4), atol=1e-12)


def test_contact_wrench_by_hand():
    # Contact on the +x face at (r, 0, 0): forces (-1, mu cos, mu sin), torques p x f / r.
    r, mu = 0.1, 0.5
    w = contact_wrenches([[r, 0, 0]], [[1, 0, 0]], center=ORIGIN, radius=r, mu=mu, edges=4)
    assert w.shape == (4, 6)
    np.testing.assert_allclose(w[:, 0], -1.0)  # unit normal component
    np.testing.assert_allclose(np.linalg.norm(w[:, 1:3], axis=1), mu)
    expected_torque = np.stack([np.zeros(4), -w[:, 2], w[:, 1]], axis=1)  # (1,0,0) x f
    np.testing.assert_allclose(w[:, 3:], expected_torque, atol=1e-15)
    # Off the normal line through the centre of mass, the first edge's tangential part
    # points towards the centre of mass (here -y), which anchors the polygon to the grasp.
    w = contact_wrenches([[r, 0.05, 0]], [[1, 0, 0]], center=ORIGIN, radius=r, mu=mu, edges=4)
    np.testing.assert_allclose(w[0, :3], [-1.0, -mu, 0.0], atol=1e-12)
    np.testing.assert_allclose(w[0, 3:], np.cross([r, 0.05, 0], [-1.0, -mu, 0.0]) / r)


# --- the known answers -------------------------------------------------------------


@pytest.mark.parametrize("mu", [0.1, 0.3, DEFAULT_MU, 1.0])
def test_three_contacts_on_sphere_equator_are_force_closure(mu):
    p, n = equator_grasp()
    q = grasp_quality(p, n, center=ORIGIN, radius=0.05, mu=mu)
    assert q.force_closure
    assert q.epsilon > 0.01
    assert q.n_contacts == 3
    assert q.volume > 0.0


def test_three_frictionless_contacts_are_not_force_closure():
    p, n = equator_grasp()
    q = grasp_quality(p, n, center=ORIGIN, radius=0.05, mu=0.0)
    assert q == GraspQuality(epsilon=0.0, force_closure=False, n_contacts=3, volume=0.0)


@pytest.mark.parametrize("mu", [0.2, 1.0, 5.0])
def test_two_antipodal_point_contacts_are_not_force_closure(mu):
    # No torsion resistance about the line through the contacts, whatever the friction.
    p, n = equator_grasp(2)
    q = grasp_quality(p, n, center=ORIGIN, radius=0.05, mu=mu, edges=16)
    assert not q.force_closure
    assert q.epsilon == 0.0


@pytest.mark.parametrize("mu", [0.2, DEFAULT_MU, 1.0])
def test_two_parallel_pads_are_force_closure(mu):
    p, n = pad_grasp()
    q = grasp_quality(p, n, center=ORIGIN, radius=cube_radius(), mu=mu)
    assert q.force_closure
    assert q.epsilon > 0.01
    assert q.n_contacts == 8


def test_epsilon_grows_with_mu():
    mus = [0.05, 0.1, 0.2, 0.4, 0.8, 1.6]
    for (p, n), radius in ((equator_grasp(), 0.05), (pad_grasp(), cube_radius())):
        eps = [grasp_quality(p, n, center=ORIGIN, radius=radius, mu=m).epsilon for m in mus]
        assert np.all(np.diff(eps) > 0), eps


def test_epsilon_invariant_under_rigid_motion():
    rng = np.random.default_rng(7)
    grasps = [
        (equator_grasp(), ORIGIN, 0.05),
        (pad_grasp(), ORIGIN, cube_radius()),
        # Off-centre CoM, contacts at different heights: no symmetry to hide behind.
        (
            (
                np.array([[0.05, 0, 0.01], [-0.025, 0.043, -0.02], [-0.025, -0.043, 0.03]]),
                np.array([[1, 0, 0.2], [-0.5, 0.866, -0.1], [-0.5, -0.866, 0.3]]),
            ),
            np.array([0.004, -0.003, 0.01]),
            0.06,
        ),
    ]
    for (p, n), c, radius in grasps:
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        ref = grasp_quality(p, n, center=c, radius=radius)
        assert ref.force_closure
        for R in Rotation.random(5, random_state=rng):
            T = np.eye(4)
            T[:3, :3] = R.as_matrix()
            T[:3, 3] = rng.uniform(-1.0, 1.0, size=3)
            moved = Contacts(p, n).transformed(T)
            c_moved = T[:3, :3] @ c + T[:3, 3]
            q = grasp_quality(moved.points, moved.normals, center=c_moved, radius=radius)
            assert q.force_closure
            assert q.epsilon == pytest.approx(ref.epsilon, rel=1e-9)
            assert q.volume == pytest.approx(ref.volume, rel=1e-7)


def test_epsilon_is_unit_free():
    # Scaling object, contacts and radius together changes nothing.
    p, n = pad_grasp()
    ref = grasp_quality(p, n, center=ORIGIN, radius=cube_radius())
    big = grasp_quality(p * 37.0, n, center=ORIGIN, radius=cube_radius() * 37.0)
    assert big.epsilon == pytest.approx(ref.epsilon, rel=1e-10)


def test_cones_in_one_half_space_are_never_force_closure():
    # If every friction cone lies in the open half-space f.d < 0, no contact force can push
    # along +d: the normals lie within 90 deg - atan(mu) of d. Random trials, several mu.
    rng = np.random.default_rng(3)
    for trial in range(40):
        mu = [0.0, 0.2, 0.5, 1.0][trial % 4]
        k = int(rng.integers(3, 12))
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        max_angle = math.pi / 2 - math.atan(mu) - 0.05
        # Normals sampled in the spherical cap of half-angle max_angle around d.
        axis = Rotation.align_vectors([d], [[0.0, 0.0, 1.0]])[0]
        theta = np.arccos(rng.uniform(math.cos(max_angle), 1.0, size=k))
        phi = rng.uniform(0.0, 2 * np.pi, size=k)
        local = np.stack(
            [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1
        )
        normals = axis.apply(local)
        points = rng.uniform(-0.05, 0.05, size=(k, 3))
        q = grasp_quality(points, normals, center=ORIGIN, radius=0.1, mu=mu)
        assert not q.force_closure
        assert q.epsilon == 0.0


def test_wedge_with_normals_in_one_half_space_needs_friction_beyond_the_tilt():
    # Both pad normals lean 5 deg towards +y, so all normals are in y > 0, yet a wedge held
    # with friction mu > tan 5 deg = 0.0875 is in force closure; below it the squeeze pushes
    # the box out along +y. With 8 edges the polygonal cone reaches at least mu cos(22.5 deg),
    # so mu = 0.1 holds whatever the polygon's rotation, and mu = 0.08 never does.
    p, n = pad_grasp(tilt_deg=5.0)
    assert np.all(n[:, 1] > 0)
    for mu in (0.0, 0.05, 0.08):
        assert not grasp_quality(p, n, center=ORIGIN, radius=cube_radius(), mu=mu).force_closure
    for mu in (0.1, 0.3):
        assert grasp_quality(p, n, center=ORIGIN, radius=cube_radius(), mu=mu).force_closure


# --- degenerate input ---------------------------------------------------------------------


def test_degenerate_contact_sets_give_zero_without_raising():
    zero = dict(epsilon=0.0, force_closure=False, volume=0.0)
    # no contacts
    q = grasp_quality(np.zeros((0, 3)), np.zeros((0, 3)), center=ORIGIN, radius=1.0)
    assert q == GraspQuality(n_contacts=0, **zero)
    # one contact
    q = grasp_quality([[0.05, 0, 0]], [[1, 0, 0]], center=ORIGIN, radius=0.05)
    assert q == GraspQuality(n_contacts=1, **zero)
    # coplanar contacts with coplanar normals, frictionless: every wrench lies in a 3-D subspace
    p, n = equator_grasp(6)
    q = grasp_quality(p, n, center=ORIGIN, radius=0.05, mu=0.0)
    assert q == GraspQuality(n_contacts=6, **zero)
    # collinear contacts on the x axis, with friction: no torque about x
    p = np.array([[0.05, 0, 0], [-0.05, 0, 0], [0.02, 0, 0], [-0.01, 0, 0]])
    n = np.array([[1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0]], dtype=float)
    q = grasp_quality(p, n, center=ORIGIN, radius=0.05, mu=1.0)
    assert q == GraspQuality(n_contacts=4, **zero)
    # duplicated contacts are still one contact
    q = grasp_quality([[0.05, 0, 0]] * 5, [[1, 0, 0]] * 5, center=ORIGIN, radius=0.05)
    assert not q.force_closure and q.epsilon == 0.0


def test_qhull_failure_gives_zero(monkeypatch):
    import scipy.spatial

    def failing_hull(*args, **kwargs):
        raise scipy.spatial.QhullError("QH6154 initial simplex is flat")

    monkeypatch.setattr(scipy.spatial, "ConvexHull", failing_hull)
    p, n = pad_grasp()
    q = grasp_quality(p, n, center=ORIGIN, radius=cube_radius())
    assert q == GraspQuality(epsilon=0.0, force_closure=False, n_contacts=8, volume=0.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(points=np.zeros((2, 2)), normals=np.ones((2, 2))), "shape"),
        (dict(points=np.zeros((2, 3)), normals=np.ones((3, 3))), "same shape"),
        (dict(points=np.zeros((1, 3)), normals=np.zeros((1, 3))), "non-zero"),
        (dict(points=np.full((1, 3), np.nan), normals=np.ones((1, 3))), "finite"),
        (dict(radius=0.0), "radius"),
        (dict(mu=-0.1), "mu"),
        (dict(edges=2), "edges"),
    ],
)
def test_grasp_quality_rejects_malformed_input(kwargs, match):
    args = dict(points=[[1.0, 0, 0]], normals=[[1.0, 0, 0]], center=ORIGIN, radius=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        grasp_quality(**args)


# --- an independent computation of epsilon ------------------------------------------------


def brute_force_epsilon(w: np.ndarray, tol: float = 1e-9) -> tuple[float, np.ndarray]:
    """Epsilon by enumerating every 6-subset of the wrenches as a candidate facet.

    A hyperplane through 6 affinely independent wrenches is a facet of the hull iff all
    wrenches lie on one side of it. Independent of Qhull and of planner.quality.
    Returns (distance from the origin to the nearest facet, or 0 if the origin is not
    strictly inside; the hull's facet hyperplanes as (K, 7) unit-normal rows [a, b]).
    """
    idx = np.array(list(itertools.combinations(range(len(w)), 6)))
    sub = w[idx]  # (K, 6, 6)
    homog = np.concatenate([sub, np.ones((*sub.shape[:2], 1))], axis=2)  # (K, 6, 7)
    _, s, vt = np.linalg.svd(homog)
    plane = vt[:, -1, :]  # null vector (a, b): a.x + b = 0
    full = s[:, -1] > 1e-9 * s[:, 0]
    plane = plane[full] / np.linalg.norm(plane[full, :6], axis=1, keepdims=True)
    side = w @ plane[:, :6].T + plane[:, 6]  # (M, K)
    facet = np.all(side <= tol, axis=0) | np.all(side >= -tol, axis=0)
    plane = plane[facet]
    # Orient so the hull is on the negative side, as Qhull does.
    plane *= np.where(np.all(side[:, facet] <= tol, axis=0), 1.0, -1.0)[:, None]
    dist_origin = -plane[:, 6]
    eps = float(dist_origin.min())
    return (eps if eps > tol else 0.0), plane


def test_epsilon_matches_brute_force_facet_enumeration_and_is_measured_from_the_origin():
    # Four contacts, an off-centre centre of mass, 4 edges each: 16 wrenches, 8008 subsets.
    p = np.array([[0.05, 0.0, 0.0], [-0.03, 0.04, 0.0], [-0.03, -0.04, 0.0], [0.0, 0.0, 0.05]])
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    c = np.array([0.01, 0.005, 0.02])
    radius, mu = 0.07, 0.6
    q = grasp_quality(p, n, center=c, radius=radius, mu=mu, edges=4)
    assert q.force_closure
    w = contact_wrenches(p, n, center=c, radius=radius, mu=mu, edges=4)
    eps, planes = brute_force_epsilon(w)
    assert q.epsilon == pytest.approx(eps, rel=1e-9)
    # Simox's definition (distance from the centroid of the hull's points) differs here, so
    # this test would catch measuring from the wrong point.
    centroid = w.mean(axis=0)
    from_centroid = float(np.min(-(planes[:, :6] @ centroid + planes[:, 6])))
    assert abs(from_centroid - q.epsilon) > 0.05 * q.epsilon


def test_not_force_closure_matches_brute_force():
    # Three contacts whose normals lean 31 deg above the horizontal: every mu = 0.3 cone
    # (half-angle 16.7 deg) pushes downwards, so no grasp force resists a push along -z. The
    # hull is a proper 6-D polytope that does not contain the origin; brute force agrees.
    p = np.array([[0.05, 0.0, 0.01], [-0.03, 0.04, 0.02], [-0.03, -0.04, 0.03]])
    n = np.array([[1.0, 0, 0.6], [-0.6, 0.8, 0.6], [-0.6, -0.8, 0.6]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    w = contact_wrenches(p, n, center=ORIGIN, radius=0.07, mu=0.3, edges=4)
    eps, _ = brute_force_epsilon(w)
    q = wrench_hull_quality(w)
    assert eps == 0.0
    assert q.epsilon == 0.0 and not q.force_closure
    assert q.volume > 0.0  # a proper 6-D hull, just not around the origin


# --- JSON input of `partgrasp quality` -----------------------------------------------------


def json_grasp() -> dict:
    p, n = pad_grasp()
    return {
        "points": p.tolist(),
        "normals": n.tolist(),
        "center_of_mass": [0.0, 0.0, 0.0],
        "radius": cube_radius(),
    }


def test_quality_from_json_matches_grasp_quality_and_honours_overrides():
    data = json_grasp()
    p, n = pad_grasp()
    ref = grasp_quality(p, n, center=ORIGIN, radius=cube_radius())
    assert quality_from_json(data) == ref
    low = grasp_quality(p, n, center=ORIGIN, radius=cube_radius(), mu=0.2, edges=6)
    assert quality_from_json({**data, "mu": 0.2, "edges": 6}) == low
    assert quality_from_json(data, mu=0.2, edges=6) == low
    assert quality_from_json({**data, "mu": 0.9, "edges": 12}, mu=0.2, edges=6) == low
    assert quality_from_json(data).as_dict() == {
        "epsilon": ref.epsilon,
        "force_closure": True,
        "n_contacts": 8,
        "volume": ref.volume,
    }


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda d: d.pop("radius"), r"missing field\(s\) \['radius'\]"),
        (lambda d: d.update(centre_of_mass=[0, 0, 0]), "unknown field"),
        (lambda d: d.update(points=[[0, 0]] * 8), "'points' must be a non-empty list"),
        (lambda d: d.update(points=[]), "'points' must be a non-empty list"),
        (lambda d: d.update(points="abc"), "'points'"),
        (lambda d: d.update(normals=d["normals"][:3]), "'normals' has 3 rows"),
        (lambda d: d.update(normals=[[0, 0, 0]] * 8), "non-zero"),
        (lambda d: d.update(points=[[float("nan"), 0, 0]] * 8), "finite"),
        (lambda d: d.update(center_of_mass=[0, 0]), "'center_of_mass'"),
        (lambda d: d.update(radius=-1.0), "'radius' must be > 0"),
        (lambda d: d.update(radius="1"), "'radius' must be a number"),
        (lambda d: d.update(mu=-0.5), "'mu' must be >= 0"),
        (lambda d: d.update(edges=2), "'edges' must be an integer from 3 to 16, got 2"),
        (lambda d: d.update(edges=4.5), "'edges' must be an integer"),
        # a small file that would take minutes: 100 contacts x 32 edges in 6-D
        (lambda d: d.update(edges=17), "'edges' must be an integer from 3 to 16, got 17"),
        (lambda d: d.update(points=[[0.01, 0, 0]] * 33, normals=[[1, 0, 0]] * 33),
         "'points' has 33 contacts; at most 32 are allowed"),
    ],
)
def test_quality_from_json_rejects_bad_input(change, match):
    data = json_grasp()
    change(data)
    with pytest.raises(ValueError, match=match):
        quality_from_json(data)


def test_quality_from_json_rejects_non_objects():
    with pytest.raises(ValueError, match="must be an object"):
        quality_from_json([1, 2, 3])  # type: ignore[arg-type]


# --- helpers and the Contacts type ---------------------------------------------------------


def test_object_radius_is_the_farthest_vertex():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, -3]])
    assert object_radius(v, [0.0, 0.0, 0.0]) == 3.0
    assert object_radius(v, [0.0, 2.0, 0.0]) == pytest.approx(math.sqrt(13.0))


def test_defaults_are_stated():
    assert 0.2 <= DEFAULT_MU <= 1.0
    assert DEFAULT_EDGES == 8
    assert quality.TOL.interior > 0


def test_contacts_are_read_only_and_validated():
    c = Contacts([[0.0, 0, 1]], [[0.0, 0, 1]], [3])
    assert len(c) == 1 and c.fingers() == 1
    with pytest.raises(ValueError):
        c.points[0, 0] = 1.0
    with pytest.raises(ValueError, match="unit"):
        Contacts([[0.0, 0, 1]], [[0.0, 0, 2]])
    with pytest.raises(ValueError, match="same length"):
        Contacts([[0.0, 0, 1]], [[0.0, 0, 1]], [1, 2])
    both = Contacts.concatenate([c, Contacts([[1.0, 0, 0]], [[1.0, 0, 0]])])
    np.testing.assert_array_equal(both.link, [3, -1])
    assert both.fingers() == 1
    assert len(Contacts.empty()) == 0
