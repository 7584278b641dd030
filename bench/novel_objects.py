"""Novel familiar objects for the held-out bench: implicit surfaces, never used to fit or tune.

The project's generator (``planner/dataset.py``) unions revolved and swept
solids with manifold3d. These objects are built another way, so that a grasp
pipeline tuned on the generator's shapes meets shapes it has not seen:

1. each part is a group of signed-distance functions (capsules, rounded
   boxes, capped cylinders, revolved polygons, polyline tubes, wedges)
   combined with smooth unions (polynomial smooth minimum);
2. the object's field is the smooth union of its groups (a mug's cavity is
   carved out after the union), sampled on a grid: a coarse grid first, then a
   fine grid only within a band around the surface (the field is 1-Lipschitz,
   so far points keep the coarse sign);
3. scikit-image's ``measure.marching_cubes`` polygonises the zero level;
   trimesh merges, keeps the largest body and decimates it (quadric, via
   fast-simplification) to at most ``MAX_FACES``; the result is watertight, one
   body, in metres;
4. every face gets the part of the group whose SDF is smallest at its centroid
   (ground truth by construction, independent of the mesh).

Objects are posed in the category's canonical frame (planner/categories.py):
``+z`` the long / up axis, the origin on it at the butt or base, ``+x`` towards
the symmetry-breaking feature (striking face, nozzle, handle). Eight objects
per category, with deliberately hard members (thin claw and cross-peen heads,
mugs wider than the Panda's 8 cm opening, barrel mugs, trigger sprayers with a
shroud, a guard loop or a long neck, thin screwdriver shafts, wide flashlight
heads). Parameters are drawn from a seeded ``numpy.random.Generator`` per
object: the set is reproducible from ``seed``.

Nothing is downloaded at run time. ``python -m bench.novel_objects --out DIR``
writes ``DIR/<category>/<name>.ply`` and ``<name>.parts.json`` (``face_parts``,
``part_names``, ``source``, ``params``); ``--png FILE`` draws the set (``--from DIR``
draws a set written before).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent

CATEGORY_PARTS: dict[str, tuple[str, str]] = {
    "hammer": ("head", "handle"),
    "screwdriver": ("shaft", "handle"),
    "flashlight": ("head", "body"),
    "spray_bottle": ("trigger_head", "bottle"),
    "mug": ("body", "handle"),
}
"""Part names per category, as in planner/categories.py (written here, not imported)."""

PER_CATEGORY = 8
MAX_FACES = 20_000
MIN_FACES = 5_000
TARGET_FACES = 12_000
"""Decimation target when marching cubes gives more than ``MAX_FACES``."""

Field = Callable[[np.ndarray], np.ndarray]
"""A signed-distance function: (N, 3) float points, metres -> (N,) float, negative inside."""


# -- signed-distance primitives ---------------------------------------------------------


def _seg_dist(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distance of (N, 3) points to the segment a-b."""
    ab = b - a
    t = np.clip((P - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(P - (a + t[:, None] * ab), axis=1)


def capsule(a, b, r: float) -> Field:
    """Capsule around the segment a-b (3,), radius r."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return lambda P: _seg_dist(P, a, b) - r


def tube(points, r) -> Field:
    """Union of capsules along a polyline (K, 3); ``r`` a radius or (K,) radii (tapered)."""
    pts = np.asarray(points, float)
    rad = np.broadcast_to(np.asarray(r, float), (len(pts),))
    a, e = pts[:-1], np.diff(pts, axis=0)  # (S, 3)
    ee = np.maximum((e * e).sum(1), 1e-18)

    def f(P):
        rel = P[:, None, :] - a[None]  # (N, S, 3)
        t = np.clip(np.einsum("nsi,si->ns", rel, e) / ee, 0.0, 1.0)
        d = np.sqrt(((rel - t[..., None] * e) ** 2).sum(-1))
        return (d - (rad[:-1] + t * (rad[1:] - rad[:-1]))).min(axis=1)
    return f


def round_box(centre, half, rounding: float = 0.0, R=None) -> Field:
    """Box with half extents ``half`` (3,) about ``centre``, edges rounded by ``rounding``.

    ``R`` (3, 3): the box's axes as columns in the object frame (default identity).
    """
    c, h = np.asarray(centre, float), np.asarray(half, float) - rounding
    Rm = np.eye(3) if R is None else np.asarray(R, float)

    def f(P):
        q = np.abs((P - c) @ Rm) - h
        return (np.linalg.norm(np.maximum(q, 0.0), axis=1)
                + np.minimum(q.max(axis=1), 0.0) - rounding)
    return f


def cylinder(a, b, r: float, rounding: float = 0.0) -> Field:
    """Capped cylinder from a to b (3,), radius r, rim rounded by ``rounding``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = (b - a) / np.linalg.norm(b - a)
    half = np.linalg.norm(b - a) / 2
    mid = (a + b) / 2

    def f(P):
        v = P - mid
        z = v @ axis
        rad = np.linalg.norm(v - z[:, None] * axis, axis=1)
        q = np.stack([rad - (r - rounding), np.abs(z) - (half - rounding)], axis=1)
        return (np.linalg.norm(np.maximum(q, 0.0), axis=1)
                + np.minimum(q.max(axis=1), 0.0) - rounding)
    return f


def sphere(c, r: float) -> Field:
    c = np.asarray(c, float)
    return lambda P: np.linalg.norm(P - c, axis=1) - r


def polygon2d(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N,) exact signed distance of (N, 2) points to a closed polygon (M, 2), negative inside."""
    a = np.asarray(poly, float)
    e = np.roll(a, -1, axis=0) - a  # (M, 2) edges
    rel = q[:, None, :] - a[None]  # (N, M, 2)
    t = np.clip(np.einsum("nmi,mi->nm", rel, e) / np.maximum((e * e).sum(1), 1e-18), 0.0, 1.0)
    d = np.sqrt(((rel - t[..., None] * e) ** 2).sum(-1)).min(axis=1)
    b = np.roll(a, -1, axis=0)
    crosses = (a[None, :, 1] > q[:, None, 1]) != (b[None, :, 1] > q[:, None, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[None, :, 0] + (q[:, None, 1] - a[None, :, 1]) * e[None, :, 0] / e[None, :, 1]
    inside = (crosses & (q[:, None, 0] < x_at)).sum(axis=1) % 2 == 1
    return np.where(inside, -d, d)


def revolved(profile, scale_xy=(1.0, 1.0)) -> Field:
    """A polygon (M, 2) in the (radius, z) half-plane revolved about z.

    ``scale_xy`` stretches the solid along x and y (an oval section); the
    field is multiplied by the smaller stretch so that it stays 1-Lipschitz.
    """
    poly = np.asarray(profile, float)
    sx, sy = scale_xy

    def f(P):
        rad = np.hypot(P[:, 0] / sx, P[:, 1] / sy)
        return polygon2d(poly, np.stack([rad, P[:, 2]], axis=1)) * min(sx, sy)
    return f


def profile_rz(z, r, close_axis: bool = True) -> np.ndarray:
    """A closed (radius, z) polygon from outline samples ``r(z)`` (both (K,)), shut on the axis."""
    z, r = np.asarray(z, float), np.asarray(r, float)
    pts = np.stack([r, z], axis=1)
    if close_axis:
        pts = np.concatenate([[[0.0, z[0]]], pts, [[0.0, z[-1]]]])
    return pts


def wedge(x0: float, x1: float, half_y: float, half_z0: float, half_z1: float, zc: float
          ) -> Field:
    """A slab from x0 to x1 (x1 < x0 or > x0), ``|y| < half_y``, thickness in z tapering
    linearly from ``half_z0`` at x0 to ``half_z1`` at x1, centred at z = zc (a peen)."""
    lo, hi = min(x0, x1), max(x0, x1)
    slope = (half_z1 - half_z0) / (x1 - x0)
    norm = math.hypot(1.0, slope)

    def f(P):
        hz = half_z0 + (np.clip(P[:, 0], lo, hi) - x0) * slope
        dz = (np.abs(P[:, 2] - zc) - hz) / norm
        return np.maximum.reduce([dz, np.abs(P[:, 1]) - half_y, P[:, 0] - hi, lo - P[:, 0]])
    return f


def smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two fields with blend radius ``k`` (metres)."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def union(*fields: Field, k: float = 0.0) -> Field:
    """Smooth union of fields with blend radius ``k``."""
    def f(P):
        out = fields[0](P)
        for g in fields[1:]:
            out = smin(out, g(P), k)
        return out
    return f


def subtract(a: Field, b: Field) -> Field:
    """``a`` minus ``b``."""
    return lambda P: np.maximum(a(P), -b(P))


def intersect(a: Field, b: Field) -> Field:
    return lambda P: np.maximum(a(P), b(P))


# -- objects --------------------------------------------------------------------------


@dataclass(frozen=True)
class ImplicitSpec:
    """An object before polygonisation.

    ``groups``: (part name, field) pairs, each a primitive group; the solid is
    their smooth union (blend ``blend``) minus ``carve``. ``bounds`` (2, 3)
    encloses it; ``voxel`` is the fine grid step, metres.
    """

    name: str
    category: str
    groups: tuple[tuple[str, Field], ...]
    bounds: np.ndarray
    voxel: float
    blend: float = 0.003
    carve: Field | None = None
    source: str = "implicit"
    params: dict = field(default_factory=dict)

    def solid(self, P: np.ndarray) -> np.ndarray:
        """(N,) the object's field at (N, 3) points."""
        out = self.groups[0][1](P)
        for _, g in self.groups[1:]:
            out = smin(out, g(P), self.blend)
        if self.carve is not None:
            out = np.maximum(out, -self.carve(P))
        return out

    def part_of(self, P: np.ndarray) -> np.ndarray:
        """(N,) part name of the group whose field is smallest at each point."""
        vals = np.stack([g(P) for _, g in self.groups], axis=1)
        names = np.array([n for n, _ in self.groups])
        return names[np.argmin(vals, axis=1)]


@dataclass(frozen=True)
class NovelObject:
    """A polygonised novel object, canonical frame, metres.

    ``vertices`` (V, 3) float64, ``faces`` (F, 3) int64, ``face_parts`` (F,) str.
    """

    name: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    face_parts: np.ndarray
    source: str
    params: dict

    @property
    def part_names(self) -> tuple[str, ...]:
        return CATEGORY_PARTS[self.category]

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def part_faces(self, part: str) -> np.ndarray:
        """Indices of the faces labelled ``part``."""
        return np.flatnonzero(self.face_parts == part)


def _chunked(fn: Field, P: np.ndarray, chunk: int = 50_000) -> np.ndarray:
    return np.concatenate([fn(P[i:i + chunk]) for i in range(0, len(P), chunk)]) if len(P) \
        else np.zeros(0)


def sample_grid(fn: Field, bounds: np.ndarray, voxel: float, levels: int = 3
                ) -> tuple[np.ndarray, np.ndarray]:
    """The field on a grid of step ``voxel``: exact near the surface, a bound elsewhere.

    Coarse to fine (steps ``2**levels`` voxels down to one): a node takes its
    parent's value unless that value is small enough for the surface to pass
    within reach (the distance back to the node where the value was computed,
    summed over the levels it was handed down), where the field is evaluated.
    The field is 1-Lipschitz, so a skipped node keeps the right sign and a
    magnitude of at least two voxels: it is never a corner of a cell that the
    surface crosses. Returns
    ``(values (nx, ny, nz), origin (3,))``; the grid's outer layer is outside.
    """
    # the odd offset keeps grid nodes off flat faces at round coordinates (z = 0): a node
    # exactly on the surface gives marching cubes degenerate, non-manifold triangles
    lo = np.asarray(bounds[0], float) - 3.37 * voxel
    hi = np.asarray(bounds[1], float) + 3 * voxel
    step = 2 ** levels
    n = np.ceil((hi - lo) / (voxel * step)).astype(int) * step + 1
    # the coarsest level: every node
    m = (n - 1) // step + 1
    axes = [lo[i] + voxel * step * np.arange(m[i]) for i in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = _chunked(fn, P).reshape(m)
    slack = np.zeros(m, dtype=np.float32)  # how far each value's node may be from where it holds
    while step > 1:
        parent_h = voxel * step
        step //= 2
        m = (n - 1) // step + 1
        mp = values.shape
        idx = [np.minimum(np.rint(np.arange(m[i]) / 2).astype(int), mp[i] - 1)
               for i in range(3)]  # the nearest parent node, at most sqrt(3) / 2 steps away
        values = values[np.ix_(*idx)]
        slack = slack[np.ix_(*idx)] + np.float32(0.87 * parent_h)
        band = np.abs(values) < slack + 2.0 * voxel
        ii = np.nonzero(band)
        pts = lo + voxel * step * np.stack(ii, axis=1)
        values[ii] = _chunked(fn, pts)
        slack[ii] = 0.0
    values[[0, -1], :, :] = voxel
    values[:, [0, -1], :] = voxel
    values[:, :, [0, -1]] = voxel
    return values, lo


def polygonise(spec: ImplicitSpec, *, max_faces: int = MAX_FACES,
               target_faces: int = TARGET_FACES, tries: int = 3) -> NovelObject:
    """Marching cubes of the spec's field, cleaned and decimated; parts from the groups.

    If no decimation stays one closed body, the grid is made 1.25 times coarser
    (up to ``tries`` times).
    """
    voxel = spec.voxel
    for _ in range(tries - 1):
        try:
            return _polygonise(spec, voxel, max_faces, target_faces)
        except RuntimeError:
            voxel *= 1.25
    return _polygonise(spec, voxel, max_faces, target_faces)


def _polygonise(spec: ImplicitSpec, voxel: float, max_faces: int, target_faces: int
                ) -> NovelObject:
    from skimage import measure

    values, origin = sample_grid(spec.solid, np.asarray(spec.bounds), voxel)
    verts, faces, _, _ = measure.marching_cubes(values, level=0.0, spacing=(voxel,) * 3,
                                                gradient_direction="ascent")
    mesh = trimesh.Trimesh(verts + origin, faces, process=True)
    mesh.remove_unreferenced_vertices()
    bodies = mesh.split(only_watertight=False)
    if len(bodies) > 1:
        mesh = max(bodies, key=lambda b: b.area)
    if len(mesh.faces) > max_faces:
        # the quadric decimation now and then pinches an edge: try a few targets
        for target in (target_faces, int(target_faces * 1.2), int(target_faces * 0.8),
                       int(target_faces * 1.4)):
            dec = mesh.simplify_quadric_decimation(face_count=target)
            dec = trimesh.Trimesh(dec.vertices, dec.faces, process=True)
            if dec.is_watertight and dec.body_count == 1:
                mesh = dec
                break
        else:
            raise RuntimeError(f"{spec.name}: no decimation to about {target_faces} faces "
                               "stayed one closed body")
    if mesh.volume < 0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.body_count == 1):
        raise RuntimeError(f"{spec.name}: the polygonised mesh is not one closed body")
    parts = spec.part_of(mesh.triangles_center)
    return NovelObject(name=spec.name, category=spec.category,
                       vertices=np.asarray(mesh.vertices, np.float64),
                       faces=np.asarray(mesh.faces, np.int64), face_parts=parts,
                       source=spec.source, params=dict(spec.params))


# -- categories -------------------------------------------------------------------------


class _Draw:
    """Draws named uniform parameters from ``rng`` and records them."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.params: dict[str, float | str] = {}

    def __call__(self, name: str, lo: float, hi: float) -> float:
        v = float(self.rng.uniform(lo, hi))
        self.params[name] = round(v, 5)
        return v


def _bounds_of(groups, margin: float, lo, hi) -> np.ndarray:
    return np.array([np.asarray(lo, float) - margin, np.asarray(hi, float) + margin])


HAMMER_STYLES = ("claw", "thin_claw", "cross_peen", "thin_cross_peen", "ball_peen", "mallet",
                 "club", "tack")


def hammer(style: str, d: _Draw) -> tuple:
    """Handle along z from 0; head across the top along x, striking face at +x."""
    tack = style == "tack"
    L = d("handle_length", 0.19, 0.22) if tack else d("handle_length", 0.25, 0.32)
    rh = d("handle_radius", 0.008, 0.01) if tack else d("handle_radius", 0.011, 0.016)
    oval = d("handle_oval", 1.0, 1.35)
    z = np.linspace(0.0, L, 12)
    taper = d("handle_taper", -0.2, 0.15)
    r = rh * (1 + taper * (z / L - 0.5)) * np.where(z < 0.01, 0.85 + 15 * z, 1.0)
    handle = revolved(profile_rz(z, r), scale_xy=(oval, 1.0))
    thin = style.startswith("thin") or tack
    ty = d("head_half_width", 0.006, 0.0085) if thin else d("head_half_width", 0.0095, 0.013)
    hz = d("head_half_height", 0.011, 0.016)
    zc = L - 0.4 * hz
    head: list[Field] = []
    if style in ("mallet",):
        rm = d("mallet_radius", 0.026, 0.036)
        lm = d("mallet_half_length", 0.045, 0.06)
        head.append(cylinder([-lm, 0, zc], [lm, 0, zc], rm, rounding=0.004))
        zc_top = zc + rm
        ext = lm
    elif style == "club":
        hs = d("club_half_side", 0.016, 0.021)
        lm = d("club_half_length", 0.05, 0.07)
        head.append(round_box([0, 0, zc], [lm, hs, hs], rounding=0.003))
        zc_top, ext = zc + hs, lm
    else:
        face_r = d("face_radius", 0.9, 1.05) * max(ty, 0.7 * hz)
        xf = d("face_reach", 0.03, 0.045) if not tack else d("face_reach", 0.02, 0.028)
        head.append(round_box([0, 0, zc], [0.014, ty, hz], rounding=0.002))  # the eye
        head.append(cylinder([0.0, 0, zc], [xf, 0, zc], face_r, rounding=0.002))
        if style in ("claw", "thin_claw"):
            n = 10
            reach = d("claw_reach", 0.05, 0.07)
            drop = d("claw_drop", 0.015, 0.03)
            s = np.linspace(0, 1, n)
            pts = np.stack([-reach * s, np.zeros(n), zc + 0.2 * hz - drop * s**2], axis=1)
            head.append(tube(pts, np.linspace(0.9 * ty, 0.35 * ty, n)))
            ext = max(xf, reach)
        elif style in ("cross_peen", "thin_cross_peen", "tack"):
            lp = d("peen_length", 0.03, 0.05) if not tack else d("peen_length", 0.02, 0.03)
            head.append(wedge(0.0, -lp, ty, hz, 0.0012, zc))
            ext = max(xf, lp)
        else:  # ball peen
            rb = d("ball_radius", 0.012, 0.016)
            xb = d("ball_reach", 0.03, 0.04)
            head.append(capsule([0, 0, zc], [-xb + rb, 0, zc], 0.6 * rb))
            head.append(sphere([-xb + rb, 0, zc], rb))
            ext = max(xf, xb)
        zc_top = zc + hz
    groups = (("handle", handle), ("head", union(*head, k=0.002)))
    bounds = _bounds_of(groups, 0.004, [-ext - 0.04, -0.04, 0], [ext + 0.04, 0.04, zc_top + 0.04])
    return groups, bounds, min(0.0009, ty / 5), None


SCREWDRIVER_STYLES = ("standard", "fluted", "precision", "stubby", "long", "bulbous", "hex_bolster",
                      "precision_long")


def screwdriver(style: str, d: _Draw) -> tuple:
    """Handle from z = 0, shaft along +z; a flat tip's blade lies in the x-z plane."""
    precision = style.startswith("precision")
    Lh = d("handle_length", 0.08, 0.1) if precision else d("handle_length", 0.085, 0.12)
    if style == "stubby":
        Lh = d("handle_length", 0.05, 0.065)
    Rh = d("handle_radius", 0.006, 0.0085) if precision else d("handle_radius", 0.012, 0.017)
    rs = d("shaft_radius", 0.0014, 0.002) if precision else d("shaft_radius", 0.0025, 0.004)
    Ls = {"long": (0.14, 0.18), "stubby": (0.025, 0.04), "precision_long": (0.1, 0.13)}.get(
        style, (0.06, 0.11))
    Ls = d("shaft_length", *Ls)
    z = np.linspace(0, Lh, 16)
    u = z / Lh
    if style == "bulbous":
        r = Rh * (0.75 + 0.35 * np.sin(np.pi * np.clip(u * 1.2, 0, 1)))
    else:
        r = Rh * (1 - 0.25 * np.clip((u - 0.75) / 0.25, 0, 1) ** 1.5)
    r = r * np.where(u < 0.08, 0.75 + 3.1 * u, 1.0)
    handle: Field = revolved(profile_rz(z, r))
    if style == "fluted":
        k = int(d("flutes", 5.5, 8.49))
        rf = 0.35 * Rh
        flutes = [capsule([(Rh + 0.6 * rf) * math.cos(2 * math.pi * i / k),
                           (Rh + 0.6 * rf) * math.sin(2 * math.pi * i / k), 0.2 * Lh],
                          [(Rh + 0.6 * rf) * math.cos(2 * math.pi * i / k),
                           (Rh + 0.6 * rf) * math.sin(2 * math.pi * i / k), 0.8 * Lh], rf)
                  for i in range(k)]
        handle = subtract(handle, union(*flutes))
    handle_groups: list[Field] = [handle]
    if style == "hex_bolster":
        hb = d("bolster_radius", 0.5, 0.65) * Rh
        hex_poly = [[hb * math.cos(a), hb * math.sin(a)] for a in np.arange(6) * math.pi / 3]
        hex_poly = np.array(hex_poly)
        zb0, zb1 = Lh - 0.002, Lh + 0.012

        def bolster(P, hp=hex_poly, zb0=zb0, zb1=zb1):
            d2 = polygon2d(hp, P[:, :2])
            dz = np.maximum(zb0 - P[:, 2], P[:, 2] - zb1)
            return np.maximum(d2, dz)
        handle_groups.append(bolster)
    z0, z1 = Lh - 0.01, Lh + Ls
    tip = d("tip_length", 0.006, 0.012)
    shaft_cyl = cylinder([0, 0, z0], [0, 0, z1], rs)
    if d.rng.random() < 0.5:
        d.params["tip"] = "flat"

        def shaft(P, z1=z1, tip=tip, rs=rs):
            w = rs * np.clip((z1 - P[:, 2]) / tip, 0.4, 1.0)  # a blade at least 0.4 rs thick
            return np.maximum(shaft_cyl(P), np.abs(P[:, 1]) - w)
    else:
        d.params["tip"] = "cross"
        zt = np.array([z0, z1 - tip, z1])
        shaft = revolved(profile_rz(zt, [rs, rs, 0.25 * rs]))
    groups = (("handle", union(*handle_groups, k=0.001)), ("shaft", shaft))
    R = max(Rh * 1.2, 0.01)
    bounds = np.array([[-R, -R, 0.0], [R, R, z1]])
    return groups, bounds, min(0.0008, rs / 3.0), None


FLASHLIGHT_STYLES = ("straight", "flared", "wide", "wide_lantern", "square_body", "penlight",
                     "tapered", "wide_flared")


def flashlight(style: str, d: _Draw) -> tuple:
    """Body from z = 0, head at the top (+z); a side switch at +x."""
    pen = style == "penlight"
    Lb = d("body_length", 0.11, 0.14) if pen else d("body_length", 0.1, 0.22)
    Rb = d("body_radius", 0.006, 0.008) if pen else d("body_radius", 0.012, 0.02)
    wide = style.startswith("wide")
    Rh = (d("head_radius", 0.041, 0.055) if wide else
          d("head_radius", 1.0, 1.15) * Rb if style in ("straight", "penlight", "square_body")
          else d("head_radius", 1.35, 1.8) * Rb)
    Lh = d("head_length", 0.03, 0.06) if not pen else d("head_length", 0.015, 0.025)
    z = np.linspace(0, Lb + 0.005, 12)
    if style == "tapered":
        rb = Rb * (0.85 + 0.15 * z / Lb)
    else:
        rb = np.full_like(z, Rb)
    rb = rb * np.where(z < 0.004, 0.85 + 35 * z, 1.0)
    if style == "square_body":
        body = round_box([0, 0, Lb / 2], [Rb, Rb, Lb / 2], rounding=0.4 * Rb)
    else:
        body = revolved(profile_rz(z, np.minimum(rb, Rb)))
    sw = sphere([Rb * 0.95, 0, d("switch_height", 0.5, 0.8) * Lb], 0.35 * Rb)
    zh = np.linspace(Lb, Lb + Lh, 10)
    s = (zh - Lb) / Lh
    if style == "wide_lantern":
        rh = Rb + (Rh - Rb) * np.clip(s * 3, 0, 1)
    else:
        rh = Rb + (Rh - Rb) * np.clip(s * 1.6, 0, 1) ** (0.6 if "flared" in style else 1.0)
    rh[-1] = 0.92 * Rh
    head = revolved(profile_rz(zh, rh))
    groups = (("body", union(body, sw, k=0.002)), ("head", head))
    R = max(Rh, Rb * 1.4) + 0.004
    bounds = np.array([[-R, -R, 0.0], [R, R, Lb + Lh]])
    return groups, bounds, min(0.001, Rb / 4), None


SPRAY_STYLES = ("round_curved", "flat_straight", "long_neck", "shroud", "guard_loop", "waisted",
                "wide_bottle", "pump")


def spray_bottle(style: str, d: _Draw) -> tuple:
    """Bottle from z = 0, a neck, and the trigger head on top with the nozzle at +x."""
    R = d("bottle_radius", 0.05, 0.058) if style == "wide_bottle" else d("bottle_radius",
                                                                         0.03, 0.045)
    Hb = d("bottle_height", 0.12, 0.2)
    rn = d("neck_radius", 0.011, 0.015)
    Ln = d("neck_length", 0.045, 0.07) if style == "long_neck" else d("neck_length", 0.01, 0.02)
    z = np.linspace(0, Hb, 16)
    u = z / Hb
    shoulder = 0.25
    s = np.clip((u - 1 + shoulder) / shoulder, 0.0, 1.0)
    r = R * (1 - (1 - rn / R) * s**1.5)
    if style == "waisted":
        r = r * (1 - 0.2 * np.exp(-((u - 0.45) / 0.15) ** 2))
    r = r * np.where(z < 0.006, 0.8 + 33 * z, 1.0)
    flat = style == "flat_straight"
    bottle = revolved(profile_rz(z, r), scale_xy=(1.15, 0.62) if flat else (1.0, 1.0))
    neck = cylinder([0, 0, Hb - 0.005], [0, 0, Hb + Ln], rn)
    z0 = Hb + Ln
    hh = d("head_height", 0.035, 0.05)
    xf = d("head_front", 0.035, 0.05)
    xr = d("head_rear", 0.012, 0.02)
    ty = d("head_half_width", 0.011, 0.016)
    parts: list[Field] = [cylinder([0, 0, z0 - 0.003], [0, 0, z0 + 0.012], rn * 1.25)]  # collar
    zt = z0 + 0.01
    if style == "pump":
        parts.append(cylinder([0, 0, zt], [0, 0, zt + hh * 0.7], 0.6 * xf))
        parts.append(cylinder([0, 0, zt + 0.5 * hh], [0.6 * xf + 0.02, 0, zt + 0.55 * hh],
                              0.005))
        ext_x = 0.6 * xf + 0.02
    else:
        parts.append(round_box([(xf - xr) / 2, 0, zt + hh / 2], [(xf + xr) / 2, ty, hh / 2],
                               rounding=0.005))
        parts.append(cylinder([xf - 0.004, 0, zt + 0.6 * hh], [xf + 0.008, 0, zt + 0.6 * hh],
                              0.005))
        tx = rn * 1.25 + 0.01
        n = 8
        s = np.linspace(0, 1, n)
        curl = 0.0 if style == "flat_straight" else d("trigger_curl", 0.004, 0.012)
        tl = d("trigger_length", 0.035, 0.05)
        trig = np.stack([tx + curl * np.sin(np.pi * s), np.zeros(n), zt + 0.2 * hh - tl * s],
                        axis=1)
        parts.append(tube(trig, 0.0035))
        if style == "shroud":  # a solid cover in front of the trigger, down to its tip
            parts.append(round_box([tx + 0.014, 0, zt + 0.2 * hh - tl / 2],
                                   [0.006, 0.9 * ty, tl / 2 + 0.004], rounding=0.004))
        if style == "guard_loop":  # a ring from the head's front down around the trigger
            a = np.linspace(0, np.pi, 12)
            rr = tl / 2 + 0.006
            loop = np.stack([tx + 0.004 + 0.6 * rr * np.sin(a), np.zeros(12),
                             zt - tl / 2 + rr * np.cos(a)], axis=1)
            loop[:, 0] += 0.01
            parts.append(tube(loop, 0.003))
        ext_x = xf + 0.03
    groups = (("bottle", union(bottle, neck, k=0.003)), ("trigger_head", union(*parts, k=0.002)))
    Rx = max(R * (1.15 if flat else 1.0), ext_x) + 0.006
    bounds = np.array([[-max(R * 1.2, xr) - 0.006, -R - 0.006, 0.0],
                       [Rx, R + 0.006, zt + hh + 0.01]])
    return groups, bounds, 0.001, None


MUG_STYLES = ("straight", "wide", "extra_wide", "barrel", "wide_barrel", "tapered", "small_handle",
              "square_handle")


def mug(style: str, d: _Draw) -> tuple:
    """Body from z = 0 (open at the top), the handle's loop in the x-z plane at +x."""
    H = d("height", 0.08, 0.11)
    R = (d("radius", 0.045, 0.05) if style in ("wide", "wide_barrel") else
         d("radius", 0.052, 0.058) if style == "extra_wide" else d("radius", 0.034, 0.042))
    t = d("wall", 0.003, 0.006)
    tb = d("base", 0.006, 0.01)
    z = np.linspace(0, H, 16)
    u = z / H
    if "barrel" in style:
        r = R * (0.86 + 0.56 * u * (1 - u))
    elif style == "tapered":
        r = R * (0.78 + 0.22 * u)
    else:
        r = np.full_like(u, R)
    outer = revolved(profile_rz(z, r * np.where(z < 0.004, 0.9 + 25 * z, 1.0)))
    zc = np.concatenate([[tb], z[z > tb], [H + 0.02]])
    rc = np.interp(zc, z, r) - t
    cavity = revolved(profile_rz(zc, np.maximum(rc, 0.004)))
    ht = d("handle_thickness", 0.004, 0.006) if style == "small_handle" else d(
        "handle_thickness", 0.005, 0.008)
    span = d("handle_span", 0.3, 0.45) if style == "small_handle" else d("handle_span", 0.5, 0.7)
    z_top = H - d("handle_top_gap", 0.008, 0.018)
    z_bot = max(tb + ht, z_top - span * H)
    reach = d("handle_reach", 0.014, 0.02) if style == "small_handle" else d(
        "handle_reach", 0.02, 0.032)
    x0 = float(np.interp([z_bot, z_top], z, r).max()) - t / 2
    zm, half = (z_top + z_bot) / 2, (z_top - z_bot) / 2
    if style == "square_handle":
        loop = np.array([[x0, 0, z_top], [x0 + reach, 0, z_top], [x0 + reach, 0, z_bot],
                         [x0, 0, z_bot]])
    else:
        a = np.linspace(np.pi / 2, -np.pi / 2, 20)
        loop = np.stack([x0 + reach * np.cos(a) + t, np.zeros(20), zm + half * np.sin(a)], axis=1)
        loop = np.concatenate([[[x0, 0, z_top]], loop, [[x0, 0, z_bot]]])
    handle = tube(loop, ht)
    groups = (("body", outer), ("handle", handle))
    Rm = float(r.max())
    bounds = np.array([[-Rm, -Rm, 0.0], [x0 + reach + t + ht, Rm, H]])
    return groups, bounds, min(0.0011, t / 3.0), cavity


BUILDERS = {"hammer": (hammer, HAMMER_STYLES), "screwdriver": (screwdriver, SCREWDRIVER_STYLES),
            "flashlight": (flashlight, FLASHLIGHT_STYLES),
            "spray_bottle": (spray_bottle, SPRAY_STYLES), "mug": (mug, MUG_STYLES)}
"""Category -> (builder, its eight styles, one object each)."""

SEED = 20_261_213
"""Seed of the held-out set: never used to fit, tune or choose anything."""
DEV_SEED = 1
"""Seed of a development set built the same way (other parameters of the same styles): what
may be looked at and tuned on while the held-out set is kept for measuring."""
"""The set's seed; the project's data set uses small seeds from 0."""


def implicit_spec(category: str, index: int, seed: int = SEED) -> ImplicitSpec:
    """The ``index``-th novel object of ``category`` (style ``index`` of the category)."""
    builder, styles = BUILDERS[category]
    style = styles[index % len(styles)]
    cat_no = list(BUILDERS).index(category)
    d = _Draw(np.random.default_rng(np.random.SeedSequence([seed, cat_no, index])))
    d.params["style"] = style
    groups, bounds, voxel, carve = builder(style, d)
    prefix = "novel" if seed == SEED else f"dev{seed}"
    return ImplicitSpec(name=f"{prefix}_{category}_{index:02d}_{style}", category=category,
                        groups=groups, bounds=bounds, voxel=voxel, carve=carve,
                        params=d.params)


# -- the set --------------------------------------------------------------------------


def specs(categories=None, *, seed: int = SEED) -> list[ImplicitSpec]:
    """Every object's spec: 8 implicit objects per category."""
    cats = list(BUILDERS) if not categories else list(categories)
    unknown = [c for c in cats if c not in BUILDERS]
    if unknown:
        raise ValueError(f"unknown category {unknown[0]!r} (known: {', '.join(BUILDERS)})")
    return [implicit_spec(c, i, seed) for c in cats for i in range(PER_CATEGORY)]


def novel_set(categories=None, *, seed: int = SEED, progress: bool = False
              ) -> list[NovelObject]:
    """The polygonised novel objects (about 1-15 s each)."""
    todo = specs(categories, seed=seed)
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        todo = tqdm(todo, desc="novel objects", unit="obj")
    return [polygonise(s) for s in todo]


def write_set(objects: list[NovelObject], out: Path) -> None:
    """``out/<category>/<name>.ply`` and ``<name>.parts.json`` per object, and ``manifest.json``."""
    out = Path(out)
    manifest = []
    for o in objects:
        folder = out / o.category
        folder.mkdir(parents=True, exist_ok=True)
        o.mesh().export(folder / f"{o.name}.ply")
        (folder / f"{o.name}.parts.json").write_text(json.dumps({
            "name": o.name, "category": o.category, "part_names": list(o.part_names),
            "face_parts": o.face_parts.tolist(), "source": o.source, "params": o.params}))
        manifest.append({"name": o.name, "category": o.category, "faces": int(len(o.faces)),
                         "source": o.source})
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))


