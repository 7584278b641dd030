"""Scene helpers: per-segment mesh pieces and the back-face culling test."""

from __future__ import annotations

import numpy as np
import trimesh

from annotator.scene import closed_outward, split_by_segment


def test_split_by_segment_keeps_each_segments_faces_on_its_own_vertices():
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    v, f = box.vertices, box.faces
    seg = np.arange(len(f)) % 3
    pieces = split_by_segment(v, f, seg, 4)
    assert [len(pf) for _, pf in pieces] == [4, 4, 4, 0]
    for k, (pv, pf) in enumerate(pieces):
        assert pv.dtype == np.float32 and pf.dtype == np.uint32
        # The same triangles, in the same order, on only the vertices they use (in order).
        np.testing.assert_allclose(pv[pf], v[f[seg == k]].astype(np.float32))
        assert len(pv) == len(np.unique(f[seg == k]))


def test_closed_outward_only_for_closed_consistently_outward_surfaces():
    box = trimesh.creation.box()
    v, f = box.vertices, box.faces
    assert closed_outward(v, f)
    assert not closed_outward(v, f[:, ::-1])  # normals point in: culling shows the inside
    assert not closed_outward(v, f[1:])  # a hole: the back faces show through it
    assert not closed_outward(v, np.vstack([f, f[:1]]))  # a face twice
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]  # one face wound the other way
    assert not closed_outward(v, flipped)
    two = np.vstack([v, v + 3.0])
    assert closed_outward(two, np.vstack([f, f + 8]))
    assert not closed_outward(two, np.vstack([f, f[:, ::-1] + 8]))  # one shell inside out
    sphere = trimesh.creation.icosphere(subdivisions=3)
    assert closed_outward(sphere.vertices, sphere.faces)
    assert not closed_outward(v, np.zeros((0, 3), dtype=np.int64))


def test_segmented_mesh_culls_back_faces_only_when_closed_and_opaque():
    import viser

    from annotator.scene import SegmentedMesh

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        box = trimesh.creation.box()
        seg = np.arange(len(box.faces)) % 2
        colours = np.array([[200, 0, 0], [0, 0, 200]], dtype=np.uint8)
        opaque = SegmentedMesh(server, server.scene, "/opaque")
        opaque.show(box.vertices, box.faces, seg, 2, colours, closed=True)
        assert [h.side for h in opaque.handles] == ["front", "front"]
        opaque.show(box.vertices, box.faces, seg, 2, colours)  # in place, e.g. an open scan
        assert [h.side for h in opaque.handles] == ["double", "double"]
        glass = SegmentedMesh(server, server.scene, "/glass", opacity=0.5)
        glass.show(box.vertices, box.faces, seg, 2, colours, closed=True)
        assert [h.side for h in glass.handles] == ["double", "double"]  # backs show through
    finally:
        server.stop()
