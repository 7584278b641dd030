"""Perception on synthetic clouds with known answers: plane, clusters, segments, primitives."""

import numpy as np
import pytest

from planner import perception
from planner.perception import CloudError, PerceptionParams


def _table(rng, n=20_000, z=0.01, half=0.4, noise=0.001):
    xy = rng.uniform(-half, half, size=(n, 2)) + [0.55, 0.0]
    return np.column_stack([xy, z + rng.normal(0, noise, n)])


def _box_surface(rng, centre, size, n=3000):
    """Points on the five faces of an axis-aligned box that are not on the table."""
    c, s = np.asarray(centre, float), np.asarray(size, float)
    u = rng.uniform(-0.5, 0.5, size=(n, 3)) * s
    face = rng.integers(0, 5, n)  # +x -x +y -y +z
    axis = np.array([0, 0, 1, 1, 2])[face]
    sign = np.array([1, -1, 1, -1, 1])[face]
    u[np.arange(n), axis] = sign * s[axis] / 2
    return c + u


def _cylinder_box(rng, n=6000):
    """A cylinder (r 12 mm, 200 mm along x) ending in a 60 mm cube, with outward normals."""
    r, L, a = 0.012, 0.20, 0.06
    m = int(n * 0.6)
    phi = rng.uniform(0, 2 * np.pi, m)
    x = rng.uniform(0, L, m)
    cyl = np.column_stack([x, r * np.cos(phi), r * np.sin(phi)])
    cyl_n = np.column_stack([np.zeros(m), np.cos(phi), np.sin(phi)])
    k = n - m
    u = rng.uniform(-a / 2, a / 2, size=(k, 3))
    face = rng.integers(0, 6, k)
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    u[np.arange(k), axis] = sign * a / 2
    box = u + [L + a / 2, 0.0, 0.0]
    box_n = np.zeros((k, 3))
    box_n[np.arange(k), axis] = sign
    # drop the cube's face points that are inside the cylinder's end and vice versa
    keep = ~((axis == 0) & (sign < 0) & (np.hypot(box[:, 1], box[:, 2]) < r))
    pts = np.concatenate([cyl, box[keep]])
    nrm = np.concatenate([cyl_n, box_n[keep]])
    truth = np.r_[np.zeros(m, int), np.ones(int(keep.sum()), int)]
    return pts, nrm, truth


def test_ransac_plane_and_euclidean_clusters_find_the_known_table_and_objects():
    rng = np.random.default_rng(0)
    a = _box_surface(rng, [0.45, -0.15, 0.04], [0.06, 0.05, 0.06])
    b = _box_surface(rng, [0.65, 0.15, 0.035], [0.04, 0.12, 0.05])
    cloud = np.concatenate([_table(rng), a, b, np.full((50, 3), np.nan)])
    scene = perception.perceive(cloud, up_hint=np.array([0.0, 0.0, 1.0]))
    n = scene.plane.normal
    assert np.degrees(np.arccos(min(1.0, n[2]))) < 0.5
    assert scene.plane.offset == pytest.approx(-0.01, abs=0.001)  # z = 0.01
    assert scene.n_input == len(cloud) and scene.n_finite == len(cloud) - 50
    assert len(scene.objects) == 2
    cents = sorted((o.points.mean(axis=0) for o in scene.objects), key=lambda c: c[0])
    assert np.allclose(cents[0][:2], [0.45, -0.15], atol=0.01)
    assert np.allclose(cents[1][:2], [0.65, 0.15], atol=0.01)
    # only points above the plane: the boxes' bottoms at the table are gone
    for o in scene.objects:
        assert scene.plane.distance(o.points).min() > 0.004


