"""Perception for the online phase: from one depth camera's point cloud to object parts.

Pipeline (paper, section III-B and IV-B; the paper uses PCL's LCCP):

1. :func:`clean_cloud` drops non-finite (and absurdly far) points and
   voxel-downsamples, so the cost of everything after it is bounded whatever
   the sensor delivers.
2. :func:`fit_plane` finds the support surface by RANSAC (batched hypotheses,
   least-squares refinement); points on or below it are removed.
3. :func:`euclidean_clusters` splits the rest into objects: connected
   components of the graph joining points closer than a radius.
4. :func:`convexity_segments` partitions an object into locally convex
   connected patches bounded by concavities, after Stein et al.'s LCCP:
   the object is over-segmented into voxel-seeded patches ("supervoxels"),
   adjacent patches are joined when their connection is convex
   (``(n_i - n_j) . (c_i - c_j) > 0``) or nearly flat, and components of the
   convex-connection graph become segments. A single depth view often sees no
   concavity where a thin part meets a flat one (a hammer lying flat: handle and
   head tops are level), so segments are also cut where their cross-section
   width jumps along their long axis.
5. :func:`fit_primitive` fits a cylinder, box and sphere to each segment and
   keeps the one that explains it best, with its size and axes.

Open3D would provide steps 2-3, but its wheel for CPython 3.11 is 400 MB and
pulls in dash, flask and ipywidgets; scipy's ``cKDTree`` and
``scipy.sparse.csgraph`` do the neighbourhood work here instead.

Frames: every point is in the robot's (sensor's world) frame, metres.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

PRIMITIVE_KINDS = ("cylinder", "box", "sphere")
"""Primitive types a segment can be fitted with."""


@dataclass(frozen=True)
class PerceptionParams:
    """Lengths (metres) and counts that steer perception, gathered in one place."""

    max_points: int = 5_000_000
    """Clouds larger than this are refused (a clear error, not minutes of work)."""
    voxel: float = 0.003
    """Voxel edge of the downsampling grid applied to every cloud."""
    max_coordinate: float = 1000.0
    """Points with a coordinate larger than this (metres, in magnitude) are dropped like
    non-finite ones: no depth sensor returns them, and beyond it the voxel grid's
    cells, packed into one int64, would overflow."""
    plane_threshold: float = 0.006
    """Largest distance of a point from the support plane to count as on it."""
    plane_iterations: int = 200
    """RANSAC hypotheses for the support plane (evaluated as one batch)."""
    plane_sample: int = 3000
    """Points used to score hypotheses (the winner is refit on all inliers)."""
    min_plane_fraction: float = 0.2
    """The support plane must hold at least this fraction of the cloud."""
    above_plane: float = 0.004
    """Points less than this above the plane are treated as the plane."""
    cluster_radius: float = 0.012
    """Points closer than this belong to the same object."""
    min_object_points: int = 60
    """Clusters with fewer points are noise."""
    max_object_size: float = 0.8
    """Clusters wider than this are not tabletop objects (walls, the robot)."""
    normal_neighbours: int = 12
    """Neighbours of a point used to estimate its normal."""
    supervoxel: float = 0.012
    """Edge of the seed grid of the convexity patches."""
    concavity_tolerance_deg: float = 12.0
    """Connections whose normals differ less than this count as convex (flat)."""
    sanity_angle_deg: float = 60.0
    """LCCP's sanity criterion: a convex connection whose centre offset is within
    this angle of the patches' intersection line is singular and does not join."""
    patch_adjacency: float = 1.5
    """Patches join only if their centroids are closer than this many voxel edges."""
    min_segment_points: int = 40
    """Segments with fewer points are merged into their largest neighbour."""
    width_slice: float = 0.01
    """Slice length along a segment's long axis for the cross-section split."""
    width_jump: float = 1.8
    """A cross-section width this many times the neighbouring one starts a new segment."""
    min_split_length: float = 0.03
    """Both pieces of a cross-section split must be at least this long."""
    cylinder_fit: float = 0.08
    """A segment is cylinder-like (and may have parts split off it) if its trimmed
    cylinder fit's RMS residual is below this fraction of the radius."""
    residual_split: float = 0.008
    """Points farther than this outside a segment's trimmed cylinder fit (and four
    times its RMS residual) are split off as their own segment (a mug's handle)."""


