"""Transfer: grasps in the robot's frame from primitives and from a mesh; bad input gets 4xx."""

import base64
import json

import numpy as np
import pytest

from planner.geometry import matrix_from_pose
from tests.server.apiutil import S, rot_z, template_row, translation

POSE = {"position": {"x": 1.0, "y": 2.0, "z": 0.5}, "orientation": {"x": 0, "y": 0, "z": S, "w": S}}
HEAD_C, HANDLE_C = np.array([0.03, 0.0, 0.30]), np.array([0.0, 0.0, 0.12])


def _primitives(**extra):
    return {"kind": "primitives", "parts": [
        {"part": "head", "type": "box", "centre": dict(zip("xyz", HEAD_C, strict=True)),
         "size": [0.1, 0.03, 0.03]},
        {"part": "handle", "type": "cylinder", "centre": dict(zip("xyz", HANDLE_C, strict=True)),
         "axes": [{"x": 0, "y": 0, "z": 1}, {"x": 1, "y": 0, "z": 0}, {"x": 0, "y": 1, "z": 0}],
         "size": [0.24, 0.03, 0.03]}], **extra}


def _request(**over):
    body = {"category": "hammer", "hand": "panda", "object": _primitives(), "pose": POSE}
    body.update(over)
    return body


@pytest.fixture
def hammer_templates(api):
    store = api.store
    oid = store.add_object(name="h0", category="hammer", vertices=np.eye(3), faces=[[0, 1, 2]],
                           source="imported")
    (gid,) = store.add_grasps([dict(
        object_id=oid, part_name="head", hand="panda", T_part_tcp=np.eye(4),
        joints=[0.011, 0.012], contact_points=np.zeros((2, 3)),
        contact_normals=[[1, 0, 0], [-1, 0, 0]], epsilon=0.1, force_closure=True)])
    T_a = translation(0.05, 0.0, 0.0) @ rot_z(np.pi / 2)
    T_b = translation(0.0, 0.04, 0.0)
    ids = store.add_templates([
        template_row("hammer", "handle", 0.90, T_part_tcp=T_a, tasks=["use", "handover"]),
        template_row("hammer", "head", 0.95, T_part_tcp=T_b, tasks=["use", "handover"],
                     source_grasp_id=gid),
        template_row("hammer", "head", 0.40, tasks=["use"]),
        template_row("hammer", "handle", 0.99, hand="barrett_bh8"),
    ])
    return ids, {"handle": T_a, "head": T_b}


def _templates(out):
    """The answer's template grasps by template id (verified or not)."""
    return {g["template_id"]: g for g in out["grasps"] if g["source"] == "template"}


def test_primitives_give_grasps_in_the_robot_frame(api, hammer_templates):
    ids, T_pt = hammer_templates
    r = api.post("/api/v1/transfer", json=_request(include_unverified=True))
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["frame"] == "robot" and out["unmatched_parts"] == [] and out["excluded_parts"] == []
    assert out["verification_surface"] == "primitives"
    assert [g["rank"] for g in out["grasps"]] == list(range(1, len(out["grasps"]) + 1))
    verified = [g["verified"] for g in out["grasps"]]
    assert verified == sorted(verified, reverse=True)  # verified first
    tmpl = _templates(out)
    assert set(tmpl) == {ids[0], ids[1], ids[2]}
    # the two offset templates put a finger into the head or the hand into the handle
    for t in ids[:2]:
        assert tmpl[t]["verified"] is False and tmpl[t]["verification"]["reason"]
    T_ro = rot_z(np.pi / 2)
    T_ro[:3, 3] = [1.0, 2.0, 0.5]
    for g in (tmpl[ids[0]], tmpl[ids[1]]):
        centre = HEAD_C if g["part"] == "head" else HANDLE_C
        expect = T_ro @ translation(*centre) @ T_pt[g["part"]]
        pose = g["pose"]
        got = matrix_from_pose([pose["position"][k] for k in "xyz"],
                               [pose["orientation"][k] for k in "xyzw"])
        np.testing.assert_allclose(got, expect, atol=1e-9)
    # head grasp at head centre + 4 cm along the object's y, which the robot sees along -x
    p = tmpl[ids[1]]["pose"]["position"]
    np.testing.assert_allclose([p["x"], p["y"], p["z"]], [1.0 - 0.04, 2.0 + 0.03, 0.8], atol=1e-9)
    # handle template turned 90 deg in the part, object turned 90 deg: 180 deg about z
    q = tmpl[ids[0]]["pose"]["orientation"]
    np.testing.assert_allclose([q["x"], q["y"], q["z"], q["w"]], [0, 0, 1, 0], atol=1e-9)
    g0, g1 = tmpl[ids[1]], tmpl[ids[0]]
    assert g0["joints"] == [0.011, 0.012] and g0["joints_source"] == "template_grasp"
    assert g1["joints"] == [0.04, 0.04] and g1["joints_source"] == "preshape"
    assert g0["joint_names"] == ["panda_finger_joint1", "panda_finger_joint2"]
    parts = {p["part"]: p for p in out["parts"]}
    assert parts["head"]["source"] == "primitive"
    np.testing.assert_allclose([parts["handle"]["pose"]["position"][k] for k in "xyz"],
                               [1.0, 2.0, 0.62], atol=1e-9)


