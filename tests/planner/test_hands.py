"""Hand descriptors, the built-in hands and the pybullet collision wrapper."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from planner.grasp_planner import close_fingers, execute_grasp_at, hand_pose
from planner.hands import (
    BUILTIN_HANDS,
    HandDescriptorError,
    get_hand,
    load_hand,
)
from planner.sim import TOL as SIM_TOL
from planner.sim import GraspSim, convex_patches


def test_builtin_registry_lists_both_hands():
    assert {"panda", "barrett_bh8"} <= set(BUILTIN_HANDS)
    for path in BUILTIN_HANDS.values():
        assert path.is_file()


def test_panda_joints_and_fingers():
    h = get_hand("panda")
    assert h.joint_names == ("panda_finger_joint1", "panda_finger_joint2")
    assert [j.type for j in h.joints] == ["prismatic", "prismatic"]
    assert [(j.lower, j.upper) for j in h.joints] == [(0.0, 0.04), (0.0, 0.04)]
    assert [f.name for f in h.fingers] == ["left", "right"]
    np.testing.assert_allclose(h.preshape, [0.04, 0.04])
    np.testing.assert_allclose(h.finger_limits(), [0.04, 0.04])
    np.testing.assert_allclose(h.finger_joint_values([0.01, 0.03]), [0.03, 0.01])
    np.testing.assert_allclose(h.T_hand_tcp[:3, 3], [0, 0, 0.1034])
    assert abs(h.approach_tcp @ h.principal_axis_tcp) < 1e-12


def test_barrett_has_three_fingers_with_two_coupled_joints():
    h = get_hand("barrett_bh8")
    assert len(h.fingers) == 3
    assert all(len(f.joints) >= 2 for f in h.fingers)
    assert len(h.joint_names) == 8  # 2 spread + 3 x (proximal, distal)
    q = h.finger_joint_values([1.0, 0.5, 0.0])
    assert q[h.joint_index("bh_f1_proximal_joint")] == pytest.approx(1.0)
    assert q[h.joint_index("bh_f1_distal_joint")] == pytest.approx(0.3429)
    assert q[h.joint_index("bh_f2_distal_joint")] == pytest.approx(0.5 * 0.3429)
    # The proximal limit (2.443 rad) ends the closing just before the distal one
    # (0.838 / 0.3429 = 2.4439).
    np.testing.assert_allclose(h.finger_limits(), 2.443, rtol=1e-12)
    q = h.apply_mimic(np.where(np.array(h.joint_names) == "bh_f1_spread_joint", 0.7, 0.0))
    assert q[h.joint_index("bh_f2_spread_joint")] == pytest.approx(0.7)


def _descriptor(name="panda"):
    return json.loads(BUILTIN_HANDS[name].read_text())


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("gcp_tcp"), "missing key 'gcp_tcp'"),
        (lambda d: d.update(principal_axis_tcp=[0, 0, 1]), "perpendicular"),
        (lambda d: d["fingers"][0]["joints"][0].update(joint="nope"), "unknown movable joint"),
        (lambda d: d["preshape"].update(panda_finger_joint1=0.5), "outside its limits"),
        (lambda d: d.update(urdf="missing.urdf"), "does not exist"),
        (lambda d: d["fingers"][1]["joints"][0].update(joint="panda_finger_joint1"),
         "already driven"),
    ],
)
def test_invalid_descriptors_raise_clear_errors(tmp_path, edit, message):
    d = _descriptor()
    d["urdf"] = str(BUILTIN_HANDS["panda"].parent / d["urdf"])
    edit(d)
    path = tmp_path / "hand.json"
    path.write_text(json.dumps(d))
    with pytest.raises(HandDescriptorError, match=message):
        load_hand(path)


def test_user_hand_from_copied_assets_resolves_meshes_next_to_urdf(tmp_path, monkeypatch):
    # A user's hand: URDF + meshes in one folder, descriptor elsewhere, run from a third cwd.
    shutil.copytree(BUILTIN_HANDS["panda"].parent, tmp_path / "myhand")
    d = _descriptor()
    d["name"] = "my_panda"
    d.pop("urdf")
    desc = tmp_path / "desc" / "my.json"
    desc.parent.mkdir()
    desc.write_text(json.dumps(d))
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    with pytest.raises(HandDescriptorError, match="urdf"):
        load_hand(desc)
    h = load_hand(desc, urdf=tmp_path / "myhand" / "panda_hand.urdf")
    assert h.name == "my_panda" and h.urdf.parent == (tmp_path / "myhand").resolve()
    box = trimesh.creation.box((0.03, 0.1, 0.1))
    with GraspSim(box.vertices, box.faces, h) as sim:
        assert sim.link_names == ("panda_hand", "panda_leftfinger", "panda_rightfinger")


@pytest.fixture(scope="module")
def slab():
    """A box 0.03 m thick along y: the Panda closes on it at 0.015 m per finger."""
    return trimesh.creation.box((0.04, 0.03, 0.04))


def _side_pose(hand):
    # Approach along -x onto the origin, fingers closing along y.
    return hand_pose(hand, np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.zeros(3))


def test_closing_stops_on_contact(slab):
    hand = get_hand("panda")
    with GraspSim(slab.vertices, slab.faces, hand) as sim:
        sim.set_hand(_side_pose(hand), hand.preshape)
        q, touched = close_fingers(sim)
        assert touched.all()
        # Stopped within a bisected 1 mm step of the faces at y = +-0.015, not inside.
        assert np.all(q >= 0.015 - 1e-4) and np.all(q <= 0.015 + 0.001 / 8 + 1e-6)
        clear = sim.link_clearance(0.01)
        assert clear[1:].min() > -1e-4 and clear[1:].max() < 0.0015


def test_closing_on_nothing_reaches_the_limit(slab):
    hand = get_hand("panda")
    with GraspSim(slab.vertices, slab.faces, hand) as sim:
        T = _side_pose(hand)
        T[:3, 3] += [0.0, 0.0, 0.5]  # far above the slab
        sim.set_hand(T, hand.preshape)
        q, touched = close_fingers(sim)
        assert not touched.any()
        np.testing.assert_allclose(q, 0.0)
        assert sim.queries < 12  # conservative advancement: not 40 single steps


def test_barrett_closing_respects_coupling(slab):
    hand = get_hand("barrett_bh8")
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.2, sections=64)
    with GraspSim(cyl.vertices, cyl.faces, hand) as sim:
        T = hand_pose(hand, np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.zeros(3))
        sim.set_hand(T, hand.preshape)
        q, touched = close_fingers(sim)
        assert touched.all()
        for f in hand.fingers:
            prox, dist = (hand.joint_index(j.joint) for j in f.joints)
            assert q[dist] == pytest.approx(0.3429 * q[prox])
            assert 0.1 < q[prox] < 2.44


def test_finger_wholly_inside_counts_as_collision():
    hand = get_hand("panda")
    big = trimesh.creation.box((0.3, 0.3, 0.3))
    T = _side_pose(hand)  # TCP at the box centre: fingers 0.15 m deep inside
    with GraspSim(big.vertices, big.faces, hand, object_shape="trimesh") as sim:
        sim.set_hand(T, hand.preshape)
        assert sim.closest(0.005).link.size == 0  # the hollow mesh alone does not see it
        assert sim.links_inside()[1:].all()
        out = execute_grasp_at(sim, hand, T)
        assert out.collision and not out.success
    with GraspSim(big.vertices, big.faces, hand) as sim:  # convex patches
        out = execute_grasp_at(sim, hand, T)
        assert out.collision and not out.success


@pytest.fixture(scope="module")
def mug():
    """A generated mug: concave (cup, handle, rim), ~9k faces."""
    from planner.dataset import generate_dataset

    o = generate_dataset({"mug": 1}, seed=0)[0]
    return trimesh.Trimesh(o.vertices, o.faces, process=False)


def test_convex_patches_partition_the_faces_into_locally_convex_pieces(mug):
    patches = convex_patches(mug.vertices, mug.faces)
    idx = np.sort(np.concatenate(patches))
    np.testing.assert_array_equal(idx, np.arange(len(mug.faces)))
    normals, faces, v = mug.face_normals, mug.faces, mug.vertices
    for p in patches:
        vi = np.unique(faces[p])
        assert len(p) == 1 or len(vi) <= SIM_TOL.patch_vertices
        # No patch vertex above any patch face's plane by more than the tolerance.
        above = v[vi] @ normals[p].T - np.einsum("ij,ij->i", normals[p], v[faces[p, 0]])
        assert above.max() <= SIM_TOL.patch_concavity + 1e-12
    # A convex box is one piece; the concave mug needs many.
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    assert len(convex_patches(box.vertices, box.faces)) == 1
    assert len(patches) > 50



def _patches_recursive(v, f, max_vertices, concavity):
    """The decomposition as a plain recursion: split at the median centroid along the
    longest extent until a node is one face or small and locally convex."""
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal = cross / np.linalg.norm(cross, axis=1)[:, None]
    offset = np.einsum("ij,ij->i", normal, tri[:, 0])

    def split(idx):
        if len(idx) == 1:
            return [idx]
        vi = np.unique(f[idx])
        if len(idx) <= 2 * max_vertices and len(vi) <= max_vertices and \
                (v[vi] @ normal[idx].T - offset[idx]).max() <= concavity:
            return [idx]
        c = tri[idx].mean(axis=1)
        order = np.argsort(c[:, np.argmax(np.ptp(c, axis=0))], kind="stable")
        half = len(idx) // 2
        return split(idx[order[half:]]) + split(idx[order[:half]])

    return split(np.arange(len(f)))


def test_convex_patches_are_those_of_the_plain_recursion(mug):
    """The level-by-level batches give the same patches, faces and order as the recursion."""
    for max_vertices, concavity in ((SIM_TOL.patch_vertices, SIM_TOL.patch_concavity),
                                    (16, 1e-3)):
        got = convex_patches(mug.vertices, mug.faces, max_vertices=max_vertices,
                             concavity=concavity)
        want = _patches_recursive(mug.vertices, mug.faces, max_vertices, concavity)
        assert len(got) == len(want)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))


def _random_near_poses(hand, mesh, n, seed):
    """Hand poses with the GCP a few mm off random surface points (some overlapping)."""
    from scipy.spatial.transform import Rotation

    pts, fi = mesh.sample(n, return_index=True, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for p, f, k in zip(pts, fi, range(n), strict=True):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=seed * 1000 + k).as_matrix()
        T[:3, 3] = p - T[:3, :3] @ hand.gcp_tcp + mesh.face_normals[f] * rng.uniform(0.0, 0.01)
        q = hand.lower + rng.uniform(0.0, 1.0, len(hand.joints)) * (hand.upper - hand.lower)
        out.append((T, q))
    return out


@pytest.mark.parametrize("hand_name", ["panda", "barrett_bh8"])
def test_patch_clearance_is_a_tight_lower_bound_of_the_exact_mesh(mug, hand_name):
    """Convex patches vs the exact concave triangle mesh, link by link: never farther
    (conservative advancement stays safe, no overlap is missed), and within the
    concavity tolerance (fingers stop at most that much early)."""
    hand = get_hand(hand_name)
    poses = _random_near_poses(hand, mug, 20, seed=5)
    with GraspSim(mug.vertices, mug.faces, hand) as fast, \
            GraspSim(mug.vertices, mug.faces, hand, object_shape="trimesh") as exact:
        assert fast.pieces > 50 and exact.pieces == 1
        near = 0
        for T, q in poses:
            fast.set_hand(T, q)
            exact.set_hand(T, q)
            a, b = fast.link_clearance(0.01), exact.link_clearance(0.01)
            seen = np.isfinite(b) & (b > 0)  # outside, within range of the exact mesh
            assert np.isfinite(a[seen]).all()
            assert np.all(a[seen] <= b[seen] + 2e-5)
            assert np.all(a[seen] >= b[seen] - SIM_TOL.patch_concavity - 2e-5)
            assert np.all(a[np.isfinite(b) & (b < 0)] < 0)  # overlaps are seen by both
            near += int(seen.sum())
        assert near >= 10


def test_patch_decomposition_is_cached_by_mesh_content(tmp_path, mug):
    hand = get_hand("panda")
    with GraspSim(mug.vertices, mug.faces, hand, cache_dir=tmp_path) as sim:
        pieces = sim.pieces
    files = list(tmp_path.glob("patches-*.obj"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    with GraspSim(mug.vertices, mug.faces, hand, cache_dir=tmp_path) as sim:
        assert sim.pieces == pieces  # loaded, not rewritten
    assert files[0].stat().st_mtime_ns == stamp
    moved = mug.vertices + [0.001, 0.0, 0.0]
    with GraspSim(moved, mug.faces, hand, cache_dir=tmp_path):
        pass
    assert len(list(tmp_path.glob("patches-*.obj"))) == 2