PARAMS = PerceptionParams()


CLOUD_ERRORS = ("empty", "too_many_points", "no_support", "no_object")
"""The reasons a :class:`CloudError` gives."""


class CloudError(ValueError):
    """The cloud cannot be perceived; ``reason`` says why in one word.

    Reasons (:data:`CLOUD_ERRORS`): ``empty`` (no finite points within
    ``max_coordinate``), ``too_many_points``, ``no_support`` (no plane holds
    enough of the cloud), ``no_object`` (nothing above the plane).
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Plane:
    """Support plane ``normal . p + offset = 0``; ``normal`` (3,) unit, pointing up
    (towards the side the objects and the sensor are on)."""

    normal: np.ndarray
    offset: float
    inlier_fraction: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed height of ``points`` (N, 3) above the plane, metres."""
        return points @ self.normal + self.offset


@dataclass(frozen=True)
class Primitive:
    """A geometric primitive fitted to a segment.

    Attributes:
        kind: one of :data:`PRIMITIVE_KINDS`.
        center: (3,) float64, robot frame, metres.
        axes: (3, 3) float64, columns are the primitive's axes in the robot frame;
            column 0 is the cylinder axis / the box's longest edge.
        size: (3,) float64 metres: box edge lengths along the axes; cylinder
            ``(length, 2 r, 2 r)``; sphere ``(2 r, 2 r, 2 r)``.
        residual: RMS distance of the points from the fitted surface, metres.
    """

    kind: str
    center: np.ndarray
    axes: np.ndarray
    size: np.ndarray
    residual: float

    def to_json_dict(self) -> dict:
        return {"kind": self.kind, "center": self.center.tolist(),
                "axes": self.axes.T.tolist(), "size": self.size.tolist(),
                "residual": float(self.residual)}


@dataclass(frozen=True)
class PerceivedObject:
    """One object cluster with its convexity segments.

    Attributes:
        points: (N, 3) float64, robot frame, metres.
        normals: (N, 3) float64 unit, oriented towards the viewpoint.
        segment: (N,) int64 segment index of each point, 0..n_segments-1.
        primitives: one :class:`Primitive` per segment.
    """

    points: np.ndarray
    normals: np.ndarray
    segment: np.ndarray
    primitives: tuple[Primitive, ...]

    @property
    def n_segments(self) -> int:
        return len(self.primitives)


@dataclass(frozen=True)
class Scene:
    """What :func:`perceive` found: the support plane, the objects, and the points
    that are not on the plane (``scene_points``, for collision checks)."""

    plane: Plane
    objects: tuple[PerceivedObject, ...]
    scene_points: np.ndarray
    n_input: int
    n_finite: int
    n_used: int


# -- cleaning -----------------------------------------------------------------------------


