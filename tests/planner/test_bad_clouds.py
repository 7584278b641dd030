"""Bad clouds never raise: perception and matching answer any cloud with parts or a reason.

A property test (hypothesis) feeds clouds made from rendered ones, perturbed,
clipped, thinned, noisy, with outliers, transformed, and degenerate ones
(collinear, planar, one point repeated, huge coordinates, NaN and inf) to
:func:`planner.perception.perceive` and :func:`planner.matching.match_parts`:
each ends in a :class:`~planner.perception.CloudError` with a documented reason,
a :class:`~planner.matching.MatchError`, or a match, never another exception.
The recipes are shared with the server's test of the same property.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from planner import matching, perception
from planner.dataset import generate_object
from tests.planner.test_matching import EYE, NOVEL_SEED, _stats, render_cloud, rest_pose

PROPERTY = settings(max_examples=20, deadline=None, derandomize=True, database=None)
"""Few examples, the same ones every run (the suite stays fast and reproducible)."""

_OPS = st.one_of(
    st.tuples(st.just("clip"), st.floats(-np.pi, np.pi), st.floats(0.05, 0.95)),
    st.tuples(st.just("sparse"), st.floats(0.0005, 1.0)),
    st.tuples(st.just("noise"), st.floats(0.0, 0.05)),
    st.tuples(st.just("outliers"), st.integers(1, 400), st.floats(0.01, 5.0)),
    st.tuples(st.just("tail"), st.integers(1, 25)),
    st.tuples(st.just("rigid"), st.floats(-np.pi, np.pi), st.floats(-2.0, 2.0)),
    st.tuples(st.just("nan"), st.floats(0.0, 1.0)),
    st.tuples(st.just("inf"), st.floats(0.0, 1.0)),
    st.tuples(st.just("scale"), st.sampled_from([1e-6, 0.1, 10.0, 1e6, 1e300])),
    st.tuples(st.just("offset"), st.sampled_from([1e3, 1e9, -1e15])),
    st.tuples(st.just("duplicate"), st.integers(2, 4)),
)
_SEEDS = st.integers(0, 2**31 - 1)
RENDERED = st.tuples(st.sampled_from(("hammer", "mug")), st.lists(_OPS, min_size=1, max_size=3),
                     _SEEDS)
"""``(base cloud, perturbations applied in order, seed)`` of a rendered cloud."""
DEGENERATE = st.tuples(st.sampled_from(("collinear", "plane", "one_point", "line_on_table",
                                        "disc_on_table", "empty")),
                       st.lists(_OPS, max_size=2), _SEEDS)
"""The same of a degenerate cloud."""
RECIPES = st.one_of(RENDERED, DEGENERATE)


def base_clouds() -> dict[str, np.ndarray]:
    """Rendered clouds of a novel hammer and mug on a table (160 x 120 rays)."""
    out = {}
    for cat in ("hammer", "mug"):
        obj = generate_object(cat, 0, NOVEL_SEED, resolution=32)
        out[cat] = render_cloud(obj.vertices, obj.faces, rest_pose(obj, 0.4), size=(160, 120))
    return out


def _table(rng, n=4000) -> np.ndarray:
    return np.column_stack([rng.uniform(0.2, 0.9, (n, 2)), rng.normal(0, 0.001, n)])


def make_cloud(recipe, bases: dict[str, np.ndarray]) -> np.ndarray:
    """The (N, 3) cloud a recipe of :data:`RECIPES` describes."""
    base, ops, seed = recipe
    rng = np.random.default_rng(seed)
    if base in bases:
        p = bases[base].copy()
    elif base == "collinear":
        p = np.outer(rng.uniform(0, 1, 3000), rng.normal(size=3)) + rng.normal(size=3)
    elif base == "plane":
        u, v = rng.normal(size=(2, 3))
        p = rng.uniform(-0.5, 0.5, (3000, 1)) * u + rng.uniform(-0.5, 0.5, (3000, 1)) * v
    elif base == "one_point":
        p = np.tile(rng.normal(size=3), (3000, 1))
    elif base == "line_on_table":
        p = np.concatenate([_table(rng), [0.5, 0.1, 0.0] + np.outer(np.linspace(0.01, 0.3, 300),
                                                                    rng.normal(size=3))])
    elif base == "disc_on_table":
        disc = np.column_stack([rng.uniform(0.45, 0.6, (1500, 2)), np.full(1500, 0.04)])
        p = np.concatenate([_table(rng), disc])
    else:
        p = np.zeros((0, 3))
    for op, *a in ops:
        p = _apply(op, a, p, rng)
    return p


def _apply(op: str, a: list, p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = len(p)
    if n == 0:
        return p
    if op == "clip":  # keep one side of a vertical plane at a quantile of the cloud
        d = np.array([np.cos(a[0]), np.sin(a[0]), 0.0])
        with np.errstate(invalid="ignore"):
            s = p @ d
        return p[s <= np.nanquantile(s, a[1])] if np.isfinite(s).any() else p
    if op == "sparse":
        return p[rng.random(n) < a[0]]
    if op == "noise":
        return p + rng.normal(0.0, a[0], p.shape)
    if op == "outliers":
        c = np.nanmedian(p, axis=0) if np.isfinite(p).any() else np.zeros(3)
        return np.concatenate([p, c + rng.uniform(-a[1], a[1], (a[0], 3))])
    if op == "tail":  # a few points past one end of the cloud, below its 0.5th percentile
        return np.concatenate([p, _tail(p, a[0])])
    if op == "rigid":
        R = np.array([[np.cos(a[0]), -np.sin(a[0]), 0], [np.sin(a[0]), np.cos(a[0]), 0],
                      [0, 0, 1]])
        return p @ R.T + a[1]
    if op in ("nan", "inf"):
        q = p.copy()
        q[rng.random(p.shape) < a[0]] = np.nan if op == "nan" else np.inf
        return q
    if op == "scale":
        with np.errstate(over="ignore"):
            return p * a[0]
    if op == "offset":
        return p + a[0]
    return np.concatenate([p] * a[0])  # duplicate


def _tail(p: np.ndarray, k: int) -> np.ndarray:
    """``k`` points spaced 8 mm continuing the cloud's longest horizontal extent past
    its low end, 1.2 cm above the table: fewer than 0.5 % of an object's points lie
    there, so they fall below its 0.5th percentile along the axis."""
    q = p[np.isfinite(p).all(axis=1) & (p[:, 2] > 0.005)] if len(p) else p
    if len(q) < 3:
        return np.zeros((0, 3))
    c = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q[:, :2] - c[:2], full_matrices=False)
    h = np.r_[vt[0], 0.0]
    end = q[np.argmin((q - c) @ h)]
    tail = end - np.outer(0.008 * np.arange(1, k + 1), h)
    tail[:, 2] = max(end[2], 0.012)
    return tail


@pytest.fixture(scope="module")
def bases():
    return base_clouds()


@pytest.fixture(scope="module")
def hammer_stats():
    return _stats("hammer")


def perceive_and_match(points: np.ndarray, stats) -> list:
    """Perceive and match every object: a reason string or a Match per object."""
    try:
        scene = perception.perceive(points, viewpoint=EYE)
    except perception.CloudError as exc:
        assert exc.reason in perception.CLOUD_ERRORS and str(exc)
        return [exc.reason]
    out = []
    for obj in scene.objects:
        try:
            out.append(matching.match_parts(obj, scene.plane, stats))
        except matching.MatchError as exc:
            assert "does not match category" in str(exc)
            out.append("matching")
    return out


def _check(recipe, bases, stats) -> None:
    for answer in perceive_and_match(make_cloud(recipe, bases), stats):
        event(f"{recipe[0]}: {'match' if isinstance(answer, matching.Match) else answer}")
        if isinstance(answer, matching.Match):
            assert answer.parts and np.isfinite(answer.T_robot_obj).all()


@PROPERTY
@given(recipe=RENDERED)
def test_perturbed_clouds_get_parts_or_a_documented_failure(bases, hammer_stats, recipe):
    _check(recipe, bases, hammer_stats)


@settings(PROPERTY, max_examples=15)
@given(recipe=DEGENERATE)
def test_degenerate_clouds_get_a_documented_failure(bases, hammer_stats, recipe):
    _check(recipe, bases, hammer_stats)


def test_points_below_the_half_percentile_along_the_axis_are_answered(bases, hammer_stats):
    """Regression: the lying hypothesis binned heights from the 0.5th percentile and
    ``np.bincount`` raised on the negative bins of points farther below it."""
    cloud = np.concatenate([bases["hammer"], _tail(bases["hammer"], 7)])
    scene = perception.perceive(cloud, viewpoint=EYE)
    obj = scene.objects[0]
    q = obj.points - obj.points.mean(axis=0)
    flat = q - np.outer(q @ scene.plane.normal, scene.plane.normal)
    s = flat @ np.linalg.svd(flat, full_matrices=False)[2][0]
    for z in (s, -s):  # both directions of the axis: the tail is below one end's 0.5 %
        below = z < np.percentile(z, 0.5) - matching.PARAMS.slice
        if below.any():
            break
    assert below.any()  # the case that raised
    (answer,) = perceive_and_match(cloud, hammer_stats)
    assert isinstance(answer, matching.Match) and {"head", "handle"} <= set(answer.parts)
