"""SDF segmentation: known parts of a box-plus-cylinder hammer, robustness, CGAL comparison."""

from __future__ import annotations

import json
import os
import subprocess
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import trimesh

from bench import cgal_ref
from bench.cgal_ref import hammer as cgal_ref_hammer
from planner import segmentation as seg

HANDLE_R, HANDLE_L = 0.016, 0.30
HEAD = (0.12, 0.04, 0.045)
HEAD_X = 0.02


def _hammer_base(sections=48):
    handle = trimesh.creation.cylinder(radius=HANDLE_R, height=HANDLE_L, sections=sections)
    head = trimesh.creation.box(extents=HEAD)
    head.apply_translation([HEAD_X, 0, HANDLE_L / 2 - 0.010])
    return trimesh.boolean.union([handle, head], engine="manifold")


@cache
def hammer(target_faces: int):
    """Watertight hammer refined (flat, geometry unchanged) to about ``target_faces``."""
    import manifold3d

    base = _hammer_base()
    man = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(base.vertices, dtype=np.float32),
            tri_verts=np.asarray(base.faces, dtype=np.uint32),
        )
    )
    lo, hi = 1e-4, 0.3
    best = None
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        mm = man.refine_to_length(mid).to_mesh()
        cand = trimesh.Trimesh(np.asarray(mm.vert_properties)[:, :3], np.asarray(mm.tri_verts))
        if best is None or abs(len(cand.faces) - target_faces) < abs(
            len(best.faces) - target_faces
        ):
            best = cand
        if abs(len(cand.faces) - target_faces) <= 0.05 * target_faces:
            break
        lo, hi = (mid, hi) if len(cand.faces) > target_faces else (lo, mid)
    assert best.is_watertight
    return np.asarray(best.vertices, dtype=np.float64), np.asarray(best.faces, dtype=np.int64)


def head_truth(vertices, faces):
    """Ground truth part per face: 1 head (inside the head box), 0 handle."""
    c = vertices[faces].mean(axis=1)
    z0 = HANDLE_L / 2 - 0.010 - HEAD[2] / 2
    # the head's bottom face (z = z0, around the handle) belongs to the head
    return ((c[:, 2] > z0 - 1e-5) | (np.abs(c[:, 0]) > HANDLE_R + 1e-4)).astype(np.int64)


def rand_index(a, b):
    from sklearn.metrics import rand_score

    return float(rand_score(a, b))


def spanning_segments(segment, truth, min_share=0.02):
    """Segments with more than ``min_share`` of their faces in each of two parts."""
    out = []
    for s in np.unique(segment):
        share = np.bincount(truth[segment == s], minlength=2) / np.count_nonzero(segment == s)
        if share.min() > min_share:
            out.append(int(s))
    return out


@pytest.mark.parametrize("cgal", [False, True])
def test_hammer_splits_into_head_and_handle(cgal):
    v, f = hammer(10000)
    s = seg.segment_mesh(v, f, seg.SegmentationParams(cgal_compatible=cgal))
    truth = head_truth(v, f)
    assert s.segment.shape == (len(f),) and s.segment.dtype == np.int64
    assert set(np.unique(s.segment)) == set(range(s.n_segments))
    assert s.n_segments >= 2
    if not cgal:
        # CGAL itself (and so the CGAL-compatible mode) merges a handle piece into
        # the head on this mesh: its graph cut keeps a single expansion move
        assert spanning_segments(s.segment, truth) == []
        assert rand_index(truth, s.segment) > 0.95
        # segments are numbered by mean SDF: the thick head has the largest
        head_seg = np.bincount(s.segment[truth == 1]).argmax()
        handle_seg = np.bincount(s.segment[truth == 0]).argmax()
        assert head_seg > handle_seg
    # metric SDF: handle about its 32 mm diameter, head thicker
    assert abs(np.median(s.sdf[truth == 0]) - 2 * HANDLE_R) < 0.15 * 2 * HANDLE_R
    assert np.median(s.sdf[truth == 1]) > 1.2 * np.median(s.sdf[truth == 0])
    np.testing.assert_allclose([s.sdf_normalized.min(), s.sdf_normalized.max()], [0, 1])