def voxel_index(points: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel of each point: ``(inverse (N,) int64 into the occupied voxels, voxel
    coordinates (M, 3) int64)``, voxels in lexicographic order.

    The three cell indices are packed into one int64 so that ``np.unique`` sorts
    plain integers (``unique(axis=0)`` is ten times slower).
    """
    cell = np.floor(points / size).astype(np.int64)
    lo = cell.min(axis=0)
    cell -= lo
    span = cell.max(axis=0) + 1
    code = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    uniq, inv = np.unique(code, return_inverse=True)
    keys = np.column_stack([uniq // (span[1] * span[2]), (uniq // span[2]) % span[1],
                            uniq % span[2]])
    return inv.reshape(-1), keys + lo


def clean_cloud(points: np.ndarray, normals: np.ndarray | None = None, *,
                params: PerceptionParams = PARAMS) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Drop non-finite points and points beyond ``params.max_coordinate``, and
    voxel-downsample (one point per occupied voxel: the mean).

    Args:
        points: (N, 3) float, metres.
        normals: optional (N, 3) float, averaged and renormalised per voxel.

    Returns:
        ``(points (M, 3) float64, normals (M, 3) or None, n_finite)``.

    Raises:
        CloudError: ``empty`` or ``too_many_points``; ValueError on a wrong shape.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or (p.size and p.shape[1] != 3):
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if len(p) > params.max_points:
        raise CloudError("too_many_points", f"{len(p)} points exceed the limit of "
                         f"{params.max_points}; downsample the cloud first")
    n = None if normals is None else np.asarray(normals, dtype=np.float64)
    if n is not None and n.shape != p.shape:
        raise ValueError(f"normals must have the shape of points {p.shape}, got {n.shape}")
    ok = (np.abs(p) <= params.max_coordinate).all(axis=1)  # False for NaN and inf too
    if n is not None:
        ok &= np.isfinite(n).all(axis=1)
    p = p[ok]
    n = None if n is None else n[ok]
    if len(p) == 0:
        raise CloudError("empty", "the cloud has no finite points within "
                         f"{params.max_coordinate:g} m of the origin")
    inv, _ = voxel_index(p, params.voxel)
    counts = np.bincount(inv)
    out = np.zeros((len(counts), 3))
    np.add.at(out, inv, p)
    out /= counts[:, None]
    if n is not None:
        nn = np.zeros((len(counts), 3))
        np.add.at(nn, inv, n)
        norm = np.linalg.norm(nn, axis=1, keepdims=True)
        n = np.where(norm > 0, nn / np.maximum(norm, 1e-12), 0.0)
    return out, n, int(ok.sum())


# -- support plane ------------------------------------------------------------------------


def fit_plane(points: np.ndarray, *, seed: int | np.random.Generator = 0,
              up_hint: np.ndarray | None = None,
              params: PerceptionParams = PARAMS) -> Plane:
    """RANSAC plane with the most inliers, refined by least squares on its inliers.

    Args:
        points: (N, 3) float64, metres.
        seed: seed or generator for the hypotheses.
        up_hint: (3,) direction the normal should point along (default: towards
            the side with fewer points far from the plane, i.e. the objects).

    Raises:
        CloudError: ``no_support`` if fewer than ``min_plane_fraction`` of the
            points lie on the best plane.
    """
    rng = np.random.default_rng(seed)
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        raise CloudError("no_support", f"{len(p)} points cannot hold a support plane")
    sample = p[rng.choice(len(p), size=min(len(p), params.plane_sample), replace=False)]
    tri = p[rng.integers(0, len(p), size=(params.plane_iterations, 3))]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(nrm, axis=1)
    good = length > 1e-9
    nrm = nrm[good] / length[good, None]
    off = -np.einsum("ij,ij->i", nrm, tri[good, 0])
    if len(nrm) == 0:
        raise CloudError("no_support", "the points are collinear: no plane")
    dist = np.abs(sample @ nrm.T + off)  # (S, H)
    best = int(np.argmax((dist < params.plane_threshold).sum(axis=0)))
    inl = np.abs(p @ nrm[best] + off[best]) < params.plane_threshold
    for _ in range(2):  # least-squares refit, then re-select inliers
        q = p[inl]
        c = q.mean(axis=0)
        _, _, vt = np.linalg.svd(q - c, full_matrices=False)
        normal = vt[2]
        offset = -normal @ c
        inl = np.abs(p @ normal + offset) < params.plane_threshold
    frac = float(inl.mean())
    if frac < params.min_plane_fraction:
        raise CloudError("no_support", f"no support plane: the best plane holds only "
                         f"{100 * frac:.0f}% of the points")
    if up_hint is not None:
        flip = float(np.dot(normal, up_hint)) < 0
    else:
        h = p[~inl] @ normal + offset
        flip = bool(len(h)) and np.median(h) < 0
    if flip:
        normal, offset = -normal, -offset
    return Plane(normal=normal, offset=float(offset), inlier_fraction=frac)


# -- clustering ---------------------------------------------------------------------------


def euclidean_clusters(points: np.ndarray, *, radius: float,
                       min_points: int = 1) -> np.ndarray:
    """Connected components of the graph joining points closer than ``radius``.

    Args:
        points: (N, 3) float64.

    Returns:
        (N,) int64 labels: clusters by decreasing size 0, 1, ...; points in
        clusters smaller than ``min_points`` get -1.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    labels = rank[comp].astype(np.int64)
    labels[sizes[comp] < min_points] = -1
    return labels


# -- normals ------------------------------------------------------------------------------


def estimate_normals(points: np.ndarray, *, k: int = 12,
                     viewpoint: np.ndarray | None = None) -> np.ndarray:
    """PCA normals of the ``k`` nearest neighbours, oriented towards ``viewpoint``.

    Args:
        points: (N, 3) float64.
        viewpoint: (3,) the sensor position; default: away from the centroid
            (right for a convex view, which is what one camera sees of most objects).

    Returns:
        (N, 3) float64 unit normals.
    """
    from scipy.spatial import cKDTree

    n = len(points)
    k = int(min(k, n))
    if k < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx]  # (N, k, 3)
    d = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", d, d)
    _, vec = np.linalg.eigh(cov)
    normals = vec[:, :, 0]
    ref = (viewpoint - points) if viewpoint is not None else (points - points.mean(axis=0))
    flip = np.einsum("ij,ij->i", normals, ref) < 0
    normals[flip] *= -1
    return normals


