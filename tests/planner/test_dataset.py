"""Tests for the familiar-object generator (planner.dataset, planner.shapes)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import trimesh

from planner import categories, dataset, shapes
from planner.shapes import TOL

EPS = TOL.position


@pytest.fixture(scope="module")
def objects() -> list[dataset.GeneratedObject]:
    """The default data set (68 objects, seed 0)."""
    return dataset.generate_dataset()


def by_category(objects, category):
    return [o for o in objects if o.category == category]


def tm(obj) -> trimesh.Trimesh:
    return trimesh.Trimesh(obj.vertices, obj.faces, process=False)


def part_vertices(obj, part: str) -> np.ndarray:
    """(n, 3) vertices of the faces labelled ``part``."""
    k = obj.part_names.index(part)
    return obj.vertices[np.unique(obj.faces[obj.face_part == k])]


# --------------------------------------------------------------------------- contract


def test_default_counts_match_paper(objects):
    counts = {c: len(by_category(objects, c)) for c in categories.CATEGORIES}
    assert counts == {
        "hammer": 20,
        "screwdriver": 18,
        "flashlight": 15,
        "spray_bottle": 5,
        "mug": 10,
    }
    assert len({o.name for o in objects}) == 68
    assert objects[7].name == "hammer_007"


def test_meshes_are_watertight_single_bodies(objects):
    for o in objects:
        m = tm(o)
        assert o.vertices.dtype == np.float64 and o.vertices.shape[1] == 3
        assert o.faces.dtype == np.int64 and o.faces.shape[1] == 3
        assert m.is_watertight, o.name
        assert m.is_winding_consistent, o.name
        assert m.volume > 0, o.name
        assert m.body_count == 1, o.name
        assert shapes.n_components(o.faces) == 1
        assert m.euler_number == (0 if o.category == "mug" else 2), o.name


def test_every_face_labelled_and_every_part_present(objects):
    for o in objects:
        cat = categories.get(o.category)
        assert o.part_names == cat.part_names
        assert o.face_part.shape == (len(o.faces),)
        assert o.face_part.dtype == np.int64
        counts = np.bincount(o.face_part, minlength=len(o.part_names))
        assert len(counts) == len(o.part_names), o.name
        assert np.all(counts > 20), (o.name, counts)
        assert o.functional_labels == {p.name: p.functional_label for p in cat.parts}


def test_sizes_and_canonical_frame(objects):
    for o in objects:
        lo, hi = categories.get(o.category).length_m
        v = o.vertices
        assert lo <= o.extents[2] <= hi, (o.name, o.extents)
        assert abs(v[:, 2].min()) < EPS, o.name  # bottom / butt end at z = 0
        # The bottom sits on the z axis: the lowest ring is centred on it.
        bottom = v[v[:, 2] < EPS]
        assert np.abs(bottom[:, :2].mean(axis=0)).max() < 1e-3, o.name
        assert 1500 <= len(o.faces) <= 13000, (o.name, len(o.faces))


def test_resolution_controls_face_count():
    coarse = dataset.generate_object("flashlight", 2, resolution=24)
    fine = dataset.generate_object("flashlight", 2, resolution=64)
    assert len(coarse.faces) < 0.5 * len(fine.faces)
    assert tm(coarse).is_watertight and tm(fine).is_watertight
    assert coarse.params["length"] == fine.params["length"]


def test_unknown_category_raises():
    with pytest.raises(KeyError):
        dataset.generate_object("teapot", 0)
    with pytest.raises(KeyError):
        dataset.generate_dataset({"teapot": 1})


# --------------------------------------------------------------------------- labels


@pytest.mark.parametrize("category", list(categories.CATEGORIES))
def test_faces_lie_on_their_own_part(category):
    """Provenance check: a face labelled p lies on part p's own surface, not the other's."""
    obj = dataset.generate_object(category, 3)
    parts = dataset.part_meshes(category, 3)
    centers = tm(obj).triangles_center
    rng = np.random.default_rng(0)
    for k, name in enumerate(obj.part_names):
        idx = np.flatnonzero(obj.face_part == k)
        idx = rng.choice(idx, size=min(300, len(idx)), replace=False)
        own = trimesh.Trimesh(*parts[name], process=False)
        other = trimesh.Trimesh(*parts[obj.part_names[1 - k]], process=False)
        _, d_own, _ = trimesh.proximity.closest_point(own, centers[idx])
        _, d_other, _ = trimesh.proximity.closest_point(other, centers[idx])
        assert d_own.max() < EPS, (name, d_own.max())
        assert np.mean(d_other < EPS) < 0.02, name


def test_hammer_parts(objects):
    for o in by_category(objects, "hammer"):
        p = o.params
        L = o.extents[2]
        assert abs(L - p["length"]) < EPS
        head, handle = part_vertices(o, "head"), part_vertices(o, "handle")
        # Head at the top, handle below the head's centre and running from z = 0.
        assert head[:, 2].min() > 0.7 * L, o.name
        assert handle[:, 2].max() < p["head_center_z"] + EPS, o.name
        assert handle[:, 2].min() < EPS and handle[:, 2].max() > 0.75 * L
        # The head is a cross piece along x, much wider than the handle.
        head_w = np.ptp(head[:, 0])
        grip = handle[(handle[:, 2] > 0.2 * L) & (handle[:, 2] < 0.6 * L)]
        handle_w = np.ptp(grip[:, :2], axis=0).max()
        assert 0.06 < head_w < 0.14, (o.name, head_w)
        assert head_w > 2.0 * handle_w, o.name
        assert 0.018 < handle_w < 0.045, (o.name, handle_w)
        if p["styles"]["head"] != "mallet":
            # Flat striking face towards +x: a regular polygon of radius rf - chamfer.
            m = tm(o)
            on_face = (m.face_normals[:, 0] > 1 - 1e-9) & (o.face_part == 0)
            x_face = m.triangles_center[on_face][:, 0]
            assert np.ptp(x_face) < EPS and x_face[0] > 0.03
            r = p["face_radius"] * (1 - p["face_chamfer_ratio"])
            polygon = 24 * r * r * np.sin(2 * np.pi / 48)
            assert m.area_faces[on_face].sum() == pytest.approx(polygon, rel=1e-4)
        if p["styles"]["head"] == "claw":
            # The claw points to -x and curls down: its tip is below the head's centre.
            tip = head[head[:, 0] < head[:, 0].min() + 0.002]
            assert head[:, 0].min() < -0.04 and tip[:, 2].mean() < p["head_center_z"], o.name


def test_screwdriver_parts(objects):
    for o in by_category(objects, "screwdriver"):
        p = o.params
        shaft, handle = part_vertices(o, "shaft"), part_vertices(o, "handle")
        assert handle[:, 2].min() < EPS
        assert handle[:, 2].max() < p["handle_length"] + EPS
        assert shaft[:, 2].max() == pytest.approx(p["length"], abs=EPS)
        # Exposed shaft: a 24-gon prism of the drawn radius between the handle
        # (or the hexagonal bolster above it) and the tip.
        z0 = p["handle_length"] + (p["bolster_length"] if p["bolster"] else 0.0)
        z1 = p["length"] - p["tip_length"]
        m = tm(o)
        tri = m.triangles[o.face_part == 0]
        side = (np.abs(m.face_normals[o.face_part == 0][:, 2]) < 1e-6) & np.all(
            (tri[..., 2] > z0 - EPS) & (tri[..., 2] < z1 + EPS), axis=1
        )
        mid = tri[side].reshape(-1, 3)
        r = np.hypot(mid[:, 0], mid[:, 1])
        assert side.sum() >= 24
        assert r.max() < p["shaft_radius"] + EPS
        assert r.min() > p["shaft_radius"] * np.cos(np.pi / 24) - EPS
        assert np.hypot(handle[:, 0], handle[:, 1]).max() > 2.5 * p["shaft_radius"]


def test_flashlight_parts(objects):
    for o in by_category(objects, "flashlight"):
        p = o.params
        L = p["length"]
        z_joint = L - p["head_length"]
        head, body = part_vertices(o, "head"), part_vertices(o, "body")
        assert head[:, 2].min() > z_joint - EPS
        assert body[:, 2].max() < z_joint + EPS
        # Lens recess: the top face of the head is a disc at L - depth of the lens radius.
        lens = head[np.abs(head[:, 2] - (L - p["lens_depth"])) < EPS]
        assert np.hypot(lens[:, 0], lens[:, 1]).max() == pytest.approx(
            p["lens_ratio"] * p["head_radius"], abs=EPS
        )


def test_spray_bottle_parts(objects):
    for o in by_category(objects, "spray_bottle"):
        p = o.params
        trig, bottle = part_vertices(o, "trigger_head"), part_vertices(o, "bottle")
        body_h = p["length"] - p["neck_height"] - p["collar_height"] - p["housing_height"]
        assert trig[:, 2].min() > body_h, o.name
        assert bottle[:, 2].max() < body_h + p["neck_height"] + 0.002, o.name
        # Nozzle towards +x: the trigger head reaches far out in +x, barely in -x.
        assert trig[:, 0].max() > 1.5 * -trig[:, 0].min(), o.name
        nozzle_tip = p["front_reach_final"] + p["nozzle_length"]
        assert trig[:, 0].max() == pytest.approx(nozzle_tip, abs=EPS)


def test_mug_is_open_cup_with_loop_handle(objects):
    for o in by_category(objects, "mug"):
        p = o.params
        m = tm(o)
        assert m.euler_number == 0  # genus 1: the handle loop
        body, handle = part_vertices(o, "body"), part_vertices(o, "handle")
        H = p["height"]
        r_out = np.hypot(body[:, 0], body[:, 1]).max()
        # A solid cylinder would fill pi r^2 H; the cup wall is a small fraction of it.
        assert m.volume < 0.45 * np.pi * r_out**2 * H, o.name
        # The axis crosses the solid only at the floor: z in [0, base].
        axis = o.vertices[np.hypot(o.vertices[:, 0], o.vertices[:, 1]) < EPS]
        np.testing.assert_allclose(np.sort(axis[:, 2]), [0.0, p["base"]], atol=EPS)
        inside = m.contains([[0, 0, 0.5 * p["base"]], [0, 0, 0.5 * (p["base"] + H)]])
        assert inside.tolist() == [True, False]
        # Handle towards +x, outside the wall, attached between base and rim.
        assert handle[:, 0].min() > 0.5 * r_out
        assert handle[:, 0].max() > r_out + 0.01
        assert np.abs(handle[:, 1]).max() < 0.01
        assert handle[:, 2].min() > p["base"] and handle[:, 2].max() < H


@pytest.mark.parametrize("seed", [1, 4, 6])
def test_mug_handles_attach_at_both_ends_for_other_seeds(seed):
    """Genus 1 needs both handle ends inside the wall, also on steep barrel walls."""
    for o in dataset.generate_dataset({"mug": 10}, seed=seed, resolution=24):
        assert tm(o).euler_number == 0, o.name


# --------------------------------------------------------------------------- seeding


def test_deterministic_for_a_seed(tmp_path):
    a = dataset.generate_object("hammer", 4, seed=11)
    b = dataset.generate_object("hammer", 4, seed=11)
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.faces.tobytes() == b.faces.tobytes()
    assert a.face_part.tobytes() == b.face_part.tobytes()
    assert a.params == b.params and a.seed == b.seed
    dataset.write_dataset([a], tmp_path / "a")
    dataset.write_dataset([b], tmp_path / "b")
    for suffix in ("hammer/hammer_004.ply", "hammer/hammer_004.parts.json", "manifest.json"):
        assert (tmp_path / "a" / suffix).read_bytes() == (tmp_path / "b" / suffix).read_bytes()


def test_different_seed_or_index_differs():
    a = dataset.generate_object("mug", 1, seed=0)
    b = dataset.generate_object("mug", 1, seed=1)
    c = dataset.generate_object("mug", 2, seed=0)
    assert a.seed != b.seed != c.seed
    assert a.params["height"] != b.params["height"]
    assert a.params["height"] != c.params["height"]


def test_object_seed_depends_only_on_seed_category_index():
    small = dataset.generate_dataset({"spray_bottle": 1, "hammer": 2}, seed=5)
    big = dataset.generate_dataset({"hammer": 3, "spray_bottle": 4}, seed=5)
    same = {o.name: o for o in big}
    for o in small:
        assert same[o.name].vertices.tobytes() == o.vertices.tobytes()
        assert same[o.name].seed == dataset.object_seed(5, o.category, int(o.name[-3:]))


def test_progress_callback():
    calls = []
    dataset.generate_dataset(
        {"mug": 2, "screwdriver": 1}, progress=lambda i, n: calls.append((i, n))
    )
    assert calls == [(1, 3), (2, 3), (3, 3)]


# --------------------------------------------------------------------------- variety


def test_every_style_occurs(objects):
    for category, axes in dataset.STYLES.items():
        objs = by_category(objects, category)
        for axis, names in axes.items():
            seen = {o.params["styles"][axis] for o in objs}
            assert seen == set(names), (category, axis, seen)
        if all(len(objs) >= len(n) for n in axes.values()):
            combos = {tuple(o.params["styles"].values()) for o in objs}
            assert len(combos) >= min(len(objs), int(np.prod([len(n) for n in axes.values()])))


def test_instances_are_not_scaled_copies(objects):
    """Scale-free shape descriptors differ between every pair in a category."""

    def descriptor(o):
        # Extents of each part and the fill ratio, all relative to the length:
        # identical for two uniformly scaled copies.
        L = o.extents[2]
        out = [np.ptp(part_vertices(o, p), axis=0) / L for p in o.part_names]
        return np.append(np.concatenate(out), tm(o).volume / np.prod(o.extents))

    for category in categories.CATEGORIES:
        desc = [descriptor(o) for o in by_category(objects, category)]
        for a, b in itertools.combinations(desc, 2):
            assert np.abs(a - b).max() > 0.005, category
        # Lengths span a good part of the category's range.
        lengths = [o.extents[2] for o in by_category(objects, category)]
        lo, hi = categories.get(category).length_m
        assert np.ptp(lengths) > 0.3 * (hi - lo), category


# --------------------------------------------------------------------------- files


@pytest.mark.parametrize("fmt", ["ply", "obj"])
def test_written_files_round_trip(tmp_path, fmt):
    objs = dataset.generate_dataset({c: 1 for c in categories.CATEGORIES}, seed=3, resolution=24)
    manifest_path = dataset.write_dataset(objs, tmp_path, fmt=fmt)
    manifest = json.loads(manifest_path.read_text())
    assert manifest["seed"] == 3
    assert manifest["counts"] == {c: 1 for c in categories.CATEGORIES}
    assert [e["name"] for e in manifest["objects"]] == [o.name for o in objs]
    for o, entry in zip(objs, manifest["objects"], strict=True):
        assert entry["mesh"] == f"{o.category}/{o.name}.{fmt}"
        mesh = trimesh.load(tmp_path / entry["mesh"], process=False)
        np.testing.assert_array_equal(mesh.faces, o.faces)
        np.testing.assert_allclose(
            mesh.vertices, o.vertices, rtol=0, atol=1e-9 if fmt == "obj" else 0
        )
        assert mesh.is_watertight
        parts = json.loads((tmp_path / entry["parts"]).read_text())
        assert parts["faces"] == entry["faces"] == len(mesh.faces)
        assert entry["vertices"] == len(mesh.vertices)
        np.testing.assert_allclose(entry["extents"], o.extents)
        assert parts["part_names"] == list(o.part_names)
        assert parts["face_parts"] == [o.part_names[k] for k in o.face_part]
        assert parts["functional_labels"] == o.functional_labels
        assert parts["seed"] == entry["seed"] == o.seed
        assert parts["params"] == json.loads(json.dumps(o.params))


def test_write_rejects_unknown_format(tmp_path):
    with pytest.raises(ValueError):
        dataset.write_dataset([], tmp_path, fmt="stl")


# --------------------------------------------------------------------------- shapes


def test_sweep_torus_known_volume():
    """A closed-ish sweep: a tube bent along a half circle has Pappus volume."""
    R, r, n = 0.05, 0.01, 200
    t = np.linspace(0.0, np.pi, n)
    path = np.column_stack([R * np.cos(t), np.zeros(n), R * np.sin(t)])
    solid = shapes.sweep(path, shapes.circle(64, r))
    polygon = 32 * r * r * np.sin(2 * np.pi / 64)
    assert solid.volume() == pytest.approx(polygon * np.pi * R, rel=1e-3)
    assert solid.genus() == 0


def test_to_arrays_labels_follow_provenance():
    a = shapes.revolve(np.full(8, 0.01), np.linspace(0.0, 0.1, 8), n_segments=32)
    b = _box(0.06, 0.02, 0.02, z=0.1)
    v, f, label = shapes.to_arrays([(5, a), (9, b)])
    centers = v[f].mean(axis=1)
    # The box is centred at z = 0.1 with half height 0.01: its faces lie in z >= 0.09.
    assert set(np.unique(label)) == {5, 9}
    assert np.all(centers[label == 9][:, 2] >= 0.09 - 1e-12)
    assert np.all(centers[label == 5][:, 2] <= 0.09 + 1e-12)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.body_count == 1


def _box(sx: float, sy: float, sz: float, *, z: float = 0.0):
    import manifold3d

    return manifold3d.Manifold.cube((sx, sy, sz), center=True).translate((0.0, 0.0, z))


def test_extra_styles_come_after_the_default_count_and_leave_the_default_set_alone(objects):
    extra = {c: [dataset.generate_object(c, i, 0) for i in range(n, n + len(axes) * 5)]
             for c, n, axes in ((c, categories.get(c).default_count, dataset.EXTRA_STYLES[c])
                                for c in dataset.EXTRA_STYLES)}
    for category, objs in extra.items():
        for axis, names in dataset.EXTRA_STYLES[category].items():
            assert set(names) <= {o.params["styles"][axis] for o in objs}, (category, axis)
            assert not {o.params["styles"][axis] for o in by_category(objects, category)} & set(
                names)
        for o in objs:
            m = tm(o)
            assert m.is_watertight and m.body_count == 1, o.name
            assert np.all(np.bincount(o.face_part, minlength=2) > 20), o.name
            lo, hi = categories.get(category).length_m
            assert lo <= o.extents[2] <= hi, (o.name, o.extents)
    for o in extra["hammer"]:
        if o.params["styles"]["head"] == "cross_peen":
            # the blades reaching out in +-x are as thin as drawn
            head = part_vertices(o, "head")
            blade = head[np.abs(head[:, 0]) > 0.6 * o.params["eye_block_length"]]
            assert np.ptp(blade[:, 1]) <= o.params["blade_thickness"] + EPS, o.name
            assert o.params["blade_thickness"] <= 0.012
    for o in extra["spray_bottle"]:
        if o.params["styles"]["trigger"] == "long":
            trig = part_vertices(o, "trigger_head")
            body_h = o.params["length"] - sum(o.params[k] for k in (
                "neck_height", "collar_height", "housing_height"))
            assert trig[:, 2].min() < body_h - 0.009, o.name  # down over the shoulder
    wide = [o for o in extra["mug"] if o.params["styles"]["profile"] == "wide"]
    assert wide and all(np.ptp(part_vertices(o, "body")[:, 1]) > 0.099 for o in wide)