def test_default_mode_gives_the_same_parts_at_2k_10k_and_50k_faces():
    results = {}
    for n in (2000, 10000, 50000):
        v, f = hammer(n)
        s = seg.segment_mesh(v, f)
        results[n] = (v, f, s)
        truth = head_truth(v, f)
        assert spanning_segments(s.segment, truth) == [], n
    counts = {n: r[2].n_segments for n, r in results.items()}
    assert len(set(counts.values())) == 1, counts
    # carry the 50k labels to the coarser meshes by nearest face centroid
    from scipy.spatial import cKDTree

    v50, f50, s50 = results[50000]
    tree = cKDTree(v50[f50].mean(axis=1))
    for n in (2000, 10000):
        v, f, s = results[n]
        _, idx = tree.query(v[f].mean(axis=1))
        assert rand_index(s.segment, s50.segment[idx]) > 0.95, n


def test_cgal_compatible_mode_depends_on_triangulation_like_cgal():
    # CGAL's per-face weights: the same shape at another resolution gives other counts
    counts = set()
    for n in (2000, 50000):
        v, f = hammer(n)
        counts.add(seg.segment_mesh(v, f, seg.SegmentationParams(cgal_compatible=True)).n_segments)
    assert len(counts) == 2


def test_steps_have_known_answers():
    np.testing.assert_allclose(
        seg.log_normalize(np.array([0.0, 1.0, 0.2])), [0, 1, np.log(2) / np.log(6)]
    )
    # two well separated value groups: two components, posteriors near 0/1
    x = np.r_[np.full(200, 0.2), np.full(100, 0.8)] + np.linspace(-0.01, 0.01, 300)
    for p, means in (seg.fit_mixture(x, 2), seg.em_cgal(x, 2)):
        if means.dtype.kind == "i":  # em_cgal returns (probability, initial labels)
            assert means.tolist() == [0] * 200 + [1] * 100
        else:
            np.testing.assert_allclose(means, [0.2, 0.8], atol=0.01)
        assert np.all(p[:200, 0] > 0.99) and np.all(p[200:, 1] > 0.99)
    # alpha expansion: a chain with noisy unaries is smoothed to two runs
    unary = np.zeros((10, 2))
    unary[:5, 1] = 1.0
    unary[5:, 0] = 1.0
    unary[2] = [1.0, 0.0]  # one noisy site that a strong edge weight overrules
    edges = np.column_stack([np.arange(9), np.arange(1, 10)])
    lab = seg.alpha_expansion(unary, edges, np.full(9, 0.8), np.argmin(unary, axis=1))
    assert lab.tolist() == [0] * 5 + [1] * 5
    segm, n = seg.connected_segments(
        np.array([1, 1, 0, 0, 1]), edges[:4], np.array([5, 5, 1, 1, 9.0])
    )
    assert n == 3 and segm.tolist() == [1, 1, 0, 0, 2]


def test_cgal_random_reproduces_cgal_draws():
    # values printed by CGAL 5.5's CGAL::Random(1340818006): operator()(9778),
    # get_double(0, 123.456) four times, operator()(48272), operator()(7)
    r = seg.CgalRandom(1340818006)
    assert r.integer(9778) == 622
    np.testing.assert_allclose(
        [r.real(0.0, 123.456) for _ in range(4)],
        [99.418019183903937, 106.02742527616024, 30.019062599390747, 47.158330485731362],
        rtol=1e-15,
    )
    assert (r.integer(48272), r.integer(7)) == (10490, 5)


def test_cgal_kmeans_and_em_on_separated_groups():
    x = np.r_[np.full(50, 0.1), np.full(30, 0.5), np.full(20, 0.9)] + np.linspace(0, 0.01, 100)
    c = seg.kmeans_cgal(x, 3)
    np.testing.assert_allclose(c, [0.1025, 0.5075, 0.9095], atol=2e-3)
    p, init = seg.em_cgal(x, 3)
    assert init.tolist() == [0] * 50 + [1] * 30 + [2] * 20
    np.testing.assert_allclose(p.sum(axis=1), 1.0)


def test_cgal_alpha_expansion_keeps_only_the_first_move():
    # chain 0-1-2-3: label 0 wins site 1 in the first move; label 2 would win
    # sites 2..3 in a later move, which CGAL's MaxFlow back-end never keeps
    unary = np.array([[0.1, 5, 5], [1.0, 1.2, 5], [5, 5, 0.5], [5, 0.2, 0.1]])
    unary[2] = [5.0, 0.4, 0.5]
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    w = np.array([2.0, 0.1, 2.0])
    init = np.array([0, 1, 1, 2])
    lab = seg.alpha_expansion_cgal(unary, edges, w, init)
    assert lab.tolist() == [0, 0, 1, 2]
    full = seg.alpha_expansion_cgal(unary, edges, w, init, maxflow_backend=False)

    def energy(lab):
        return unary[np.arange(4), lab].sum() + w[lab[edges[:, 0]] != lab[edges[:, 1]]].sum()

    assert energy(full) < energy(lab)
    ref = seg.alpha_expansion(unary, edges, w, init)
    assert energy(full) == pytest.approx(energy(ref))


