"""Collision queries between one hand and one static object, in a pybullet DIRECT client.

:class:`GraspSim` owns its physics client. The simulation's world frame *is* the
object frame, so every pose and point returned here is in the object frame. The
hand is its URDF on a fixed base.

**Object shape.** By default the object is a compound of small convex pieces,
one per *surface patch* (:func:`convex_patches`): the faces are split until each
patch is locally convex (no patch vertex more than ``TOL.patch_concavity`` above
any patch face's plane) and has at most ``TOL.patch_vertices`` vertices. Every
patch lies inside its own hull, so the hulls cover the true surface: a hand link
that overlaps the surface overlaps a hull (penetration is never missed), and a
hull distance is a lower bound of the true surface distance, which is what
conservative advancement needs. Seen from outside, a convex patch *is* its hull's
outer boundary, so the bound is exact there; only where a patch is concave by up
to ``patch_concavity`` can a finger stop that much early. One query then returns
one pair per nearby piece instead of one per triangle: ~100x fewer pairs and
GJK calls on a 10k-face part. ``object_shape="trimesh"`` loads the exact
concave triangle mesh instead (pybullet ``GEOM_FORCE_CONCAVE_TRIMESH``): slow,
kept as the reference.

**Units.** pybullet runs in centimetres (``TOL.world_scale`` units per metre):
Bullet's GJK takes support points closer than ``sqrt(1e-4) = 0.01`` units as
equal (``VORONOI_DEFAULT_EQUAL_VERTEX_THRESHOLD``) and stops early, which at
metre scale made distances to small hulls up to 0.35 mm too large (measured on
random 2 cm caps; 0.11 mm on the Barrett palm at 10 units per metre); at 100
units per metre the error is below 0.02 mm. Everything crossing this class's
interface is in metres.

Both object shapes are hollow as seen by pybullet (patch hulls are thin
shells): a hand link wholly inside the object may report no closest point.
:meth:`GraspSim.inside` (ray parity on the true mesh, through trimesh/embree)
covers that case; the planner calls it on the start pose and on the result,
and in between only moves by conservative advancement from a collision-free
pose, which cannot cross the surface.

Contacts are found with rays on the true mesh rather than from pybullet's
closest points, so that a pad resting on one large triangle still gives a
patch of points: every hand link carries surface samples with outward normals
(in its URDF link frame); a sample whose ray along its normal meets the
object's outside within a small window becomes a contact, with the outward
normal of the object face it hit.

This is the only module that talks to pybullet for collision; quaternions are
converted here (pybullet order x, y, z, w) and nowhere else in the planner.
"""

from __future__ import annotations

import hashlib
import logging
import math
import tempfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planner.contacts import Contacts
from planner.hands import HandDescriptor
from planner.quality import object_radius

if TYPE_CHECKING:  # pragma: no cover
    import trimesh

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimTolerances:
    """Lengths in metres used by the collision wrapper."""

    sample_spacing: float = 0.003
    """Spacing of the contact samples on a link's surface."""
    max_samples_per_link: int = 600
    """Upper bound of contact samples per link (large links are sampled more coarsely)."""
    ray_back: float = 0.002
    """Contact rays start this far behind the link surface (catches slight overlap)."""
    urdf_mesh_margin: float = 0.001
    """Collision margin, in pybullet units, that pybullet's URDF loader gives convex
    mesh links (its ``gUrdfDefaultCollisionMargin``). The link's shape sits in a
    compound shape, so ``changeDynamics(collisionMargin=0)`` does not reach it; the
    distances of such links are corrected by this amount instead (measured: 0.001
    units, i.e. 0.01 mm at ``world_scale`` 100)."""
    world_scale: float = 100.0
    """pybullet length units per metre (see the module docstring: Bullet's GJK is
    only accurate for features larger than about 0.01 units)."""
    patch_vertices: int = 128
    """Most vertices of one convex object piece (GJK cost grows with it)."""
    process_cache_files: int = 64
    """Patch decompositions kept in a process's temporary cache (about 1 MB each
    for a 10k-face mesh)."""
    patch_concavity: float = 2e-4
    """Metres a patch vertex may lie above the plane of another face of its patch:
    how far inside a concave region a finger may stop early."""


TOL = SimTolerances()


