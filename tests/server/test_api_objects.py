"""Objects: upload (importer checks, limits, nothing half-written), read back, labels."""

import numpy as np

from planner.mesh_io import mesh_from_ply_bytes
from tests.server.apiutil import box_ply


def _upload(api, data: bytes, *, filename="box.ply", role="tutor", **form):
    form.setdefault("category", "screwdriver")
    return api.post("/api/v1/objects", role, files={"file": (filename, data)}, data=form)


def test_upload_and_read_back(api):
    data = box_ply()
    r = _upload(api, data, name="stick")
    assert r.status_code == 201, r.text
    obj = r.json()
    assert obj["name"] == "stick" and obj["category"] == "screwdriver"
    assert obj["source"] == "imported" and obj["n_faces"] == 12 and obj["status"] == "unsegmented"
    np.testing.assert_allclose(obj["extents_m"], [0.04, 0.04, 0.3])
    assert api.get(f"/api/v1/objects/{obj['id']}").json() == obj
    mesh = api.get(f"/api/v1/objects/{obj['id']}/mesh")
    assert mesh.headers["content-type"] == "application/octet-stream"
    v, f = mesh_from_ply_bytes(mesh.content)
    assert f.shape == (12, 3)
    np.testing.assert_allclose(v.max(axis=0) - v.min(axis=0), [0.04, 0.04, 0.3])
    page = api.get("/api/v1/objects", params={"category": "screwdriver"}).json()
    assert [o["id"] for o in page["items"]] == [obj["id"]] and page["next_offset"] is None
    assert api.get("/api/v1/objects", params={"category": "chair"}).status_code == 404


def test_upload_units_and_default_name(api):
    r = _upload(api, box_ply((40.0, 40.0, 300.0)), filename="my_tool.ply", units="mm")
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "my_tool"
    np.testing.assert_allclose(r.json()["extents_m"], [0.04, 0.04, 0.3])