def _potts_energy(unary, edges, w, lab):
    return unary[np.arange(len(lab)), lab].sum() + w[lab[edges[:, 0]] != lab[edges[:, 1]]].sum()


def test_two_level_graph_cut_finds_the_split_and_the_full_cuts_labels():

    v, f = hammer(10000)
    m = seg._mesh_terms(v, f, weighted=True)
    adj, area, length, dihedral = m.adjacency, m.area, m.edge_length, m.dihedral
    truth = head_truth(v, f)
    # noisy data costs that prefer the true part, an edge cost per unit length
    rng = np.random.default_rng(0)
    unary = np.zeros((len(f), 3))
    unary[np.arange(len(f)), 1 - truth] = 1.0
    unary[:, 2] = 1.5
    unary += rng.uniform(0, 0.6, unary.shape)
    unary *= (area / area.mean())[:, None]
    w = 2.0 * dihedral * length / length.mean()
    lab = seg.alpha_expansion_two_level(
        unary, adj, w, centroid=v[f].mean(axis=1), area=area, merge_cost=dihedral
    )
    full = seg.alpha_expansion(unary, adj, w, np.argmin(unary, axis=1))
    assert np.mean(lab == truth) > 0.99
    # the clusters computed with the mesh's terms (while the rays are cast) give the same cut
    assert m.clusters is not None
    assert np.array_equal(seg.alpha_expansion_two_level(unary, adj, w, clusters=m.clusters), lab)
    assert _potts_energy(unary, adj, w, lab) <= _potts_energy(unary, adj, w, full) * (1 + 1e-9)
    # no smoothness: every face takes its cheapest label
    lab0 = seg.alpha_expansion_two_level(
        unary, adj, 0 * w, centroid=v[f].mean(axis=1), area=area, merge_cost=dihedral
    )
    assert np.array_equal(lab0, np.argmin(unary, axis=1))


def test_nearest_centre_is_argmin_first_on_ties():
    x = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.6])
    c = np.array([0.5, 0.0, 1.0, 0.5])
    want = np.argmin(np.abs(x[:, None] - c[None, :]), axis=1)
    assert seg.nearest_centre(x, c).tolist() == want.tolist() == [1, 0, 0, 0, 2, 0]


def test_dihedral_cost_concave_cheaper_than_convex_flat_dearest():
    # two faces folded by 90 degrees along the x axis, as a ridge (convex) and a valley
    v = np.array(
        [[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, 0, -1], [0.5, 0, 1], [0.5, -1, 0]], float
    )
    f = np.array([[0, 1, 2], [1, 0, 3], [1, 0, 4], [1, 0, 5]])
    adj = np.array([[0, 1], [0, 2], [0, 3]])
    edges = np.array([[0, 1]] * 3)
    cost = seg.dihedral_cost(v, f, adj, edges)
    # f1's free vertex (z = -1) lies behind f0 (normal +z): a ridge, convex
    np.testing.assert_allclose(cost, [-np.log(0.08 * 0.5), -np.log(0.5), -np.log(5e-6)])


def test_bad_meshes_give_a_segmentation_or_a_clear_error():
    v, f = hammer(2000)
    c = v[f].mean(axis=1)
    open_f = f[~(c[:, 2] < -HANDLE_L / 2 + 1e-6)]  # hole: the handle's end cap removed
    extra = np.array([[open_f[0, 0], open_f[0, 1], open_f[0, 0]]])  # degenerate face
    bad = np.vstack([open_f, extra])
    s = seg.segment_mesh(v, bad)
    assert s.segment.shape == (len(bad),) and np.all(np.isfinite(s.sdf))
    assert np.isnan(s.sdf_raw[-1])
    # an STL-like vertex soup: every face has its own vertices
    soup_v = v[f].reshape(-1, 3)
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    s2 = seg.segment_mesh(soup_v, soup_f)
    assert s2.n_segments < 10
    with pytest.raises(ValueError):
        seg.segment_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(ValueError):
        seg.SegmentationParams(clusters=0)


