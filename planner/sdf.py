"""Shape Diameter Function (SDF) per face, and its post-processing.

Follows CGAL's ``Surface_mesh_segmentation`` (Shapira, Shamir, Cohen-Or 2008;
CGAL 5.5, ``SDF_calculation.h``, ``Disk_samplers.h``, ``Filters.h``):

1. From each face centroid a cone of ``rays`` rays (opening angle
   ``cone_angle``, default 2/3 pi) is cast around the *inward* normal. Ray
   directions come from Vogel's golden-angle disk sampling biased towards the
   centre (radius ``i / N``, all weights 1), laid on the plane basis CGAL's
   ``Plane_3::base1 / base2`` would give. All rays of all faces are cast in
   batches with Embree (embreex, the engine of trimesh's ray module, called directly;
   on Linux a forked process shares the batches on the second core, see
   :func:`map_chunks`); a ray counts only if
   its first hit leaves the surface from the inside (acute angle with the hit
   face's inward normal), otherwise it is dropped, as in CGAL.
2. Per face, ray lengths further than 1.5 median absolute deviations from the
   median are rejected and the rest are averaged. A face with no usable ray
   (degenerate face, every ray escaped through a hole) gets NaN.
3. :func:`postprocess_sdf`: NaN faces take the mean of their edge neighbours'
   values (the rest the minimum), a bilateral filter over edge-ring
   neighbourhoods smooths the values (window ``floor(sqrt(F / 2000)) + 1``
   rings, spatial sigma half the window, range sigma 1.5 times the local RMS
   deviation), and values are linearly normalised to [0, 1].

Units: the raw and smoothed SDF are in the mesh's length unit (metres in this
project); the normalised SDF is unit-free. Face ``i`` is always row ``i`` of
``faces``.
"""

from __future__ import annotations

import atexit
import logging
import math
import os
import select
import signal
import sys
import time
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

DEFAULT_RAYS = 25
DEFAULT_CONE_ANGLE = 2.0 * math.pi / 3.0


@dataclass(frozen=True)
class Tolerances:
    """Numeric tolerances of the SDF stage, gathered in one place.

    ``ray_offset``: ray origins start this fraction of the mesh's bounding-box
    diagonal along the ray, so that Embree's float32 arithmetic cannot report
    the origin face itself; the offset is added back to the hit distance.
    ``grazing``: hits with ``|cos|`` between ray and hit face normal below this
    are treated as misses (the ray runs along the face).
    ``degenerate_area``: faces whose doubled area is below this fraction of the
    squared diagonal have no normal and get no SDF value (CGAL skips collinear
    faces).
    ``mad_factor``: CGAL_NUMBER_OF_MAD, rays within this many median absolute
    deviations of the median are kept.
    ``batch_rays``: rays cast per Embree call (their temporaries stay in cache).
    ``fork_rays``: with two workers, meshes with at least this many rays share
    them with a forked process (embreex holds the GIL, so threads do not help);
    ``fork_faces``: likewise, the bilateral smoothing of meshes with at least
    this many faces, in ``fork_chunks`` ranges; ``fork_timeout``: the longest
    wait for such a process (seconds) before doing its share here.
    """

    ray_offset: float = 1e-5
    grazing: float = 1e-9
    degenerate_area: float = 1e-14
    mad_factor: float = 1.5
    batch_rays: int = 1 << 16
    fork_rays: int = 1 << 17
    fork_faces: int = 20000
    fork_chunks: int = 8
    fork_timeout: float = 60.0


TOL = Tolerances()


def disk_samples(rays: int) -> np.ndarray:
    """CGAL's default disk sampling (``Vogel_disk_sampling``, biased to the centre).

    Parameters
    ----------
    rays : int
      Number of samples (rays per face), ``>= 1``.

    Returns
    -------
    samples : (rays, 3) float64
      ``x, y`` on the unit disk (sample ``i`` at radius ``i / rays`` and angle
      ``i * (3 - sqrt 5) * pi``) and the weight (1 for every sample).
    """
    if rays < 1:
        raise ValueError(f"rays must be >= 1, got {rays}")
    i = np.arange(rays, dtype=np.float64)
    q = i * (3.0 - math.sqrt(5.0)) * math.pi
    r = i / rays
    return np.column_stack([r * np.cos(q), r * np.sin(q), np.ones(rays)])