# -- convexity segmentation ---------------------------------------------------------------


_FORWARD = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                     if (i, j, k) > (0, 0, 0)], dtype=np.int64)
"""The 13 forward offsets of the 26-neighbourhood (each adjacency is found once)."""


_DIRECTIONS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                        if (i, j, k) != (0, 0, 0)], dtype=np.float64)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)
"""26 directions that bin normals, so that one patch never mixes two faces of an edge."""


def _patches(points: np.ndarray, normals: np.ndarray,
             size: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel-seeded patches split by normal direction (a cheap stand-in for VCCS).

    Returns ``(patch (N,) int64 of each point, (E, 2) adjacent patch pairs)``:
    patches are adjacent when their voxels are (the same or) 26-neighbours.
    """
    cell_of, keys = voxel_index(points - points.min(axis=0), size)
    nbin = np.argmax(normals @ _DIRECTIONS.T, axis=1)
    code = cell_of * len(_DIRECTIONS) + nbin
    pcode, patch = np.unique(code, return_inverse=True)
    patch = patch.reshape(-1)
    pcell = pcode // len(_DIRECTIONS)  # cell of each patch (sorted)
    n_cells = len(keys)
    # slots[c, k]: k-th patch of cell c
    start = np.searchsorted(pcell, np.arange(n_cells))
    count = np.bincount(pcell, minlength=n_cells)
    kmax = int(count.max())
    slots = np.full((n_cells, kmax), -1, dtype=np.int64)
    rank = np.arange(len(pcell)) - start[pcell]
    slots[pcell, rank] = np.arange(len(pcell))
    # adjacent cells (each pair once), plus each cell with itself
    span = keys.max(axis=0) + 3
    ccode = ((keys[:, 0] + 1) * span[1] + keys[:, 1] + 1) * span[2] + keys[:, 2] + 1
    order = np.argsort(ccode)
    sorted_code = ccode[order]
    cell_pairs = [np.column_stack([np.arange(n_cells), np.arange(n_cells)])]
    for off in _FORWARD:
        nb = keys + off
        c = ((nb[:, 0] + 1) * span[1] + nb[:, 1] + 1) * span[2] + nb[:, 2] + 1
        pos = np.clip(np.searchsorted(sorted_code, c), 0, n_cells - 1)
        hit = sorted_code[pos] == c
        cell_pairs.append(np.column_stack([np.flatnonzero(hit), order[pos[hit]]]))
    cp = np.concatenate(cell_pairs)
    edges = []
    for i in range(kmax):
        for j in range(kmax):
            a, b = slots[cp[:, 0], i], slots[cp[:, 1], j]
            ok = (a >= 0) & (b >= 0)
            same = cp[:, 0] == cp[:, 1]
            ok &= ~same | (a < b)
            edges.append(np.column_stack([a[ok], b[ok]]))
    return patch, np.concatenate(edges)


def _merge_small(labels: np.ndarray, edges: np.ndarray, weight: np.ndarray,
                 min_size: float) -> np.ndarray:
    """Merge components lighter than ``min_size`` into their most connected neighbour."""
    labels = labels.copy()
    for _ in range(10):
        mass = np.bincount(labels, weights=weight)
        small = mass < min_size
        if not small.any():
            break
        a, b = labels[edges[:, 0]], labels[edges[:, 1]]
        cross = a != b
        a, b = a[cross], b[cross]
        a, b = np.concatenate([a, b]), np.concatenate([b, a])
        keep = small[a]
        a, b = a[keep], b[keep]
        if len(a) == 0:
            break
        # most shared connections, then the heavier neighbour
        pair, count = np.unique(np.column_stack([a, b]), axis=0, return_counts=True)
        score = count * 1e6 + mass[pair[:, 1]]
        order = np.lexsort((-score, pair[:, 0]))
        pair = pair[order]
        first = np.r_[True, pair[1:, 0] != pair[:-1, 0]]
        target = np.arange(len(mass))
        target[pair[first, 0]] = pair[first, 1]
        # do not let two small components swap into each other
        mutual = target[target] == np.arange(len(mass))
        mutual &= target != np.arange(len(mass))
        keep_self = mutual & (mass < mass[target])
        target[mutual & ~keep_self] = np.arange(len(mass))[mutual & ~keep_self]
        labels = target[labels]
    _, labels = np.unique(labels, return_inverse=True)
    return labels.reshape(-1)


def _width_split(points: np.ndarray, params: PerceptionParams) -> np.ndarray | None:
    """Cut a segment where its cross-section width jumps along its long axis.

    Returns (N,) bool (the far side of the cut) or None when there is no jump.
    """
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    s = (points - c) @ vt[0]
    lo, hi = np.percentile(s, [1, 99])
    if hi - lo < 2 * params.min_split_length:
        return None
    nb = int(np.ceil((hi - lo) / params.width_slice))
    b = np.clip(((s - lo) / params.width_slice).astype(np.int64), 0, nb - 1)
    perp = points - c - np.outer(s, vt[0])
    w_dir = perp @ vt[1]
    wmin = np.full(nb, np.inf)
    wmax = np.full(nb, -np.inf)
    np.minimum.at(wmin, b, w_dir)
    np.maximum.at(wmax, b, w_dir)
    count = np.bincount(b, minlength=nb)
    width = np.where(count >= 3, wmax - wmin, np.nan)
    # fill empty slices so a gap does not look like a jump
    ok = np.isfinite(width)
    if ok.sum() < 4:
        return None
    width = np.interp(np.arange(nb), np.flatnonzero(ok), width[ok])
    width = np.maximum(width, 3 * params.voxel)
    min_slices = int(np.ceil(params.min_split_length / params.width_slice))
    best, best_k = 0.0, -1
    for k in range(min_slices, nb - min_slices + 1):
        left = np.median(width[max(0, k - min_slices):k])
        right = np.median(width[k:k + min_slices])
        ratio = max(left, right) / min(left, right)
        if ratio > best:
            best, best_k = ratio, k
    if best < params.width_jump:
        return None
    return b >= best_k


def convexity_segments(points: np.ndarray, normals: np.ndarray, *,
                       up: np.ndarray | None = None,
                       params: PerceptionParams = PARAMS) -> np.ndarray:
    """Partition an object into locally convex connected segments (LCCP-like).

    Args:
        points: (N, 3) float64, one object, metres.
        normals: (N, 3) float64 unit normals oriented towards the sensor.
        up: (3,) support-plane normal; also tried as a cylinder axis when
            splitting off parts that stick out of a segment's cylinder.

    Returns:
        (N,) int64 segment index, 0..S-1, largest segment first.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    patch, edges = _patches(points, normals, params.supervoxel)
    m = int(patch.max()) + 1
    count = np.bincount(patch, minlength=m).astype(np.float64)
    cen = np.stack([np.bincount(patch, weights=points[:, i], minlength=m) for i in range(3)],
                   axis=1) / count[:, None]
    nsum = np.stack([np.bincount(patch, weights=normals[:, i], minlength=m) for i in range(3)],
                    axis=1)
    nrm = nsum / np.maximum(np.linalg.norm(nsum, axis=1, keepdims=True), 1e-12)
    a, b = edges[:, 0], edges[:, 1]
    d = cen[a] - cen[b]
    dist = np.linalg.norm(d, axis=1)
    d /= np.maximum(dist[:, None], 1e-12)
    convex = np.einsum("ij,ij->i", nrm[a] - nrm[b], d) > 0
    flat = np.einsum("ij,ij->i", nrm[a], nrm[b]) > np.cos(
        np.radians(params.concavity_tolerance_deg))
    # LCCP's sanity criterion: a convex-looking connection whose centre offset runs
    # along the intersection line of the two patch planes is a singular configuration
    # (patches side by side across an edge they do not share); treat it as concave.
    s = np.cross(nrm[a], nrm[b])
    s_len = np.linalg.norm(s, axis=1)
    along = np.abs(np.einsum("ij,ij->i", s, d)) / np.maximum(s_len, 1e-12)
    singular = (s_len > 1e-3) & (along > np.cos(np.radians(params.sanity_angle_deg)))
    near = dist < params.patch_adjacency * params.supervoxel
    join = near & (flat | (convex & ~singular))
    graph = coo_matrix((np.ones(int(join.sum())), (a[join], b[join])), shape=(m, m))
    _, comp = connected_components(graph, directed=False)
    comp = _merge_small(comp, edges, count, params.min_segment_points)
    seg = comp[patch]
    # split segments joined without a visible concavity: by a cylinder's outliers,
    # then by a jump of the cross-section width
    out = seg.copy()
    nxt = int(seg.max()) + 1
    for s in range(int(seg.max()) + 1):
        idx = np.flatnonzero(seg == s)
        if len(idx) < 2 * params.min_segment_points:
            continue
        far = _residual_split(points[idx], up, params)
        if far is not None:
            out[idx[far]] = nxt
            nxt += 1
            idx = idx[~far]
        far = _width_split(points[idx], params)
        if far is not None and params.min_segment_points <= far.sum() <= len(idx) - \
                params.min_segment_points:
            out[idx[far]] = nxt
            nxt += 1
    sizes = np.bincount(out)
    present = np.flatnonzero(sizes)
    order = present[np.argsort(-sizes[present], kind="stable")]
    rank = np.full(len(sizes), -1, dtype=np.int64)
    rank[order] = np.arange(len(order))
    return rank[out]


# -- primitives ---------------------------------------------------------------------------


def _circle_fit(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) circle fit: ``(centre (2,), radius)``."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    rhs = (xy ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    c = sol[:2]
    r2 = sol[2] + c @ c
    return c, float(np.sqrt(max(r2, 0.0)))


def _fit_box(p: np.ndarray) -> Primitive:
    """Minimum-volume oriented bounding box (trimesh) with edges sorted longest first."""
    import trimesh

    T_box_world, ext = None, None
    try:
        with np.errstate(divide="ignore", invalid="ignore"):  # degenerate sets: checked below
            T_box_world, ext = trimesh.bounds.oriented_bounds(p)
    except Exception:  # noqa: BLE001 - degenerate (planar, collinear) point sets
        pass
    if T_box_world is None or not (np.isfinite(T_box_world).all() and np.isfinite(ext).all()):
        T_box_world, ext = np.eye(4), np.ptp(p, axis=0)
        T_box_world[:3, 3] = -(p.min(axis=0) + p.max(axis=0)) / 2
    R = T_box_world[:3, :3].T
    centre = R @ (-T_box_world[:3, 3])
    order = np.argsort(-np.asarray(ext))
    R, ext = R[:, order], np.asarray(ext, dtype=np.float64)[order]
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1
    local = (p - centre) @ R
    q = np.abs(local) - ext / 2
    inside = np.minimum(np.max(q, axis=1), 0.0)
    d = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.abs(inside)
    return Primitive("box", centre, R, ext, float(np.sqrt(np.mean(d ** 2))))


def fit_primitive(points: np.ndarray) -> Primitive:
    """Fit a cylinder, a box and a sphere to ``points`` (N, 3) and keep the best.

    Each candidate is scored by the RMS distance of the points from its surface,
    relative to its size; a cylinder must also be round (its radius no more
    than the visible half-width times 1.5) and a sphere round in all
    directions. Partial views are fine: the circle and sphere fits are
    algebraic and use the visible arc.
    """
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    if len(p) < 4:
        return Primitive("box", c, np.eye(3), np.zeros(3), 0.0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    axes = vt.T.copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    local = (p - c) @ axes
    lo, hi = np.percentile(local, [2, 98], axis=0)
    ext = np.maximum(hi - lo, 1e-6)
    scale = float(ext.max())
    # box: the minimum-volume oriented box (PCA axes are arbitrary for a cube),
    # scored by the distance of the points to its nearest face
    box = _fit_box(p)
    box_res = box.residual
    # cylinder along the longest axis
    cen2, r = _circle_fit(local[:, 1:])
    cyl_d = np.abs(np.linalg.norm(local[:, 1:] - cen2, axis=1) - r)
    cyl_res = float(np.sqrt(np.mean(cyl_d ** 2)))
    cyl_center = c + axes @ np.array([(hi[0] + lo[0]) / 2, cen2[0], cen2[1]])
    cyl = Primitive("cylinder", cyl_center, axes, np.array([ext[0], 2 * r, 2 * r]), cyl_res)
    # sphere
    A = np.column_stack([2 * local, np.ones(len(local))])
    sol, *_ = np.linalg.lstsq(A, (local ** 2).sum(axis=1), rcond=None)
    sc = sol[:3]
    rs = float(np.sqrt(max(sol[3] + sc @ sc, 0.0)))
    sph_d = np.abs(np.linalg.norm(local - sc, axis=1) - rs)
    sph_res = float(np.sqrt(np.mean(sph_d ** 2)))
    sph = Primitive("sphere", c + axes @ sc, axes, np.full(3, 2 * rs), sph_res)
    cands = [(box_res / scale, box)]
    if r <= 0.75 * ext[1] * 1.5 and ext[0] > 1.2 * ext[1] * 0.5:
        cands.append((cyl_res / scale * 0.8, cyl))
    if rs <= 0.75 * scale * 1.5 and ext[2] > 0.25 * ext[0] and ext[1] > 0.6 * ext[0]:
        cands.append((sph_res / scale * 0.8, sph))
    return min(cands, key=lambda t: t[0])[1]


# -- the whole stage ----------------------------------------------------------------------


def perceive(points: np.ndarray, normals: np.ndarray | None = None, *,
             viewpoint: np.ndarray | None = None, up_hint: np.ndarray | None = None,
             seed: int = 0, params: PerceptionParams = PARAMS) -> Scene:
    """Support plane, objects, convexity segments and primitives of a cloud.

    Args:
        points: (N, 3) float, robot frame, metres; NaN / inf points are dropped.
        normals: optional (N, 3); when absent they are estimated (oriented
            towards ``viewpoint``).
        viewpoint: (3,) sensor position in the robot frame, if known.
        up_hint: (3,) roughly "up" in the robot frame, orients the plane normal.
        seed: RANSAC seed.

    Returns:
        :class:`Scene`; its objects are ordered by size (largest first).

    Raises:
        CloudError: ``empty``, ``too_many_points``, ``no_support`` or ``no_object``.
    """
    n_input = int(np.asarray(points).shape[0]) if np.ndim(points) == 2 else 0
    p, nrm, n_finite = clean_cloud(points, normals, params=params)
    plane = fit_plane(p, seed=seed, up_hint=up_hint, params=params)
    h = plane.distance(p)
    above = h > max(params.above_plane, params.plane_threshold)
    rest = p[above]
    rest_n = None if nrm is None else nrm[above]
    if len(rest) < params.min_object_points:
        raise CloudError("no_object", f"nothing stands on the support plane: {len(rest)} "
                         f"points above it (need {params.min_object_points})")
    labels = euclidean_clusters(rest, radius=params.cluster_radius,
                                min_points=params.min_object_points)
    objects = []
    for lab in range(int(labels.max()) + 1 if labels.size else 0):
        idx = np.flatnonzero(labels == lab)
        q = rest[idx]
        if np.ptp(q, axis=0).max() > params.max_object_size:
            continue
        qn = rest_n[idx] if rest_n is not None else estimate_normals(
            q, k=params.normal_neighbours, viewpoint=viewpoint)
        seg = convexity_segments(q, qn, up=plane.normal, params=params)
        prims = tuple(fit_primitive(q[seg == s]) for s in range(int(seg.max()) + 1))
        objects.append(PerceivedObject(points=q, normals=qn, segment=seg, primitives=prims))
    if not objects:
        raise CloudError("no_object", "no object-sized cluster above the support plane")
    log.info("perceived %d object(s) from %d points (%d used)", len(objects), n_input, len(p))
    return Scene(plane=plane, objects=tuple(objects), scene_points=rest, n_input=n_input,
                 n_finite=n_finite, n_used=len(p))


def _trimmed_cylinder(points: np.ndarray, axis: np.ndarray, rounds: int = 3,
                      keep: float = 0.8) -> tuple[np.ndarray, float, np.ndarray]:
    """Circle fit of the points projected along ``axis``, refit on the best ``keep``
    fraction ``rounds`` times. Returns ``(axis point (3,), radius, distance (N,))``."""
    axis = axis / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(axis, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    c0 = points.mean(axis=0)
    xy = np.column_stack([(points - c0) @ u, (points - c0) @ w])
    sel = np.ones(len(xy), dtype=bool)
    for _ in range(rounds):
        cen, r = _circle_fit(xy[sel])
        dist = np.abs(np.linalg.norm(xy - cen, axis=1) - r)
        sel = dist <= np.quantile(dist, keep)
    return c0 + cen[0] * u + cen[1] * w, r, dist


def _residual_split(points: np.ndarray, up: np.ndarray | None,
                    params: PerceptionParams) -> np.ndarray | None:
    """Split off points that lie far outside the segment's best trimmed cylinder.

    Returns (N,) bool of the split-off points, or None.
    """
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    axes = list(vt) + ([] if up is None else [np.asarray(up, float)])
    best = None
    ext = np.ptp(points, axis=0).max()
    for a in axes:
        _, r, dist = _trimmed_cylinder(points, a)
        if not 0.003 < r < ext:
            continue
        rms = float(np.sqrt(np.mean(np.sort(dist)[: int(0.8 * len(dist))] ** 2)))
        if best is None or rms / r < best[0]:
            best = (rms / r, rms, dist)
    if best is None or best[0] > params.cylinder_fit:
        return None
    out = best[2] > max(4 * best[1], params.residual_split)
    if not params.min_segment_points <= out.sum() <= 0.5 * len(points):
        return None
    lab = euclidean_clusters(points[out], radius=params.cluster_radius,
                             min_points=params.min_segment_points)
    far = np.zeros(len(points), dtype=bool)
    far[np.flatnonzero(out)[lab >= 0]] = True
    return far if far.sum() >= params.min_segment_points else None
