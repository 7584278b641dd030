"""Mesh segmentation from the Shape Diameter Function, after CGAL.

The pipeline of CGAL's ``Surface_mesh_segmentation`` (``Surface_mesh_
segmentation.h``, ``Expectation_maximization.h``, ``alpha_expansion_
graphcut.h``), step by step:

1. raw SDF per face and its post-processing (:mod:`planner.sdf`),
2. soft clustering: ``log(5 s + 1) / log 6`` of the normalised SDF ``s``,
   a Gaussian mixture of ``k`` components started from k-means, data cost
   ``-log(max(p, 5e-6))`` of each face's posterior,
3. hard clustering: alpha-expansion graph cut with a Potts cost per
   shared edge of ``100 * lambda * -log(max(c, 5e-6))``, ``c = theta / pi``
   for a concave and ``0.08 theta / pi`` for a convex edge of dihedral
   deviation ``theta`` (concave creases are cheap to cut, flat ones dear),
4. segments: connected components of equal cluster, numbered by increasing
   mean SDF.

Two modes (:class:`SegmentationParams`):

- ``cgal_compatible=True`` follows CGAL as above, with its triangulation-
  dependent weights (per-face data terms, per-edge smoothness terms, a
  smoothing window in edge rings, a mixture fitted to all faces alike) and
  its exact arithmetic: CGAL's seeded k-means++ (:class:`CgalRandom`,
  :func:`kmeans_cgal`), its EM (:func:`em_cgal`) and its default graph-cut
  back-end, which keeps only the first expansion move
  (:func:`alpha_expansion_cgal`). It reproduces cgal-ref's clusters face for
  face.
- the default, area- and length-weighted mode gives the same energy whatever
  the triangulation and minimises it properly (a mixture fitted by EM to
  convergence, a converged alpha expansion): coarse meshes are first
  subdivided for the SDF (results go back to the input faces), the SDF is
  smoothed by a metric diffusion, the mixture is fitted to an area-proportional
  sample of faces, a face's data term is multiplied by its area and an edge's
  smoothness term by its length, both relative to a reference mesh of
  ``reference_faces`` equal triangles of the same surface area (600 by default,
  tuned on the generated data set). Because that energy does not depend on the
  triangulation, fine meshes are cut on face clusters first and then only on a
  band around the clusters' cut (:func:`alpha_expansion_two_level`).

Face ``i`` is row ``i`` of the input ``faces`` in every output array.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from planner import graph_cut
from planner import sdf as sdf_mod

log = logging.getLogger(__name__)

LOG_NORMALIZATION_ALPHA = 5.0
"""CGAL_NORMALIZATION_ALPHA: ``log(alpha s + 1) / log(alpha + 1)``."""
CONVEX_FACTOR = 0.08
"""CGAL_CONVEX_FACTOR: convex edges' dihedral term is scaled by this."""
LAMBDA_MULTIPLIER = 100.0
"""CGAL_SMOOTHING_LAMBDA_MULTIPLIER: the user's lambda is scaled by this."""


@dataclass(frozen=True)
class Tolerances:
    """Numeric constants of the clustering stages, in one place.

    ``probability`` and ``angle`` floor the values whose ``-log`` is taken (CGAL's
    5e-6). ``em_threshold`` and
    ``em_iterations`` are CGAL's EM stopping rule (relative log-likelihood
    gain, at most 10 iterations), ``kmeans_iterations`` its k-means limit.
    ``fit_samples``: faces drawn for the default mode's mixture;
    ``mixture_tol``: its EM stops when the mean log-likelihood per sample
    gains less than this.
    ``expansion_sweeps``: sweeps over all labels of the default mode's alpha
    expansion, -1 until convergence. One sweep changed the energy by at most
    0.1%, but cost part-mapping accuracy on flashlights of the generated data
    set, so the default converges.
    ``coarse_*`` and ``band_*``: the default mode's two-level graph cut
    (:func:`alpha_expansion_two_level`) on meshes of at least
    ``coarse_min_faces`` faces: faces are grouped in about ``coarse_clusters``
    cells of a voxel grid, joined only across edges whose dihedral cost (before
    lambda) is at least ``coarse_merge_cost`` (4: flatter than a 3 degree valley
    or a 40 degree ridge, so creases, where parts meet, stay cluster borders);
    the converged cut on the clusters is refined on the faces within
    ``band_rings`` edge rings of its borders, the band grown (doubled) up to
    ``band_rounds`` times while the refinement moves a border at the band's edge.
    """

    probability: float = 5e-6
    angle: float = 5e-6
    em_threshold: float = 1e-3
    em_iterations: int = 10
    kmeans_iterations: int = 10
    fit_samples: int = 5000
    mixture_tol: float = 1e-4
    expansion_sweeps: int = -1
    coarse_min_faces: int = 6000
    coarse_clusters: int = 1000
    coarse_merge_cost: float = 4.0
    band_rings: int = 4
    band_rounds: int = 3


TOL = Tolerances()