PART_COLOURS = {0: (0.85, 0.33, 0.1), 1: (0.2, 0.45, 0.75)}


def render_grid(objects: list[NovelObject], png: Path, cols: int = 9) -> None:
    """A PNG grid of the objects, faces coloured by part, with matplotlib."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    rows = math.ceil(len(objects) / cols)
    fig = plt.figure(figsize=(cols * 2.0, rows * 2.3), dpi=90)
    light = np.array([0.4, -0.6, 0.7]) / np.linalg.norm([0.4, -0.6, 0.7])
    for i, o in enumerate(objects):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        m = o.mesh()
        keep = np.arange(len(m.faces))
        part_idx = np.array([o.part_names.index(p) for p in o.face_parts[keep]])
        base = np.array([PART_COLOURS[k] for k in part_idx])
        shade = 0.45 + 0.55 * np.clip(m.face_normals[keep] @ light, 0, 1)
        ax.add_collection3d(Poly3DCollection(m.triangles[keep], facecolors=base * shade[:, None],
                                             linewidths=0))
        c = m.bounds.mean(axis=0)
        r = (m.bounds[1] - m.bounds[0]).max() / 2
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
        ax.view_init(elev=15, azim=-60)
        ax.set_axis_off()
        ax.set_title(o.name.replace("novel_", "").replace("_", " "), fontsize=7)
    fig.suptitle("novel objects (orange / blue: first / second part of the category)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def read_set(folder: Path) -> list[NovelObject]:
    """The objects :func:`write_set` wrote into ``folder``, in its manifest's order."""
    folder = Path(folder)
    out = []
    for row in json.loads((folder / "manifest.json").read_text()):
        base = folder / row["category"] / row["name"]
        m = trimesh.load(f"{base}.ply", process=False)
        meta = json.loads(Path(f"{base}.parts.json").read_text())
        out.append(NovelObject(name=row["name"], category=row["category"],
                               vertices=np.asarray(m.vertices, np.float64),
                               faces=np.asarray(m.faces, np.int64),
                               face_parts=np.asarray(meta["face_parts"]), source=meta["source"],
                               params=meta["params"]))
    return out


def main(argv=None) -> int:
    """Build the set; write it with ``--out``, draw it with ``--png``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="write PLY + parts JSON here")
    ap.add_argument("--png", type=Path, help="draw the set into this PNG")
    ap.add_argument("--category", action="append", choices=list(BUILDERS))
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--from", dest="src", type=Path,
                    help="read a set written with --out instead of building it")
    args = ap.parse_args(argv)
    objs = (read_set(args.src) if args.src else
            novel_set(args.category, seed=args.seed, progress=True))
    for o in objs:
        share = {p: round(float(np.mean(o.face_parts == p)), 3) for p in o.part_names}
        print(f"{o.name:<40} {len(o.faces):>6} faces  extents "
              f"{np.ptp(o.vertices, axis=0).round(3).tolist()}  parts {share}")
    if args.out:
        write_set(objs, args.out)
    if args.png:
        render_grid(objs, args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
