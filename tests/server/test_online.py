"""Online transfer from a cloud over the store, the REST cloud input, and one simulated pick."""

import numpy as np
import pytest

from db import NotFound, open_store
from planner.dataset import generate_dataset, generate_object
from planner.grasp_planner import part_frame
from server import online, pipeline
from tests.planner.test_matching import EYE, NOVEL_SEED, render_cloud, rest_pose
from tests.server.apiutil import cloud_request, template_row

UP = np.array([0.0, 0.0, 1.0])


def _side_grasp() -> np.ndarray:
    """``T_part_tcp`` of a Panda grasp across a handle: TCP (= GCP) at the part origin,
    approach along -x of the part, the hand's x axis along the handle (z)."""
    approach, axis = np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([axis, np.cross(approach, axis), approach])
    return T


def _fill(store, n=4):
    pipeline.store_generated(store, generate_dataset({"hammer": n}, seed=0, resolution=32))
    pipeline.ensure_hands(store)
    store.add_templates([
        template_row("hammer", "handle", 0.9, T_part_tcp=_side_grasp(), tasks=["use"]),
        template_row("hammer", "head", 0.8, T_part_tcp=_side_grasp(), tasks=["use"]),
    ])


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    s = open_store(tmp_path_factory.mktemp("online"))
    _fill(s)
    yield s
    s.close()


@pytest.fixture(scope="module")
def hammer_scene():
    obj = generate_object("hammer", 1, NOVEL_SEED, resolution=32)
    T = rest_pose(obj, 0.7)
    return obj, T, render_cloud(obj.vertices, obj.faces, T)


def test_a_hammer_cloud_gets_a_feasible_handle_grasp_in_the_robot_frame(store, hammer_scene):
    obj, T, cloud = hammer_scene
    res = online.transfer_from_cloud(store, cloud, category="hammer", task="use",
                                     viewpoint=EYE, up=UP)
    assert res.failure == "" and res.chosen >= 0, res.message
    g = res.grasp
    assert g.feasible and g.q_grasp.shape == (7,) and g.part in ("handle", "head")
    k = obj.part_names.index(g.part)
    T_true = T @ part_frame(obj.vertices, obj.faces, np.flatnonzero(obj.face_part == k))
    # the template's TCP sits on the part origin (turned about the axis, maybe backed off)
    assert np.linalg.norm(g.T_robot_tcp[:3, 3] - T_true[:3, 3]) < 0.03
    assert g.T_robot_tcp[:3, 2] @ UP < -0.5  # from above: the table is below
    # verified on the primitives fitted to the cloud's segments, then checked on the arm:
    # every verified grasp before the chosen one was refused by the arm with a reason
    assert res.surface == online.CLOUD_SURFACE == "primitives"
    assert g.verified and g.verdict.force_closure and g.verdict.part_touch > 0.5
    assert all(x.verified for x in res.grasps)
    assert all(x.feasible is False and x.reason for x in res.grasps[:res.chosen])
    d = res.to_json_dict()
    assert d["chosen"] == res.chosen and {p["part"] for p in d["parts"]} == {"head", "handle"}
    assert len(d["primitives"]) == res.scene.objects[res.object_index].n_segments


def test_the_cloud_can_be_verified_on_its_completed_segment_hulls(store, hammer_scene):
    res = online.transfer_from_cloud(store, hammer_scene[2], category="hammer", task="use",
                                     viewpoint=EYE, up=UP, surface="hulls", check=False)
    assert res.surface == "hulls" and res.failure == "" and res.chosen == -1
    assert res.grasps and all(g.verified for g in res.grasps)
    everything = online.transfer_from_cloud(store, hammer_scene[2], category="hammer",
                                            task="use", viewpoint=EYE, up=UP, check=False,
                                            include_unverified=True, max_grasps=50)
    flags = [g.verified for g in everything.grasps]
    assert flags == sorted(flags, reverse=True) and False in flags  # the failed ones last
    assert all(g.verdict.reason for g in everything.grasps if not g.verified)
    with pytest.raises(ValueError, match="surface must be one of"):
        online.transfer_from_cloud(store, hammer_scene[2], category="hammer", surface="cloud")


def test_statistics_are_learned_once_and_stored(store, hammer_scene):
    online.transfer_from_cloud(store, hammer_scene[2], category="hammer", check=False)
    rows = store.list_evaluations(kind=online.STATS_KIND, category="hammer")
    assert len(rows) == 1 and rows[0].params["objects"] == 4
    assert rows[0].metrics["x_part"] == "head"


@pytest.mark.parametrize("make, reason", [
    (lambda rng: np.zeros((0, 3)), "no finite points"),
    (lambda rng: np.full((500, 3), np.nan), "no finite points"),
    (lambda rng: np.column_stack([rng.uniform(0.2, 0.9, (20_000, 2)),
                                  rng.normal(0, 0.001, 20_000)]), "nothing stands"),
    (lambda rng: np.column_stack([rng.uniform(0.2, 0.9, (1_000_000, 2)),
                                  rng.normal(0, 0.001, 1_000_000)]), "nothing stands"),
])
def test_bad_clouds_get_a_clear_answer_and_no_grasp(store, make, reason):
    res = online.transfer_from_cloud(store, make(np.random.default_rng(0)), category="hammer")
    assert res.failure == "perception" and reason in res.message
    assert res.grasps == () and res.chosen == -1 and res.grasp is None


