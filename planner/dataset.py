"""Procedural familiar-object data set: tool-like meshes with ground-truth parts.

Every object is a watertight, single-body triangle mesh in metres, in its
category's canonical frame (see :mod:`planner.categories`: ``+z`` long / up
axis, origin on that axis at the bottom or butt end, ``+x`` towards the
symmetry-breaking feature), plus the part name of every face.

Parts are built from revolved profiles, prisms, hulls and sweeps
(:mod:`planner.shapes`) and united with manifold3d; the part of each output
face is read from manifold3d's run provenance, never guessed from geometry.

Variety: each category has discrete style axes (e.g. hammer head: claw,
ball-peen, mallet). Styles are dealt round-robin with a seed-dependent offset,
so every style occurs once a category has as many objects as styles, and the
pairing of two axes walks through all combinations. All continuous dimensions
are drawn independently per object, so no two instances are scaled copies.

Seeding: the object ``(category, index)`` of a data set with seed ``s`` is
built from ``numpy.random.default_rng(object_seed(s, category, index))``;
adding objects of one category never changes the others, and the same seed
gives byte-identical meshes.
"""

from __future__ import annotations

import json
import logging
import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planner import categories, shapes
from planner.shapes import TOL

if TYPE_CHECKING:  # pragma: no cover - typing only
    from manifold3d import Manifold

log = logging.getLogger(__name__)

STYLES: dict[str, dict[str, tuple[str, ...]]] = {
    "hammer": {
        "head": ("claw", "ball_peen", "mallet"),
        "handle": ("round", "oval", "tapered", "flared", "grip_rings"),
    },
    "screwdriver": {
        "tip": ("flat", "phillips"),
        "handle": ("cylindrical", "bulbous", "fluted", "waisted"),
    },
    "flashlight": {
        "head": ("flared", "straight", "wide_lens"),
        "body": ("straight", "tapered", "grip_rings", "faceted"),
    },
    "spray_bottle": {
        "bottle": ("round", "flat", "waisted"),
        "trigger": ("straight", "curved", "double"),
    },
    "mug": {
        "profile": ("straight", "tapered", "barrel"),
        "handle": ("round", "d_shaped", "squared"),
    },
}
"""Discrete style axes per category, in the order they are dealt."""

EXTRA_STYLES: dict[str, dict[str, tuple[str, ...]]] = {
    "hammer": {"head": ("cross_peen", "thin_claw")},
    "spray_bottle": {"trigger": ("long", "plate")},
    "mug": {"profile": ("wide", "deep_barrel")},
}
"""Styles added to an axis for objects past the category's default count.

The first ``default_count`` objects of a category are dealt :data:`STYLES`
alone, so the default data set (and every figure measured on it) stays as it
was; asking for more objects (``--count hammer=30``) deals these too: thin
cross-peen and claw heads (5-16 mm thick, where the generator's others are
21-29 mm), trigger levers reaching down over the shoulder and flat plates,
mugs 10-13 cm wide and barrels bulging by a fifth or more.
"""

MAX_RIPPLES = 14
"""Most grip rings / grooves / fins on one part: long parts get a coarser pitch
instead of more faces."""
MIN_RESOLUTION = TOL.min_segments
"""Fewest segments around a circle (``resolution``); coarser circles are not round."""
MAX_RESOLUTION = 192
"""Most segments around a circle: four times the default, under 130k faces for the largest
object (a mug; faces grow with the square of the resolution), below the API's 200k-face
upload limit."""


def check_resolution(resolution: object) -> int:
    """``resolution`` as an int if it is a whole number in
    ``MIN_RESOLUTION..MAX_RESOLUTION``, else ``ValueError`` saying so."""
    if (isinstance(resolution, bool) or not isinstance(resolution, int | np.integer)
            or not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION):
        raise ValueError(f"resolution must be a whole number from {MIN_RESOLUTION} to "
                         f"{MAX_RESOLUTION}, got {str(resolution)[:24]}")
    return int(resolution)


@dataclass(frozen=True, eq=False)
class GeneratedObject:
    """One generated object with per-face ground-truth parts.

    Compared by identity (``eq=False``): its fields are arrays; compare
    ``vertices.tobytes()`` etc. to test equality of content.

    Attributes
    ----------
    name : str
        Unique name in a data set, ``<category>_<index:03d>``.
    category : str
        Key into :data:`planner.categories.CATEGORIES`.
    vertices : (V, 3) float64
        Vertex positions in metres, canonical category frame.
    faces : (F, 3) int64
        Triangles, counter-clockwise seen from outside.
    face_part : (F,) int64
        Index into ``part_names`` of the part each face belongs to.
    part_names : tuple of str
        The category's part names in category order.
    params : dict
        JSON-able shape parameters that were drawn: ``styles``, dimensions in
        metres, and dimensionless factors whose names end in ``_ratio`` or
        ``_fraction`` (``_deg`` for angles).
    seed : int
        Per-object seed the continuous parameters were drawn from.
    """

    name: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_names: tuple[str, ...]
    params: dict = field(default_factory=dict)
    seed: int = 0

    @property
    def functional_labels(self) -> dict[str, str]:
        """Default functional label of each part (from the category registry)."""
        cat = categories.get(self.category)
        return {p.name: p.functional_label for p in cat.parts}

    @property
    def extents(self) -> np.ndarray:
        """(3,) float64 axis-aligned extents in metres."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


# --------------------------------------------------------------------------- seeding


def object_seed(seed: int, category: str, index: int) -> int:
    """Per-object seed derived from the data-set seed, the category and the index."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(category.encode()), int(index)])
    # 32 bits keep the seed exact in JSON readers that use doubles (browsers).
    return int(ss.generate_state(1, np.uint32)[0])


def style_axes(category: str, index: int) -> dict[str, tuple[str, ...]]:
    """The style axes object ``index`` is dealt from: :data:`STYLES`, and from the
    category's default count on also :data:`EXTRA_STYLES`."""
    axes = STYLES[category]
    if index < categories.get(category).default_count:
        return axes
    extra = EXTRA_STYLES.get(category, {})
    return {axis: names + extra.get(axis, ()) for axis, names in axes.items()}


