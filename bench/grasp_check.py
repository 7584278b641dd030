"""An independent check of a Franka Panda grasp on a mesh whose faces carry part labels.

The yardstick of ``bench/novel.py``: it shares no code with what it checks
(nothing from ``planner/``, ``server/``, ``db/`` or ``annotator/``; only numpy,
scipy, trimesh and data files). The hand is read from pybullet_data's
``franka_panda/panda.urdf`` (finger joint origins and axes) and its collision
meshes (the palm and the finger, both convex), the TCP offset from the
numbers in ``planner/hand_assets/panda/panda.json`` read as data.

Frames: the TCP pose is ``T_obj_tcp`` (4, 4), the TCP frame in the object's
frame, as the REST API returns it after mapping back to the object. The hand
frame is ``T_obj_hand = T_obj_tcp @ inv(T_hand_tcp)``; the fingers slide along
the hand's y axis (left finger at ``+q``, right at ``-q``, q = 0.04 m open).

A grasp is checked in four steps:

1. Collision of the open hand: object surface samples inside a hand piece (the
   depth is the distance to the piece's nearest face, exact for a convex piece)
   and hand surface samples inside the object (the depth is the distance to the
   closest point of the mesh). A depth above ``TOL.penetration`` (0.5 mm) is a
   collision.
2. Closing: each finger moves along its closing direction until first contact,
   found by rays both ways: from the finger's pad samples along the closing
   direction onto the mesh, and from object samples backwards onto the finger
   (so that object features thinner than the pad sampling are not missed).
   A finger that travels its whole stroke (0.04 m) touches nothing.
3. Contacts: the object points within ``TOL.contact_window`` of the closed pad
   (from both ray sets), thinned to ``TOL.contacts_per_pad`` well-spread points
   per finger, with the outward normals of the faces they lie on.
4. Quality: the Ferrari-Canny L1 epsilon with ``mu = 0.5`` and 8 friction-cone
   edges per contact (unit normal force plus a tangential part of length mu),
   torques divided by the largest distance from the centroid to the surface;
   the convex hull of the wrenches is scipy's Qhull, epsilon the distance from
   the origin to the nearest facet if the origin is strictly inside, else 0.

Success: no collision, both fingers in contact, force closure, and more than
half of the contacts on faces of the requested part.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError, cKDTree

ROOT = Path(__file__).resolve().parent.parent
PANDA_JSON = ROOT / "planner" / "hand_assets" / "panda" / "panda.json"
"""The project's Panda descriptor, read as data for its TCP offset ``T_hand_tcp``."""


@dataclass(frozen=True)
class CheckTolerances:
    """Every length and count of the check, metres unless stated."""

    penetration: float = 5e-4
    """Deeper than this is a collision of the open hand."""
    contact_window: float = 1.0e-3
    """Object points this close to the closed pad (beyond first contact) are contacts."""
    contacts_per_pad: int = 8
    """Contacts kept per finger, spread by farthest-point thinning."""
    hand_spacing: float = 1.5e-3
    """Spacing of the hand's surface samples (collision and pad rays)."""
    object_spacing: float = 1.5e-3
    """Spacing of the object's surface samples."""
    max_object_samples: int = 60_000
    """Cap on object samples (very large surfaces are sampled more sparsely)."""
    stroke: float = 0.04
    """How far each finger closes from the open hand (the Panda's joint range)."""
    on_part_share: float = 0.5
    """More than this share of the contacts must lie on the requested part."""
    mu: float = 0.5
    """Coulomb friction coefficient of the friction cones."""
    cone_edges: int = 8
    """Edges of each linearised friction cone."""
    interior: float = 1e-9
    """The origin is strictly inside the wrench hull if farther than this from every facet."""


TOL = CheckTolerances()


# -- convex pieces --------------------------------------------------------------


@dataclass(frozen=True)
class ConvexPiece:
    """A convex hand piece in its link frame.

    ``points`` (V, 3) float hull vertices, ``equations`` (H, 4) float facets
    ``a . x + b <= 0`` inside with unit ``a``, ``samples`` (S, 3) and
    ``sample_normals`` (S, 3) float surface samples with outward normals.
    """

    name: str
    points: np.ndarray
    equations: np.ndarray
    samples: np.ndarray
    sample_normals: np.ndarray


