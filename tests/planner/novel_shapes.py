"""Objects built another way than planner.dataset, with known parts, to test part naming.

Each is a ``planner.dataset.GeneratedObject`` (mesh, part of every face).
The generator revolves profiles and sweeps sections; these are trimesh
primitives (boxes, cylinders, tori, trimesh's own revolve) united and cut
with manifold3d, in the canonical category frame. The part of every face is
manifold3d's provenance (``planner.shapes.to_arrays``), as in the generator,
so the known answer is exact. Sizes are those the generator does not make:
a cross-peen head 6 mm thick, a barrel mug, a mug 10 cm wide, a spray
bottle with a box trigger.
"""

from __future__ import annotations

import manifold3d as mf
import numpy as np
import trimesh
from trimesh import creation

from planner import categories, shapes
from planner.dataset import GeneratedObject


def _solid(mesh: trimesh.Trimesh) -> mf.Manifold:
    m = mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
                            tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))
    if m.status() != mf.Error.NoError or m.is_empty():
        raise RuntimeError(f"not a closed solid: {m.status()}")
    return m


def _at(mesh: trimesh.Trimesh, xyz) -> trimesh.Trimesh:
    mesh.apply_translation(xyz)
    return mesh


def _object(name: str, category: str, pieces: list[tuple[str, mf.Manifold]]) -> GeneratedObject:
    """The union of ``(part name, solid)`` pieces, its base moved to z = 0."""
    names = categories.get(category).part_names
    v, f, label = shapes.to_arrays([(names.index(p), s) for p, s in pieces])
    v = v - np.array([0.0, 0.0, v[:, 2].min()])
    return GeneratedObject(name, category, v, f, label, names, params={"source": "novel"})


def cross_peen_hammer(thickness: float = 0.006) -> GeneratedObject:
    """Round handle (r 12 mm, 0.30 m) under a flat head ``thickness`` thick (y), 11 cm long.

    The head is a plate with a wedge peen towards -x; an eye block 24 mm wide
    holds the handle's top, as on a real hammer.
    """
    handle = _at(creation.cylinder(radius=0.012, height=0.30, sections=40), (0, 0, 0.15))
    eye = _at(creation.box((0.03, 0.024, 0.028)), (0, 0, 0.30))
    plate = _at(creation.box((0.075, thickness, 0.028)), (0.0225, 0, 0.30))
    peen = trimesh.convex.convex_hull(np.array([
        [-0.014, s * thickness / 2, z] for s in (-1, 1) for z in (0.286, 0.314)
    ] + [[-0.055, s * 0.001, z] for s in (-1, 1) for z in (0.288, 0.312)]))
    return _object("cross_peen_hammer", "hammer", [
        ("handle", _solid(handle)), ("head", _solid(eye)), ("head", _solid(plate)),
        ("head", _solid(peen))])


def _cup(radius_of_z, height: float, wall: float, base: float) -> tuple[mf.Manifold, mf.Manifold]:
    """Outer solid and inner cavity of a cup whose outer radius is ``radius_of_z(z)``."""
    z = np.linspace(0.0, height, 40)
    r = radius_of_z(z)
    outer = creation.revolve(np.column_stack([np.r_[0.0, r, 0.0], np.r_[0.0, z, height]]),
                             sections=64)
    zi = np.linspace(base, height + 0.01, 40)
    ri = radius_of_z(np.minimum(zi, height)) - wall
    inner = creation.revolve(np.column_stack([np.r_[0.0, ri, 0.0], np.r_[base, zi, zi[-1]]]),
                             sections=64)
    return _solid(outer), _solid(inner)


def barrel_mug() -> GeneratedObject:
    """Barrel cup (radius 36 mm at the ends, 44 mm at mid-height, 10 cm tall), torus handle."""
    height = 0.10

    def radius(z):
        u = z / height
        return 0.036 + 0.032 * u * (1 - u)

    outer, cavity = _cup(radius, height, 0.004, 0.008)
    ring = creation.torus(major_radius=0.028, minor_radius=0.0055, major_sections=48,
                          minor_sections=16)
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    ring = _at(ring, (0.046, 0, 0.052))
    body = outer - cavity
    handle = _solid(ring) - cavity
    return _object("barrel_mug", "mug", [("body", body), ("handle", handle)])


def wide_mug() -> GeneratedObject:
    """Straight cup 10 cm wide and 8 cm tall with a squared handle of three bars."""
    outer, cavity = _cup(lambda z: np.full_like(z, 0.05), 0.08, 0.004, 0.007)
    bars = [
        _at(creation.box((0.032, 0.012, 0.009)), (0.060, 0, 0.066)),
        _at(creation.box((0.032, 0.012, 0.009)), (0.060, 0, 0.018)),
        _at(creation.box((0.009, 0.012, 0.057)), (0.0725, 0, 0.042)),
    ]
    handle = _solid(bars[0])
    for b in bars[1:]:
        handle = handle + _solid(b)
    return _object("wide_mug", "mug", [("body", outer - cavity), ("handle", handle - cavity)])


def box_trigger_spray_bottle() -> GeneratedObject:
    """Cylindrical bottle (r 40 mm) with a cone shoulder, neck, box housing and a flat trigger."""
    z = np.array([0.0, 0.15, 0.18, 0.18])
    r = np.array([0.04, 0.04, 0.013, 0.0])
    bottle = creation.revolve(np.column_stack([np.r_[0.0, r], np.r_[0.0, z]]), sections=64)
    neck = _at(creation.cylinder(radius=0.013, height=0.03, sections=40), (0, 0, 0.19))
    collar = _at(creation.cylinder(radius=0.017, height=0.016, sections=40), (0, 0, 0.21))
    housing = _at(creation.box((0.075, 0.026, 0.045)), (0.012, 0, 0.238))
    nozzle = creation.cylinder(radius=0.005, height=0.012, sections=24)
    nozzle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))
    nozzle = _at(nozzle, (0.053, 0, 0.245))
    trigger = creation.box((0.007, 0.018, 0.05))
    trigger.apply_transform(trimesh.transformations.rotation_matrix(0.25, (0, 1, 0)))
    trigger = _at(trigger, (0.034, 0, 0.205))
    return _object("box_trigger_spray_bottle", "spray_bottle", [
        ("bottle", _solid(bottle)), ("bottle", _solid(neck)),
        ("trigger_head", _solid(collar)), ("trigger_head", _solid(housing)),
        ("trigger_head", _solid(nozzle)), ("trigger_head", _solid(trigger))])