def test_euclidean_clusters_label_blobs_by_size_and_drop_small_ones():
    rng = np.random.default_rng(1)
    big = rng.normal([0, 0, 0], 0.003, size=(300, 3))
    mid = rng.normal([0.2, 0, 0], 0.003, size=(200, 3))
    tiny = rng.normal([0.5, 0, 0], 0.001, size=(5, 3))
    labels = perception.euclidean_clusters(np.concatenate([mid, big, tiny]), radius=0.01,
                                           min_points=10)
    assert (labels[:200] == 1).all() and (labels[200:500] == 0).all()
    assert (labels[500:] == -1).all()


def test_cylinder_plus_box_splits_into_a_cylinder_and_a_box():
    rng = np.random.default_rng(2)
    pts, nrm, truth = _cylinder_box(rng)
    seg = perception.convexity_segments(pts, nrm)
    assert seg.max() + 1 == 2
    # each segment is (almost) one of the two true shapes
    for s in range(2):
        frac = np.bincount(truth[seg == s], minlength=2) / (seg == s).sum()
        assert frac.max() > 0.95
    prims = {perception.fit_primitive(pts[seg == s]).kind: perception.fit_primitive(pts[seg == s])
             for s in range(2)}
    assert set(prims) == {"cylinder", "box"}
    cyl, box = prims["cylinder"], prims["box"]
    assert cyl.size[1] == pytest.approx(0.024, abs=0.003)  # diameter
    assert cyl.size[0] == pytest.approx(0.20, abs=0.015)
    assert abs(cyl.axes[0, 0]) > 0.99  # along x
    assert np.allclose(np.sort(box.size), 0.06, atol=0.006)
    assert np.allclose(box.center, [0.23, 0.0, 0.0], atol=0.005)


def test_fit_primitive_recovers_a_partial_sphere():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] > -0.2]  # one camera sees a cap, not the whole ball
    p = perception.fit_primitive(0.04 * d + [0.1, 0.2, 0.3])
    assert p.kind == "sphere"
    assert p.size[0] == pytest.approx(0.08, abs=0.004)
    assert np.allclose(p.center, [0.1, 0.2, 0.3], atol=0.003)


@pytest.mark.parametrize("cloud, reason", [
    (np.zeros((0, 3)), "empty"),
    (np.full((1000, 3), np.nan), "empty"),
])
def test_empty_and_nan_clouds_are_refused_clearly(cloud, reason):
    with pytest.raises(CloudError) as exc:
        perception.perceive(cloud)
    assert exc.value.reason == reason


def test_a_cloud_all_on_the_table_has_no_object():
    rng = np.random.default_rng(4)
    with pytest.raises(CloudError, match="nothing stands on the support plane") as exc:
        perception.perceive(_table(rng))
    assert exc.value.reason == "no_object"


def test_a_cloud_without_a_dominant_plane_has_no_support():
    rng = np.random.default_rng(5)
    with pytest.raises(CloudError) as exc:
        perception.perceive(rng.uniform(0, 1, size=(3000, 3)))
    assert exc.value.reason == "no_support"


def test_a_million_points_are_downsampled_and_the_object_found():
    rng = np.random.default_rng(6)
    obj = _box_surface(rng, [0.5, 0.0, 0.04], [0.05, 0.05, 0.06], n=200_000)
    cloud = np.concatenate([_table(rng, n=800_000), obj])
    scene = perception.perceive(cloud, up_hint=np.array([0.0, 0.0, 1.0]))
    assert scene.n_input == 1_000_000 and scene.n_used < 200_000
    assert len(scene.objects) == 1
    assert np.allclose(scene.objects[0].points.mean(axis=0)[:2], [0.5, 0.0], atol=0.01)


def test_too_many_points_are_refused_before_any_work():
    with pytest.raises(CloudError) as exc:
        perception.perceive(np.zeros((2001, 3)), params=PerceptionParams(max_points=2000))
    assert exc.value.reason == "too_many_points"


def test_wrong_shapes_are_value_errors():
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        perception.clean_cloud(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="normals"):
        perception.clean_cloud(np.zeros((10, 3)), np.zeros((9, 3)))