def test_bad_uploads_store_nothing(api):
    def n_objects():
        return api.store.counts()["objects"]

    r = _upload(api, b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    assert r.status_code == 422 and "box.ply" in r.json()["detail"]
    r = _upload(api, box_ply((400.0, 400.0, 3000.0)))  # millimetres sent as metres
    assert r.status_code == 422 and "units" in r.json()["detail"]
    r = _upload(api, box_ply(), category="chair")
    assert r.status_code == 422 and "unknown category 'chair'" in r.json()["detail"]
    r = _upload(api, box_ply(), name="no spaces allowed")
    assert r.status_code == 422
    r = _upload(api, box_ply(), name="box\n")  # "$" of the old pattern let a newline through
    assert r.status_code == 422
    assert r.json()["detail"] == ("the object name may hold only letters, digits, '_', '.' and "
                                  "'-' (give name=...)")
    r = _upload(api, box_ply(), units="inch")
    assert r.status_code == 422
    r = _upload(api, b"\0" * 300_000)  # above max_upload_bytes = 200 000
    assert r.status_code == 413 and "larger than" in r.json()["detail"]
    assert n_objects() == 0
    assert _upload(api, box_ply(), name="a").status_code == 201
    r = _upload(api, box_ply(), name="a")
    assert r.status_code == 409 and "exists" in r.json()["detail"]
    assert n_objects() == 1
    assert _upload(api, box_ply(), role="robot").status_code == 403


def _segmented(api):
    oid = _upload(api, box_ply(), name="stick").json()["id"]
    seg = np.repeat([0, 1, 2], 4)  # 12 faces, 3 segments
    seg_id = api.store.add_segmentation(
        oid, segment=seg, sdf=np.full(12, 0.02), params={}, mode="test",
        parts=[{"name": "handle", "segment_ids": [0, 1]}])
    return oid, seg_id


def test_segmentation_and_parts(api):
    oid, seg_id = _segmented(api)
    s = api.get(f"/api/v1/objects/{oid}/segmentation").json()
    assert s["id"] == seg_id and s["n_segments"] == 3
    assert s["face_segment"] == [0] * 4 + [1] * 4 + [2] * 4
    assert s["face_sdf_m"] is None
    s = api.get(f"/api/v1/objects/{oid}/segmentation", params={"sdf": True}).json()
    assert s["face_sdf_m"] == [0.02] * 12
    p = api.get(f"/api/v1/objects/{oid}/parts").json()
    assert p["version"] == 1 and p["parts"] == [{
        "name": "handle", "segment_ids": [0, 1], "functional_label": "handle",
        "grasp_prohibited": False, "tasks": ["use"]}]
    # only the handle is named: the object is marked for review, with the reason
    o = api.get(f"/api/v1/objects/{oid}").json()
    assert o["status"] == "needs_review" and o["review"] == ["no face is named 'shaft'"]
    (listed,) = api.get("/api/v1/objects").json()["items"]
    assert listed["status"] == "needs_review" and listed["review"] == o["review"]


def test_label_update_with_versions(api):
    oid, seg_id = _segmented(api)
    url = f"/api/v1/objects/{oid}/parts"
    body = {"version": 1, "parts": [
        {"name": "handle", "segment_ids": [0]},
        {"name": "shaft", "segment_ids": [1, 2], "grasp_prohibited": True, "tasks": ["handover"]}]}
    assert api.put(url, "robot", json=body).status_code == 403
    r = api.put(url, "tutor", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["version"] == 2
    assert r.json()["parts"][1]["grasp_prohibited"] is True
    o = api.get(f"/api/v1/objects/{oid}").json()  # every part named: the mark is cleared
    assert o["status"] == "labelled" and o["review"] == []
    # a second tutor who read version 1 is refused with the current version
    r = api.put(url, "tutor", json=body)
    assert r.status_code == 409 and r.json()["current_version"] == 2
    # bad labels: 422, and nothing changed
    bad = {"version": 2, "parts": [{"name": "blade", "segment_ids": [0]}]}
    r = api.put(url, "tutor", json=bad)
    assert r.status_code == 422 and "'blade' is not a part" in r.json()["detail"]
    bad = {"version": 2, "parts": [{"name": "handle", "segment_ids": [7]}]}
    assert api.put(url, "tutor", json=bad).status_code == 422
    bad = {"version": 2, "parts": [{"name": "handle", "segment_ids": [0],
                                    "functional_label": "weapon"}]}
    assert api.put(url, "tutor", json=bad).status_code == 422
    after = api.get(url).json()
    assert after["version"] == 2 and [p["name"] for p in after["parts"]] == ["handle", "shaft"]


def test_unsegmented_and_missing_objects_404_and_delete(api):
    oid = _upload(api, box_ply(), name="plain").json()["id"]
    assert api.get(f"/api/v1/objects/{oid}/segmentation").status_code == 404
    assert api.get(f"/api/v1/objects/{oid}/parts").status_code == 404
    assert api.get("/api/v1/objects/999").status_code == 404
    assert api.get("/api/v1/objects/0").status_code == 422
    assert api.get("/api/v1/objects/99999999999999999999999").status_code == 422
    assert api.delete(f"/api/v1/objects/{oid}", "tutor").status_code == 403
    assert api.delete(f"/api/v1/objects/{oid}", "admin").status_code == 204
    assert api.get(f"/api/v1/objects/{oid}").status_code == 404
    assert api.store.counts()["meshes"] == 0


def test_face_limit_applies(tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.auth import HEADER, create_key
    from tests.server.apiutil import make_settings

    app = create_app(make_settings(tmp_path, max_faces=10))
    with TestClient(app) as client:
        store = app.state.store()
        _, key = create_key(store, "tutor")
        r = client.post("/api/v1/objects", headers={HEADER: key},
                        files={"file": ("box.ply", box_ply())}, data={"category": "mug"})
        assert r.status_code == 422 and "12 faces" in r.json()["detail"], r.text
        assert store.counts()["objects"] == 0


def _balls(n: int) -> bytes:
    """``n`` separate icospheres of 80 faces in a row, as PLY bytes."""
    import trimesh

    balls = [trimesh.creation.icosphere(subdivisions=1, radius=0.01).apply_translation(
        [0.03 * k, 0.0, 0.0]) for k in range(n)]
    return trimesh.util.concatenate(balls).export(file_type="ply")


def test_refusals_name_the_form_fields_never_a_cli_option(api):
    r = _upload(api, box_ply((400.0, 400.0, 3000.0)))  # millimetres sent as metres
    assert r.status_code == 422
    assert r.json()["detail"].endswith("wrong units? try the form field units=mm (3 m)")
    r = _upload(api, _balls(70), filename="balls.ply")
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail == ("balls.ply: mesh has 70 separate shells, more than the limit of 64; use "
                      "the form field largest_body=true (keeps only the largest, 1.4% of the "
                      "surface area)")
    assert api.store.counts()["objects"] == 0
    r = _upload(api, _balls(70), filename="balls.ply", largest_body="true")
    assert r.status_code == 201 and r.json()["n_faces"] == 80


def test_a_mesh_of_several_shells_is_one_object(api):
    r = _upload(api, _balls(3), filename="three.ply", category="mug")
    assert r.status_code == 201, r.text
    assert r.json()["n_faces"] == 240
    oid = r.json()["id"]
    v, f = mesh_from_ply_bytes(api.get(f"/api/v1/objects/{oid}/mesh").content)
    np.testing.assert_allclose(v.max(axis=0) - v.min(axis=0), [0.08, 0.02, 0.02], rtol=0.06)


def test_face_limit_refusal_names_no_cli_option(tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.auth import HEADER, create_key
    from tests.server.apiutil import make_settings

    app = create_app(make_settings(tmp_path, max_faces=10))
    with TestClient(app) as client:
        _, key = create_key(app.state.store(), "tutor")
        r = client.post("/api/v1/objects", headers={HEADER: key},
                        files={"file": ("box.ply", box_ply())}, data={"category": "mug"})
        assert r.status_code == 422
        assert r.json()["detail"] == ("box.ply: PLY declares 12 faces, more than the limit of "
                                      "10; decimate it first")


def test_a_save_read_before_a_resegmentation_gets_409_and_the_new_labels_stay(api):
    """The tester's lost label: labels read from segmentation 1 at version 1, then the object
    is re-segmented (with a head part); the stale save must not drop the head."""
    oid, first = _segmented(api)
    url = f"/api/v1/objects/{oid}/parts"
    read = api.get(url).json()
    assert (read["segmentation_id"], read["version"]) == (first, 1)
    second = api.store.add_segmentation(
        oid, segment=np.repeat([0, 1, 2], 4), sdf=None, params={}, mode="test",
        parts=[{"name": "handle", "segment_ids": [0]}, {"name": "shaft", "segment_ids": [1, 2]}])
    new = api.get(url).json()
    assert new["segmentation_id"] == second and new["version"] == 2  # not 1 again
    stale = {"version": 1, "parts": [{"name": "handle", "segment_ids": [0, 1, 2]}]}
    for body in (stale, {**stale, "segmentation_id": first}):  # an old client, a new one
        r = api.put(url, "tutor", json=body)
        assert r.status_code == 409, r.text
        assert (r.json()["current_segmentation_id"], r.json()["current_version"]) == (second, 2)
    assert api.get(url).json() == new  # the shaft label is still there
    r = api.put(url, "tutor", json={**stale, "segmentation_id": first, "version": 2})
    assert r.status_code == 409 and r.json()["current_segmentation_id"] == second
    r = api.put(url, "tutor", json={**stale, "segmentation_id": second, "version": 2})
    assert r.status_code == 200, r.text
    assert (r.json()["segmentation_id"], r.json()["version"]) == (second, 3)
    assert api.store.check() == []


def test_versions_and_segmentation_ids_must_be_json_integers(api):
    oid, seg_id = _segmented(api)
    url = f"/api/v1/objects/{oid}/parts"
    parts = [{"name": "handle", "segment_ids": [0]}]
    for body in ({"version": "1", "parts": parts}, {"version": 1.0, "parts": parts},
                 {"version": True, "parts": parts},
                 {"version": 1, "segmentation_id": str(seg_id), "parts": parts}):
        r = api.put(url, "tutor", json=body)
        assert r.status_code == 422, (body, r.text)
    assert api.get(url).json()["version"] == 1  # nothing saved