def plane_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit in-plane basis of planes with the given normals, as CGAL builds it.

    ``base1`` follows ``Construct_base_vector_3``: a coordinate axis when a
    normal component is exactly zero, otherwise the normal rotated in the
    plane of its two largest components; ``base2 = normal x base1``.

    Parameters
    ----------
    normals : (n, 3) float64
      Unit plane normals.

    Returns
    -------
    base1, base2 : (n, 3) float64
      Unit vectors orthogonal to the normal and to each other.
    """
    n = np.asarray(normals, dtype=np.float64)
    a, b, c = n[:, 0], n[:, 1], n[:, 2]
    aa, ab, ac = np.abs(a), np.abs(b), np.abs(c)
    zero = np.zeros_like(a)
    one = np.ones_like(a)
    # generic case: drop the smallest component
    b1 = np.where(
        ((aa <= ab) & (aa <= ac))[:, None],
        np.column_stack([zero, -c, b]),
        np.where(
            ((ab <= aa) & (ab <= ac))[:, None],
            np.column_stack([-c, zero, a]),
            np.column_stack([-b, a, zero]),
        ),
    )
    b1 = np.where((c == 0)[:, None], np.column_stack([zero, zero, one]), b1)
    b1 = np.where((b == 0)[:, None], np.column_stack([zero, one, zero]), b1)
    b1 = np.where((a == 0)[:, None], np.column_stack([one, zero, zero]), b1)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(n, b1)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    return b1, b2


def check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert a triangle mesh.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
      Raises ``ValueError`` with a one-line message for empty meshes, wrong
      shapes, out-of-range indices or non-finite coordinates.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3) (triangles), got {f.shape}")
    if len(f) == 0:
        raise ValueError("mesh has no faces")
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be integer vertex indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces reference vertex indices outside 0..{len(v) - 1}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or infinite coordinates")
    return v, f


def compute_sdf(
    vertices,
    faces,
    *,
    rays: int = DEFAULT_RAYS,
    cone_angle: float = DEFAULT_CONE_ANGLE,
    workers: int | None = None,
    meanwhile=None,
    tol: Tolerances = TOL,
) -> np.ndarray:
    """Raw Shape Diameter Function of every face (CGAL's ``sdf_values``, no post-processing).

    Parameters
    ----------
    vertices : (V, 3) float
      Vertex positions, metres.
    faces : (F, 3) int
      Triangles, wound counter-clockwise seen from outside (outward normals).
    rays : int
      Rays per face.
    cone_angle : float
      Full opening angle of the ray cone, radians, clamped to [0, pi].
    workers : int, optional
      Processes casting rays: with 2 or more, meshes of at least
      ``Tolerances.fork_rays`` rays share them with a forked child process on
      Linux (:func:`map_chunks`);
      default ``min(2, os.cpu_count())``. The result does not depend on it.
    meanwhile : callable, optional
      Called once without arguments while the child casts its rays (before
      the casting when there is no child), so that work that does not need the
      SDF overlaps it; its result is ignored. See :func:`map_chunks`.

    Returns
    -------
    sdf_raw : (F,) float64
      Outlier-filtered mean ray length per face, metres; NaN where no ray gave a
      value (degenerate face, all rays escaped or hit the surface from outside).
      Ray lengths are Embree's float32 hit distances (relative error ~1e-7).
    """
    v, f = check_mesh(vertices, faces)
    cone_angle = float(np.clip(cone_angle, 0.0, math.pi))
    tri = v[f]  # (F, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    dbl_area = np.linalg.norm(cross, axis=1)
    is_used = np.zeros(len(v), dtype=bool)
    is_used[f.ravel()] = True
    used = v[is_used]
    lo = used.min(axis=0)
    diag = float(np.linalg.norm(used.max(axis=0) - lo))
    ok = dbl_area > tol.degenerate_area * max(diag, 1e-300) ** 2
    out_normal = np.zeros_like(cross)
    out_normal[ok] = cross[ok] / dbl_area[ok, None]
    centroid = tri.mean(axis=1)
    ok_idx = np.flatnonzero(ok)
    if len(ok_idx) == 0:
        log.warning("SDF: every face is degenerate")
        if meanwhile is not None:
            meanwhile()
        return np.full(len(f), np.nan)

    samples = disk_samples(rays)
    # direction of ray r in the frame (inward normal, base1, base2); its norm
    # depends on the sample only, so unit directions are one matrix product
    cn, sn = math.cos(cone_angle / 2.0), math.sin(cone_angle / 2.0)
    coef = np.column_stack([np.full(rays, cn), sn * samples[:, 0], sn * samples[:, 1]])
    coef /= np.linalg.norm(coef, axis=1, keepdims=True)  # (R, 3)

    # Embree works in float32: shift and scale the mesh to ~100 units, as trimesh does
    scale = 100.0 / max(diag, 1e-300)
    scene = _embree_scene((v - lo) * scale, f)
    offset = tol.ray_offset * diag
    coef32 = coef.astype(np.float32)
    ng_norm = (dbl_area * scale * scale).astype(np.float32)  # |Ng| Embree reports per face

    # origin and direction of ray r of a face as rows of one product:
    # [o_r; d_r] = [[1, off c_r], [0, c_r]] . [centroid; inward; base1; base2]
    lift = np.zeros((2 * rays, 4), dtype=np.float32)
    lift[:rays, 0] = 1.0
    lift[:rays, 1:] = coef32 * np.float32(offset * scale)
    lift[rays:, 1:] = coef32

    def run(chunk: np.ndarray) -> np.ndarray:
        n = len(chunk)
        inward = -out_normal[chunk]
        b1, b2 = plane_basis(inward)
        frame = np.stack([(centroid[chunk] - lo) * scale, inward, b1, b2]).astype(np.float32)
        # one float32 GEMM (Embree's precision) gives the rays ray-major, (R, n):
        # origins and directions are contiguous views of it, no copies
        od = lift @ frame.reshape(4, -1)
        d = od[rays:].reshape(rays, n, 3)  # unit directions
        r = scene.run(od[:rays].reshape(-1, 3), d.reshape(-1, 3), output=1)
        hit = r["primID"].reshape(rays, n)
        ng = r["Ng"].reshape(rays, n, 3)  # hit face's geometric normal, not unit
        # CGAL keeps a ray only if it leaves through the front of the hit face
        # (acute angle with its outward normal), never the face it starts from
        hit_ok = (hit >= 0) & (hit != chunk)
        front = np.einsum("rnc,rnc->rn", ng, d) > tol.grazing * ng_norm[np.where(hit_ok, hit, 0)]
        length = r["tfar"].reshape(rays, n).astype(np.float64) / scale + offset
        dist = np.where(front & hit_ok, length, np.nan).T  # (n, R)
        return robust_mean(np.ascontiguousarray(dist), samples[:, 2], mad_factor=tol.mad_factor)

    n_workers = workers if workers is not None else min(2, os.cpu_count() or 1)
    if len(ok_idx) * rays < tol.fork_rays:
        n_workers = 1
    # chunks of batch_rays rays: small enough for their temporaries to stay in
    # cache, and for the two processes to finish together
    n_chunks = min(len(ok_idx), -(-len(ok_idx) * rays // tol.batch_rays))
    chunks = np.array_split(ok_idx, n_chunks)
    from threadpoolctl import threadpool_limits

    # the products per chunk are small: BLAS threads would only contend with the rays
    with threadpool_limits(limits=1, user_api="blas"):
        if n_workers > 1:
            # embreex holds the GIL while it casts, so threads cannot share the
            # rays: a forked copy of this process (scene committed, memory shared
            # copy-on-write) casts its own share
            one = np.ones((1, 3), np.float32)
            scene.run(one, one)  # commit: build the BVH once, before the fork
        sdf = map_chunks(
            run, chunks, len(f), workers=n_workers, meanwhile=meanwhile, timeout=tol.fork_timeout
        )
    n_missing = int(np.count_nonzero(np.isnan(sdf)))
    if n_missing:
        log.info("SDF: %d of %d faces have no ray value", n_missing, len(f))
    return sdf


def _can_fork() -> bool:
    """Whether :func:`map_chunks` may fork: Linux only (macOS frameworks are not fork-safe)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def map_chunks(
    run,
    chunks: list[np.ndarray],
    size: int,
    *,
    workers: int = 1,
    meanwhile=None,
    timeout: float = TOL.fork_timeout,
) -> np.ndarray:
    """``out[c] = run(c)`` for every index chunk ``c``, with a forked helper when ``workers > 1``.

    ``run`` maps an index chunk to a float64 vector of its length; ``out`` is a
    (size,) float64 vector, NaN outside the chunks. ``meanwhile`` (no
    arguments, result ignored) is called once in this process before it takes
    its first chunk, so that work independent of ``run`` overlaps the child's.

    With two workers on Linux, a forked copy of this process takes chunks from
    the end while this one takes them from the start, both writing into shared
    memory, until they meet: the split follows how fast each side really is.
    Claims are plain flags, so at the meeting point both may compute one chunk;
    the values are the same. If the fork fails, the child dies, or it does not
    finish within four times this process's own time (at least 2 s, at most
    ``timeout``; a lock held by another thread at fork time, for one), the
    chunks it did not finish are computed here, so the result never depends on
    the child. A child that has finished is not waited for while it exits: it
    is reaped at the next call or at the interpreter's exit.
    """
    import mmap

    def here() -> np.ndarray:  # everything in this process
        if meanwhile is not None:
            meanwhile()
        out = np.full(size, np.nan)
        for c in chunks:
            out[c] = run(c)
        return out

    reap_children()
    if workers < 2 or len(chunks) < 2 or not _can_fork():
        return here()
    n = len(chunks)
    # one anonymous shared mapping: per chunk 0 free / 1 taken here / 2 taken by
    # the child / 3 finished by the child, then the values
    pad = -(-n // 8) * 8
    shared = mmap.mmap(-1, pad + 8 * max(size, 1))
    state = np.frombuffer(shared, dtype=np.uint8, count=n)
    out = np.frombuffer(shared, dtype=np.float64, count=size, offset=pad)
    out[:] = np.nan
    try:
        r_fd, w_fd = os.pipe()
        try:
            pid = os.fork()
        except OSError as e:  # no fork allowed here (process limits, sandboxes)
            os.close(r_fd)
            os.close(w_fd)
            log.info("SDF: cannot fork (%s); one process", e)
            return here()
        if pid == 0:  # child: no logging, no imports, only numpy and what run uses
            status = 1
            try:
                os.close(r_fd)
                for i in range(n - 1, -1, -1):
                    if state[i]:
                        break
                    state[i] = 2
                    out[chunks[i]] = run(chunks[i])
                    state[i] = 3
                os.write(w_fd, b"\0")  # the pipe's syscall orders the stores above
                status = 0
            finally:
                os._exit(status)
        os.close(w_fd)
        mine = []
        try:
            start = time.monotonic()
            if meanwhile is not None:
                meanwhile()
            for i in range(n):
                if state[i]:
                    break
                state[i] = 1
                out[chunks[i]] = run(chunks[i])
                mine.append(i)
            own = time.monotonic() - start
            # wait for the child's word (or its end: an empty read), a few times
            # as long as this process took, at most `timeout`
            wait = min(timeout, max(2.0, 4.0 * own))
            finished = bool(select.select([r_fd], [], [], wait)[0]) and os.read(r_fd, 1) == b"\0"
        except BaseException:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            raise
        finally:
            os.close(r_fd)
        if finished:  # it is exiting: reap it later rather than wait for its teardown
            _reap_later(pid)
        else:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        left = sorted(set(np.flatnonzero(state != 3).tolist()) - set(mine))
        if left and not finished:
            log.warning("SDF: the forked child process failed; computing its share here")
        for i in left:
            out[chunks[i]] = run(chunks[i])
        return out.copy()
    finally:
        del state, out
        shared.close()


_unreaped: list[int] = []
"""Children of :func:`map_chunks` that had sent their results but not yet exited."""


def _reap_later(pid: int) -> None:
    _unreaped.append(pid)
    reap_children()


def reap_children(block: bool = False) -> None:
    """Reap :func:`map_chunks`' finished children that have exited (all, waiting, with ``block``).

    Their CPU time counts in ``RUSAGE_CHILDREN`` only once they are reaped.
    """
    for pid in list(_unreaped):
        try:
            done, _ = os.waitpid(pid, 0 if block else os.WNOHANG)
        except ChildProcessError:  # reaped by someone else
            done = pid
        if done:
            _unreaped.remove(pid)


atexit.register(reap_children, block=True)


def _embree_scene(vertices: np.ndarray, faces: np.ndarray):
    """An embreex scene of the triangles (the backend of trimesh's ray module)."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as e:  # pragma: no cover - embreex is a pinned dependency
        raise ImportError("the SDF needs Embree through embreex (pip install embreex)") from e
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(
        scene=scene,
        vertices=np.ascontiguousarray(vertices, dtype=np.float32),
        indices=np.ascontiguousarray(faces, dtype=np.int32),
    )
    return scene


def _median_sorted(s: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Median of the first ``n[i]`` entries of each sorted row ``s[i]`` (n >= 1)."""
    rows = np.arange(len(s))
    h = n // 2
    upper = s[rows, h]
    lower = s[rows, np.maximum(h - 1, 0)]
    return np.where(n % 2 == 1, upper, 0.5 * (upper + lower))


def _row_median(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Median of the non-NaN entries of each row of ``d`` (``n`` of them, ``n >= 1``).

    Full rows (no NaN, the usual case on closed meshes) use a partition, the
    others a sort (NaN sort last).
    """
    r = d.shape[1]
    out = np.empty(len(d))
    full = n == r
    if np.any(full):
        h = r // 2
        kth = [h] if r % 2 else [h - 1, h]
        p = np.partition(d[full], kth, axis=1)
        out[full] = p[:, h] if r % 2 else 0.5 * (p[:, h - 1] + p[:, h])
    part = ~full
    if np.any(part):
        out[part] = _median_sorted(np.sort(d[part], axis=1), n[part])
    return out


def robust_mean(dist: np.ndarray, weights: np.ndarray, *, mad_factor: float = 1.5) -> np.ndarray:
    """Per-row weighted mean of ray lengths after median-absolute-deviation outlier rejection.

    Mirrors CGAL's ``remove_outliers_and_calculate_sdf_value``: keep lengths
    with ``|d - median| <= mad_factor * MAD``; if nothing positive remains, the
    median; a single length is returned as is.

    Parameters
    ----------
    dist : (F, R) float64
      Ray lengths, NaN for rays without a value.
    weights : (R,) float64
      Weight of each ray (column).

    Returns
    -------
    value : (F,) float64
      NaN for rows without any length.
    """
    dist = np.asarray(dist, dtype=np.float64)
    n = dist.shape[1] - np.count_nonzero(np.isnan(dist), axis=1)
    out = np.full(len(dist), np.nan)
    has = n > 0
    if not np.any(has):
        return out
    all_have = bool(np.all(has))
    d = dist if all_have else dist[has]
    nh = n if all_have else n[has]
    med = _row_median(d, nh)
    dev = np.abs(d - med[:, None])
    mad = _row_median(dev, nh)
    keep = dev <= mad_factor * mad[:, None]  # NaN compares False
    w = np.where(keep, np.asarray(weights, dtype=np.float64)[None, :], 0.0)
    total = np.einsum("ij,ij->i", np.where(keep, d, 0.0), w)
    wsum = w.sum(axis=1)
    val = np.where(total == 0.0, med, total / np.where(wsum == 0.0, 1.0, wsum))
    if all_have:
        return val
    out[has] = val
    return out


# ----------------------------------------------------------------------------
# post-processing
# ----------------------------------------------------------------------------


def face_adjacency(faces: np.ndarray, *, return_edges: bool = False):
    """Pairs of faces sharing an edge used by exactly two faces.

    Parameters
    ----------
    faces : (F, 3) int
      Triangles over merged vertices (faces touch only through shared indices).
    return_edges : bool
      Also return the shared edge of each pair.

    Returns
    -------
    adjacency : (E, 2) int64
      Face index pairs, ``adjacency[:, 0] < adjacency[:, 1]``, sorted by edge;
      non-manifold edges (three or more faces) and boundary edges are left out.
    edges : (E, 2) int64
      Only with ``return_edges``: the shared edge's vertex indices (sorted).
    """
    f = np.asarray(faces, dtype=np.int64)
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    face_of = np.repeat(np.arange(len(f)), 3)
    key = edges[:, 0] * (int(f.max()) + 1 if len(f) else 1) + edges[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    count = np.diff(np.r_[start, len(ks)])
    two = start[count == 2]
    a = face_of[order[two]]
    b = face_of[order[two + 1]]
    keep = a != b
    pairs = np.column_stack([np.minimum(a, b), np.maximum(a, b)])[keep]
    if return_edges:
        return pairs, edges[order[two]][keep]
    return pairs


def window_size(n_faces: int) -> int:
    """CGAL's bilateral window in edge rings: ``floor(sqrt(F / 2000)) + 1``."""
    return int(math.sqrt(n_faces / 2000.0)) + 1


def fill_missing(values: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
    """Fill NaN values from edge neighbours, as CGAL's ``check_missing_sdf_values``.

    Faces are visited in index order; a NaN face takes the mean of its
    neighbours that have a value at that moment (earlier filled faces count,
    as in CGAL's in-place loop). Faces still without a value get the minimum
    of the original values. The loop runs over NaN faces only.

    Parameters
    ----------
    values : (F,) float64
      NaN marks a missing value.
    adjacency : (E, 2) int
      Face pairs from :func:`face_adjacency`.

    Returns
    -------
    filled : (F,) float64
      Raises ``ValueError`` if no face has a value.
    """
    out = np.array(values, dtype=np.float64)
    missing = np.flatnonzero(np.isnan(out))
    if len(missing) == 0:
        return out
    if len(missing) == len(out):
        raise ValueError("no face has an SDF value (no ray hit the inside of the surface)")
    min_val = float(np.nanmin(out))
    nb = _neighbour_lists(len(out), adjacency)
    indptr, idx = nb
    still = []
    for i in missing:
        vals = out[idx[indptr[i] : indptr[i + 1]]]
        vals = vals[~np.isnan(vals)]
        if len(vals):
            out[i] = vals.mean()
        else:
            still.append(i)
    out[still] = min_val
    return out


def _neighbour_lists(n: int, adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR (indptr, indices) of the symmetric face graph."""
    import scipy.sparse as sp

    a = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
    m = sp.coo_matrix(
        (np.ones(2 * len(a), dtype=np.int8), (np.r_[a[:, 0], a[:, 1]], np.r_[a[:, 1], a[:, 0]])),
        shape=(n, n),
    ).tocsr()
    m.sum_duplicates()
    return m.indptr, m.indices


def ring_neighbourhoods(n: int, adjacency: np.ndarray, window: int):
    """All face pairs within ``window`` edge rings, with their ring distance.

    Breadth-first over edge neighbours, as CGAL's ``Neighbor_selector_by_edge``,
    done for all faces at once with sparse matrix products (:func:`_ring_csr`).

    Returns
    -------
    rows, cols : (P,) int64
      Pair ``(i, j)``: face ``j`` lies within ``window`` rings of face ``i``
      (each face is its own neighbour at distance 0); ``rows`` ascending.
    ring : (P,) int64
      Edge-ring distance of the pair.
    """
    indptr, cols, ring = _ring_csr(n, np.asarray(adjacency, dtype=np.int64).reshape(-1, 2), window)
    return np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr)), cols, ring


def _ring_csr(n: int, a: np.ndarray, window: int, rows: slice | None = None):
    """:func:`ring_neighbourhoods` as CSR rows: ``(indptr, cols (P,), ring (P,))``.

    ``rows``: only these faces' windows (a slice of face indices; ``indptr``
    then has one entry per face of the slice, plus one).

    Entry ``(i, j)`` of ``(I + eps A)^window`` (``A`` the face graph) is
    ``sum_m C(window, m) eps^m (A^m)_ij``, whose leading term is ``eps^d`` times
    a walk count for the ring distance ``d``. Walks of length ``m`` number at
    most ``degree^m`` (3 for :func:`face_adjacency`), so with ``eps = 10^-D``
    small enough every entry lies in ``[eps^d, 10^(D-2) eps^d]`` and ``d`` is read
    off its binary exponent. Windows too large for float64 fall back to one
    boolean product per ring.
    """
    import scipy.sparse as sp

    degree = int(np.bincount(a.ravel(), minlength=n).max()) if len(a) else 1
    # C(window, m) * degree^m bounds an entry's factor over eps^d
    spread = max(math.comb(window, m) * float(degree) ** m for m in range(window + 1))
    digits = math.ceil(math.log10(spread)) + 2
    if window * digits > 280:  # eps^window would underflow
        r_all, cols, ring = _ring_neighbourhoods_by_level(n, a, window)
        order = np.lexsort((cols, r_all))
        indptr = np.r_[0, np.cumsum(np.bincount(r_all, minlength=n))]
        cols, ring = cols[order], ring[order]
        if rows is None:
            return indptr, cols, ring
        lo, hi = indptr[rows.start], indptr[rows.stop]
        return indptr[rows.start : rows.stop + 1] - lo, cols[lo:hi], ring[lo:hi]
    eps = 10.0**-digits
    step = sp.csr_matrix(
        (
            np.r_[np.full(2 * len(a), eps), np.ones(n)],
            (np.r_[a[:, 0], a[:, 1], np.arange(n)], np.r_[a[:, 1], a[:, 0], np.arange(n)]),
        ),
        shape=(n, n),
    )
    step.sum_duplicates()
    power = step if rows is None else step[rows]
    for _ in range(window - 1):
        power = power @ step
    if window == 0:
        power = sp.identity(n, dtype=np.float64, format="csr")[rows or slice(None)]
    # entry = m 2^e with m in [0.5, 1), so -e log10(2) lies in [digits (d - 1) + 1.7,
    # digits d): less 1, over digits, it lies strictly between d - 1 and d
    _, e = np.frexp(power.data)
    ring = np.ceil((-e * math.log10(2.0) - 1.0) / digits).astype(np.int64)
    return power.indptr.astype(np.int64), power.indices.astype(np.int64), ring


def _ring_neighbourhoods_by_level(n: int, a: np.ndarray, window: int):
    """:func:`ring_neighbourhoods` with one boolean product and sum per ring (any window)."""
    import scipy.sparse as sp

    step = sp.csr_matrix(
        (
            np.ones(2 * len(a) + n, dtype=np.float32),
            (np.r_[a[:, 0], a[:, 1], np.arange(n)], np.r_[a[:, 1], a[:, 0], np.arange(n)]),
        ),
        shape=(n, n),
    )
    step.data[:] = 1.0
    reach = sp.identity(n, dtype=np.float32, format="csr")
    # count[i, j] = number of levels k in 0..window with j within k rings of i
    count = reach.copy()
    for _ in range(window):
        reach = reach @ step
        reach.data[:] = 1.0
        count = count + reach
    count = count.tocoo()
    ring = (window + 1 - np.rint(count.data)).astype(np.int64)
    return count.row.astype(np.int64), count.col.astype(np.int64), ring


@dataclass(frozen=True)
class RingWindows:
    """Every face's window of ``window`` edge rings as CSR rows (:func:`ring_windows`)."""

    window: int
    indptr: np.ndarray  # (F + 1,) int64
    cols: np.ndarray  # (P,) int64, the faces of each window
    ring: np.ndarray  # (P,) int64, their ring distance


def ring_windows(n: int, adjacency: np.ndarray, window: int | None = None) -> RingWindows:
    """The windows :func:`bilateral_smooth` averages over, from the mesh alone.

    They depend on the face graph only, so they can be computed before the
    SDF is (``window`` defaults to :func:`window_size` of ``n``).
    """
    window = window_size(n) if window is None else int(window)
    a = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
    return RingWindows(window, *_ring_csr(n, a, window))


def bilateral_smooth(
    values: np.ndarray,
    adjacency: np.ndarray,
    *,
    window: int | None = None,
    weights: np.ndarray | None = None,
    workers: int | None = None,
    windows: RingWindows | None = None,
    tol: Tolerances = TOL,
) -> np.ndarray:
    """CGAL's ``Bilateral_filtering`` of per-face values over edge-ring windows.

    Each face becomes the weighted mean of the faces within ``window`` rings,
    weight ``exp(-r^2 / (2 s^2)) * exp(-(v_j - v_i)^2 / (2 t_i^2))`` with ring
    distance ``r``, ``s = window / 2`` and ``t_i = 1.5 *`` the RMS difference
    between face ``i`` and its window (faces whose window is uniform keep their
    value).

    Parameters
    ----------
    values : (F,) float64
      Values without NaN.
    adjacency : (E, 2) int
      Face pairs from :func:`face_adjacency`.
    window : int, optional
      Rings; default :func:`window_size` of ``F``.
    weights : (F,) float64, optional
      Extra per-face weight of each neighbour (e.g. face area); CGAL uses none.
    workers : int, optional
      With 2 or more, meshes of at least ``tol.fork_faces`` faces share the
      faces with a forked process on Linux; the result does not depend on it.
    windows : RingWindows, optional
      Every face's window, computed before (:func:`ring_windows`, with
      ``window`` rings); then the filter is only arithmetic and runs here.

    Returns
    -------
    smoothed : (F,) float64
    """
    v = np.asarray(values, dtype=np.float64)
    n = len(v)
    if windows is not None:
        if window is not None and window != windows.window:
            raise ValueError(f"window {window} but the windows have {windows.window} rings")
        window = windows.window
    if window is None:
        window = window_size(n)
    a = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
    spatial = np.exp(-0.5 * (np.arange(window + 1) / (window / 2.0)) ** 2)  # per ring distance
    wts = None if weights is None else np.asarray(weights, dtype=np.float64)

    def smooth(chunk: np.ndarray) -> np.ndarray:  # the faces of a contiguous index range
        rows = slice(int(chunk[0]), int(chunk[-1]) + 1)
        if windows is not None:  # all rows
            indptr, cols, ring = windows.indptr, windows.cols, windows.ring
        else:
            indptr, cols, ring = _ring_csr(n, a, window, rows)
        cnt = np.diff(indptr)
        start = indptr[:-1]  # every face is in its own window: no empty row
        vi = v[rows]
        vc = v[cols]
        # in place where it can be: the window arrays are millions of entries long
        sq = np.repeat(vi, cnt)
        np.subtract(vc, sq, out=sq)
        np.multiply(sq, sq, out=sq)  # squared difference to the window's face
        dev = np.sqrt(np.add.reduceat(sq, start) / cnt)
        sigma_r = 1.5 * dev
        # -1 / (2 sigma_r^2) per face; faces with a uniform window keep their value
        gain = np.where(dev > 0, -0.5 / np.where(dev > 0, sigma_r, 1.0) ** 2, 0.0)
        w = np.repeat(gain, cnt)
        np.multiply(sq, w, out=w)
        np.exp(w, out=w)
        w *= spatial[ring]
        if wts is not None:
            w *= wts[cols]
        num = np.add.reduceat(np.multiply(w, vc, out=sq), start)
        den = np.add.reduceat(w, start)
        return np.where(dev > 0, num / np.where(den > 0, den, 1.0), vi)

    n_workers = workers if workers is not None else min(2, os.cpu_count() or 1)
    if windows is not None or n_workers < 2 or n < tol.fork_faces:
        return smooth(np.arange(n))
    # windows shared with a forked process (scipy's products hold the GIL)
    chunks = np.array_split(np.arange(n), tol.fork_chunks)
    return map_chunks(smooth, chunks, n, workers=n_workers, timeout=tol.fork_timeout)


def linear_normalize(values: np.ndarray) -> np.ndarray:
    """Map values linearly to [0, 1] (all zeros if they are all equal)."""
    v = np.asarray(values, dtype=np.float64)
    lo, hi = float(v.min()), float(v.max())
    if hi == lo:
        log.warning("SDF is constant (%g); normalised SDF set to 0", lo)
        return np.zeros_like(v)
    return (v - lo) / (hi - lo)


def postprocess_sdf(
    sdf_raw: np.ndarray,
    adjacency: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    window: int | None = None,
    workers: int | None = None,
    windows: RingWindows | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """CGAL's ``sdf_values_postprocessing``: fill, bilateral smoothing, normalisation.

    Parameters
    ----------
    sdf_raw : (F,) float64
      Raw SDF in metres, NaN where missing.
    adjacency : (E, 2) int
      Face pairs from :func:`face_adjacency`.
    weights : (F,) float64, optional
      Per-face weights for the smoothing (face areas in the area-weighted mode).
    window : int, optional
      Smoothing window in rings (default from the face count, as CGAL).
    workers : int, optional
      Processes for the smoothing (:func:`bilateral_smooth`).
    windows : RingWindows, optional
      The smoothing windows, if computed before (:func:`ring_windows`).

    Returns
    -------
    sdf : (F,) float64
      Filled and smoothed SDF, metres (not normalised).
    sdf_normalized : (F,) float64
      ``sdf`` linearly mapped to [0, 1].
    """
    filled = fill_missing(sdf_raw, adjacency)
    smoothed = bilateral_smooth(
        filled, adjacency, window=window, weights=weights, workers=workers, windows=windows
    )
    return smoothed, linear_normalize(smoothed)


def diffuse(
    values: np.ndarray,
    adjacency: np.ndarray,
    *,
    area: np.ndarray,
    edge_length: np.ndarray,
    centroid_distance: np.ndarray,
    sigma: float,
    range_factor: float = 1.5,
) -> np.ndarray:
    """Edge-aware smoothing at a metric scale, independent of the triangulation.

    One implicit (backward Euler) heat-diffusion step of duration
    ``sigma**2 / 2`` with a finite-volume Laplacian on the faces: the flux
    across a shared edge is ``length / centroid distance`` times a range weight
    ``exp(-(v_j - v_i)^2 / (2 t^2))``, ``t = range_factor *`` the
    length-weighted RMS difference over all edges, so steps in the SDF (part
    boundaries) diffuse less than ray noise. The kernel's spread is ``sigma``
    metres whatever the face sizes, unlike CGAL's ring windows.

    Parameters
    ----------
    values : (F,) float64
      Values without NaN.
    adjacency : (E, 2) int
      Face pairs.
    area : (F,) float64
      Face areas, m^2.
    edge_length, centroid_distance : (E,) float64
      Shared edge length and distance between the two face centroids, metres.
    sigma : float
      Smoothing scale, metres.

    Returns
    -------
    smoothed : (F,) float64
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    v = np.asarray(values, dtype=np.float64)
    n = len(v)
    a = np.asarray(adjacency, dtype=np.int64).reshape(-1, 2)
    if len(a) == 0 or sigma <= 0:
        return v.copy()
    diff = v[a[:, 1]] - v[a[:, 0]]
    lw = np.asarray(edge_length, dtype=np.float64)
    rms = math.sqrt(float(np.sum(lw * diff * diff) / max(float(lw.sum()), 1e-300)))
    t = range_factor * rms
    g = np.exp(-0.5 * (diff / t) ** 2) if t > 0 else np.ones(len(a))
    k = lw / np.maximum(np.asarray(centroid_distance, dtype=np.float64), 1e-12) * g
    tau = 0.5 * sigma * sigma
    m = np.maximum(np.asarray(area, dtype=np.float64), 1e-300)
    deg = np.bincount(a[:, 0], k, minlength=n) + np.bincount(a[:, 1], k, minlength=n)
    # (M + tau L) x = M v is SPD and diagonally dominant. CG on its Jacobi
    # scaling S = D^-1/2 (M + tau L) D^-1/2 (unit diagonal) has the iterates of
    # Jacobi-preconditioned CG (only the norm of its stopping test differs)
    # without a preconditioner call per iteration.
    # A smoothing needs no tight solve (relative residual 1e-4, so float32, at
    # half the memory traffic); slivers make the system stiff, so the iteration
    # count is capped and the last iterate (a smoothed field already) is used
    # if the cap is hit.
    s = 1.0 / np.sqrt(m + tau * deg)
    off = -tau * k * s[a[:, 0]] * s[a[:, 1]]
    ii = np.arange(n)
    system = sp.csr_matrix(
        (
            np.r_[off, off, np.ones(n)].astype(np.float32),
            (np.r_[a[:, 0], a[:, 1], ii], np.r_[a[:, 1], a[:, 0], ii]),
        ),
        shape=(n, n),
    )
    rhs = (s * m * v).astype(np.float32)
    y, info = spla.cg(system, rhs, x0=(v / s).astype(np.float32), rtol=1e-4, maxiter=400)
    sol = s * y.astype(np.float64)
    if info < 0:
        log.warning("SDF diffusion: CG broke down (info=%d); using a direct solve", info)
        sol = s * spla.spsolve(system.astype(np.float64).tocsc(), rhs.astype(np.float64))
    elif info > 0:
        log.debug("SDF diffusion: CG stopped after %d iterations", info)
    return sol