def convex_piece(name: str, vertices: np.ndarray, spacing: float, seed: int = 0) -> ConvexPiece:
    """The convex hull of (V, 3) ``vertices`` with surface samples ``spacing`` apart."""
    hull = ConvexHull(np.asarray(vertices, dtype=np.float64))
    mesh = trimesh.Trimesh(hull.points, hull.simplices, process=True)
    mesh.fix_normals()
    count = max(64, int(mesh.area / spacing**2))
    pts, face = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    return ConvexPiece(name=name, points=hull.points[hull.vertices], equations=hull.equations,
                       samples=np.asarray(pts), sample_normals=mesh.face_normals[face])


def depth_inside(equations: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) distance of each point inside a convex piece to its boundary (<= 0 outside).

    equations : (H, 4) facets in the points' frame; points : (N, 3).
    """
    return -(points @ equations[:, :3].T + equations[:, 3]).max(axis=1)


def ray_enter(equations: np.ndarray, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(N,) distance along ``direction`` at which each ray enters a convex piece (inf: misses).

    Slab test over the facets: the ray ``o + t d`` is inside where every
    ``a . (o + t d) + b <= 0``. Rays starting inside get a negative entry.
    """
    a, b = equations[:, :3], equations[:, 3]
    num = -(origins @ a.T + b)  # (N, H): a.(o + t d) + b <= 0  <=>  t * (a.d) <= num
    den = np.broadcast_to(a @ direction, num.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    t_in = np.where(den < 0, t, -np.inf).max(axis=1)
    t_out = np.where(den > 0, t, np.inf).min(axis=1)
    parallel_out = ((den == 0) & (num < 0)).any(axis=1)
    hit = (t_in <= t_out) & ~parallel_out
    return np.where(hit, t_in, np.inf)


# -- the hand -------------------------------------------------------------------


def _origin(elem) -> np.ndarray:
    """(4, 4) transform of a URDF ``<origin xyz rpy>`` element (identity if absent)."""
    T = np.eye(4)
    if elem is None:
        return T
    xyz = [float(v) for v in elem.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in elem.get("rpy", "0 0 0").split()]
    T[:3, :3] = _rpy(*rpy)
    T[:3, 3] = xyz
    return T


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def pybullet_panda_dir() -> Path:
    """pybullet_data's ``franka_panda`` folder (a data file, not code of this project)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda"


@dataclass(frozen=True)
class PandaHand:
    """The Panda hand as convex pieces in the hand frame.

    ``palm`` is in the hand frame; ``finger`` (left and right) in their link
    frames, with ``T_hand_finger0`` (2, 4, 4) the link frames at q = 0 and
    ``axis_hand`` (2, 3) the unit joint axes (the finger sits at
    ``T_hand_finger0 + q * axis``). ``T_hand_tcp`` (4, 4) places the TCP.
    """

    palm: ConvexPiece
    fingers: tuple[ConvexPiece, ConvexPiece]
    T_hand_finger0: np.ndarray
    axis_hand: np.ndarray
    T_hand_tcp: np.ndarray
    open_q: float = 0.04

    @classmethod
    def load(cls, urdf_dir: Path | None = None, panda_json: Path = PANDA_JSON,
             tol: CheckTolerances = TOL) -> PandaHand:
        """Read pybullet_data's ``panda.urdf`` and collision meshes, and the TCP offset."""
        root = pybullet_panda_dir() if urdf_dir is None else Path(urdf_dir)
        urdf = ET.parse(root / "panda.urdf").getroot()
        links = {e.get("name"): e for e in urdf.findall("link")}
        joints = {e.get("name"): e for e in urdf.findall("joint")}

        def link_mesh(name: str) -> np.ndarray:
            col = links[name].find("collision")
            rel = col.find("geometry/mesh").get("filename").replace("package://", "")
            m = trimesh.load(root / rel, force="mesh")
            T = _origin(col.find("origin"))
            return np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3]

        palm = convex_piece("palm", link_mesh("panda_hand"), tol.hand_spacing)
        fingers, T0, axes = [], [], []
        for joint, link in (("panda_finger_joint1", "panda_leftfinger"),
                            ("panda_finger_joint2", "panda_rightfinger")):
            j = joints[joint]
            assert j.find("parent").get("link") == "panda_hand", "finger not on the hand"
            fingers.append(convex_piece(link, link_mesh(link), tol.hand_spacing))
            T0.append(_origin(j.find("origin")))
            ax = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            axes.append(T0[-1][:3, :3] @ ax / np.linalg.norm(ax))
        desc = json.loads(Path(panda_json).read_text())
        T_hand_tcp = np.eye(4)
        T_hand_tcp[:3, :3] = _rpy(*desc["T_hand_tcp"]["rpy"])
        T_hand_tcp[:3, 3] = desc["T_hand_tcp"]["xyz"]
        q_open = float(desc["preshape"]["panda_finger_joint1"])
        return cls(palm=palm, fingers=(fingers[0], fingers[1]), T_hand_finger0=np.stack(T0),
                   axis_hand=np.stack(axes), T_hand_tcp=T_hand_tcp, open_q=q_open)

    def T_hand_finger(self, k: int, q: float) -> np.ndarray:
        """(4, 4) link frame of finger ``k`` (0 left, 1 right) at joint value ``q``, hand frame."""
        T = self.T_hand_finger0[k].copy()
        T[:3, 3] += q * self.axis_hand[k]
        return T


