"""SDF per face: known values on a cylinder and a box, CGAL's sampling and filters, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from planner import sdf


def _cylinder(radius=0.02, height=0.3, sections=64, subdiv=0):
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    for _ in range(subdiv):
        m = m.subdivide()
    return m


def test_disk_samples_follow_cgal_vogel_pattern():
    s = sdf.disk_samples(25)
    assert s.shape == (25, 3)
    np.testing.assert_allclose(s[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.hypot(s[:, 0], s[:, 1]), np.arange(25) / 25, atol=1e-12)
    golden = (3.0 - math.sqrt(5.0)) * math.pi
    np.testing.assert_allclose(math.atan2(s[1, 1], s[1, 0]), golden, atol=1e-12)
    assert np.all(s[:, 2] == 1.0)


def test_plane_basis_is_cgal_rule_and_orthonormal():
    n = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8], [0.48, 0.6, 0.64]])
    b1, b2 = sdf.plane_basis(n)
    np.testing.assert_allclose(b1[0], [1, 0, 0])  # a == 0 -> x axis
    np.testing.assert_allclose(b1[2], [0, 1, 0])  # b == 0 -> y axis
    for x in (b1, b2):
        np.testing.assert_allclose(np.linalg.norm(x, axis=1), 1.0)
        np.testing.assert_allclose(np.einsum("ij,ij->i", x, n), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", b1, b2), 0.0, atol=1e-12)


def test_robust_mean_rejects_outliers_like_cgal():
    d = np.array(
        [
            [1.0, 1.0, 1.1, 0.9, 10.0],  # 10 is > 1.5 MAD from the median: dropped
            [2.0, np.nan, np.nan, np.nan, np.nan],  # one ray: its length
            [np.nan] * 5,  # no ray: NaN
            [1.0, 3.0, np.nan, np.nan, np.nan],  # even count: both kept, mean 2
        ]
    )
    out = sdf.robust_mean(d, np.ones(5))
    np.testing.assert_allclose(out[[0, 1, 3]], [1.0, 2.0, 2.0])
    assert np.isnan(out[2])


def test_cylinder_sdf_is_near_its_diameter_away_from_the_caps():
    m = _cylinder(subdiv=1)
    raw = sdf.compute_sdf(m.vertices, m.faces)
    c = m.triangles_center
    side = (np.abs(m.face_normals[:, 2]) < 1e-6) & (np.abs(c[:, 2]) < 0.15 - 0.06)
    assert side.sum() > 100
    assert not np.any(np.isnan(raw))
    med = float(np.median(raw[side]))
    # the 120 degree cone averages chords 2 r cos(phi) and tilted ones 2 r / cos(t)
    assert abs(med - 0.04) < 0.1 * 0.04, med
    assert float(np.std(raw[side])) < 0.05 * 0.04


def test_box_sdf_is_its_thickness_on_the_large_faces():
    m = trimesh.creation.box(extents=[0.2, 0.2, 0.02])
    for _ in range(4):
        m = m.subdivide()
    raw = sdf.compute_sdf(m.vertices, m.faces)
    c = m.triangles_center
    centre = (
        (np.abs(m.face_normals[:, 2]) > 0.99) & (np.abs(c[:, 0]) < 0.05) & (np.abs(c[:, 1]) < 0.05)
    )
    # rays within 60 degrees of the normal cross the slab: 0.02 / cos(angle)
    exp = np.mean(
        0.02 / np.cos(np.arctan(np.hypot(*sdf.disk_samples(25)[:, :2].T) * math.tan(math.pi / 3)))
    )
    np.testing.assert_allclose(np.median(raw[centre]), exp, rtol=0.1)
    assert 0.02 <= np.median(raw[centre]) < 0.03


def test_face_adjacency_skips_boundary_and_non_manifold_edges():
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 4], [1, 5, 2]])
    adj = sdf.face_adjacency(faces)
    # edge (0, 2) is shared by three faces: left out; edge (1, 2) by faces 0 and 3
    assert adj.tolist() == [[0, 3]]


def test_fill_missing_uses_neighbours_then_minimum():
    values = np.array([1.0, np.nan, 3.0, np.nan])
    adj = np.array([[0, 1], [1, 2]])  # face 3 is isolated
    out = sdf.fill_missing(values, adj)
    np.testing.assert_allclose(out, [1.0, 2.0, 3.0, 1.0])
    with pytest.raises(ValueError):
        sdf.fill_missing(np.full(3, np.nan), adj)


def test_bilateral_window_and_constant_values():
    assert [sdf.window_size(n) for n in (1000, 2000, 8000, 10000, 50000)] == [1, 2, 3, 3, 6]
    m = _cylinder(sections=16)
    adj = sdf.face_adjacency(m.faces)
    out = sdf.bilateral_smooth(np.full(len(m.faces), 0.5), adj)
    np.testing.assert_allclose(out, 0.5)


@pytest.mark.parametrize("window", [3, 8, 40])  # 40: past float64, one product per ring
def test_ring_neighbourhoods_match_breadth_first_search(window):
    import networkx as nx

    m = _cylinder(sections=12)
    adj = sdf.face_adjacency(m.faces)
    rows, cols, ring = sdf.ring_neighbourhoods(len(m.faces), adj, window)
    g = nx.Graph()
    g.add_nodes_from(range(len(m.faces)))
    g.add_edges_from(adj.tolist())
    for src in (0, 5, 17):
        want = nx.single_source_shortest_path_length(g, src, cutoff=window)
        got = dict(zip(cols[rows == src].tolist(), ring[rows == src].tolist(), strict=True))
        assert got == want


def test_ring_neighbourhoods_on_a_graph_of_high_degree():
    import networkx as nx

    g = nx.random_regular_graph(7, 60, seed=3)
    adj = np.sort(np.array(g.edges), axis=1)
    rows, cols, ring = sdf.ring_neighbourhoods(60, adj, 4)
    for src in (0, 31):
        want = nx.single_source_shortest_path_length(g, src, cutoff=4)
        got = dict(zip(cols[rows == src].tolist(), ring[rows == src].tolist(), strict=True))
        assert got == want


def test_open_mesh_degenerate_and_non_manifold_faces_still_give_an_sdf():
    m = _cylinder(subdiv=1)
    keep = np.abs(m.face_normals[:, 2]) < 0.5  # drop both caps: an open tube
    v = m.vertices.copy()
    f = m.faces[keep]
    # a degenerate (zero-area) face and a fin on an existing edge (non-manifold)
    f = np.vstack([f, [f[0, 0], f[0, 1], f[0, 0]], [f[1, 0], f[1, 1], len(v)]])
    v = np.vstack([v, v[f[1, 0]] + [0.0, 0.0, 0.01]])
    raw = sdf.compute_sdf(v, f)
    assert np.isnan(raw[-2])  # degenerate: no normal, no value
    assert np.count_nonzero(np.isfinite(raw)) > 0.8 * len(f)
    adj = sdf.face_adjacency(f)
    smooth, norm = sdf.postprocess_sdf(raw, adj)
    assert np.all(np.isfinite(smooth)) and np.all((norm >= 0) & (norm <= 1))


def test_bad_arrays_raise_clear_errors():
    with pytest.raises(ValueError, match="no faces"):
        sdf.compute_sdf(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(ValueError, match="outside"):
        sdf.compute_sdf(np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(ValueError, match="triangles"):
        sdf.compute_sdf(np.zeros((4, 3)), np.array([[0, 1, 2, 3]]))


@pytest.mark.skipif(not sdf._can_fork(), reason="fork-based split only on Linux")
def test_chunks_shared_with_a_forked_process_give_the_serial_result_and_survive_a_failing_child(
    monkeypatch,
):
    import os
    import time

    real_fork, children = os.fork, []

    def fork():
        pid = real_fork()
        children.append(pid)
        return pid

    monkeypatch.setattr(os, "fork", fork)

    chunks = [np.arange(i, i + 5) for i in range(0, 40, 5)]
    want = np.full(45, np.nan)
    want[:40] = np.sqrt(np.arange(40.0))
    parent = os.getpid()
    seen = []

    def run(c):
        seen.append(os.getpid())  # only this process's calls are recorded here
        time.sleep(0.05)  # slow enough for the child to start and take its share
        return np.sqrt(c.astype(np.float64))

    calls = []
    got = sdf.map_chunks(run, chunks, 45, workers=2, meanwhile=lambda: calls.append(1))
    np.testing.assert_array_equal(got, want)
    assert calls == [1]  # meanwhile ran once, here
    assert len(seen) < len(chunks)  # the child took some of the chunks

    def fails_in_child(c):
        if os.getpid() != parent:
            raise RuntimeError("child")
        return np.sqrt(c.astype(np.float64))

    got = sdf.map_chunks(fails_in_child, chunks, 45, workers=2)
    np.testing.assert_array_equal(got, want)

    def child_dies(c):
        if os.getpid() != parent:
            os._exit(3)
        return np.sqrt(c.astype(np.float64))

    got = sdf.map_chunks(child_dies, chunks, 45, workers=2, timeout=5.0)
    np.testing.assert_array_equal(got, want)
    sdf.reap_children(block=True)  # no child is left behind
    assert sdf._unreaped == [] and len(children) == 3
    for pid in children:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)


@pytest.mark.skipif(not sdf._can_fork(), reason="fork-based split only on Linux")
def test_a_hanging_child_is_killed_and_its_chunks_done_here():
    import os
    import time

    parent = os.getpid()
    chunks = [np.arange(i, i + 2) for i in range(0, 8, 2)]

    def hangs_in_child(c):
        if os.getpid() != parent:
            time.sleep(60)
        return c * 1.0

    t = time.monotonic()
    got = sdf.map_chunks(hangs_in_child, chunks, 8, workers=2, timeout=1.0)
    assert time.monotonic() - t < 20
    np.testing.assert_array_equal(got, np.arange(8.0))


def test_an_error_here_reaches_the_caller():
    chunks = [np.arange(2), np.arange(2, 4)]

    def boom():
        raise RuntimeError("meanwhile failed")

    for workers in (1, 2):
        with pytest.raises(RuntimeError, match="meanwhile failed"):
            sdf.map_chunks(lambda c: c * 1.0, chunks, 4, workers=workers, meanwhile=boom)


@pytest.mark.parametrize("holes", [False, True])
def test_sdf_is_the_same_with_one_or_two_workers(holes):
    m = _cylinder(subdiv=3)  # > fork_rays rays: two workers split over a forked process
    if holes:  # and an open sheet beside it: its rays escape, its faces get no value (NaN)
        sheet = trimesh.creation.box(extents=[0.1, 0.1, 0.1]).subdivide().subdivide()
        sheet.update_faces(sheet.face_normals[:, 2] > 0.5)
        sheet.apply_translation([0.3, 0.0, 0.0])
        m = trimesh.util.concatenate([m, sheet])
    assert len(m.faces) * 25 >= sdf.TOL.fork_rays
    one = sdf.compute_sdf(m.vertices, m.faces, workers=1)
    two = sdf.compute_sdf(m.vertices, m.faces, workers=2)
    np.testing.assert_array_equal(one, two)
    assert np.isnan(one).any() == holes and np.isfinite(one).any()


def test_bilateral_smooth_split_over_a_forked_process_gives_the_same_values():
    import dataclasses

    m = _cylinder(sections=24, subdiv=1)
    adj = sdf.face_adjacency(m.faces)
    vals = np.random.default_rng(2).random(len(m.faces))
    one = sdf.bilateral_smooth(vals, adj, window=3, workers=1)
    tol = dataclasses.replace(sdf.TOL, fork_faces=10)
    two = sdf.bilateral_smooth(vals, adj, window=3, workers=2, tol=tol)
    np.testing.assert_array_equal(one, two)
    assert np.std(one) < np.std(vals)  # it smooths


def test_bilateral_smooth_over_windows_computed_before_gives_the_same_values():
    m = _cylinder(sections=24, subdiv=1)
    adj = sdf.face_adjacency(m.faces)
    vals = np.random.default_rng(3).random(len(m.faces))
    windows = sdf.ring_windows(len(m.faces), adj, 3)
    want = sdf.bilateral_smooth(vals, adj, window=3, workers=1)
    np.testing.assert_array_equal(sdf.bilateral_smooth(vals, adj, windows=windows), want)
    np.testing.assert_array_equal(sdf.bilateral_smooth(vals, adj, window=3, windows=windows), want)
    assert not np.array_equal(sdf.bilateral_smooth(vals, adj, window=2, workers=1), want)
    with pytest.raises(ValueError, match="window 2 but the windows have 3 rings"):
        sdf.bilateral_smooth(vals, adj, window=2, windows=windows)


@pytest.mark.parametrize("window", [3, 40])
def test_ring_windows_of_a_range_of_faces_are_those_rows(window):
    m = _cylinder(sections=12)
    adj = sdf.face_adjacency(m.faces)
    n = len(m.faces)
    rows, cols, ring = sdf.ring_neighbourhoods(n, adj, window)
    indptr, c2, r2 = sdf._ring_csr(n, adj, window, slice(10, 30))
    sel = (rows >= 10) & (rows < 30)
    r_of = np.repeat(np.arange(10, 30), np.diff(indptr))
    got = sorted(zip(r_of.tolist(), c2.tolist(), r2.tolist(), strict=True))
    want = sorted(zip(rows[sel].tolist(), cols[sel].tolist(), ring[sel].tolist(), strict=True))
    assert got == want


def test_split_without_fork_runs_everything_here(monkeypatch):
    import os

    def no_fork():
        raise OSError("fork not allowed")

    monkeypatch.setattr(os, "fork", no_fork)
    chunks = [np.arange(i, i + 4) for i in range(0, 16, 4)]
    calls = []
    got = sdf.map_chunks(
        lambda c: c * 2.0, chunks, 16, workers=2, meanwhile=lambda: calls.append(1)
    )
    np.testing.assert_array_equal(got, np.arange(16) * 2.0)
    assert calls == [1]