def test_to_json_dict_round_trips():
    v, f = hammer(2000)
    s = seg.segment_mesh(v, f)
    d = json.loads(json.dumps(s.to_json_dict()))
    assert d["faces"] == len(f) and d["n_segments"] == s.n_segments
    assert len(d["sdf"]) == len(d["segment"]) == len(d["sdf_normalized"]) == len(f)
    assert d["params"]["clusters"] == 5 and "sdf" in d["time_s"]


# --------------------------------------------------------------------- CGAL reference


@cache
def _cgal_exe() -> Path:
    """The in-repo CGAL reference (bench/cgal_ref), built on first use; skipped without CGAL.

    In CI (``CI`` set) a driver that does not build fails the CGAL tests instead.
    """
    try:
        return cgal_ref.build()
    except cgal_ref.BuildError as e:
        if os.environ.get("CI", "").lower() not in ("", "0", "false"):
            pytest.fail(str(e))
        pytest.skip(str(e))


def _run_cgal(vertices, faces, tmp_path, *extra):
    return cgal_ref.run(vertices, faces, tmp_path, *extra, exe=_cgal_exe())


def test_cgal_compatible_matches_cgal_reference(tmp_path):
    v, f = hammer(10000)
    ref = _run_cgal(v, f, tmp_path, "--cluster-ids")
    ours = seg.segment_mesh(v, f, seg.SegmentationParams(cgal_compatible=True))
    raw_ref = np.array([np.nan if x is None or x < 0 else x for x in ref["sdf_raw"]])
    ok = np.isfinite(raw_ref) & np.isfinite(ours.sdf_raw)
    assert ok.mean() > 0.99
    assert np.corrcoef(raw_ref[ok], ours.sdf_raw[ok])[0, 1] >= 0.95
    np.testing.assert_allclose(ours.sdf_normalized, ref["sdf"], atol=1e-6)
    # CGAL's clusters face for face: same mixture, same single expansion move of label 0
    assert rand_index(ours.cluster, np.asarray(ref["segment"])) >= 0.99
    assert np.mean(ours.cluster == np.asarray(ref["segment"])) >= 0.99


def test_cgal_compatible_segments_match_cgal_reference(tmp_path):
    v, f = hammer(10000)
    ref = _run_cgal(v, f, tmp_path)
    ours = seg.segment_mesh(v, f, seg.SegmentationParams(cgal_compatible=True))
    assert ours.n_segments == ref["n_segments"]
    assert rand_index(ours.segment, np.asarray(ref["segment"])) >= 0.99


def test_cgal_reference_keeps_file_order_and_skips_only_the_face_it_cannot_insert(tmp_path):
    v, f = hammer(2000)
    clean = _run_cgal(v, f, tmp_path)
    bad = np.insert(f, 100, f[0], axis=0)  # face 0 again: its edges would have three faces
    with pytest.raises(subprocess.CalledProcessError) as refused:
        _run_cgal(v, bad, tmp_path)
    assert refused.value.returncode == 2 and "face 100" in refused.value.stderr
    skipped = _run_cgal(v, bad, tmp_path, "--allow-skip")
    assert skipped["faces"] == len(bad) and skipped["meta"]["skipped_faces"] == 1
    assert skipped["sdf_raw"][100] is None and skipped["segment"][100] == -1
    keep = np.arange(len(bad)) != 100  # the mesh CGAL sees is the clean one
    for key in ("sdf_raw", "sdf", "segment"):
        assert np.array(skipped[key], dtype=object)[keep].tolist() == clean[key]
    assert skipped["n_segments"] == clean["n_segments"]


def test_reference_hammer_has_the_readme_face_counts_and_the_unrefined_volume():
    v, f = cgal_ref_hammer.hammer(10000)
    assert len(f) == 9778  # the README's CGAL figures are measured on this mesh
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.body_count == 1
    # 48-gon prism handle plus box head, minus the part of the handle inside the head
    prism = 0.5 * 48 * 0.016**2 * np.sin(2 * np.pi / 48)  # cross-section, m^2
    inside = 0.15 - (0.14 - 0.045 / 2)  # handle's top minus head's bottom, m
    assert m.volume == pytest.approx(prism * (0.30 - inside) + 0.12 * 0.04 * 0.045, rel=1e-6)


def test_merged_faces_join_equal_vertices_to_the_first_of_them():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [-0.0, 0, 0]])
    f = np.array([[0, 1, 2], [3, 5, 4], [6, 3, 4]])
    assert seg.merged_faces(v.astype(float), f).tolist() == [[0, 1, 2], [1, 5, 2], [0, 1, 2]]