def test_unverified_grasps_come_back_only_on_request_with_their_reasons(api, hammer_templates):
    out = api.post("/api/v1/transfer", json=_request()).json()
    assert out["grasps"] and all(g["verified"] for g in out["grasps"])
    assert all(g["verification"]["reason"] is None for g in out["grasps"])
    every = api.post("/api/v1/transfer", json=_request(include_unverified=True)).json()
    assert [g for g in every["grasps"] if g["verified"]] == out["grasps"]
    failed = [g for g in every["grasps"] if not g["verified"]]
    assert failed and all(g["verification"]["reason"] in (
        "collision", "approach_collision", "penetration", "fewer_than_two_fingers", "off_part",
        "not_force_closure") for g in failed)


def test_transfer_rules_task_parts_and_limit(api, hammer_templates):
    ids, _ = hammer_templates
    every = {"include_unverified": True}
    out = api.post("/api/v1/transfer", json=_request(task="handover", **every)).json()
    assert set(_templates(out)) == {ids[1]}  # handle left free
    assert {g["part"] for g in out["grasps"]} == {"head"}
    assert out["excluded_parts"][0]["part"] == "handle"
    out = api.post("/api/v1/transfer", json=_request(parts=["handle"], **every)).json()
    assert set(_templates(out)) == {ids[0]} and {g["part"] for g in out["grasps"]} == {"handle"}
    out = api.post("/api/v1/transfer", json=_request(max_grasps=1, **every)).json()
    assert len(out["grasps"]) == 1
    one_part = _primitives()
    one_part["parts"] = one_part["parts"][:1]
    out = api.post("/api/v1/transfer", json=_request(object=one_part, **every)).json()
    assert out["unmatched_parts"] == ["handle"] and {g["part"] for g in out["grasps"]} == {"head"}
    out = api.post("/api/v1/transfer", json=_request(hand="barrett_bh8", **every)).json()
    assert ids[3] in _templates(out)
    assert all(len(g["joints"]) == 8 for g in out["grasps"])


def _bad(**over):
    return _request(**over)