def test_an_object_of_another_category_is_not_given_a_grasp(store):
    mug = generate_object("mug", 2, NOVEL_SEED, resolution=32)
    cloud = render_cloud(mug.vertices, mug.faces, rest_pose(mug, 1.0))
    res = online.transfer_from_cloud(store, cloud, category="hammer", viewpoint=EYE, up=UP)
    assert res.failure == "matching" and "does not match category 'hammer'" in res.message
    assert res.grasps == () and res.chosen == -1


def test_missing_templates_and_bad_requests(store, hammer_scene):
    res = online.transfer_from_cloud(store, hammer_scene[2], category="hammer", task="pour",
                                     viewpoint=EYE, up=UP)
    assert res.failure == "no_templates" and "templates build" in res.message
    with pytest.raises(KeyError, match="unknown category"):
        online.transfer_from_cloud(store, hammer_scene[2], category="teapot")
    with pytest.raises(NotFound):
        online.transfer_from_cloud(store, hammer_scene[2], category="hammer", hand="nohand")
    with pytest.raises(KeyError, match="no part 'blade'"):
        online.transfer_from_cloud(store, hammer_scene[2], category="hammer", parts=["blade"])


def test_novel_seed_avoids_the_training_seed(store):
    assert online.novel_seed(store) == online.NOVEL_SEED_BASE != 0


def test_one_simulated_pick_of_a_novel_hammer_succeeds(store):
    from planner.dynamics import DYNAMICS, GraspTrial

    r = online.run_trial(store, "hammer", 2, dataset_seed=online.novel_seed(store), task="use")
    assert r.outcome == "success", r.message
    # executed and judged by the dynamics protocol: clear of the true mesh, held, lifted
    assert isinstance(r.execution, GraspTrial) and r.execution.outcome == "held"
    assert r.execution.penetration <= DYNAMICS.max_penetration
    assert r.execution.slip <= DYNAMICS.max_slip
    assert r.lift > 0.08 and r.frame_error < 0.03
    s = online.summarize_trials([r])
    assert s["hammer"]["trials"] == 1 and s["hammer"]["success_rate"] == 1.0


# -- REST ------------------------------------------------------------------------------


def _ply(points: np.ndarray) -> bytes:
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n")
    return head.encode() + np.ascontiguousarray(points, dtype="<f4").tobytes()


def test_rest_transfer_accepts_a_cloud_as_rows_and_as_a_ply_upload(api, hammer_scene):
    import json

    _fill(api.store, n=3)
    cloud = hammer_scene[2]
    # under the test's 200 kB body limit: half the object's points, some of the table
    body = cloud_request(cloud, EYE, object_step=2, table_step=30)
    r = api.post("/api/v1/transfer", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["failure"] is None and out["chosen"] >= 1
    chosen = out["grasps"][out["chosen"] - 1]
    assert chosen["feasible"] is True and len(chosen["arm_joints"]) == 7
    assert {p["part"] for p in out["parts"]} == {"head", "handle"}
    assert all(p["source"] == "cloud" for p in out["parts"])
    assert out["verification_surface"] == "primitives" and chosen["verified"] is True
    assert chosen["verification"]["reason"] is None and chosen["source"] == "template"
    assert out["primitives"] and out["primitives"][0]["type"] in ("cylinder", "box", "sphere")
    # the same cloud, sparser, as a binary PLY upload
    sub = cloud[np.random.default_rng(0).choice(len(cloud), 15_000, replace=False)]
    meta = {k: v for k, v in body.items() if k != "object"}
    meta["object"] = {"viewpoint": body["object"]["viewpoint"], "up": body["object"]["up"]}
    r = api.post("/api/v1/transfer/upload", files={"file": ("c.ply", _ply(sub))},
                 data={"request": json.dumps(meta), "kind": "cloud"})
    assert r.status_code == 200, r.text
    assert r.json()["chosen"] >= 1


def test_rest_bad_clouds_are_answered_not_crashed(api):
    _fill(api.store, n=3)
    base = {"category": "hammer", "hand": "panda"}
    r = api.post("/api/v1/transfer", json={**base, "object": {"kind": "cloud", "points": []}})
    assert r.status_code == 200 and r.json()["failure"] == "perception"
    assert r.json()["grasps"] == [] and r.json()["chosen"] is None
    r = api.post("/api/v1/transfer", json={**base, "object": {"kind": "cloud"}})
    assert r.status_code == 422
    r = api.post("/api/v1/transfer", json={**base, "object": {
        "kind": "cloud", "points": [[0, 0, 0]], "data_base64": "AAAA"}})
    assert r.status_code == 422
    r = api.post("/api/v1/transfer", json={**base, "object": {
        "kind": "cloud", "points": [[1e6, 0, 0]]}})
    assert r.status_code == 422
    r = api.post("/api/v1/transfer", json={**base, "object": {
        "kind": "cloud", "data_base64": "bm90IGEgcGx5"}})  # "not a ply"
    assert r.status_code == 422 and "PLY" in r.text
    # mesh and primitive requests still need their pose
    r = api.post("/api/v1/transfer", json={**base, "object": {
        "kind": "primitives", "parts": [{"part": "head", "type": "box",
                                         "centre": {"x": 0, "y": 0, "z": 0},
                                         "size": [0.1, 0.03, 0.03]}]}})
    assert r.status_code == 422 and "pose is required" in r.text