def pose_to_pb(T: np.ndarray) -> tuple[list[float], list[float]]:
    """(4, 4) pose -> pybullet ``(position, quaternion xyzw)``.

    Shepperd's method in scalar arithmetic: a pose is converted at every hand move,
    where scipy's ``Rotation`` costs a third of a millisecond a call.
    """
    T = np.asarray(T, dtype=np.float64)
    (a, b, c), (d, e, f), (g, h, i) = T[:3, :3].tolist()
    tr = a + e + i
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(h - f) / s, (c - g) / s, (d - b) / s, 0.25 * s]
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = [0.25 * s, (b + d) / s, (c + g) / s, (h - f) / s]
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = [(b + d) / s, 0.25 * s, (f + h) / s, (c - g) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = [(c + g) / s, (f + h) / s, 0.25 * s, (d - b) / s]
    n = math.sqrt(sum(x * x for x in q))
    return T[:3, 3].tolist(), [x / n for x in q]


def pose_from_pb(position, quaternion_xyzw) -> np.ndarray:
    """pybullet ``(position, quaternion xyzw)`` -> (4, 4) float64 pose (the quaternion
    normalised)."""
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = position
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


@dataclass(frozen=True, eq=False)
class ClosestPoints:
    """Closest-point pairs between hand links and the object, object frame.

    Attributes:
        link: (K,) int64, pybullet link index of the hand (-1 = base link).
        distance: (K,) float64, signed distance in metres (negative = overlap).
        point_hand: (K, 3) float64, point on the hand link.
        point_object: (K, 3) float64, point on the object.
        normal: (K, 3) float64, unit direction from the object towards the hand.
    """

    link: np.ndarray
    distance: np.ndarray
    point_hand: np.ndarray
    point_object: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return len(self.link)


def _shape_mesh(shape, T_link_shape: np.ndarray, scale: float = 1.0) -> trimesh.Trimesh:
    """Collision geometry of one pybullet shape as a trimesh in the URDF link frame.

    ``shape`` is a ``getCollisionShapeData`` row (dimensions in pybullet units),
    ``T_link_shape`` its pose in metres, ``scale`` metres per pybullet unit."""
    import pybullet as pb
    import trimesh

    geom, dims, filename = shape[2], shape[3], shape[4]
    if geom == pb.GEOM_BOX:
        m = trimesh.creation.box(extents=dims)
    elif geom == pb.GEOM_SPHERE:
        m = trimesh.creation.icosphere(subdivisions=2, radius=dims[0])
    elif geom == pb.GEOM_CYLINDER:
        m = trimesh.creation.cylinder(radius=dims[1], height=dims[0], sections=32)
    elif geom == pb.GEOM_CAPSULE:
        m = trimesh.creation.capsule(radius=dims[1], height=dims[0], count=[16, 16])
    elif geom == pb.GEOM_MESH:
        # pybullet collides a non-concave mesh as its convex hull; sample the same.
        m = trimesh.load(filename.decode(), force="mesh").convex_hull
        m.apply_scale(np.asarray(dims, dtype=np.float64))
    else:
        raise ValueError(f"unsupported collision geometry type {geom}")
    m.apply_scale(scale)
    m.apply_transform(T_link_shape)
    return m


def convex_patches(vertices: np.ndarray, faces: np.ndarray, *,
                   max_vertices: int = TOL.patch_vertices,
                   concavity: float = TOL.patch_concavity) -> list[np.ndarray]:
    """Split a triangle mesh into compact, locally convex surface patches.

    Faces are split recursively at the median of their centroids along the
    longest extent until a patch has at most ``max_vertices`` vertices and none
    of them lies more than ``concavity`` above the plane of any face of the
    patch (a convex patch is the outer boundary of its own hull). Single faces
    are always accepted. Deterministic.

    The recursion runs one tree level at a time, every node of a level in one
    batch of array operations (a novel object's decomposition is on the online
    answer's critical path); patches come out in the order of a depth-first
    recursion that visits the upper half of a split first.

    Args:
        vertices: (V, 3) float, metres.
        faces: (F, 3) int, outward winding.
        max_vertices: vertex cap per patch.
        concavity: metres, allowed local concavity.

    Returns:
        One (k_i,) int64 array of face indices per patch; together they
        partition ``range(F)``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    centre = tri.mean(axis=1)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]
    offset = np.einsum("ij,ij->i", normal, tri[:, 0])
    # Node k of the open level owns order[start[k]:start[k] + size[k]]; path[k] is its
    # sequence of choices from the root (0: lower half of a split, 1: upper half).
    order = np.arange(len(f))
    start = np.zeros(1, dtype=np.int64)
    size = np.array([len(f)], dtype=np.int64)
    path: list[tuple[int, ...]] = [()]
    done: list[tuple[tuple[int, ...], np.ndarray]] = []
    while len(size):
        accept = size == 1
        small = (size > 1) & (size <= 2 * max_vertices)  # a patch of V vertices has ~2V faces
        if small.any():
            accept |= _convex_nodes(v, f, normal, offset, order, start, size, small,
                                    max_vertices, concavity)
        done += [(path[k], order[start[k]:start[k] + size[k]]) for k in np.flatnonzero(accept)]
        ids = np.flatnonzero(~accept)
        if not len(ids):
            break
        node = np.repeat(np.arange(len(size)), size)
        keep = ~accept[node]
        sub, node = order[keep], node[keep]
        c = centre[sub]
        lo = np.full((len(size), 3), np.inf)
        hi = np.full((len(size), 3), -np.inf)
        np.minimum.at(lo, node, c)
        np.maximum.at(hi, node, c)
        key = c[np.arange(len(sub)), np.argmax(hi - lo, axis=1)[node]]
        order = sub[np.lexsort((key, node))]  # stable: ties keep their order
        sz = size[ids]
        half = sz // 2
        first = np.concatenate([[0], np.cumsum(sz)[:-1]])
        start = np.stack([first, first + half], axis=1).ravel()
        size = np.stack([half, sz - half], axis=1).ravel()
        path = [p for k in ids for p in (path[k] + (0,), path[k] + (1,))]
    done.sort(key=lambda d: d[0], reverse=True)
    return [idx for _, idx in done]


def _convex_nodes(v: np.ndarray, f: np.ndarray, normal: np.ndarray, offset: np.ndarray,
                  order: np.ndarray, start: np.ndarray, size: np.ndarray, candidate: np.ndarray,
                  max_vertices: int, concavity: float, chunk: int = 256) -> np.ndarray:
    """(K,) bool: which candidate nodes of :func:`convex_patches` are patches.

    A node passes with at most ``max_vertices`` distinct vertices none of which
    lies more than ``concavity`` above any of its faces' planes. Nodes are
    tested ``chunk`` at a time on tables padded by repeating a node's first
    vertex and face (repeats do not change a maximum).
    """
    out = np.zeros(len(size), dtype=bool)
    ids = np.flatnonzero(candidate)
    nv = len(v)
    for c0 in range(0, len(ids), chunk):
        blk = ids[c0:c0 + chunk]
        sz = size[blk]
        fidx = np.concatenate([order[start[k]:start[k] + size[k]] for k in blk])
        node = np.repeat(np.arange(len(blk)), sz)
        ukey = np.unique((node[:, None] * nv + f[fidx]).ravel())  # (node, vertex) pairs
        nvert = np.bincount(ukey // nv, minlength=len(blk))
        sel = np.flatnonzero(nvert <= max_vertices)
        if not len(sel):
            continue
        vfirst = np.concatenate([[0], np.cumsum(nvert)[:-1]])
        ffirst = np.concatenate([[0], np.cumsum(sz)[:-1]])
        vi = np.minimum(np.arange(nvert[sel].max()), nvert[sel, None] - 1) + vfirst[sel, None]
        fi = fidx[np.minimum(np.arange(sz[sel].max()), sz[sel, None] - 1) + ffirst[sel, None]]
        height = np.matmul(v[ukey[vi] % nv], normal[fi].transpose(0, 2, 1)) - offset[fi][:, None]
        out[blk[sel]] = height.max(axis=(1, 2)) <= concavity
    return out


def _write_patches_obj(path: Path, vertices: np.ndarray, faces: np.ndarray,
                       patches: list[np.ndarray], scale: float) -> None:
    """Write the patches as one Wavefront object each (pybullet loads every object
    of a file as one convex hull of a compound), vertices scaled by ``scale``.

    Each object lists its own vertices (sorted by index) and then its faces; the
    lines of all objects are formatted in two bulk operations.
    """
    nv = len(vertices)
    sizes = np.array([len(p) for p in patches], dtype=np.int64)
    owner = np.repeat(np.arange(len(patches)), sizes)
    corner = owner[:, None] * nv + faces[np.concatenate(patches)]  # (F, 3) (patch, vertex)
    ukey, inv = np.unique(corner, return_inverse=True)
    nvert = np.bincount(ukey // nv, minlength=len(patches))
    coords = (vertices[ukey % nv] * scale).ravel().tolist()
    v_lines = (("v %.9g %.9g %.9g\n" * nvert.sum()) % tuple(coords)).splitlines(keepends=True)
    corners = (inv.reshape(-1) + 1).tolist()  # 1-based line numbers of the file's vertices
    f_lines = (("f %d %d %d\n" * sizes.sum()) % tuple(corners)).splitlines(keepends=True)
    vs = np.concatenate([[0], np.cumsum(nvert)]).tolist()
    fs = np.concatenate([[0], np.cumsum(sizes)]).tolist()
    chunks = []
    for k in range(len(patches)):
        chunks.append(f"o p{k}\n")
        chunks += v_lines[vs[k]:vs[k + 1]]
        chunks += f_lines[fs[k]:fs[k + 1]]
    # Atomic, and a temporary file of its own: processes that plan parts of the same
    # object at the same time write the same cache entry.
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=path.stem, suffix=".tmp",
                                     delete=False) as tmp:
        tmp.write("".join(chunks))
    Path(tmp.name).replace(path)


_PROCESS_CACHE: list[tempfile.TemporaryDirectory] = []

_HAND_GEOMETRY: dict[tuple, tuple[list, list, np.ndarray]] = {}
"""Per hand URDF (path, modification time, world scale): its links' contact samples,
geometry vertices and distance margins (:meth:`GraspSim._sample_links`)."""


def _process_cache_dir() -> Path:
    """This process's temporary patch cache (created on first use, removed at exit)."""
    if not _PROCESS_CACHE:
        _PROCESS_CACHE.append(tempfile.TemporaryDirectory(prefix="partgrasp-patches-"))
    return Path(_PROCESS_CACHE[0].name)


def _trim_process_cache(folder: Path) -> None:
    """Keep the ``TOL.process_cache_files`` newest decompositions of the process cache."""
    files = sorted(folder.glob("patches-*.obj"), key=lambda p: p.stat().st_mtime_ns)
    for old in files[: max(0, len(files) - TOL.process_cache_files)]:
        old.unlink(missing_ok=True)


def mesh_key(vertices: np.ndarray, faces: np.ndarray, concavity: float | None = None) -> str:
    """Content hash of a mesh and of the patch settings (the cache file name);
    ``concavity`` None is ``TOL.patch_concavity``."""
    conc = TOL.patch_concavity if concavity is None else float(concavity)
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(repr((TOL.world_scale, TOL.patch_vertices, conc)).encode())
    return h.hexdigest()


def patch_file(vertices: np.ndarray, faces: np.ndarray, *,
               cache_dir: str | Path | None = None, concavity: float | None = None) -> Path:
    """The OBJ file of a mesh's convex surface patches (:func:`convex_patches`), written
    on first use: one object per patch, in pybullet units (``TOL.world_scale`` per metre).

    Args:
        vertices: (V, 3) float, metres. faces: (F, 3) int.
        cache_dir: folder of the file, named by :func:`mesh_key`; None uses this
            process's temporary cache (see :class:`GraspSim`).
        concavity: the patches' allowed concavity, metres (None: ``TOL.patch_concavity``).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    folder = _process_cache_dir() if cache_dir is None else Path(cache_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"patches-{mesh_key(v, f, concavity)}.obj"
    if not path.exists():
        patches = convex_patches(v, f, concavity=TOL.patch_concavity if concavity is None
                                 else float(concavity))
        _write_patches_obj(path, v, f, patches, TOL.world_scale)
        log.debug("object decomposed into %d convex patches (%s)", len(patches), path)
        if cache_dir is None:
            _trim_process_cache(folder)
    return path


class GraspSim:
    """A pybullet DIRECT client with one static object and one hand.

    Args:
        vertices: (V, 3) float, object vertices, metres, object frame.
        faces: (F, 3) int, triangles with outward (counter-clockwise) winding.
        hand: the hand to load.
        object_shape: ``"patches"`` (default: compound of convex surface
            patches, see the module docstring) or ``"trimesh"`` (exact concave
            triangle mesh, slow; the reference).
        cache_dir: folder for the patch decomposition, one file per mesh content
            hash (:func:`mesh_key`), reused by later simulations of the same mesh;
            None uses a temporary folder of this process (created on first use,
            removed at exit, holding the ``TOL.process_cache_files`` newest files),
            so that re-creating a simulation of the same mesh skips the decomposition.
        patch_concavity: the patches' allowed concavity in metres (default
            ``TOL.patch_concavity``): a larger one gives fewer pieces, built faster,
            and fingers that stop up to that much early in concave regions.

    Attributes:
        hand: the :class:`HandDescriptor`.
        mesh: the object as a ``trimesh.Trimesh`` (rays and inside tests).
        pieces: number of convex pieces of the object shape (1 for ``"trimesh"``).
        queries: number of closest-point queries issued so far.
        rays: number of contact rays cast so far.
        link_names: name of each hand link by pybullet index + 1 (base first).

    Use as a context manager or call :meth:`close`.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, hand: HandDescriptor, *,
                 object_shape: str = "patches", cache_dir: str | Path | None = None,
                 patch_concavity: float | None = None) -> None:
        import pybullet as pb
        import trimesh

        if object_shape not in ("patches", "trimesh"):
            raise ValueError(f"object_shape must be 'patches' or 'trimesh', not {object_shape!r}")
        self._pb = pb
        self.hand = hand
        self._scale = S = float(TOL.world_scale)
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        self.mesh = trimesh.Trimesh(v, f, process=False)
        self.queries = 0
        self.rays = 0
        self._cid = pb.connect(pb.DIRECT)
        try:
            # Mesh files are read once and never again: no cache (it would grow per sim).
            pb.setPhysicsEngineParameter(enableFileCaching=0, physicsClientId=self._cid)
            col = self._object_shape(v, f, object_shape, cache_dir, patch_concavity)
            self.object_id = pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=col,
                                                physicsClientId=self._cid)
            self.pieces = len(pb.getCollisionShapeData(self.object_id, -1,
                                                       physicsClientId=self._cid))
            self.hand_id = pb.loadURDF(
                str(hand.urdf), useFixedBase=True, globalScaling=S,
                flags=pb.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=self._cid)
            # Exact distances: by default pybullet pads shapes with collision margins
            # (1 unit each measured here), which would stop fingers short. This reaches
            # the object; URDF mesh links are corrected in closest().
            for link in range(-1, pb.getNumJoints(self.hand_id, physicsClientId=self._cid)):
                pb.changeDynamics(self.hand_id, link, collisionMargin=0.0,
                                  physicsClientId=self._cid)
            pb.changeDynamics(self.object_id, -1, collisionMargin=0.0, physicsClientId=self._cid)
            self._index_hand()
        except Exception:
            pb.disconnect(self._cid)
            raise
        self._T_obj_tcp = np.eye(4)
        self._q = hand.preshape.copy()
        self.set_hand(np.eye(4), hand.preshape)

    # -- setup -----------------------------------------------------------------
    def _object_shape(self, v: np.ndarray, f: np.ndarray, kind: str,
                      cache_dir: str | Path | None, concavity: float | None) -> int:
        """pybullet collision shape id of the object (scaled to pybullet units)."""
        pb, cid, S = self._pb, self._cid, self._scale
        if kind == "trimesh":
            return pb.createCollisionShape(
                pb.GEOM_MESH, vertices=(v * S).tolist(), indices=f.ravel().tolist(),
                flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
        path = patch_file(v, f, cache_dir=cache_dir, concavity=concavity)
        return pb.createCollisionShape(pb.GEOM_MESH, fileName=str(path), physicsClientId=cid)

    def _pose_from_pb(self, position, quaternion_xyzw) -> np.ndarray:
        """pybullet pose in pybullet units -> (4, 4) pose in metres."""
        return pose_from_pb(np.asarray(position, dtype=np.float64) / self._scale,
                            quaternion_xyzw)

    def _index_hand(self) -> None:
        pb, cid, hid, S = self._pb, self._cid, self.hand_id, self._scale
        n = pb.getNumJoints(hid, physicsClientId=cid)
        infos = [pb.getJointInfo(hid, i, physicsClientId=cid) for i in range(n)]
        base = pb.getBodyInfo(hid, physicsClientId=cid)[0].decode()
        self.link_names = (base, *(info[12].decode() for info in infos))
        self._link_index = {name: i - 1 for i, name in enumerate(self.link_names)}
        joint_index = {info[1].decode(): i for i, info in enumerate(infos)}
        self._parent = np.array([info[16] for info in infos], dtype=np.int64)
        try:
            self._pb_joints = [joint_index[name] for name in self.hand.joint_names]
        except KeyError as err:
            raise ValueError(f"pybullet did not load joint {err} of {self.hand.urdf}") from None
        # Prismatic joint values are lengths: pybullet units.
        self._joint_scale = np.array(
            [S if infos[j][2] == pb.JOINT_PRISMATIC else 1.0 for j in self._pb_joints])

        # Per link: T_link_com (pybullet reports shapes relative to the inertial frame).
        self._T_link_com = []
        for link in range(-1, n):
            dyn = pb.getDynamicsInfo(hid, link, physicsClientId=cid)
            self._T_link_com.append(self._pose_from_pb(dyn[3], dyn[4]))
        self._T_base_com = self._T_link_com[0]

        # Contact samples and geometry vertices per link, in the URDF link frame: the same
        # for every simulation of the hand, so sampled once per process.
        key = (str(self.hand.urdf), Path(self.hand.urdf).stat().st_mtime_ns, S)
        if key not in _HAND_GEOMETRY:
            _HAND_GEOMETRY[key] = self._sample_links(n)
        self._samples, self._vertices, self._margin = _HAND_GEOMETRY[key]

    def _sample_links(self, n: int) -> tuple[list, list, np.ndarray]:
        """Per link (base first): ``(samples (points, outward normals), geometry vertices)``
        in the URDF link frame, and the pybullet margin to correct its distances by."""
        pb, cid, hid, S = self._pb, self._cid, self.hand_id, self._scale
        rng = np.random.default_rng(0)  # fixed: the samples are part of the hand model
        samples: list[tuple[np.ndarray, np.ndarray]] = []
        vertices: list[np.ndarray] = []
        margin = np.zeros(n + 1)
        for link in range(-1, n):
            shapes = pb.getCollisionShapeData(hid, link, physicsClientId=cid)
            if shapes and all(s[2] == pb.GEOM_MESH for s in shapes):
                margin[link + 1] = TOL.urdf_mesh_margin / S
            meshes = [_shape_mesh(s, self._T_link_com[link + 1] @ self._pose_from_pb(s[5], s[6]),
                                  1.0 / S) for s in shapes]
            if not meshes:
                samples.append((np.zeros((0, 3)), np.zeros((0, 3))))
                vertices.append(np.zeros((0, 3)))
                continue
            pts, nrm = [], []
            for m in meshes:
                count = int(np.clip(m.area / TOL.sample_spacing**2, 8, TOL.max_samples_per_link))
                p, fi = m.sample(count, return_index=True, seed=rng)
                pts.append(p)
                nrm.append(m.face_normals[fi])
            samples.append((np.concatenate(pts), np.concatenate(nrm)))
            vertices.append(np.concatenate([m.vertices for m in meshes]))
        for a in [margin, *vertices, *(x for pair in samples for x in pair)]:
            a.flags.writeable = False  # shared by every simulation of the hand
        return samples, vertices, margin

    # -- lifecycle -------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._cid is not None and self._pb.isConnected(self._cid):
            self._pb.disconnect(self._cid)
        self._cid = None

    def __enter__(self) -> GraspSim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # -- state -----------------------------------------------------------------
    def link_index(self, name: str) -> int:
        """pybullet index of hand link ``name`` (-1 = base link)."""
        try:
            return self._link_index[name]
        except KeyError:
            raise KeyError(f"hand {self.hand.name!r} has no link {name!r}") from None

    def link_descendants(self, name: str) -> list[int]:
        """pybullet indices of link ``name`` and every link below it in the tree."""
        root = self.link_index(name)
        out = [root]
        for i in range(len(self._parent)):
            j = i
            while j >= 0 and j != root:
                j = int(self._parent[j])
            if j == root and i != root:
                out.append(i)
        return sorted(out)

    def set_hand(self, T_obj_tcp: np.ndarray | None = None, q: np.ndarray | None = None) -> None:
        """Place the hand.

        Args:
            T_obj_tcp: (4, 4) float, TCP frame in the object frame; None keeps the pose.
            q: (J,) float, joint values in ``hand.joint_names`` order (mimic joints
                are applied); None keeps them.
        """
        pb, cid = self._pb, self._cid
        if T_obj_tcp is not None:
            self._T_obj_tcp = np.array(T_obj_tcp, dtype=np.float64)
            T_obj_base = self._T_obj_tcp @ invert(self.hand.T_hand_tcp)
            pos, quat = pose_to_pb(T_obj_base @ self._T_base_com)
            pb.resetBasePositionAndOrientation(self.hand_id, [c * self._scale for c in pos],
                                               quat, physicsClientId=cid)
        if q is not None:
            self._q = self.hand.apply_mimic(q)
            for j, value in zip(self._pb_joints, self._q * self._joint_scale, strict=True):
                pb.resetJointState(self.hand_id, j, float(value), physicsClientId=cid)

    @property
    def T_obj_tcp(self) -> np.ndarray:
        """(4, 4) current TCP pose in the object frame (a copy)."""
        return self._T_obj_tcp.copy()

    @property
    def joints(self) -> np.ndarray:
        """(J,) current joint values (a copy)."""
        return self._q.copy()

    def link_poses(self) -> np.ndarray:
        """(L, 4, 4) float64 URDF link frames in the object frame, base link first."""
        pb, cid = self._pb, self._cid
        n = len(self.link_names) - 1
        out = np.empty((n + 1, 4, 4))
        out[0] = self._T_obj_tcp @ invert(self.hand.T_hand_tcp)
        for i, st in enumerate(pb.getLinkStates(self.hand_id, list(range(n)),
                                                computeForwardKinematics=True,
                                                physicsClientId=cid)):
            out[i + 1] = self._pose_from_pb(st[4], st[5])
        return out

    def link_vertices(self, links: list[int] | None = None) -> list[np.ndarray]:
        """Collision-geometry vertices of hand links in the object frame.

        Args:
            links: pybullet link indices (-1 = base); None = all links.

        Returns:
            One (n_i, 3) float64 array per requested link.
        """
        poses = self.link_poses()
        links = list(range(-1, len(self.link_names) - 1)) if links is None else links
        return [self._vertices[k + 1] @ poses[k + 1][:3, :3].T + poses[k + 1][:3, 3]
                for k in links]

    def finger_links(self) -> list[list[int]]:
        """pybullet indices of the links each finger moves (declared links and all
        links below its driven joints), one list per finger."""
        out = []
        for f in self.hand.fingers:
            moving = {self.link_index(name) for name in f.links}
            for fj in f.joints:
                child = self.hand.joints[self.hand.joint_index(fj.joint)].child
                moving.update(self.link_descendants(child))
            out.append(sorted(moving))
        return out

    def finger_motion_bounds(self, samples: int = 9) -> np.ndarray:
        """(n_fingers,) float64: metres any point of a finger moves per unit of its
        closing parameter ``t``, at most (conservative advancement bound).

        For a revolute joint the bound is the largest distance from the joint
        origin to the geometry it moves, over ``samples`` poses along the closing
        motion, times 1.05; for a prismatic joint it is 1. The joints of a finger
        add up, weighted by their coupling ratios. The hand pose is restored.
        """
        if getattr(self, "_motion_bounds", None) is not None:
            return self._motion_bounds
        T_keep, q_keep = self.T_obj_tcp, self.joints
        hand = self.hand
        tmax = hand.finger_limits()
        reach = np.zeros(len(hand.fingers))
        per_joint: list[list[float]] = [[0.0] * len(f.joints) for f in hand.fingers]
        for s in np.linspace(0.0, 1.0, samples):
            self.set_hand(np.eye(4), hand.finger_joint_values(s * tmax))
            poses = self.link_poses()
            for i, f in enumerate(hand.fingers):
                for k, fj in enumerate(f.joints):
                    j = hand.joints[hand.joint_index(fj.joint)]
                    if j.type == "prismatic":
                        per_joint[i][k] = 1.0
                        continue
                    below = self.link_descendants(j.child)
                    origin = poses[self.link_index(j.child) + 1][:3, 3]
                    verts = np.concatenate(self.link_vertices(below))
                    r = float(np.linalg.norm(verts - origin, axis=1).max()) if len(verts) else 0.0
                    per_joint[i][k] = max(per_joint[i][k], r)
        for i, f in enumerate(hand.fingers):
            reach[i] = 1.05 * sum(fj.ratio * r for fj, r in zip(f.joints, per_joint[i],
                                                                  strict=True))
        self.set_hand(T_keep, q_keep)
        self._motion_bounds = reach
        return reach

    @cached_property
    def centre_radius(self) -> tuple[np.ndarray, float]:
        """The object's centre of mass (its centroid if open) and torque radius, metres.

        Returns ``(centre (3,) float64, radius)`` in the object frame, as the
        grasp quality measure needs them (``planner.quality.object_radius``).
        """
        m = self.mesh
        centre = np.asarray(m.center_mass if m.is_volume else m.centroid, dtype=np.float64)
        return centre, object_radius(m.vertices, centre)

    def hand_reach(self) -> float:
        """How far (metres) the open hand reaches past its GCP along the approach direction."""
        T_keep, q_keep = self.T_obj_tcp, self.joints
        self.set_hand(np.eye(4), self.hand.preshape)
        verts = np.concatenate(self.link_vertices())
        self.set_hand(T_keep, q_keep)
        return float(((verts - self.hand.gcp_tcp) @ self.hand.approach_tcp).max())

    # -- queries ---------------------------------------------------------------
    def closest(self, distance: float) -> ClosestPoints:
        """All hand-link / object point pairs closer than ``distance`` metres.

        One pybullet ``getClosestPoints`` query (counted in :attr:`queries`).
        The object reports one pair per nearby convex piece (per nearby triangle
        for ``object_shape="trimesh"``). Distances of URDF mesh links are
        corrected for pybullet's margin (``TOL.urdf_mesh_margin``).
        """
        self.queries += 1
        S = self._scale
        res = self._pb.getClosestPoints(self.hand_id, self.object_id, float(distance) * S,
                                        physicsClientId=self._cid)
        if not res:
            z = np.zeros((0, 3))
            return ClosestPoints(np.zeros(0, dtype=np.int64), np.zeros(0), z, z, z)
        # pybullet tuple layout: 3 linkIndexA, 5 positionOnA, 6 positionOnB,
        # 7 contactNormalOnB (B -> A), 8 contactDistance.
        link = np.fromiter((r[3] for r in res), dtype=np.int64, count=len(res))
        margin = self._margin[link + 1]
        dist = np.fromiter((r[8] for r in res), dtype=np.float64, count=len(res)) / S + margin
        keep = dist < distance
        if not keep.any():
            z = np.zeros((0, 3))
            return ClosestPoints(np.zeros(0, dtype=np.int64), np.zeros(0), z, z, z)
        res = [r for r, k in zip(res, keep, strict=True) if k]
        normal = np.array([r[7] for r in res], dtype=np.float64)
        margin = margin[keep]
        return ClosestPoints(
            link=link[keep],
            distance=dist[keep],
            # pybullet's point on A lies on the padded surface; move it back by the margin.
            point_hand=np.array([r[5] for r in res], dtype=np.float64) / S
            - margin[:, None] * normal,
            point_object=np.array([r[6] for r in res], dtype=np.float64) / S,
            normal=normal,
        )

    def link_clearance(self, distance: float) -> np.ndarray:
        """(L,) float64 smallest distance of each hand link to the object, base first.

        Links farther than ``distance`` get ``+inf``. One query (only the link
        index and distance of each pair are read: a query near a fine mesh
        returns hundreds of pairs).
        """
        self.queries += 1
        S = self._scale
        res = self._pb.getClosestPoints(self.hand_id, self.object_id, float(distance) * S,
                                        physicsClientId=self._cid)
        out = np.full(len(self.link_names), np.inf)
        if res:
            pairs = np.array([(r[3], r[8]) for r in res], dtype=np.float64)
            link = pairs[:, 0].astype(np.int64)
            np.minimum.at(out, link + 1, pairs[:, 1] / S + self._margin[link + 1])
            out[out >= distance] = np.inf
        return out

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(P,) bool: which points (P, 3), object frame, lie inside the object (ray parity)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        return np.asarray(self.mesh.contains(pts), dtype=bool)

    def links_inside(self) -> np.ndarray:
        """(L,) bool: hand links whose geometry centre lies inside the object.

        A link that crosses the surface is seen by :meth:`closest`; this catches
        the links that are wholly inside the hollow concave mesh.
        """
        centres = np.array([v.mean(axis=0) if len(v) else np.full(3, np.nan)
                            for v in self.link_vertices()])
        ok = np.isfinite(centres).all(axis=1)
        out = np.zeros(len(centres), dtype=bool)
        out[ok] = self.inside(centres[ok])
        return out

    def penetration(self) -> float:
        """How deep (metres, 0 if not at all) the hand as placed reaches into the true mesh.

        The deepest of the hand's surface samples and geometry vertices that lie
        inside the object (ray parity), measured to the nearest point of the mesh.
        Unlike :meth:`closest`, which sees the convex patches, this is the solid
        itself, so a link wholly inside it counts with its full depth.
        """
        poses = self.link_poses()
        pts = []
        for k in range(len(self.link_names)):
            T = poses[k]
            local = np.concatenate([self._samples[k][0], self._vertices[k]])
            pts.append(local @ T[:3, :3].T + T[:3, 3])
        p = np.concatenate(pts)
        inside = p[self.inside(p)]
        if len(inside) == 0:
            return 0.0
        _, dist, _ = self.mesh.nearest.on_surface(inside)
        return float(dist.max())

    def surface_contacts(self, links: list[int], window: float, max_per_link: int) -> Contacts:
        """Contact patches of the given links with the object.

        Every surface sample of a link casts a ray along its outward normal,
        starting ``TOL.ray_back`` behind the surface; a first hit on the outside of
        the object (face normal against the ray) no farther than ``window`` in
        front of the link surface is a contact. Each link keeps at most
        ``max_per_link`` of them, picked by farthest-point sampling so the patch's
        extent (what resists torsion) survives.

        Args:
            links: pybullet link indices (-1 = base).
            window: metres in front of the link surface that still count as touching.
            max_per_link: cap on contacts per link.

        Returns:
            :class:`Contacts` in the object frame; ``link`` holds pybullet indices.
        """
        if not links:
            return Contacts.empty()
        poses = self.link_poses()
        origins, dirs, owner = [], [], []
        for k in links:
            pts, nrm = self._samples[k + 1]
            T = poses[k + 1]
            n_w = nrm @ T[:3, :3].T
            origins.append(pts @ T[:3, :3].T + T[:3, 3] - TOL.ray_back * n_w)
            dirs.append(n_w)
            owner.append(np.full(len(pts), k, dtype=np.int64))
        o, d, own = np.concatenate(origins), np.concatenate(dirs), np.concatenate(owner)
        self.rays += len(o)
        loc, ray, tri = self.mesh.ray.intersects_location(o, d, multiple_hits=False)
        if len(ray) == 0:
            return Contacts.empty()
        along = np.einsum("ij,ij->i", loc - o[ray], d[ray])
        fn = self.mesh.face_normals[tri]
        keep = (along <= TOL.ray_back + window) & (np.einsum("ij,ij->i", fn, d[ray]) < 0.0)
        loc, fn, lk = loc[keep], fn[keep], own[ray[keep]]
        sel = []
        for k in np.unique(lk):
            idx = np.flatnonzero(lk == k)
            sel.append(idx[farthest_points(loc[idx], max_per_link)])
        if not sel:
            return Contacts.empty()
        s = np.concatenate(sel)
        return Contacts(loc[s], fn[s], lk[s])


def farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to ``k`` of ``points`` (P, 3) by greedy farthest-point sampling.

    Starts from the point farthest from the centroid, so the choice is deterministic.
    """
    if len(points) <= k:
        return np.arange(len(points))
    d = np.linalg.norm(points - points.mean(axis=0), axis=1)
    chosen = [int(np.argmax(d))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    return np.array(chosen)