def object_styles(category: str, index: int, seed: int = 0) -> dict[str, str]:
    """Styles of object ``index``: each axis cycles with a seed-dependent offset.

    Axis ``j`` takes style ``(index + index // L + offset_j) mod n_j`` with
    ``L = lcm(n_0, ..., n_j)``: every axis shows all its styles within its
    first ``n_j`` objects, and for two axes the pairs run through all
    ``n_0 * n_1`` combinations before any repeats.
    """
    axes = style_axes(category, index)
    ss = np.random.SeedSequence([int(seed), zlib.crc32(category.encode()), 0x5717E5])
    offsets = ss.generate_state(len(axes))
    out, period = {}, 1
    for j, ((axis, names), off) in enumerate(zip(axes.items(), offsets, strict=True)):
        period = math.lcm(period, len(names))
        lap = index // period if j else 0
        out[axis] = names[(index + lap + int(off)) % len(names)]
    return out


class _Draw:
    """Draws uniform parameters from a Generator and records them by name."""

    def __init__(self, rng: np.random.Generator, params: dict):
        self.rng = rng
        self.params = params

    def __call__(self, name: str, lo: float, hi: float) -> float:
        x = float(self.rng.uniform(lo, hi))
        self.params[name] = x
        return x

    def flag(self, name: str, p: float) -> bool:
        x = bool(self.rng.random() < p)
        self.params[name] = x
        return x

    def set(self, name: str, value):
        """Record a derived value (e.g. after clamping)."""
        self.params[name] = float(value) if isinstance(value, float | np.floating) else value
        return value


# --------------------------------------------------------------------------- profiles


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _round_end(z: np.ndarray, length: float, floor: float) -> np.ndarray:
    """Factor ``(n,)`` that rounds a profile off over ``length`` at ``z = 0``.

    Quarter-ellipse from ``floor`` (fraction of the radius kept at the very
    end) to 1 at ``z = length``.
    """
    s = np.clip(1.0 - z / length, 0.0, 1.0)
    return floor + (1.0 - floor) * np.sqrt(1.0 - s * s)


def _end_spacing(z0: float, z1: float, n: int, dense: float = 0.1) -> np.ndarray:
    """``n`` increasing heights on ``[z0, z1]``, denser near both ends (cosine spacing
    over the first and last ``dense`` fraction)."""
    t = np.linspace(0.0, 1.0, n)
    # Blend linear and cosine spacing: cosine clusters samples where ends are rounded.
    c = 0.5 - 0.5 * np.cos(np.pi * t)
    w = dense / 0.5
    return z0 + (z1 - z0) * ((1 - w) * t + w * c)


def _periodic_spacing(
    z0: float, z1: float, n: int, g0: float, g1: float, pitch: float, per_pitch: int = 4
) -> np.ndarray:
    """Heights on ``[z0, z1]``: :func:`_end_spacing` outside ``[g0, g1]`` and a uniform
    ``per_pitch`` samples per period inside it, so ripples of period ``pitch``
    are resolved without aliasing."""
    g0, g1 = max(g0, z0), min(g1, z1)
    base = _end_spacing(z0, z1, n)
    dense = np.linspace(g0, g1, int(np.ceil((g1 - g0) / pitch * per_pitch)) + 1)
    return np.unique(np.concatenate([base[(base < g0) | (base > g1)], dense]))


# --------------------------------------------------------------------------- hammer