# -- the object -----------------------------------------------------------------


@dataclass
class ObjectModel:
    """A watertight mesh with a part name per face, prepared for checks.

    ``mesh`` in the object frame (metres), ``face_parts`` (F,) str.
    """

    mesh: trimesh.Trimesh
    face_parts: np.ndarray
    samples: np.ndarray = field(init=False)
    sample_faces: np.ndarray = field(init=False)
    centre: np.ndarray = field(init=False)
    radius: float = field(init=False)
    seed: int = 0
    tol: CheckTolerances = TOL

    def __post_init__(self) -> None:
        self.face_parts = np.asarray(self.face_parts).astype(str)
        if len(self.face_parts) != len(self.mesh.faces):
            raise ValueError(f"face_parts has {len(self.face_parts)} entries for "
                             f"{len(self.mesh.faces)} faces")
        count = int(min(self.tol.max_object_samples, self.mesh.area / self.tol.object_spacing**2))
        pts, faces = trimesh.sample.sample_surface_even(self.mesh, max(count, 256), seed=self.seed)
        # vertices too: sharp edges and thin features are where hands collide
        self.samples = np.concatenate([np.asarray(pts), self.mesh.vertices])
        vf = np.array([f[0] if len(f) else 0 for f in self.mesh.vertex_faces.tolist()],
                      dtype=np.int64)
        self.sample_faces = np.concatenate([np.asarray(faces), vf])
        self.centre = (np.asarray(self.mesh.center_mass) if self.mesh.is_volume
                       else self.mesh.vertices.mean(axis=0))
        self.radius = float(np.linalg.norm(self.mesh.vertices - self.centre, axis=1).max())
        self._tree = cKDTree(self.samples)

    @classmethod
    def from_arrays(cls, vertices: np.ndarray, faces: np.ndarray, face_parts, **kw
                    ) -> ObjectModel:
        """From (V, 3) float vertices (metres), (F, 3) int faces and (F,) part names."""
        mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64),
                               process=False)
        return cls(mesh=mesh, face_parts=face_parts, **kw)

    def near(self, centre: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the object samples within ``radius`` of ``centre`` (3,)."""
        return np.asarray(self._tree.query_ball_point(centre, radius), dtype=np.int64)


# -- quality --------------------------------------------------------------------


def cone_edges(normals_out: np.ndarray, mu: float = TOL.mu, edges: int = TOL.cone_edges
               ) -> np.ndarray:
    """(N, E, 3) friction-cone edge forces: unit push along the inward normal plus mu tangent.

    normals_out : (N, 3) outward unit object normals.
    """
    n = -normals_out / np.linalg.norm(normals_out, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    ang = 2 * np.pi * np.arange(edges) / edges
    tang = np.cos(ang)[None, :, None] * t1[:, None] + np.sin(ang)[None, :, None] * t2[:, None]
    return n[:, None, :] + mu * tang


def ferrari_canny(points: np.ndarray, normals_out: np.ndarray, centre: np.ndarray,
                  radius: float, mu: float = TOL.mu, edges: int = TOL.cone_edges,
                  tol: CheckTolerances = TOL) -> tuple[bool, float]:
    """Force closure and the L1 epsilon of point contacts with friction.

    points, normals_out : (N, 3), metres and outward unit normals; centre (3,)
    the torque origin, radius the torque scale (metres). Returns
    ``(force_closure, epsilon)``; degenerate wrench sets give ``(False, 0.0)``.
    """
    if len(points) < 2:
        return False, 0.0
    f = cone_edges(np.asarray(normals_out, np.float64), mu, edges)  # (N, E, 3)
    r = (np.asarray(points, np.float64) - centre)[:, None, :]
    w = np.concatenate([f, np.cross(r, f) / radius], axis=2).reshape(-1, 6)
    try:
        hull = ConvexHull(w)
    except (QhullError, ValueError):  # flat in 6-D: a torque the grasp cannot resist
        return False, 0.0
    eps = float((-hull.equations[:, -1]).min())
    return (eps > tol.interior), max(eps, 0.0)


# -- the check ------------------------------------------------------------------


@dataclass(frozen=True)
class GraspCheck:
    """What the check found for one grasp (object frame, metres).

    ``contact_points`` / ``contact_normals`` (N, 3) and ``contact_finger`` (N,)
    int (0 left, 1 right); ``closing_m`` (2,) how far each finger closed
    (``inf`` when it touched nothing).
    """

    collision: bool
    penetration_m: float
    fingers_in_contact: int
    closing_m: np.ndarray
    contact_points: np.ndarray
    contact_normals: np.ndarray
    contact_finger: np.ndarray
    on_part_share: float
    force_closure: bool
    epsilon: float

    @property
    def success(self) -> bool:
        """No collision, both fingers touching, force closure, mostly on the part."""
        return (not self.collision and self.fingers_in_contact == 2 and self.force_closure
                and self.on_part_share > TOL.on_part_share)

    def as_dict(self) -> dict:
        """JSON-ready summary (no arrays)."""
        return {"success": self.success, "collision": self.collision,
                "penetration_m": self.penetration_m, "fingers_in_contact":
                self.fingers_in_contact, "force_closure": self.force_closure,
                "epsilon": self.epsilon, "on_part_share": self.on_part_share,
                "n_contacts": int(len(self.contact_points))}


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def _piece_in(T_obj_link: np.ndarray, piece: ConvexPiece) -> tuple[np.ndarray, np.ndarray]:
    """Facets (H, 4) and samples (S, 3) of a piece placed at ``T_obj_link``, object frame."""
    R, t = T_obj_link[:3, :3], T_obj_link[:3, 3]
    a = piece.equations[:, :3] @ R.T
    b = piece.equations[:, 3] - a @ t
    return np.concatenate([a, b[:, None]], axis=1), _transform(T_obj_link, piece.samples)


def _penetration(obj: ObjectModel, placed: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
                 ) -> float:
    """Deepest penetration (m) between the object and the placed pieces (<= 0: none)."""
    deepest = 0.0
    for eq, samples, verts in placed:
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        box = np.all((obj.samples >= lo) & (obj.samples <= hi), axis=1)
        if box.any():
            deepest = max(deepest, float(depth_inside(eq, obj.samples[box]).max()))
        lo_o, hi_o = obj.mesh.bounds
        near = samples[np.all((samples >= lo_o) & (samples <= hi_o), axis=1)]
        if len(near):
            inside = near[obj.mesh.contains(near)]
            if len(inside):
                _, dist, _ = trimesh.proximity.closest_point(obj.mesh, inside)
                deepest = max(deepest, float(dist.max()))
    return deepest


def _thin(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to ``k`` well-spread points of (N, 3) (farthest-point order)."""
    if len(points) <= k:
        return np.arange(len(points))
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < k:
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.asarray(chosen)


def _close_finger(obj: ObjectModel, eq: np.ndarray, pad: np.ndarray, direction: np.ndarray,
                  reach: np.ndarray, tol: CheckTolerances):
    """Close one finger along ``direction`` (3,) from its open placement.

    eq (H, 4) the finger's facets and pad (P, 3) its pad samples, object
    frame; reach the object sample indices near the sweep. Returns
    ``(travel, points (N, 3), faces (N,))``: the first-contact travel (inf if
    none within the stroke) and the object points within the contact window.
    """
    limit = tol.stroke + tol.contact_window
    locs, ray_idx, tri = obj.mesh.ray.intersects_location(
        pad, np.broadcast_to(direction, pad.shape), multiple_hits=False)
    t_ray = np.full(len(pad), np.inf)
    if len(ray_idx):
        t_ray[ray_idx] = (locs - pad[ray_idx]) @ direction
    tri_of = np.full(len(pad), -1, dtype=np.int64)
    tri_of[ray_idx] = tri
    pts_obj = obj.samples[reach]
    t_obj = ray_enter(eq, pts_obj, -direction) if len(reach) else np.zeros(0)
    t_obj = np.where(t_obj >= 0, t_obj, np.inf)  # behind the finger: it moves away
    t_ray = np.where(t_ray >= 0, t_ray, np.inf)
    travel = min(t_ray.min(initial=np.inf), t_obj.min(initial=np.inf))
    if not travel <= tol.stroke:
        return math.inf, np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    near_ray = t_ray <= min(travel + tol.contact_window, limit)
    near_obj = t_obj <= min(travel + tol.contact_window, limit)
    hit_pts = pad[near_ray] + t_ray[near_ray, None] * direction
    points = np.concatenate([hit_pts, pts_obj[near_obj]])
    faces = np.concatenate([tri_of[near_ray], obj.sample_faces[reach][near_obj]])
    return travel, points, faces


def check_grasp(obj: ObjectModel, hand: PandaHand, T_obj_tcp: np.ndarray, part: str,
                tol: CheckTolerances = TOL) -> GraspCheck:
    """Check the Panda grasp with TCP at ``T_obj_tcp`` (4, 4, object frame) on ``part``."""
    T_obj_tcp = np.asarray(T_obj_tcp, dtype=np.float64)
    if T_obj_tcp.shape != (4, 4) or not np.isfinite(T_obj_tcp).all():
        raise ValueError("T_obj_tcp must be a finite (4, 4) transform")
    T_obj_hand = T_obj_tcp @ np.linalg.inv(hand.T_hand_tcp)
    placed = []
    links = [T_obj_hand]
    pieces = [hand.palm]
    for k in range(2):
        links.append(T_obj_hand @ hand.T_hand_finger(k, hand.open_q))
        pieces.append(hand.fingers[k])
    for T, piece in zip(links, pieces, strict=True):
        eq, samples = _piece_in(T, piece)
        placed.append((eq, samples, _transform(T, piece.points)))
    depth = _penetration(obj, placed)

    travel = np.full(2, np.inf)
    pts, nrm, fin, faces = [], [], [], []
    for k in range(2):
        direction = -(T_obj_hand[:3, :3] @ hand.axis_hand[k])  # closing: q decreases
        eq, samples, verts = placed[k + 1]
        piece = hand.fingers[k]
        # the pad samples' normals, in the object frame, face the closing direction
        R = (T_obj_hand @ hand.T_hand_finger0[k])[:3, :3]
        pad_mask = (piece.sample_normals @ R.T) @ direction > 0.9
        pad = samples[pad_mask]
        centre = 0.5 * (verts.min(axis=0) + verts.max(axis=0)) + 0.5 * tol.stroke * direction
        reach_r = 0.5 * np.linalg.norm(verts.max(axis=0) - verts.min(axis=0)) + tol.stroke
        reach = obj.near(centre, reach_r)
        s, p, f = _close_finger(obj, eq, pad, direction, reach, tol)
        if not math.isfinite(s):
            continue
        travel[k] = s
        keep = _thin(p, tol.contacts_per_pad)
        pts.append(p[keep])
        faces.append(f[keep])
        nrm.append(obj.mesh.face_normals[f[keep]])
        fin.append(np.full(len(keep), k))
    if pts:
        P, N, Fc, Fi = (np.concatenate(pts), np.concatenate(nrm), np.concatenate(faces),
                        np.concatenate(fin))
    else:
        P, N, Fc, Fi = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int)
    fc, eps = ferrari_canny(P, N, obj.centre, obj.radius, tol.mu, tol.cone_edges, tol)
    share = float(np.mean(obj.face_parts[Fc] == part)) if len(Fc) else 0.0
    return GraspCheck(collision=depth > tol.penetration, penetration_m=depth,
                      fingers_in_contact=int(np.isfinite(travel).sum()), closing_m=travel,
                      contact_points=P, contact_normals=N, contact_finger=Fi,
                      on_part_share=share, force_closure=fc, epsilon=eps)
