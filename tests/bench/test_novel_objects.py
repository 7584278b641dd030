"""Known answers for the novel-object set (bench/novel_objects.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from bench import novel_objects as no


def test_polygon_distance_is_exact_and_signed():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    q = np.array([[0.5, 0.5], [2.0, 0.5], [0.5, 0.9], [2.0, 2.0]])
    assert no.polygon2d(square, q) == pytest.approx([-0.5, 1.0, -0.1, np.sqrt(2)])


def test_the_banded_grid_keeps_every_sign_and_the_exact_values_near_the_surface():
    f = no.sphere([0.0, 0.0, 0.0], 0.03)
    voxel = 0.001
    values, origin = no.sample_grid(f, np.array([[-0.03] * 3, [0.03] * 3]), voxel)
    axes = [origin[k] + voxel * np.arange(values.shape[k]) for k in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    full = f(P).reshape(values.shape)
    inner = (slice(1, -1),) * 3  # the outer layer is set outside on purpose
    assert (np.sign(values[inner]) == np.sign(full[inner])).all()
    near = np.abs(full) < 2 * voxel
    assert np.abs(values - full)[near].max() < 1e-12


def test_two_labelled_spheres_give_one_closed_body_with_parts_by_side():
    left, right = no.sphere([-0.02, 0, 0], 0.025), no.sphere([0.02, 0, 0], 0.025)
    spec = no.ImplicitSpec(name="pair", category="mug", groups=(("body", left),
                                                                ("handle", right)),
                           bounds=np.array([[-0.05, -0.03, -0.03], [0.05, 0.03, 0.03]]),
                           voxel=0.0008, blend=0.0)
    obj = no.polygonise(spec)
    m = obj.mesh()
    assert m.is_watertight and m.body_count == 1
    assert no.MIN_FACES <= len(m.faces) <= no.MAX_FACES
    # two overlapping balls: volume of the union within 2 % (lens overlap subtracted)
    r, d = 0.025, 0.04
    lens = np.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    assert m.volume == pytest.approx(2 * 4 / 3 * np.pi * r**3 - lens, rel=0.02)
    c = m.triangles_center
    assert (obj.face_parts[c[:, 0] < -0.002] == "body").all()
    assert (obj.face_parts[c[:, 0] > 0.002] == "handle").all()


def test_an_extra_wide_mug_is_wider_than_the_panda_opening_with_its_handle_at_plus_x():
    obj = no.polygonise(no.implicit_spec("mug", no.MUG_STYLES.index("extra_wide")))
    m = obj.mesh()
    assert m.is_watertight and m.body_count == 1
    assert no.MIN_FACES <= len(m.faces) <= no.MAX_FACES
    body = m.vertices[np.unique(m.faces[obj.part_faces("body")])]
    handle = m.triangles_center[obj.part_faces("handle")]
    assert np.ptp(body[:, 1]) > 0.08  # the Panda opens 8 cm
    assert m.bounds[0, 2] == pytest.approx(0.0, abs=1e-3)  # base at z = 0
    assert handle[:, 0].min() > 0.8 * body[:, 0].max()  # handle outside the body, at +x
    assert abs(handle[:, 1]).max() < 0.01  # in the x-z plane
    # open at the top: a ray down the axis meets the inside of the base, not a lid
    hit, _, _ = m.ray.intersects_location([[0, 0, 0.3]], [[0, 0, -1.0]], multiple_hits=False)
    assert hit[0, 2] < 0.02


def test_a_thin_cross_peen_hammer_in_its_canonical_frame():
    spec = no.implicit_spec("hammer", no.HAMMER_STYLES.index("thin_cross_peen"))
    obj = no.polygonise(spec)
    m = obj.mesh()
    assert m.is_watertight and m.body_count == 1
    head = m.triangles_center[obj.part_faces("head")]
    handle = m.triangles_center[obj.part_faces("handle")]
    length = m.bounds[1, 2] - m.bounds[0, 2]
    assert m.bounds[0, 2] == pytest.approx(0.0, abs=1e-3) and 0.25 <= length <= 0.4
    assert head[:, 2].min() > 0.85 * handle[:, 2].max() - 0.02  # the head on top
    peen = head[head[:, 0] < -0.02]  # beyond the eye, where the handle blends in
    assert np.ptp(peen[:, 1]) < 0.018  # thin across
    # the striking face at +x is a round face, the peen at -x a thin wedge
    face = head[head[:, 0] > 0.025]
    edge = peen[peen[:, 0] < -(spec.params["peen_length"] - 0.004)]
    assert np.ptp(face[:, 2]) > 0.015 and np.ptp(edge[:, 2]) < 0.006


def test_the_set_is_deterministic_and_follows_the_seed():
    a = no.implicit_spec("spray_bottle", 3)
    b = no.implicit_spec("spray_bottle", 3)
    c = no.implicit_spec("spray_bottle", 3, seed=no.SEED + 1)
    assert a.params == b.params and a.params["style"] == "shroud"
    assert a.params != c.params
    P = np.random.default_rng(0).uniform(-0.1, 0.3, size=(500, 3))
    assert np.array_equal(a.solid(P), b.solid(P))


def test_every_category_has_eight_styles_and_an_unknown_one_is_refused():
    assert all(len(styles) == no.PER_CATEGORY for _, styles in no.BUILDERS.values())
    with pytest.raises(ValueError, match="unknown category"):
        no.specs(["teapot"])


def test_write_set_gives_ply_and_parts_per_face(tmp_path):
    spec = no.ImplicitSpec(name="ball", category="mug",
                           groups=(("body", no.sphere([0, 0, 0.03], 0.03)),),
                           bounds=np.array([[-0.03, -0.03, 0.0], [0.03, 0.03, 0.06]]),
                           voxel=0.001)
    obj = no.polygonise(spec)
    no.write_set([obj], tmp_path)
    m = trimesh.load(tmp_path / "mug" / "ball.ply", process=False)
    parts = json.loads((tmp_path / "mug" / "ball.parts.json").read_text())
    assert len(parts["face_parts"]) == len(m.faces) == len(obj.faces)
    assert np.allclose(m.vertices, obj.vertices)
    assert json.loads((tmp_path / "manifest.json").read_text())[0]["name"] == "ball"