@dataclass(frozen=True)
class SegmentationParams:
    """Parameters of :func:`segment_mesh` (CGAL's defaults).

    ``clusters``: Gaussian components ``k``; ``smoothing``: CGAL's lambda
    (>= 0); ``rays`` and ``cone_angle`` (radians): the SDF ray cone;
    ``cgal_compatible``: follow CGAL step by step instead of the area- and
    length-weighted default; ``seed``: k-means / sampling seed.
    ``min_faces``: in the default mode, meshes with fewer faces are subdivided
    (each triangle into 4, repeatedly) before the SDF; ``reference_faces``:
    face count of the reference triangulation the default mode's weights are
    relative to (the smoothing's strength relative to the data term scales as
    ``lambda / sqrt(reference_faces)``; 600 was chosen on the generated data
    set, seed 0, with ``bench/segmentation_gt.py``); ``smoothing_scale``: the
    default mode's SDF smoothing scale as a fraction of ``sqrt(surface area)``;
    ``workers``: ray-casting processes (:func:`planner.sdf.compute_sdf`).
    """

    clusters: int = 5
    smoothing: float = 0.26
    rays: int = 25
    cone_angle: float = 2.0 * math.pi / 3.0
    cgal_compatible: bool = False
    seed: int = 0
    min_faces: int = 6000
    reference_faces: int = 600
    smoothing_scale: float = 0.01
    workers: int | None = None

    def __post_init__(self):
        if self.clusters < 1:
            raise ValueError(f"clusters must be >= 1, got {self.clusters}")
        if self.rays < 1:
            raise ValueError(f"rays must be >= 1, got {self.rays}")
        if not 0.0 < self.cone_angle <= math.pi:
            raise ValueError(f"cone_angle must be in (0, pi] radians, got {self.cone_angle}")
        if self.smoothing < 0:
            raise ValueError(f"smoothing must be >= 0, got {self.smoothing}")
        if self.reference_faces < 1 or self.min_faces < 0:
            raise ValueError("reference_faces must be >= 1 and min_faces >= 0")


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment_mesh`; row ``i`` of every array is input face ``i``.

    ``sdf``: (F,) float64 metric SDF in metres after post-processing (missing
    values filled, smoothed), **not** normalised; the value the grasp planner
    uses for ``x - sdf/2 n``. ``sdf_raw``: (F,) float64 raw SDF in metres, NaN
    where no ray gave a value. ``sdf_normalized``: (F,) float64 ``sdf``
    linearly mapped to [0, 1]. ``segment``: (F,) int64 connected segment id,
    ``0..n_segments-1`` by increasing mean SDF. ``cluster``: (F,) int64 SDF
    cluster (Gaussian component, by increasing mean) after the graph cut.
    ``time_s``: seconds per stage.
    """

    sdf: np.ndarray
    sdf_raw: np.ndarray
    sdf_normalized: np.ndarray
    segment: np.ndarray
    n_segments: int
    params: SegmentationParams
    time_s: dict[str, float] = field(default_factory=dict)
    cluster: np.ndarray | None = None

    @property
    def n_faces(self) -> int:
        return len(self.segment)

    def to_json_dict(self) -> dict:
        """JSON-ready dict: ``faces, sdf, sdf_raw, sdf_normalized, segment, n_segments,
        time_s, params``; missing raw values are ``None``."""
        raw = [None if not np.isfinite(x) else float(x) for x in self.sdf_raw]
        return {
            "faces": int(self.n_faces),
            "sdf": self.sdf.astype(float).tolist(),
            "sdf_raw": raw,
            "sdf_normalized": self.sdf_normalized.astype(float).tolist(),
            "segment": self.segment.astype(int).tolist(),
            "n_segments": int(self.n_segments),
            "time_s": {k: float(v) for k, v in self.time_s.items()},
            "params": asdict(self.params),
        }


# ----------------------------------------------------------------------------
# steps
# ----------------------------------------------------------------------------


def log_normalize(values: np.ndarray, alpha: float = LOG_NORMALIZATION_ALPHA) -> np.ndarray:
    """``log(alpha v + 1) / log(alpha + 1)`` of values in [0, 1] (CGAL's log normalisation)."""
    return np.log(np.asarray(values, dtype=np.float64) * alpha + 1.0) / math.log(alpha + 1.0)


def _kmeans_centres(x: np.ndarray, k: int, *, seed: int, n_init: int, tol: Tolerances):
    """1-D k-means: scikit-learn's k-means++ seeding, then Lloyd steps as CGAL runs them.

    Lloyd iterations stop when no value changes its nearest centre, at most
    ``kmeans_iterations``; with ``n_init > 1`` the start with the lowest
    within-cluster sum of squares wins. Returns sorted centres, (k,) float64.
    """
    from sklearn.cluster import kmeans_plusplus

    rng = np.random.default_rng(seed)
    best, best_err = None, np.inf
    for _ in range(n_init):
        c, _ = kmeans_plusplus(x[:, None], k, random_state=int(rng.integers(2**31 - 1)))
        c = np.sort(c.ravel())
        assign = None
        for _ in range(tol.kmeans_iterations):
            new = nearest_centre(x, c)
            if assign is not None and np.array_equal(new, assign):
                break
            assign = new
            cnt = np.bincount(assign, minlength=k)
            sums = np.bincount(assign, x, minlength=k)
            c = np.where(cnt > 0, sums / np.maximum(cnt, 1), c)
        err = float(np.sum((x - c[nearest_centre(x, c)]) ** 2))
        if err < best_err:
            best, best_err = np.sort(c), err
    return best


def fit_mixture(
    values: np.ndarray,
    k: int,
    *,
    seed: int = 0,
    sample_weights: np.ndarray | None = None,
    tol: Tolerances = TOL,
) -> tuple[np.ndarray, np.ndarray]:
    """Soft clustering of 1-D values with a Gaussian mixture, default mode.

    Initialised as CGAL does (k-means centres, each component's deviation the
    RMS distance of the values nearest to it, equal mixing weights), but
    k-means keeps the best of 4 k-means++ starts and EM (scikit-learn's
    spherical ``GaussianMixture``) runs to convergence, on
    an area-proportional sample of ``fit_samples`` faces drawn with ``seed``
    when ``sample_weights`` are given. (The CGAL-compatible mode uses
    :func:`em_cgal` instead, CGAL's own arithmetic.)

    Parameters
    ----------
    values : (F,) float64
      Log-normalised SDF.
    k : int
      Components (reduced to the number of distinct values if larger).
    sample_weights : (F,) float64, optional
      Face areas; the mixture is fitted to faces drawn with these weights.

    Returns
    -------
    probability : (F, k') float64
      Posterior of each component per face, components by increasing mean.
    means : (k',) float64
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    x = np.asarray(values, dtype=np.float64)
    k = int(min(k, len(np.unique(x))))
    if k <= 1:
        return np.ones((len(x), 1)), np.array([float(x.mean())])
    fit_x = x
    if sample_weights is not None:
        rng = np.random.default_rng(seed)
        p = np.asarray(sample_weights, dtype=np.float64)
        p = p / p.sum()
        fit_x = x[rng.choice(len(x), size=tol.fit_samples, replace=True, p=p)]
        k = int(min(k, len(np.unique(fit_x))))
        if k <= 1:
            return np.ones((len(x), 1)), np.array([float(x.mean())])
    centres = _kmeans_centres(fit_x, k, seed=seed, n_init=4, tol=tol)
    nearest = np.argmin(np.abs(fit_x[:, None] - centres[None, :]), axis=1)
    d2 = (fit_x - centres[nearest]) ** 2
    cnt = np.bincount(nearest, minlength=k)
    var = np.bincount(nearest, d2, minlength=k) / np.maximum(cnt, 1)
    var = np.maximum(var, 1e-10)
    # All three starting values are given, so the responsibilities of
    # init_params are discarded: "random_from_data" only spares the k-means
    # that the default "kmeans" would run first (about 40 ms, same result).
    gm = GaussianMixture(
        n_components=k, covariance_type="spherical", weights_init=np.full(k, 1.0 / k),
        means_init=centres[:, None], precisions_init=1.0 / var, reg_covar=1e-10,
        random_state=seed, max_iter=100, tol=tol.mixture_tol, init_params="random_from_data",
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gm.fit(fit_x[:, None])
    # The posteriors of all faces from the fitted components, (k, F) at once:
    # cheaper than predict_proba's (F, k) validation and layout, same values.
    mix, mean, var = gm.weights_, gm.means_.ravel(), gm.covariances_
    order = np.argsort(mean)
    mix, mean, var = mix[order], mean[order], var[order]
    proba = _posteriors(x, mix, mean, var).T
    return proba, mean


def _posteriors(x, mix, mean, var):
    """Posterior of each 1-D Gaussian component for every value, (k, n) float64."""
    log_p = (
        -0.5 * (x[None, :] - mean[:, None]) ** 2 / var[:, None]
        - 0.5 * (np.log(2.0 * np.pi) + np.log(var))[:, None]
        + np.log(mix)[:, None]
    )
    log_p -= log_p.max(axis=0)
    p = np.exp(log_p)
    return p / p.sum(axis=0)


class CgalRandom:
    """CGAL's ``CGAL::Random(seed)``: boost's ``rand48`` with boost's distributions.

    Reproduces the draws CGAL's k-means++ makes (``K_means_clustering.h``,
    seed 1340818006): the engine is the 48-bit LCG ``x' = 0x5DEECE66D x + 11``
    seeded with ``seed << 16 | 0x330E``, returning ``x >> 17``; the constructor
    draws once (``get_int(0, 1 << 15)``); integers in ``[0, n)`` come from
    boost's bucket rule, doubles in ``[lo, hi)`` from ``draw / 2^31``.
    """

    _A, _C, _M = 0x5DEECE66D, 0xB, (1 << 48) - 1
    _RANGE = 0x7FFFFFFF

    def __init__(self, seed: int = 1340818006):
        self._x = ((seed & 0xFFFFFFFF) << 16 | 0x330E) & self._M
        self.integer(1 << 15)

    def _draw(self) -> int:
        self._x = (self._A * self._x + self._C) & self._M
        return self._x >> 17

    def integer(self, n: int) -> int:
        """Uniform integer in ``[0, n)`` (``CGAL::Random::operator()(n)``)."""
        if n <= 1:
            return 0
        bucket = (self._RANGE + 1) // n
        while True:
            r = self._draw() // bucket
            if r < n:
                return r

    def real(self, lo: float, hi: float) -> float:
        """Uniform double in ``[lo, hi)`` (``CGAL::Random::get_double``)."""
        while True:
            r = self._draw() / float(self._RANGE + 1) * (hi - lo) + lo
            if r < hi:
                return r


CGAL_KMEANS_SEED = 1340818006
"""CGAL_DEFAULT_SEED of ``K_means_clustering.h``."""


def nearest_centre(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the nearest centre of every value, the first on ties (``argmin`` of ``|x - c|``).

    One pass per centre over contiguous values instead of an (n, k) array.

    Parameters
    ----------
    x : (n,) float64
    centres : (k,) float64

    Returns
    -------
    index : (n,) int64
    """
    best = np.abs(x - centres[0])
    index = np.zeros(len(x), dtype=np.int64)
    for j in range(1, len(centres)):
        d = np.abs(x - centres[j])
        closer = d < best
        index[closer] = j
        np.minimum(best, d, out=best)
    return index


def kmeans_cgal(x: np.ndarray, k: int, tol: Tolerances = TOL) -> np.ndarray:
    """CGAL's ``K_means_clustering`` (k-means++ start, one run), value for value.

    The k-means++ draws come from :class:`CgalRandom`; Lloyd iterations assign
    every value to its nearest centre (first on ties) and move non-empty
    centres to their members' mean, until no assignment changes, at most
    ``kmeans_iterations`` times.

    Parameters
    ----------
    x : (n,) float64
      Values (log-normalised SDF), ``n >= k``.

    Returns
    -------
    centres : (k,) float64, sorted
    """
    x = np.asarray(x, dtype=np.float64)
    rnd = CgalRandom(CGAL_KMEANS_SEED)
    centres = [float(x[rnd.integer(len(x))])]
    dist2 = np.full(len(x), np.finfo(np.float64).max)
    for _ in range(1, k):
        dist2 = np.minimum(dist2, (centres[-1] - x) ** 2)
        cum = np.cumsum(dist2)  # sequential, as CGAL's running sum
        pick = rnd.real(0.0, float(cum[-1]))
        centres.append(float(x[min(int(np.searchsorted(cum, pick, side="right")), len(x) - 1)]))
    c = np.array(centres)
    assign = np.full(len(x), -1)
    for _ in range(tol.kmeans_iterations):
        new = nearest_centre(x, c)
        changed = not np.array_equal(new, assign)
        assign = new
        cnt = np.bincount(assign, minlength=k)
        sums = np.bincount(assign, x, minlength=k)
        c = np.where(cnt > 0, sums / np.maximum(cnt, 1), c)
        if not changed:
            break
    return np.sort(c)


def em_cgal(x: np.ndarray, k: int, tol: Tolerances = TOL) -> tuple[np.ndarray, np.ndarray]:
    """CGAL's ``Expectation_maximization`` with k-means initialisation, step for step.

    Start: :func:`kmeans_cgal` means, equal mixing weights, each deviation the
    RMS distance of the values nearest to that mean. Then EM iterations (the
    first E-step from the start parameters) until the log-likelihood gain is
    below ``em_threshold`` times its magnitude, at most ``em_iterations``. CGAL's
    Gaussian has no ``sqrt(2 pi)`` factor, which changes only the likelihood's
    scale in that rule; it is kept for the same stopping point. This is CGAL's
    own arithmetic rather than a library mixture so that ``--cgal-compatible``
    reproduces CGAL's clusters.

    Returns
    -------
    probability : (n, k) float64
      Responsibilities (``fill_with_probabilities``), components by mean.
    init : (n,) int64
      Most likely component per value (``fill_with_center_ids``).
    """
    x = np.asarray(x, dtype=np.float64)
    mean = kmeans_cgal(x, k, tol)
    near = nearest_centre(x, mean)
    cnt = np.bincount(near, minlength=k)
    dev = np.sqrt(np.bincount(near, (x - mean[near]) ** 2, minlength=k) / np.maximum(cnt, 1))
    mix = np.full(k, 1.0 / k)

    # components along rows: (k, n) arrays, every reduction over contiguous values
    def weighted(mean, dev, mix):
        flat = dev == 0.0
        inv = 1.0 / np.where(flat, 1.0, dev)
        with np.errstate(over="ignore", invalid="ignore"):
            z = (x[None, :] - mean[:, None]) * inv[:, None]
            p = np.exp(-0.5 * z * z)
            p *= (inv * mix)[:, None]
        if np.any(flat):  # a component of equal values: an indicator
            p[flat] = (x[None, :] == mean[flat, None]) * mix[flat, None]
        return p

    def e_step(mean, dev, mix):
        p = weighted(mean, dev, mix)
        total = p.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            return p / total, float(np.sum(np.log(total)))

    resp, _ = e_step(mean, dev, mix)
    likelihood = -np.finfo(np.float64).max
    for _ in range(tol.em_iterations):
        member = resp.sum(axis=1)
        mean = (resp @ x) / member
        dev = np.sqrt(np.einsum("kn,kn->k", resp, (x[None, :] - mean[:, None]) ** 2) / member)
        mix = member / len(x)
        resp, new_likelihood = e_step(mean, dev, mix)
        progress = new_likelihood - likelihood
        likelihood = new_likelihood
        if progress < tol.em_threshold * abs(likelihood):
            break
    order = np.argsort(mean, kind="stable")
    mean, dev, mix = mean[order], dev[order], mix[order]
    p = weighted(mean, dev, mix)
    with np.errstate(divide="ignore", invalid="ignore"):
        proba = (p / p.sum(axis=0)).T
    return proba, np.argmax(p, axis=0).astype(np.int64)


def alpha_expansion_cgal(
    unary: np.ndarray,
    edges: np.ndarray,
    edge_weights: np.ndarray,
    init_labels: np.ndarray,
    *,
    maxflow_backend: bool = True,
) -> np.ndarray:
    """CGAL's ``alpha_expansion_graphcut`` (``alpha_expansion_graphcut.h``), move for move.

    Labels are expanded in the order ``0..k-1``, cycling until a whole cycle
    keeps no move; a move is kept only if the cut value its back-end reports is
    below the last kept one (relative tolerance 1e-10). Each move is CGAL's
    graph: face ``i`` gets t-links ``(unary[i, alpha], unary[i, l_i])``
    (``DBL_MAX`` to the sink if ``l_i = alpha``), an edge between equal labels
    other than ``alpha`` a symmetric link, an edge between different labels an
    extra node. Minimum cuts are :func:`planner.graph_cut.min_cut`'s.

    ``maxflow_backend=True`` (CGAL's default, ``Alpha_expansion_MaxFlow_tag``)
    reproduces that back-end's behaviour: its ``Graph::clear()`` does not reset
    the accumulated flow, so from the second move on the reported cut is the sum
    of all cuts so far, never below the last kept one, and only the first move
    (``alpha = 0``) is ever kept. The result is the initial labelling with one
    expansion of label 0, which is what cgal-ref returns (checked face for face
    by ``bench/cgal_energy.py``). Since every later move would be rejected (all
    costs are positive), they are not computed. ``maxflow_backend=False`` is
    CGAL's boost back-end: a converged alpha expansion.

    Parameters
    ----------
    unary : (F, k) float64
    edges : (E, 2) int
    edge_weights : (E,) float64
    init_labels : (F,) int

    Returns
    -------
    labels : (F,) int64
    """
    f, k = unary.shape
    lab = np.asarray(init_labels, dtype=np.int64).copy()
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(edge_weights, dtype=np.float64)
    rows = np.arange(f)
    min_cut = np.inf
    success = True
    while success:
        success = False
        for alpha in range(k):
            l1, l2 = lab[e[:, 0]], lab[e[:, 1]]
            same = l1 == l2
            ii = np.flatnonzero(same & (l1 != alpha))
            diff = np.flatnonzero(~same)
            aux = f + np.arange(len(diff))
            wd = w[diff]
            w1 = np.where(l1[diff] == alpha, 0.0, wd)
            w2 = np.where(l2[diff] == alpha, 0.0, wd)
            cut = graph_cut.min_cut(
                np.r_[unary[:, alpha], np.zeros(len(diff))],
                np.r_[np.where(lab == alpha, np.inf, unary[rows, lab]), wd],
                np.concatenate([e[ii], np.column_stack([aux, e[diff, 0]]),
                                np.column_stack([aux, e[diff, 1]])]),
                np.r_[w[ii], w1, w2])
            if min_cut - cut.value <= cut.value * 1e-10:
                continue
            min_cut = cut.value
            success = True
            lab[(lab != alpha) & cut.sink[:f]] = alpha
            if maxflow_backend:
                # later moves report (accumulated flow) > min_cut and are all rejected
                return lab
    return lab


def data_cost(probability: np.ndarray, tol: Tolerances = TOL) -> np.ndarray:
    """``max(-log(max(p, 5e-6)), DBL_EPSILON)`` per face and cluster, (F, k) float64."""
    p = np.maximum(np.asarray(probability, dtype=np.float64), tol.probability)
    return np.maximum(-np.log(p), np.finfo(np.float64).eps)


def dihedral_cost(
    vertices: np.ndarray,
    faces: np.ndarray,
    adjacency: np.ndarray,
    shared_edges: np.ndarray,
    tol: Tolerances = TOL,
) -> np.ndarray:
    """CGAL's per-edge smoothness term before lambda: ``-log(max(c, 5e-6))``.

    ``c = theta / pi`` for a concave edge and ``0.08 theta / pi`` for a convex
    one, ``theta`` the angle between the two face normals (0 for a flat edge,
    where cutting is dearest).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    adjacency : (E, 2) int64
      Face pairs; ``shared_edges`` (E, 2) their shared vertex pair.

    Returns
    -------
    cost : (E,) float64, >= 0
    """
    f0, f1 = adjacency[:, 0], adjacency[:, 1]
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    cos = np.clip(np.einsum("ij,ij->i", n[f0], n[f1]), -1.0, 1.0)
    theta = np.arccos(cos)
    # the vertex of f1 off the shared edge lies in front of f0: a valley (concave)
    other = faces[f1].sum(axis=1) - shared_edges.sum(axis=1)
    concave = np.einsum("ij,ij->i", n[f0], vertices[other] - vertices[shared_edges[:, 0]]) > 0
    c = theta / math.pi * np.where(concave, 1.0, CONVEX_FACTOR)
    return -np.log(np.maximum(c, tol.angle))


def alpha_expansion(
    unary: np.ndarray,
    edges: np.ndarray,
    edge_weights: np.ndarray,
    init_labels: np.ndarray,
    tol: Tolerances = TOL,
) -> np.ndarray:
    """Potts-model alpha-expansion graph cut (:func:`planner.graph_cut.alpha_expansion`).

    Runs at most ``tol.expansion_sweeps`` sweeps over the labels (-1: until a
    sweep lowers nothing) to lower
    ``sum_i unary[i, l_i] + sum_(i,j) w_ij [l_i != l_j]``.

    Parameters
    ----------
    unary : (F, k) float64
    edges : (E, 2) int64, ``edges[:, 0] < edges[:, 1]``
    edge_weights : (E,) float64, >= 0
    init_labels : (F,) int

    Returns
    -------
    labels : (F,) int64
    """
    return graph_cut.alpha_expansion(unary, edges, edge_weights, init_labels,
                                     sweeps=tol.expansion_sweeps)


@dataclass(frozen=True)
class FaceClusters:
    """The coarse level of :func:`alpha_expansion_two_level`, from the mesh alone."""

    cluster: np.ndarray  # (F,) cluster of each face
    member: object  # (C, F) scipy.sparse CSR: member[c, i] = 1 if face i is in cluster c
    edges: np.ndarray  # (C', 2) cluster pairs that share face edges
    edge_of: np.ndarray  # (E_cut,) the cluster edge of each face edge in ``cut``
    cut: np.ndarray  # (E,) bool, face edges between two clusters
    step: object  # (F, F) scipy.sparse CSR float32, the face graph


def face_clusters(
    edges: np.ndarray,
    *,
    centroid: np.ndarray,
    area: np.ndarray,
    merge_cost: np.ndarray,
    tol: Tolerances = TOL,
) -> FaceClusters:
    """Crease-respecting face clusters for :func:`alpha_expansion_two_level`.

    Voxel cells of side ``sqrt(area / coarse_clusters)``, split into connected
    pieces over edges with ``merge_cost >= coarse_merge_cost`` only. Needs no
    SDF, so it can be computed while the rays are cast.

    Parameters
    ----------
    edges : (E, 2) int64, ``edges[:, 0] < edges[:, 1]``
    centroid : (F, 3) float64
      Face centroids, metres.
    area : (F,) float64
      Face areas, m^2.
    merge_cost : (E,) float64
      Dihedral cost of each edge before lambda (:func:`dihedral_cost`).
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f = len(centroid)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    h = math.sqrt(max(float(np.sum(area)), 1e-300) / tol.coarse_clusters)
    cell = np.floor((centroid - centroid.min(axis=0)) / h).astype(np.int64)
    dims = cell.max(axis=0) + 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    join = (key[e[:, 0]] == key[e[:, 1]]) & (merge_cost >= tol.coarse_merge_cost)
    ej = e[join]
    graph = sp.coo_matrix((np.ones(len(ej)), (ej[:, 0], ej[:, 1])), shape=(f, f))
    n_cl, cluster = connected_components(graph, directed=False)
    member = sp.csr_matrix((np.ones(f), (cluster, np.arange(f))), shape=(n_cl, f))
    ca, cb = cluster[e[:, 0]], cluster[e[:, 1]]
    cut = ca != cb
    pair = np.minimum(ca[cut], cb[cut]) * n_cl + np.maximum(ca[cut], cb[cut])
    pair_u, inv = np.unique(pair, return_inverse=True)
    step = sp.csr_matrix(
        (np.ones(2 * len(e), dtype=np.float32), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
        shape=(f, f),
    )
    return FaceClusters(
        cluster=cluster,
        member=member,
        edges=np.column_stack([pair_u // n_cl, pair_u % n_cl]),
        edge_of=inv.ravel(),
        cut=cut,
        step=step,
    )


def alpha_expansion_two_level(
    unary: np.ndarray,
    edges: np.ndarray,
    edge_weights: np.ndarray,
    *,
    clusters: FaceClusters | None = None,
    centroid: np.ndarray | None = None,
    area: np.ndarray | None = None,
    merge_cost: np.ndarray | None = None,
    tol: Tolerances = TOL,
) -> np.ndarray:
    """Potts alpha expansion on face clusters, then on a band of faces around their cut.

    The default mode's energy is area- and length-weighted, so a coarser
    partition of the surface carries the same energy: a labelling constant on
    clusters has exactly the energy of the cluster graph (summed data costs,
    summed weights of the edges between clusters). Clusters come from
    :func:`face_clusters` (creases stay cluster borders). The converged
    expansion on the clusters, started from each cluster's cheapest label, is
    carried to the faces; then the faces within ``band_rings`` rings of a
    label change are optimised again (converged) with the faces outside
    the band held fixed, their edges into the band turned into data costs.
    While the refinement changes a face at the band's edge, the band is
    doubled and refined again (``band_rounds``).

    Parameters
    ----------
    unary : (F, k) float64
      Data cost per face and label.
    edges : (E, 2) int64, ``edges[:, 0] < edges[:, 1]``
    edge_weights : (E,) float64, >= 0
      Potts cost of cutting each edge.
    clusters : FaceClusters, optional
      :func:`face_clusters` of these edges, if computed before; otherwise it
      is computed from ``centroid``, ``area`` and ``merge_cost``.

    Returns
    -------
    labels : (F,) int64
      Never of higher energy than the cluster-level labelling; it is a local
      minimum of every expansion move restricted to the final band.
    """
    f, k = unary.shape
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(edge_weights, dtype=np.float64)
    if k == 1:
        return np.zeros(f, dtype=np.int64)
    if len(e) == 0 or not np.any(w > 0):
        return np.argmin(unary, axis=1).astype(np.int64)
    if clusters is None:
        clusters = face_clusters(e, centroid=centroid, area=area, merge_cost=merge_cost, tol=tol)

    c_unary = np.asarray(clusters.member @ unary)
    c_w = np.bincount(clusters.edge_of, w[clusters.cut], len(clusters.edges))
    c_lab = alpha_expansion(c_unary, clusters.edges, c_w, np.argmin(c_unary, axis=1), tol)
    labels = c_lab[clusters.cluster]
    log.debug("two-level graph cut: %d faces in %d clusters", f, len(c_unary))

    step = clusters.step
    rows = np.arange(k)
    rings = tol.band_rings
    for _ in range(max(1, tol.band_rounds)):
        band = np.zeros(f, dtype=bool)
        change = labels[e[:, 0]] != labels[e[:, 1]]
        band[e[change].ravel()] = True
        if not np.any(band):
            break
        for _ in range(rings):
            band |= (step @ band.astype(np.float32)) > 0
        idx = np.flatnonzero(band)
        local = np.full(f, -1, dtype=np.int64)
        local[idx] = np.arange(len(idx))
        ia, ib = band[e[:, 0]], band[e[:, 1]]
        b_unary = unary[idx].copy()
        # an edge from a band face to a fixed face costs its weight unless the labels agree
        for inside, outside, m in ((0, 1, ia & ~ib), (1, 0, ib & ~ia)):
            fi, fo, wm = local[e[m, inside]], labels[e[m, outside]], w[m]
            for lab in rows:
                b_unary[:, lab] += np.bincount(fi, wm * (fo != lab), len(idx))
        both = ia & ib
        b_lab = alpha_expansion(b_unary, local[e[both]], w[both], labels[idx], tol)
        rim = band & ((step @ (~band).astype(np.float32)) > 0)
        moved_rim = np.any(b_lab[local[np.flatnonzero(rim)]] != labels[rim])
        labels[idx] = b_lab
        if not moved_rim:
            break
        rings *= 2
    return labels


def connected_segments(
    labels: np.ndarray,
    adjacency: np.ndarray,
    order_values: np.ndarray,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Connected components of equal label, numbered by increasing mean of ``order_values``.

    Parameters
    ----------
    labels : (F,) int
    adjacency : (E, 2) int
      Face pairs sharing an edge.
    order_values : (F,) float64
      Segments are sorted by their (``weights``-weighted) mean of these.

    Returns
    -------
    segment : (F,) int64
    n_segments : int
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(labels)
    a = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
    same = a[labels[a[:, 0]] == labels[a[:, 1]]]
    g = sp.coo_matrix((np.ones(len(same)), (same[:, 0], same[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(g, directed=False)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    wsum = np.bincount(comp, w, n_comp)
    plain = np.bincount(comp, order_values, n_comp) / np.bincount(comp, minlength=n_comp)
    # components of zero-area faces only fall back to the plain mean
    mean = np.where(
        wsum > 0, np.bincount(comp, w * order_values, n_comp) / np.where(wsum > 0, wsum, 1.0), plain
    )
    # ties broken by the first face of the component, like CGAL's traversal order
    first = np.full(n_comp, n)
    np.minimum.at(first, comp, np.arange(n))
    order = np.lexsort((first, mean))
    rank = np.empty(n_comp, dtype=np.int64)
    rank[order] = np.arange(n_comp)
    return rank[comp], int(n_comp)


def merged_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces re-indexed so that vertices with identical coordinates are one vertex.

    Keeps face order and count and indexes into the same ``vertices`` (the
    first of each group of equal vertices), so that STL-like vertex soups get
    their face adjacency.
    """
    # a stable lexicographic sort puts equal vertices together, lowest index first
    order = np.lexsort(np.asarray(vertices).T[::-1])
    sv = vertices[order]
    start = np.r_[True, np.any(sv[1:] != sv[:-1], axis=1)]
    rep = np.empty(len(vertices), dtype=np.int64)
    rep[order] = order[start][np.cumsum(start) - 1]
    return rep[faces]


def refine(vertices: np.ndarray, faces: np.ndarray, min_faces: int, max_levels: int = 3):
    """Subdivide every triangle into 4 (shared edge midpoints) until ``F >= min_faces``.

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64
      Refined mesh; the geometry is unchanged and stays watertight if it was.
    parent : (F',) int64
      Input face of each refined face.
    """
    import trimesh.remesh

    v, f = vertices, faces
    parent = np.arange(len(f))
    for _ in range(max_levels):
        if len(f) >= min_faces:
            break
        v, f, index = trimesh.remesh.subdivide(v, f, return_index=True)
        child_parent = np.empty(len(f), dtype=np.int64)
        for src, new in index.items():
            child_parent[np.asarray(new)] = src
        parent = parent[child_parent]
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64), parent


@dataclass(frozen=True)
class _MeshTerms:
    """What the segmentation needs of the mesh itself, apart from its SDF."""

    adjacency: np.ndarray  # (E, 2) face pairs sharing an edge
    dihedral: np.ndarray  # (E,) dihedral_cost
    windows: sdf_mod.RingWindows | None = None  # CGAL's smoothing windows, CGAL mode only
    # the weighted mode's
    centroid: np.ndarray | None = None  # (F, 3)
    area: np.ndarray | None = None  # (F,)
    edge_length: np.ndarray | None = None  # (E,)
    centroid_distance: np.ndarray | None = None  # (E,)
    clusters: FaceClusters | None = None  # the two-level cut's (coarse_min_faces or more)


def _mesh_terms(vertices, faces, *, weighted: bool) -> _MeshTerms:
    adjacency, shared = sdf_mod.face_adjacency(faces, return_edges=True)
    dihedral = dihedral_cost(vertices, faces, adjacency, shared)
    if not weighted:
        return _MeshTerms(adjacency, dihedral, windows=sdf_mod.ring_windows(len(faces), adjacency))
    tri = vertices[faces]
    centroid = tri.mean(axis=1)
    length = np.linalg.norm(vertices[shared[:, 0]] - vertices[shared[:, 1]], axis=1)
    dist = np.linalg.norm(centroid[adjacency[:, 0]] - centroid[adjacency[:, 1]], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    clusters = None
    if len(faces) >= TOL.coarse_min_faces:
        clusters = face_clusters(adjacency, centroid=centroid, area=area, merge_cost=dihedral)
    return _MeshTerms(adjacency, dihedral, centroid=centroid, area=area, edge_length=length,
                      centroid_distance=dist, clusters=clusters)


# ----------------------------------------------------------------------------
# pipeline
# ----------------------------------------------------------------------------


def segment_mesh(
    vertices, faces, params: SegmentationParams = SegmentationParams()
) -> Segmentation:
    """Segment a triangle mesh into parts from its SDF (see the module docstring).

    Parameters
    ----------
    vertices : (V, 3) float
      Metres.
    faces : (F, 3) int
      Triangles with outward winding. Open meshes, holes, non-manifold edges
      and degenerate faces are accepted: rays that escape count as missing and
      are filled from neighbours; non-manifold edges do not join segments.
    params : SegmentationParams

    Returns
    -------
    Segmentation
      Per input face. Raises ``ValueError`` for empty or malformed arrays and
      when no ray hits the inside of the surface anywhere.
    """
    from threadpoolctl import threadpool_limits

    # The BLAS calls here are on short vectors: OpenBLAS's worker threads only
    # cost time, and on a busy machine their spinning made the CG diffusion and
    # the mixture 10-20x slower. Ray casting keeps its own two threads.
    with threadpool_limits(limits=1, user_api="blas"):
        return _segment_mesh(vertices, faces, params)


def _segment_mesh(vertices, faces, params: SegmentationParams) -> Segmentation:
    """:func:`segment_mesh` without the thread limit."""
    t_start = time.perf_counter()
    times: dict[str, float] = {}
    v_in, f_in = sdf_mod.check_mesh(vertices, faces)
    fm_in = merged_faces(v_in, f_in)
    cgal = params.cgal_compatible

    t = time.perf_counter()
    if cgal:
        v, f, parent = v_in, fm_in, None
    else:
        v, f, parent = refine(v_in, fm_in, params.min_faces)
        if len(f) == len(f_in):
            parent = None
    times["refine"] = time.perf_counter() - t

    # the mesh's own terms do not need the SDF: computed while the rays are cast
    t = time.perf_counter()
    terms: list[_MeshTerms] = []

    def meanwhile():
        terms.append(_mesh_terms(v, f, weighted=not cgal))
        if not cgal:  # a process's first import of it takes ~0.5 s: overlap it too
            import sklearn.mixture  # noqa: F401

    raw = sdf_mod.compute_sdf(
        v, f, rays=params.rays, cone_angle=params.cone_angle, workers=params.workers,
        meanwhile=meanwhile,
    )
    times["sdf"] = time.perf_counter() - t
    (m,) = terms
    adjacency, area, edge_len = m.adjacency, m.area, m.edge_length

    t = time.perf_counter()
    if cgal:  # CGAL's weights ignore areas and lengths
        total_area = 0.0
        smoothed, normalized = sdf_mod.postprocess_sdf(raw, adjacency, windows=m.windows)
    else:
        total_area = float(area.sum())
        filled = sdf_mod.fill_missing(raw, adjacency)
        sigma = params.smoothing_scale * math.sqrt(total_area)
        smoothed = sdf_mod.diffuse(
            filled,
            adjacency,
            area=area,
            edge_length=edge_len,
            centroid_distance=m.centroid_distance,
            sigma=sigma,
        )
        normalized = sdf_mod.linear_normalize(smoothed)
    times["postprocess"] = time.perf_counter() - t

    t = time.perf_counter()
    logn = log_normalize(normalized)
    if cgal:
        proba, init = em_cgal(logn, min(params.clusters, len(np.unique(logn))))
    else:
        proba, _ = fit_mixture(logn, params.clusters, seed=params.seed, sample_weights=area)
        init = np.argmax(proba, axis=1)
    unary = data_cost(proba)
    times["soft_clustering"] = time.perf_counter() - t

    t = time.perf_counter()
    lam = max(0.0, params.smoothing) * LAMBDA_MULTIPLIER
    pair_w = lam * m.dihedral
    if not cgal:
        ref_area = total_area / params.reference_faces
        # mean edge length of a mesh of reference_faces equilateral triangles
        ref_len = math.sqrt(4.0 * ref_area / math.sqrt(3.0))
        unary = unary * (area / ref_area)[:, None]
        pair_w = pair_w * (edge_len / ref_len)
    if cgal:
        labels = alpha_expansion_cgal(unary, adjacency, pair_w, init)
    elif m.clusters is not None:
        labels = alpha_expansion_two_level(unary, adjacency, pair_w, clusters=m.clusters)
    else:
        labels = alpha_expansion(unary, adjacency, pair_w, init)
    times["graph_cut"] = time.perf_counter() - t

    t = time.perf_counter()
    if parent is not None:
        # back to the input faces: midpoint subdivision makes a face's children
        # equal in area, so a plain majority vote and plain means are area-weighted
        n_in = len(f_in)
        k = proba.shape[1]
        votes = np.bincount(parent * k + labels, minlength=n_in * k).reshape(n_in, k)
        labels = np.argmax(votes, axis=1)
        cnt = np.bincount(parent, minlength=n_in)
        smoothed = np.bincount(parent, smoothed, n_in) / cnt
        normalized = np.bincount(parent, normalized, n_in) / cnt
        has = ~np.isnan(raw)
        raw_cnt = np.bincount(parent[has], minlength=n_in)
        raw_sum = np.bincount(parent[has], raw[has], n_in)
        raw = np.where(raw_cnt > 0, raw_sum / np.maximum(raw_cnt, 1), np.nan)
        adjacency = sdf_mod.face_adjacency(fm_in)
        tri = v_in[fm_in]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    segment, n_segments = connected_segments(
        labels, adjacency, normalized, weights=None if cgal else area
    )
    times["segments"] = time.perf_counter() - t
    times["total"] = time.perf_counter() - t_start
    log.info(
        "segmented %d faces into %d segments in %.3f s (%s mode)",
        len(f_in),
        n_segments,
        times["total"],
        "CGAL-compatible" if cgal else "weighted",
    )
    return Segmentation(
        sdf=smoothed,
        sdf_raw=raw,
        sdf_normalized=normalized,
        segment=segment,
        n_segments=n_segments,
        params=params,
        time_s=times,
        cluster=labels.astype(np.int64),
    )