def _hammer(d: _Draw, styles: dict[str, str], res: int) -> list[tuple[str, Manifold]]:
    head_style, handle_style = styles["head"], styles["handle"]
    L = d("length", 0.26, 0.39)
    nseg = shapes.segments(res)
    nz = shapes.segments(res, 1.0)

    if head_style == "mallet":
        hr = d("head_radius", 0.017, 0.028)
        hz, ty, bw = 2 * hr, 2 * hr, 2 * hr
    else:
        hz = d("head_height", 0.022, 0.032)
        ty = d("head_thickness", *((0.008, 0.016) if head_style == "thin_claw"
                                   else (0.021, 0.029)))
        bw = d("eye_block_length", 0.026, 0.036)
        rf = d.set("face_radius", d("face_radius_ratio", 0.43, 0.56) * hz)
    if head_style == "cross_peen":
        # a flat plate tb thick (y) round a thicker eye block; ty is the eye's
        tb = d("blade_thickness", 0.005, 0.012)
        ty = d.set("head_thickness", tb * d("eye_thickness_ratio", 1.2, 2.0))

    # ---- head, built around z = 0 and lifted so its top is at z = L ----
    head: list[Manifold] = []
    if head_style == "mallet":
        hl = d("head_length", 0.075, 0.115)
        bulge = d("head_bulge_ratio", 0.0, 0.12)
        back = d("back_face_ratio", 0.85, 1.0)
        chamfer = d("face_chamfer_ratio", 0.1, 0.22) * hr
        x = _end_spacing(-hl / 2, hl / 2, nz, dense=0.2)
        v = 2 * x / hl
        rr = hr * (1 + bulge * (1 - v * v)) * np.where(v < 0, back + (1 - back) * (1 + v), 1.0)
        rr *= _round_end(x + hl / 2, chamfer, 0.8) * _round_end(hl / 2 - x, chamfer, 0.8)
        head.append(shapes.along_x(shapes.revolve(rr, x, n_segments=nseg)))
    elif head_style == "cross_peen":
        head.extend(_cross_peen(d, bw, ty, tb, hz, nseg))
    else:
        p = d("eye_block_exponent", 2.5, 6.0)
        block = _mf().Manifold.extrude(
            _mf().CrossSection([shapes.superellipse(nseg, bw / 2, ty / 2, p)]), hz
        )
        head.append(block.translate((0, 0, -hz / 2)))
        # Striking face: a revolved profile along +x with a neck and a chamfer.
        face_x = d("face_reach", 0.035, 0.055)
        rn = d("face_neck_ratio", 0.7, 0.9) * rf
        ch = d("face_chamfer_ratio", 0.08, 0.2) * rf
        xs = np.array(
            [0.0, bw / 2, bw / 2 + 0.45 * (face_x - bw / 2), face_x - 3 * ch, face_x - ch, face_x]
        )
        rb0 = 0.48 * min(ty, hz)
        rs = np.array([rb0, rb0, rn, rf, rf, rf - ch])
        xx = np.linspace(0, face_x, nz // 2)
        rr = np.interp(xx, xs, rs)
        head.append(shapes.along_x(shapes.revolve(rr, xx, n_segments=nseg)))
        if head_style in ("claw", "thin_claw"):
            head.append(_claw(d, bw, ty, hz, 0.0, nseg, nz))
        else:
            nl = d("peen_neck_length", 0.008, 0.02)
            rp = d("peen_neck_ratio", 0.55, 0.8) * rb0
            rball = d("ball_ratio", 0.8, 1.05) * rf
            x_ball = bw / 2 + nl + 0.8 * rball
            xx = np.linspace(0.0, x_ball + rball, 2 * nz // 3)
            zz = np.clip(xx - x_ball, -rball, rball)
            sphere = np.sqrt(np.maximum(rball**2 - zz**2, 0.0))
            neck = np.interp(xx, [0, bw / 2, bw / 2 + nl], [rb0, rb0, rp])
            rr = np.where(xx < x_ball, np.maximum(neck, sphere), sphere)
            rr[-1] = 0.0
            peen = shapes.revolve(rr, xx, n_segments=nseg).rotate((0, -90, 0))
            head.append(peen)
    top = max(h.bounding_box()[5] for h in head)
    zc = d.set("head_center_z", L - top)
    head = [h.translate((0.0, 0.0, zc)) for h in head]

    # ---- handle (revolved profile, optionally oval) ----
    nzh = shapes.segments(res, 0.75)
    r0 = d("handle_radius", 0.0115, 0.0155)
    oval = handle_style == "oval"
    aspect = d("handle_aspect_ratio", 1.3, 1.6) if oval else d("handle_aspect_ratio", 1.0, 1.15)
    sx, sy = np.sqrt(aspect), 1.0 / np.sqrt(aspect)
    z_top = zc + 0.25 * hz
    z = _end_spacing(0.0, z_top, nzh)
    u = z / z_top
    if handle_style == "tapered":
        k = d("taper_ratio", 0.25, 0.45)
        r = r0 * (1.0 + k * (0.5 - u))
    elif handle_style == "flared":
        f, w = d("flare_ratio", 0.15, 0.35), d("flare_length", 0.025, 0.05)
        r = r0 * (1.0 + f * np.exp(-((z / w) ** 2)))
    elif handle_style == "grip_rings":
        a, pitch = d("ring_depth_ratio", 0.06, 0.11), d("ring_pitch", 0.01, 0.016)
        grip = d("grip_fraction", 0.3, 0.5) * z_top
        pitch = d.set("ring_pitch", max(pitch, grip / MAX_RIPPLES))
        z = _periodic_spacing(0.0, z_top, nzh, 0.0, grip + pitch, pitch)
        u = z / z_top
        window = 1.0 - _smoothstep((z - grip) / (0.3 * pitch))
        r = r0 * (1.0 + a * window * (0.5 + 0.5 * np.cos(2 * np.pi * z / pitch)) ** 2)
    else:
        bulge = d("grip_bulge_ratio", 0.0, 0.12)
        r = r0 * (1.0 + bulge * np.sin(np.pi * np.clip(u / 0.6, 0, 1)))
    # Neck: the handle thins below the head so its top sits inside the eye.
    fit = 0.4 * min(ty / sy, bw / sx)
    r_neck = d.set("neck_radius", min(d("neck_ratio", 0.6, 0.85) * r0, fit))
    neck_len = d("neck_length", 0.03, 0.07)
    z_hb = zc - hz / 2
    s = _smoothstep((z - (z_hb - neck_len)) / neck_len)
    r = r * (1 - s) + r_neck * s
    r *= _round_end(z, d("butt_round", 0.003, 0.008), 0.55)
    handle = shapes.revolve(r, z, n_segments=nseg).scale((sx, sy, 1.0))

    return [("handle", handle)] + [("head", h) for h in head]


def _cross_peen(d: _Draw, bw: float, ty: float, tb: float, hz: float,
                nseg: int) -> list[Manifold]:
    """Eye block ``ty`` thick, a flat striking blade towards +x and a wedge peen towards
    -x, both ``tb`` thick (y), around ``z = 0``; the peen's edge runs along y."""
    mf = _mf()
    p = d("eye_block_exponent", 2.5, 6.0)
    eye = mf.Manifold.extrude(mf.CrossSection([shapes.superellipse(nseg, bw / 2, ty / 2, p)]), hz)
    reach = d("face_reach", 0.03, 0.05)
    peen = d("peen_length", 0.03, 0.05)
    edge = d("peen_edge_ratio", 0.05, 0.15) * hz
    e = TOL.embed
    blade = shapes.hull(np.array([[x, y, z] for x in (bw / 2 - e, reach)
                                  for y in (-tb / 2, tb / 2) for z in (-hz / 2, hz / 2)]))
    wedge = shapes.hull(np.array(
        [[-(bw / 2 - e), y, z] for y in (-tb / 2, tb / 2) for z in (-hz / 2, hz / 2)]
        + [[-(bw / 2 + peen), y, z] for y in (-tb / 2, tb / 2) for z in (-edge / 2, edge / 2)]))
    return [eye.translate((0, 0, -hz / 2)), blade, wedge]


def _claw(d: _Draw, bw: float, ty: float, hz: float, zc: float, nseg: int, nz: int) -> Manifold:
    """Curved, tapered split claw on the ``-x`` side of a hammer head."""
    length = d("claw_length", 0.04, 0.065)
    curl = np.deg2rad(d("claw_curl_deg", 15.0, 65.0))
    s = np.linspace(0.0, length, nz)
    phi = curl * (s / length) ** 1.5
    ds = np.gradient(s)
    x = -(bw / 2 - TOL.embed) - np.cumsum(np.cos(phi) * ds) + ds[0]
    zz = zc - np.cumsum(np.sin(phi) * ds) + ds[0] * np.sin(phi[0])
    path = np.column_stack([x, np.zeros_like(x), zz])
    tip_h = d("claw_tip_height_ratio", 0.12, 0.25) * hz
    tip_w = d("claw_tip_width_ratio", 0.7, 0.95) * ty
    t = s / length
    scale = np.column_stack(
        [(1 - t) * 0.95 * hz / 2 + t * tip_h / 2, (1 - t) * 0.95 * ty / 2 + t * tip_w / 2]
    )
    section = shapes.superellipse(max(16, nseg // 2), 1.0, 1.0, 4.0)
    claw = shapes.sweep(path, section, scale=scale)
    # V-shaped slot between the two claws, swept along the claw's centre line
    # and run past the tip so the cut goes through.
    root = d("claw_slot_root_fraction", 0.2, 0.45)
    k0 = int(root * (len(s) - 1))
    ext = path[-1] + (path[-1] - path[-2]) / np.linalg.norm(path[-1] - path[-2]) * 0.01
    slot_path = np.concatenate([path[k0:], ext[None]], axis=0)
    m = len(slot_path)
    slot_w = d("claw_slot_width_ratio", 0.15, 0.3) * ty
    ts = np.linspace(0.0, 1.0, m)
    slot_scale = np.column_stack([np.full(m, hz), 0.05 * ty + ts * slot_w])
    slot = shapes.sweep(slot_path, shapes.superellipse(16, 1.0, 0.5, 2.0), scale=slot_scale)
    return claw - slot


# --------------------------------------------------------------------------- screwdriver


def _screwdriver(d: _Draw, styles: dict[str, str], res: int) -> list[tuple[str, Manifold]]:
    mf = _mf()
    nseg = shapes.segments(res)
    nz = shapes.segments(res, 1.0)
    L = d("length", 0.16, 0.31)
    Lh = d.set("handle_length", min(d("handle_length_drawn", 0.075, 0.125), 0.6 * L))
    rh = d("handle_radius", 0.011, 0.017)
    rs = d("shaft_radius", 0.0022, 0.004)
    tip_len = d("tip_length", 0.008, 0.016)
    nose = d("nose_fraction", 0.15, 0.3) * Lh
    r_ferrule = max(2.2 * rs, 0.0045)

    z = _end_spacing(0.0, Lh, nz)
    u = z / Lh
    style = styles["handle"]
    if style == "bulbous":
        c = d("bulb_center_fraction", 0.3, 0.5)
        w = d("bulb_width_fraction", 0.2, 0.35)
        a = d("bulb_ratio", 0.15, 0.35)
        r = rh * (0.85 + a * np.exp(-(((u - c) / w) ** 2)))
    elif style == "waisted":
        c, a = d("waist_center_fraction", 0.45, 0.65), d("waist_ratio", 0.1, 0.22)
        r = rh * (1.0 - a * np.exp(-(((u - c) / 0.18) ** 2)))
    else:
        r = rh * (1.0 + d("handle_taper_ratio", -0.08, 0.08) * (0.5 - u))
    s = _smoothstep((z - (Lh - nose)) / nose)
    r = r * (1 - s) + r_ferrule * s
    r *= _round_end(z, d("butt_round_ratio", 0.25, 0.6) * rh, 0.45)
    handle = shapes.revolve(r, z, n_segments=nseg)
    if style == "fluted":
        k = d.set("flutes", int(round(d("flutes", 4.5, 8.49))))
        depth = d("flute_depth_ratio", 0.07, 0.14)
        phase = d("flute_phase", 0.0, 2 * np.pi / k)
        z0, z1 = 0.12 * Lh, Lh - 1.1 * nose

        def factor(theta, zv, k=k, depth=depth, phase=phase, z0=z0, z1=z1):
            win = _smoothstep((zv - z0) / (0.1 * Lh)) * _smoothstep((z1 - zv) / (0.1 * Lh))
            return 1.0 - depth * win * np.maximum(np.cos(k * (theta - phase)), 0.0) ** 2

        handle = shapes.radial_warp(handle, factor)

    shaft: list[Manifold] = []
    z_s0, z_s1 = Lh - 0.5 * nose, L - tip_len
    nseg_s = shapes.segments(res, 0.5)
    shaft.append(mf.Manifold.cylinder(z_s1 - z_s0, rs, rs, nseg_s).translate((0, 0, z_s0)))
    if d.flag("bolster", 0.5):
        bl = d("bolster_length", 0.006, 0.012)
        shaft.append(
            mf.Manifold.cylinder(bl + 0.5 * nose, 1.9 * rs, 1.9 * rs, 6).translate((0, 0, z_s0))
        )
    # The tip hull starts TOL.embed down inside the shaft: solids that only
    # touch along a face are not welded by the union.
    ring = np.concatenate(
        [
            np.column_stack([rs * shapes.circle(nseg_s), np.full(nseg_s, z)])
            for z in (z_s1 - TOL.embed, z_s1)
        ]
    )
    if styles["tip"] == "flat":
        w, th = d("blade_width_ratio", 1.9, 2.5) * rs, d("blade_thickness", 0.0005, 0.0009)
        edge = np.array(
            [[w / 2, th / 2, L], [-w / 2, th / 2, L], [w / 2, -th / 2, L], [-w / 2, -th / 2, L]]
        )
        shaft.append(shapes.hull(np.concatenate([ring, edge])))
    else:
        wing = d("phillips_wing_ratio", 0.3, 0.45) * rs
        th = 0.35 * rs
        for axis in (0, 1):
            e = np.zeros((4, 3))
            e[:, 2] = L
            e[:, axis] = [wing, -wing, wing, -wing]
            e[:, 1 - axis] = [th / 2, th / 2, -th / 2, -th / 2]
            shaft.append(shapes.hull(np.concatenate([ring, e])))
    return [("handle", handle)] + [("shaft", s_) for s_ in shaft]


# --------------------------------------------------------------------------- flashlight


def _flashlight(d: _Draw, styles: dict[str, str], res: int) -> list[tuple[str, Manifold]]:
    mf = _mf()
    nseg = shapes.segments(res)
    nz = shapes.segments(res, 0.75)
    L = d("length", 0.13, 0.34)
    rb = d("body_radius", 0.011, 0.02)
    Lhd = d("head_length_fraction", 0.18, 0.32) * L
    Lhd = d.set("head_length", float(np.clip(Lhd, 0.025, 0.09)))
    Lb = L - Lhd

    # ---- body ----
    body_style = styles["body"]
    z = _end_spacing(0.0, Lb + min(0.004, 0.3 * Lhd), nz)
    u = z / Lb
    if body_style == "tapered":
        k = d("tail_radius_ratio", 0.78, 0.92)
        r = rb * (k + (1 - k) * np.clip(u, 0, 1))
    elif body_style == "grip_rings":
        a, pitch = d("groove_depth_ratio", 0.05, 0.1), d("groove_pitch", 0.007, 0.013)
        g0, g1 = d("grip_start_fraction", 0.15, 0.3) * Lb, d("grip_end_fraction", 0.6, 0.85) * Lb
        pitch = d.set("groove_pitch", max(pitch, (g1 - g0) / MAX_RIPPLES))
        z = _periodic_spacing(0.0, Lb + min(0.004, 0.3 * Lhd), nz, g0 - pitch, g1 + pitch, pitch)
        u = z / Lb
        win = _smoothstep((z - g0) / pitch) * _smoothstep((g1 - z) / pitch)
        r = rb * (1 - a * win * (0.5 - 0.5 * np.cos(2 * np.pi * (z - g0) / pitch)) ** 2)
    elif body_style == "faceted":
        r = np.full_like(z, rb)
    else:
        r = rb * (1.0 + d("body_bulge_ratio", -0.05, 0.06) * np.sin(np.pi * np.clip(u, 0, 1)))
    r *= _round_end(z, d("tail_round_ratio", 0.2, 0.6) * rb, 0.6)
    r_top = float(r[-1])
    body = [shapes.revolve(r, z, n_segments=nseg)]
    if body_style == "faceted":
        # Polygonal grip section: a low-segment revolve between round end caps.
        k = d.set("facets", int(round(d("facets", 5.5, 8.49))))
        f0, f1 = d("facet_start_fraction", 0.1, 0.25) * Lb, d("facet_end_fraction", 0.6, 0.9) * Lb
        rk = rb * d("facet_radius_ratio", 1.03, 1.1) / np.cos(np.pi / k)
        body.append(mf.Manifold.cylinder(f1 - f0, rk, rk, k).translate((0, 0, f0)))
        r_top = max(r_top, rk) if f1 > Lb - 0.005 else r_top
    if d.flag("switch", 0.5):
        zs = d("switch_z", 0.5, 0.8) * Lb
        rsw = d("switch_radius", 0.003, 0.005)
        h = d("switch_height", 0.0015, 0.003)
        r_here = float(np.interp(zs, z, r))
        sw = mf.Manifold.cylinder(h + 3 * TOL.embed, rsw, rsw, shapes.segments(res, 0.5))
        body.append(shapes.along_x(sw).translate((r_here - 3 * TOL.embed, 0, zs)))

    # ---- head ----
    head_style = styles["head"]
    r_start = 1.04 * r_top
    if head_style == "flared":
        rh = rb * d("head_ratio", 1.25, 1.6)
        flare = d("flare_fraction", 0.45, 0.8)
    elif head_style == "wide_lens":
        rh = rb * d("head_ratio", 1.7, 2.3)
        flare = d("flare_fraction", 0.25, 0.45)
    else:
        rh = rb * d("head_ratio", 1.03, 1.12)
        flare = 0.2
    rh = d.set("head_radius", float(min(max(rh, r_start), 0.05)))
    zh = _end_spacing(Lb, L, nz)
    v = (zh - Lb) / Lhd
    if head_style == "wide_lens":
        # Concave flare: the radius rises fast at first, like a searchlight bowl.
        rr = r_start + (rh - r_start) * np.sqrt(np.clip(v / flare, 0, 1))
    else:
        rr = r_start + (rh - r_start) * _smoothstep(v / flare)
    if head_style == "straight" and d.flag("fins", 0.6):
        pitch = d.set(
            "fin_pitch", max(d("fin_pitch", 0.003, 0.006), 0.7 * Lhd / (MAX_RIPPLES // 2))
        )
        zh = _periodic_spacing(Lb, L, nz, Lb + 0.1 * Lhd, Lb + 0.8 * Lhd, pitch)
        v = (zh - Lb) / Lhd
        rr = r_start + (rh - r_start) * _smoothstep(v / flare)
        fin = (v > 0.15) & (v < 0.75)
        rr = rr * (1 - 0.06 * fin * (0.5 - 0.5 * np.cos(2 * np.pi * (zh - Lb) / pitch)))
    rr *= _round_end(L - zh, d("bezel_round_ratio", 0.1, 0.3) * rh, 0.85)
    head = shapes.revolve(rr, zh, n_segments=nseg)
    lens_r = d("lens_ratio", 0.75, 0.88) * rh
    depth = d("lens_depth", 0.0015, 0.005)
    recess = mf.Manifold.cylinder(depth + 0.01, lens_r, lens_r, nseg).translate((0, 0, L - depth))
    head = head - recess
    return [("body", b) for b in body] + [("head", head)]


# --------------------------------------------------------------------------- spray bottle


def _spray_bottle(d: _Draw, styles: dict[str, str], res: int) -> list[tuple[str, Manifold]]:
    mf = _mf()
    nseg = shapes.segments(res)
    nz = shapes.segments(res, 1.0)
    Lt = d("length", 0.195, 0.31)
    R = d("bottle_radius", 0.033, 0.05)
    rn = d("neck_radius", 0.011, 0.015)
    neck_h = d("neck_height", 0.018, 0.028)
    collar_h = d("collar_height", 0.012, 0.018)
    housing_h = d("housing_height", 0.035, 0.05)
    body_h = Lt - neck_h - collar_h - housing_h
    shoulder = d("shoulder_height", 0.025, 0.05)

    # ---- bottle ----
    style = styles["bottle"]
    z = _end_spacing(0.0, body_h, nz)
    u = z / body_h
    if style == "waisted":
        w, c = d("waist_ratio", 0.12, 0.22), d("waist_center_fraction", 0.4, 0.6)
        r = R * (1 - w * np.exp(-(((u - c) / 0.18) ** 2)))
    else:
        r = R * (1 + d("wall_bulge_ratio", -0.03, 0.05) * np.sin(np.pi * u))
    s = _smoothstep((z - (body_h - shoulder)) / shoulder)
    r = r * (1 - s) + rn * s
    r *= _round_end(z, d("base_round", 0.006, 0.014), 0.7)
    bottle = shapes.revolve(r, z, n_segments=nseg)
    if style == "flat":
        bottle = bottle.scale((d("flat_x_ratio", 1.05, 1.2), d("flat_y_ratio", 0.5, 0.7), 1.0))
    z_c0 = body_h + neck_h
    neck = mf.Manifold.cylinder(neck_h + 0.004 + TOL.embed, rn, rn, nseg).translate(
        (0, 0, body_h - 0.004)
    )

    # ---- trigger head ----
    rc = rn * d("collar_ratio", 1.15, 1.35)
    z_c1 = z_c0 + collar_h
    collar = mf.Manifold.cylinder(collar_h + TOL.embed, rc, rc, nseg).translate((0, 0, z_c0))
    xr = rc * d("rear_overhang_ratio", 0.9, 1.3)
    xfb = max(d("front_bottom_ratio", 0.5, 0.85) * d("front_reach", 0.032, 0.05), rc + 0.013)
    xf = d.set("front_reach_final", max(d.params["front_reach"], xfb + 0.006))
    drop = d("top_drop_fraction", 0.0, 0.4) * housing_h
    ty = d("housing_width", 0.02, 0.03)
    poly = np.array(
        [
            [-xr, z_c1 - TOL.embed],
            [xfb, z_c1 - TOL.embed],
            [xf, z_c1 + 0.35 * housing_h],
            [xf, Lt - drop],
            [-0.7 * xr, Lt],
            [-xr, Lt - 0.3 * housing_h],
        ]
    )
    housing = shapes.extrude_xz(poly, ty)
    rnoz = d("nozzle_radius", 0.003, 0.0055)
    lnoz = d("nozzle_length", 0.004, 0.01)
    z_noz = 0.5 * (z_c1 + 0.35 * housing_h + Lt - drop)
    nozzle = shapes.along_x(
        mf.Manifold.cylinder(lnoz + TOL.embed, rnoz, 0.85 * rnoz, shapes.segments(res, 0.5))
    ).translate((xf - TOL.embed, 0, z_noz))

    tstyle = styles["trigger"]
    if tstyle == "plate":
        th, tw = d("trigger_thickness", 0.0025, 0.004), d("trigger_width", 0.024, 0.034)
    else:
        th = d("trigger_thickness", 0.004, 0.007)
        wide = tstyle == "double"
        tw = d("trigger_width", 0.02, 0.026) if wide else d("trigger_width", 0.012, 0.02)
    x_t = rc + 0.004 + th / 2 + d("trigger_offset", 0.0, 0.004)
    x_t = min(x_t, xfb - th)
    z_t0 = z_c1 + 0.25 * housing_h
    if tstyle == "long":
        # down over the shoulder, tilted out enough to clear the bottle
        z_t1 = body_h - d("trigger_drop", 0.01, 0.03)
    else:
        z_t1 = body_h + 0.003 + (0.0 if tstyle == "double"
                                 else d("trigger_shortening", 0.0, 0.01))
    length = z_t0 - z_t1
    ss = np.linspace(0.0, 1.0, nz)
    if tstyle == "long":
        clear = float(np.interp(z_t1, z, r)) * d.params.get("flat_x_ratio", 1.0) + th + 0.003
        tilt = max(np.deg2rad(d("trigger_tilt_deg", 5.0, 15.0)),
                   float(np.arctan2(clear - x_t, length)))
        phi = np.full_like(ss, d.set("trigger_tilt", tilt))
    elif tstyle in ("straight", "plate"):
        tilt = np.deg2rad(d("trigger_tilt_deg", 3.0, 15.0))
        phi = np.full_like(ss, tilt)
    elif tstyle == "curved":
        phi = np.deg2rad(d("trigger_curl_deg", 30.0, 60.0)) * ss**2
    else:
        phi = np.deg2rad(d("trigger_curl_deg", 10.0, 25.0)) * np.sin(np.pi * ss) ** 2
    ds = length / (nz - 1)
    tx = x_t + np.concatenate([[0.0], np.cumsum(np.sin(phi[1:]) * ds)])
    tz = z_t0 - np.concatenate([[0.0], np.cumsum(np.cos(phi[1:]) * ds)])
    path = np.column_stack([tx, np.zeros_like(tx), tz])
    trigger = shapes.sweep(path, shapes.superellipse(max(16, nseg // 2), th / 2, tw / 2, 4.0))
    return [("bottle", bottle), ("bottle", neck)] + [
        ("trigger_head", m) for m in (collar, housing, nozzle, trigger)
    ]


# --------------------------------------------------------------------------- mug


def _mug(d: _Draw, styles: dict[str, str], res: int) -> list[tuple[str, Manifold]]:
    nseg = shapes.segments(res)
    nz = shapes.segments(res, 0.5)
    H = d("height", 0.075, 0.125)
    R = d("radius", 0.032, 0.048)
    t = d("wall", 0.0028, 0.006)
    tb = d("base", 0.005, 0.011)

    # Outer radius as a function of height: r(z) = R * (c0 + c1 u + c2 u^2), u = z / H.
    profile = styles["profile"]
    if profile == "tapered":
        k = d("base_radius_ratio", 0.72, 0.88)
        coef = (k, 1.0 - k, 0.0)
    elif profile in ("barrel", "deep_barrel"):
        bulge = d("barrel_ratio", *((0.08, 0.16) if profile == "barrel" else (0.18, 0.3)))
        coef = (1.0 - bulge, 4.0 * bulge, -4.0 * bulge)
    else:
        flare = d("flare_ratio", -0.03, 0.05)
        coef = (1.0, flare, 0.0)
    if profile == "wide":
        R = d.set("radius", d("wide_radius", 0.05, 0.065))

    def Rz(zv, coef=coef):
        u = np.asarray(zv, dtype=np.float64) / H
        return R * (coef[0] + coef[1] * u + coef[2] * u * u)

    cb = d("foot_round", 0.002, 0.005)
    fi = d("inner_fillet", 0.003, 0.008)
    zr = H - t / 2
    a = np.linspace(-np.pi / 2, 0.0, 6)
    foot = np.column_stack([Rz(0.0) - cb + cb * np.cos(a), cb + cb * np.sin(a)])
    zo = np.linspace(cb, zr, nz)[1:]
    outer = np.column_stack([Rz(zo), zo])
    a = np.linspace(0.0, np.pi, 10)[1:-1]
    rim = np.column_stack([Rz(zr) - t / 2 + t / 2 * np.cos(a), zr + t / 2 * np.sin(a)])
    zi = np.linspace(zr, tb + fi, nz)
    inner = np.column_stack([Rz(zi) - t, zi])
    a = np.linspace(0.0, -np.pi / 2, 6)[1:]
    ci = Rz(tb + fi) - t - fi
    fillet = np.column_stack([ci + fi * np.cos(a), tb + fi + fi * np.sin(a)])
    poly = np.concatenate([[[0.0, 0.0]], foot, outer, rim, inner, fillet, [[0.0, tb]]])
    body = shapes.revolve_polygon(poly, n_segments=nseg)

    # ---- handle: a section swept along a planar loop in x-z, both ends in the wall ----
    hw = d("handle_width", 0.008, 0.015)
    ht = d("handle_thickness", 0.006, 0.011)
    z_top = H - d("handle_top_gap", 0.008, 0.02) - ht / 2
    z_bot = max(tb + ht / 2 + 0.004, d("handle_bottom_fraction", 0.12, 0.32) * H)
    z_bot = d.set("handle_bottom_z", min(z_bot, z_top - 0.035))
    half = 0.5 * (z_top - z_bot)
    zc = 0.5 * (z_top + z_bot)
    zs = np.linspace(z_bot, z_top, 32)
    x0 = float(Rz(zs).max()) + d("handle_clearance", 0.0, 0.003)
    reach = d("handle_reach", 0.017, 0.03)
    hstyle = styles["handle"]
    if hstyle == "round":
        egg = d("handle_egg_ratio", -0.25, 0.25)
        th_ = np.linspace(np.pi / 2, -np.pi / 2, 64)
        loop = np.column_stack(
            [x0 + reach * np.cos(th_) * (1 + egg * np.sin(th_)), zc + half * np.sin(th_)]
        )
    elif hstyle == "d_shaped":
        straight = d("handle_straight_fraction", 0.15, 0.45) * reach
        straight = d.set(
            "handle_straight", float(max(0.0, min(straight, reach - np.sqrt(0.8 * ht * half))))
        )
        th_ = np.linspace(np.pi / 2, -np.pi / 2, 64)
        arc = np.column_stack(
            [x0 + straight + (reach - straight) * np.cos(th_), zc + half * np.sin(th_)]
        )
        loop = np.concatenate([[[x0, z_top]], arc, [[x0, z_bot]]])
    else:
        # Corner radius above the half thickness, or the swept tube folds over.
        rc = max(0.8 * ht, d("handle_corner_drawn", 0.005, 0.009))
        rc = d.set("handle_corner", float(min(rc, 0.9 * min(reach, half))))
        slant = d("handle_slant_fraction", -0.2, 0.2) * reach
        a1 = np.linspace(np.pi / 2, 0.0, 12)
        a2 = np.linspace(0.0, -np.pi / 2, 12)
        xo_t, xo_b = x0 + reach + slant / 2, x0 + reach - slant / 2
        c1 = np.column_stack([xo_t - rc + rc * np.cos(a1), z_top - rc + rc * np.sin(a1)])
        c2 = np.column_stack([xo_b - rc + rc * np.cos(a2), z_bot + rc + rc * np.sin(a2)])
        loop = np.concatenate([[[x0, z_top]], c1, c2, [[x0, z_bot]]])
    ends = np.array([[Rz(z_top) - t / 2, z_top], [Rz(z_bot) - t / 2, z_bot]])
    loop = np.concatenate([ends[:1], loop, ends[1:]])
    loop = shapes.resample_polyline(loop, shapes.segments(res, 1.25))
    path = np.column_stack([loop[:, 0], np.zeros(len(loop)), loop[:, 1]])
    p = d("handle_section_exponent", 2.0, 3.5)
    section = shapes.superellipse(max(16, nseg // 2), ht / 2, hw / 2, p)
    handle = shapes.sweep(path, section)
    return [("body", body), ("handle", handle)]


_BUILDERS: dict[str, Callable[[_Draw, dict[str, str], int], list[tuple[str, Manifold]]]] = {
    "hammer": _hammer,
    "screwdriver": _screwdriver,
    "flashlight": _flashlight,
    "spray_bottle": _spray_bottle,
    "mug": _mug,
}
"""Geometry builder per category; each returns ``(part name, solid)`` pieces."""


def _mf():
    import manifold3d

    return manifold3d


# --------------------------------------------------------------------------- public API


def generate_object(
    category: str, index: int, seed: int = 0, *, resolution: int = 48
) -> GeneratedObject:
    """Generate object ``index`` of ``category`` for data-set seed ``seed``.

    Parameters
    ----------
    category : str
        A key of :data:`planner.categories.CATEGORIES`.
    index : int
        Index of the object within its category (>= 0).
    seed : int
        Data-set seed; the per-object seed is :func:`object_seed`.
    resolution : int
        Segments around a full circle (profiles are sampled comparably);
        48 gives roughly 2k-12k faces per object.

    Returns
    -------
    GeneratedObject
        Watertight single-body mesh in the canonical frame with per-face parts.
    """
    cat = categories.get(category)
    if category not in _BUILDERS:
        raise KeyError(f"no generator for category {category!r}")
    resolution = check_resolution(resolution)
    oseed = object_seed(seed, category, index)
    styles = object_styles(category, index, seed)
    params: dict = {
        "dataset_seed": int(seed),
        "index": int(index),
        "styles": dict(styles),
        "resolution": resolution,
    }
    draw = _Draw(np.random.default_rng(oseed), params)
    pieces = _BUILDERS[category](draw, styles, int(resolution))
    part_names = cat.part_names
    label = {p: i for i, p in enumerate(part_names)}
    vertices, faces, face_part = shapes.to_arrays([(label[p], m) for p, m in pieces])
    name = f"{category}_{index:03d}"
    present = np.bincount(face_part, minlength=len(part_names))
    if np.any(present == 0):
        missing = [p for p, c in zip(part_names, present, strict=True) if c == 0]
        raise RuntimeError(f"{name}: part(s) {missing} vanished in the union")
    if shapes.n_components(faces) != 1:
        raise RuntimeError(f"{name}: generated mesh is not a single body")
    return GeneratedObject(
        name=name,
        category=category,
        vertices=vertices,
        faces=faces,
        face_part=face_part,
        part_names=part_names,
        params=params,
        seed=oseed,
    )


def part_meshes(
    category: str, index: int, seed: int = 0, *, resolution: int = 48
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each part of object ``index`` as its own closed solid, before the union.

    Same parameters as :func:`generate_object`. Returns ``{part name:
    (vertices (V, 3) float64 metres, faces (F, 3) int64)}``; the faces of the
    generated object labelled with a part lie on that part's surface, which
    makes this the reference for checking labels and for measuring parts.
    """
    cat = categories.get(category)
    oseed = object_seed(seed, category, index)
    styles = object_styles(category, index, seed)
    draw = _Draw(np.random.default_rng(oseed), {})
    pieces = _BUILDERS[category](draw, styles, int(resolution))
    out = {}
    for part in cat.part_names:
        own = [(0, m) for p, m in pieces if p == part]
        v, f, _ = shapes.to_arrays(own)
        out[part] = (v, f)
    return out


def default_counts() -> dict[str, int]:
    """Default number of objects per category (the paper's data set, 68 objects)."""
    return {name: cat.default_count for name, cat in categories.CATEGORIES.items()}


def generate_dataset(
    counts: Mapping[str, int] | None = None,
    seed: int = 0,
    *,
    resolution: int = 48,
    progress: Callable[[int, int], None] | None = None,
) -> list[GeneratedObject]:
    """Generate ``counts[category]`` objects per category (default: :func:`default_counts`).

    ``progress(done, total)`` is called after each object. Objects are ordered
    by category (registry order for the defaults, mapping order otherwise),
    then by index.
    """
    counts = default_counts() if counts is None else dict(counts)
    for c in counts:
        categories.get(c)
    check_resolution(resolution)  # before the first object is built
    total = sum(counts.values())
    out: list[GeneratedObject] = []
    for category, n in counts.items():
        for i in range(int(n)):
            out.append(generate_object(category, i, seed, resolution=resolution))
            if progress is not None:
                progress(len(out), total)
    log.info("generated %d objects (seed %d, resolution %d)", total, seed, resolution)
    return out


def write_dataset(
    objects: Sequence[GeneratedObject],
    out_dir: Path,
    *,
    fmt: str = "ply",
    seed: int | None = None,
) -> Path:
    """Write meshes, per-face part files and a manifest; return the manifest path.

    Layout: ``out_dir/<category>/<name>.<fmt>``, ``out_dir/<category>/<name>.parts.json``
    and ``out_dir/manifest.json``. Face ``i`` of each mesh file is face ``i`` of
    the object, so ``face_parts[i]`` labels it: PLY is written here as binary
    with float64 vertices (exact round trip), OBJ through trimesh with 10
    decimals and without any merging.

    Parameters
    ----------
    objects : sequence of GeneratedObject
    out_dir : Path
    fmt : {"ply", "obj"}
    seed : int, optional
        Generator seed to record in the manifest; by default the ``dataset_seed``
        the objects were generated with (``None`` if they disagree).
    """
    import trimesh  # lazy: only the writer needs it

    if fmt not in ("ply", "obj"):
        raise ValueError(f"unsupported mesh format {fmt!r} (use 'ply' or 'obj')")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries, counts = [], {}
    for obj in objects:
        cat_dir = out_dir / obj.category
        cat_dir.mkdir(exist_ok=True)
        mesh_path = cat_dir / f"{obj.name}.{fmt}"
        parts_path = cat_dir / f"{obj.name}.parts.json"
        if fmt == "ply":
            _write_ply(mesh_path, obj.vertices, obj.faces)
        else:
            mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False, validate=False)
            mesh.export(mesh_path, file_type="obj", digits=10, include_normals=False)
        names = np.asarray(obj.part_names, dtype=object)[obj.face_part].tolist()
        parts = {
            "name": obj.name,
            "category": obj.category,
            "faces": int(len(obj.faces)),
            "part_names": list(obj.part_names),
            "face_parts": names,
            "functional_labels": obj.functional_labels,
            "params": obj.params,
            "seed": int(obj.seed),
        }
        parts_path.write_text(json.dumps(parts))
        counts[obj.category] = counts.get(obj.category, 0) + 1
        entries.append(
            {
                "name": obj.name,
                "category": obj.category,
                "mesh": mesh_path.relative_to(out_dir).as_posix(),
                "parts": parts_path.relative_to(out_dir).as_posix(),
                "faces": int(len(obj.faces)),
                "vertices": int(len(obj.vertices)),
                "extents": [float(x) for x in obj.extents],
                "seed": int(obj.seed),
            }
        )
    if seed is None:
        seeds = {o.params.get("dataset_seed") for o in objects}
        seed = seeds.pop() if len(seeds) == 1 else None
    manifest = {"seed": seed, "counts": counts, "format": fmt, "objects": entries}
    path = out_dir / "manifest.json"
    path.write_text(json.dumps(manifest, indent=1))
    return path


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY with float64 vertices ``(V, 3)`` and int32 faces ``(F, 3)``,
    written in the given order."""
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment PartGrasp generated object, metres\n"
        f"element vertex {len(vertices)}\n"
        "property double x\nproperty double y\nproperty double z\n"
        f"element face {len(faces)}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    face_rec = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face_rec["n"] = 3
    face_rec["v"] = faces
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
        fh.write(face_rec.tobytes())