@pytest.mark.parametrize("body, words", [
    (_bad(category="chair"), "unknown category 'chair'"),
    (_bad(hand="shadow"), "unknown hand 'shadow'"),
    (_bad(parts=["blade"]), "no part 'blade'"),
    (_bad(pose={"position": {"x": 0, "y": 0, "z": 0},
                "orientation": {"x": 0, "y": 0, "z": 1, "w": 1}}), "unit length"),
    (_bad(pose={"position": {"x": 1e6, "y": 0, "z": 0},
                "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}), "less than or equal"),
    (_bad(max_grasps=0), "greater than or equal"),
    (_bad(include_unverified="maybe"), "valid boolean"),
    (_bad(include_unverified=None), "valid boolean"),
    (_bad(verification_surface="mesh"), "Extra inputs are not permitted"),
    (_bad(object={"kind": "point_cloud"}), "kind"),
    (_bad(object=_primitives(parts=[])), "at least 1"),
    (_bad(object={"kind": "primitives", "parts": [
        {"part": "head", "type": "box", "centre": {"x": 0, "y": 0, "z": 0}, "size": [-1, 1, 1]}]}),
     "size"),
    (_bad(object={"kind": "primitives", "parts": [
        {"part": "head", "type": "box", "centre": {"x": 0, "y": 0, "z": 0}, "size": [1, 1, 1],
         "axes": [{"x": 1, "y": 0, "z": 0}, {"x": 1, "y": 0, "z": 0}, {"x": 0, "y": 0, "z": 1}]}]}),
     "orthonormal"),
    (_bad(object={"kind": "primitives", "parts": [
        {"part": "head", "type": "box", "centre": {"x": 0, "y": 0, "z": 0}, "size": [1, 1, 1]},
        {"part": "head", "type": "sphere", "centre": {"x": 0, "y": 0, "z": 0},
         "size": [1, 1, 1]}]}),
     "twice"),
    (_bad(object={"kind": "primitives", "parts": [
        {"part": "blade", "type": "box", "centre": {"x": 0, "y": 0, "z": 0}, "size": [1, 1, 1]}]}),
     "no part 'blade'"),
    (_bad(object={"kind": "mesh", "data_base64": "not base64!"}), "base64"),
    (_bad(object={"kind": "mesh", "format": "ply",
                  "data_base64": base64.b64encode(b"ply\nnonsense\n" * 10).decode()}), "object"),
])
def test_bad_transfer_requests_get_422_with_a_message(api, body, words):
    r = api.post("/api/v1/transfer", json=body)
    assert r.status_code == 422, r.text
    assert words in json.dumps(r.json()["detail"])


def test_nan_pose_is_refused(api):
    text = json.dumps(_request()).replace('"x": 1.0', '"x": NaN', 1)
    assert "NaN" in text
    headers = {**api.headers("robot"), "content-type": "application/json"}
    r = api.client.post("/api/v1/transfer", content=text, headers=headers)
    assert r.status_code == 422 and "finite" in r.text


def test_oversized_and_unauthorised_transfers(api):
    big = _request(object={"kind": "mesh", "data_base64": "A" * 300_000})
    assert api.post("/api/v1/transfer", json=big).status_code == 413
    assert api.client.post("/api/v1/transfer", json=_request()).status_code == 401


def test_mesh_transfer_segments_maps_and_frames_parts(api):
    """A novel generated hammer: the part frames are the segmented parts' centroids."""
    from planner import dataset
    from planner.grasp_planner import part_frame

    (obj,) = dataset.generate_dataset({"hammer": 1}, seed=987, resolution=24)
    (tid,) = api.store.add_templates([template_row("hammer", "handle", 0.8)])
    data = base64.b64encode(_ply(obj)).decode()
    body = _request(object={"kind": "mesh", "format": "ply", "data_base64": data},
                    include_unverified=True)
    r = api.post("/api/v1/transfer", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    parts = {p["part"]: p for p in out["parts"]}
    assert {"head", "handle"} <= set(parts) and parts["handle"]["source"] == "segmentation"
    # the handle's frame lies near the ground-truth handle's centroid (robot frame)
    gt = part_frame(obj.vertices, obj.faces,
                    np.flatnonzero(obj.face_part == obj.part_names.index("handle")))
    T_ro = matrix_from_pose([1.0, 2.0, 0.5], [0, 0, S, S])
    expect = (T_ro @ gt)[:3, 3]
    got = [parts["handle"]["pose"]["position"][k] for k in "xyz"]
    np.testing.assert_allclose(got, expect, atol=0.02)
    g = _templates(out)[tid]  # identity template: the TCP is at the handle frame
    np.testing.assert_allclose([g["pose"]["position"][k] for k in "xyz"], got, atol=1e-9)
    # approaching along the handle's axis, the open hand is in the handle
    assert g["verified"] is False and g["verification"]["reason"] == "collision"
    assert out["verification_surface"] == "mesh"
    # the same mesh as a multipart upload gets the same answer
    meta = {k: v for k, v in body.items() if k != "object"}
    r = api.post("/api/v1/transfer/upload", files={"file": ("hammer.ply", _ply(obj))},
                 data={"request": json.dumps(meta), "format": "ply"})
    assert r.status_code == 200, r.text
    assert r.json() == out


def test_upload_transfer_bad_input(api):
    meta = {k: v for k, v in _request().items() if k != "object"}
    files = {"file": ("x.ply", b"ply\nnonsense\n")}
    r = api.post("/api/v1/transfer/upload", files=files, data={"request": "{not json"})
    assert r.status_code == 422 and "not valid JSON" in r.json()["detail"]
    r = api.post("/api/v1/transfer/upload", files=files,
                 data={"request": json.dumps({**meta, "category": "chair"})})
    assert r.status_code == 422 and "chair" in r.json()["detail"]
    r = api.post("/api/v1/transfer/upload", files=files,
                 data={"request": json.dumps({**meta, "max_grasps": -1})})
    assert r.status_code == 422 and "max_grasps" in str(r.json()["detail"])
    r = api.post("/api/v1/transfer/upload", files=files, data={"request": json.dumps(meta)})
    assert r.status_code == 422 and "object" in r.json()["detail"]


def _ply(obj) -> bytes:
    from planner.mesh_io import mesh_to_ply_bytes

    return mesh_to_ply_bytes(obj.vertices, obj.faces)


def test_simulate_closes_the_hand_on_the_primitives(api):
    """Panda fingers close along the TCP's y: on a 3 cm box each stops at 1.5 cm."""
    ids = api.store.add_templates([template_row("hammer", "head", 0.9),
                                   template_row("hammer", "handle", 0.5)])
    obj = {"kind": "primitives", "parts": [
        {"part": "head", "type": "box", "centre": {"x": 0.03, "y": 0.0, "z": 0.3},
         "size": [0.02, 0.03, 0.02]},
        {"part": "handle", "type": "cylinder", "centre": {"x": 0.0, "y": 0.0, "z": 0.05},
         "axes": [{"x": 0, "y": 0, "z": 1}, {"x": 1, "y": 0, "z": 0}, {"x": 0, "y": 1, "z": 0}],
         "size": [0.08, 0.03, 0.03]}]}
    r = api.post("/api/v1/transfer", json=_request(object=obj, simulate=True,
                                                   include_unverified=True))
    assert r.status_code == 200, r.text
    out = r.json()["grasps"]
    by = {(g["source"], g["template_id"]): g for g in out}
    head, handle = by[("template", ids[0])], by[("template", ids[1])]
    assert head["joints_source"] == "simulated"
    np.testing.assert_allclose(head["joints"], [0.015, 0.015], atol=5e-4)
    assert head["simulated"]["force_closure"] and not head["simulated"]["collision"]
    assert head["simulated"]["fingers_in_contact"] == 2
    # it holds, but 10 cm back along its approach (the pre-grasp) the hand is in the
    # handle below: not verified; moved on the head by the adaptation, it is
    assert head["verification"]["reason"] == "approach_collision" and not head["verified"]
    assert out[0]["source"] == "adapted" and out[0]["template_id"] == ids[0]
    assert out[0]["verified"] and out[0]["part"] == "head"
    # the TCP at the handle's centre puts the hand inside the cylinder
    assert handle["simulated"]["collision"] and handle["joints"] == [0.04, 0.04]
    assert handle["verification"]["reason"] == "collision"
    r = api.post("/api/v1/transfer", json=_request(object=obj, simulate=True, max_grasps=51))
    assert r.status_code == 422 and "max_grasps must be <= 50" in r.text


def test_mesh_refusals_name_the_request_fields(api):
    from tests.server.apiutil import box_ply

    data = base64.b64encode(box_ply((40.0, 40.0, 300.0))).decode()  # millimetres as metres
    r = api.post("/api/v1/transfer", json=_request(
        object={"kind": "mesh", "format": "ply", "data_base64": data}))
    assert r.status_code == 422
    assert r.json()["detail"].endswith(
        'wrong units? try object.units "mm" (0.3 m) or object.units "cm" (3 m)')
    meta = {k: v for k, v in _request().items() if k != "object"}
    r = api.post("/api/v1/transfer/upload", files={"file": ("t.ply", box_ply((40, 40, 300)))},
                 data={"request": json.dumps(meta)})
    assert r.status_code == 422
    assert r.json()["detail"].endswith("wrong units? try the form field units=mm (0.3 m) or "
                                       "the form field units=cm (3 m)")


def test_a_mesh_bomb_is_refused_and_the_server_answers_on(tmp_path):
    """Issue 14: a GLB placing one mesh 40,000 times took the server down for good."""
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.auth import HEADER, create_key
    from tests.planner import mesh_bombs
    from tests.server.apiutil import box_ply, make_settings

    app = create_app(make_settings(tmp_path, max_upload_bytes=4 * 2**20))
    with TestClient(app) as client:
        store = app.state.store()
        headers = {HEADER: create_key(store, "robot")[1]}
        for copies, words in ((40_000, "GLB has 40000 nodes, more than the limit of 10000"),
                              (40, "GLB scene places 51200 faces")):
            bomb, _ = mesh_bombs.glb_instancing(copies)
            body = _request(object={"kind": "mesh", "format": "glb",
                                    "data_base64": base64.b64encode(bomb).decode()})
            r = client.post("/api/v1/transfer", headers=headers, json=body)
            assert r.status_code == 422 and words in r.json()["detail"], r.text
            assert "--" not in r.json()["detail"]
        assert client.post("/api/v1/transfer", headers=headers, json=_request()).status_code == 200
        good = base64.b64encode(box_ply()).decode()
        body = _request(object={"kind": "mesh", "format": "ply", "data_base64": good})
        r = client.post("/api/v1/transfer", headers=headers, json=body)
        assert r.status_code == 200, r.text
        assert store.counts()["objects"] == 0
