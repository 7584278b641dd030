"""Tests of the SQLite store: migrations, round trips, atomicity, locking, check()."""

from __future__ import annotations

import dataclasses
import itertools
import sqlite3
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from db import (
    AlreadyExists,
    NotFound,
    Store,
    VersionConflict,
    default_home,
    open_store,
)
from db.migrate import SchemaTooNew, migrate, migrations, split_statements, user_version
from planner.categories import CATEGORIES

# ----------------------------------------------------------------- fixtures


def box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box: vertices (8, 3) float64, faces (12, 3) int64 outward."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array(list(itertools.product((0, 1), repeat=3)))
    v = lo + corners * (hi - lo)
    f = np.array([
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
    ])
    return v, f


def hammer(rng: np.random.Generator, length: float = 0.3):
    """A two-box hammer in the canonical frame; returns vertices, faces, gt (24,) int32.

    Vertices get random full-precision noise so the round trip tests every bit.
    gt indexes ``CATEGORIES['hammer'].part_names`` = (head, handle).
    """
    hv, hf = box([-0.01, -0.01, 0.0], [0.01, 0.01, length - 0.03])
    kv, kf = box([-0.04, -0.015, length - 0.03], [0.05, 0.015, length])
    v = np.concatenate([hv, kv]) + rng.normal(scale=1e-4, size=(16, 3))
    f = np.concatenate([hf, kf + 8])
    gt = np.repeat(np.array([1, 0], dtype=np.int32), 12)
    return v, f, gt


def rigid(rng: np.random.Generator) -> np.ndarray:
    """A random rigid (4, 4) float64 transform."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    T = np.eye(4)
    T[:3, :3] = q
    T[:3, 3] = rng.normal(scale=0.05, size=3)
    return T


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.fixture
def clock():
    """Deterministic clock: 1000, 1001, 1002, ... seconds."""
    counter = itertools.count(1000)
    return lambda: float(next(counter))


@pytest.fixture
def store(tmp_path, clock):
    s = Store(tmp_path / "pg.sqlite", clock=clock)
    s.ensure_categories(CATEGORIES.values())
    s.add_hand("parallel", urdf_path="hands/parallel.urdf", descriptor={"joints": ["f1", "f2"]})
    yield s
    s.close()


def add_hammer(store: Store, rng, name="hammer_000", **kw) -> int:
    v, f, gt = hammer(rng)
    return store.add_object(
        name=name, category="hammer", vertices=v, faces=f, source="generated",
        gt_face_part=gt, params={"seed": 3, "length": 0.3}, **kw,
    )


def segment_hammer(store: Store, object_id: int, rng, parts=True) -> int:
    """Segment a hammer into its two boxes (segment 0 = handle box, 1 = head box)."""
    seg = np.repeat(np.array([0, 1]), 12)
    sdf = rng.uniform(0.01, 0.05, size=24)
    return store.add_segmentation(
        object_id, segment=seg, sdf=sdf, params={"k": 2, "lambda": 0.4}, mode="sdf_gmm_gc",
        parts=[{"name": "handle", "segment_ids": [0]}, {"name": "head", "segment": 1}]
        if parts else None,
    )


def grasp_row(object_id, rng, **kw):
    row = dict(
        object_id=object_id, part_name="handle", hand="parallel", T_part_tcp=rigid(rng),
        joints=rng.uniform(0, 0.04, size=2), contact_points=rng.normal(size=(2, 3)),
        contact_normals=rng.normal(size=(2, 3)), epsilon=0.12, force_closure=True, seed=11,
    )
    row.update(kw)
    return row


def template_row(rng, T, **kw):
    row = dict(
        category="hammer", part_name="handle", hand="parallel", T_part_tcp=rigid(rng),
        T_part_tcp_initial=rigid(rng), transferability=T, q0=0.1, q1=0.2, q2=0.9, sc=0.8,
        part_touch=0.75, optimised=True, seed=5,
    )
    row.update(kw)
    return row


# --------------------------------------------------------------- migrations


def test_fresh_database_is_migrated_to_the_number_of_migrations(tmp_path):
    with Store(tmp_path / "a.sqlite") as s:
        assert s.schema_version == len(migrations()) >= 4
        tables = {r[0] for r in s._all("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"categories", "category_parts", "meshes", "objects", "segmentations", "parts",
            "hands", "grasps", "templates", "transfer_weights", "evaluations", "jobs",
            "api_keys"} <= tables


def test_opening_twice_is_idempotent_and_keeps_data(tmp_path, rng):
    path = tmp_path / "a.sqlite"
    with Store(path) as s:
        s.ensure_categories(CATEGORIES.values())
        oid = add_hammer(s, rng)
    with Store(path) as s:
        assert s.schema_version == len(migrations())
        assert s.get_object(oid).name == "hammer_000"
        assert s.check() == []


def test_database_at_an_older_version_is_migrated_forward(tmp_path):
    path = tmp_path / "old.sqlite"
    conn = sqlite3.connect(path, isolation_level=None)
    assert migrate(conn, target=1) == 1
    conn.execute(
        "INSERT INTO categories(name, default_count, length_min_m, length_max_m)"
        " VALUES ('hammer', 3, 0.2, 0.3)"
    )
    with pytest.raises(sqlite3.OperationalError):
        conn.execute("SELECT * FROM jobs")
    conn.close()
    with Store(path) as s:
        assert s.schema_version == len(migrations())
        assert s.get_category("hammer").default_count == 3
        indexes = {r[0] for r in s._all("SELECT name FROM sqlite_master WHERE type = 'index'")}
        assert {"jobs_status", "templates_by_part"} <= indexes
        job = s.create_job("segment", {"object": 1})
        assert s.get_job(job).status == "queued"


def test_templates_of_a_store_older_than_the_part_touch_read_as_not_measured(tmp_path, rng):
    path = tmp_path / "v3.sqlite"
    with Store(path) as s:
        s.ensure_categories(CATEGORIES.values())
        s.add_hand("parallel", urdf_path="p.urdf")
        tid = s.add_templates([template_row(rng, 0.5)])[0]
    conn = sqlite3.connect(path, isolation_level=None)  # as migration 0003 left the table
    conn.execute("ALTER TABLE templates DROP COLUMN part_touch")
    conn.execute("PRAGMA user_version = 3")
    conn.close()
    with Store(path) as s:
        assert s.schema_version == len(migrations())
        assert s.get_template(tid).part_touch is None
        new = s.add_templates([template_row(rng, 0.4, part_touch=0.25)])[0]
        assert s.get_template(new).part_touch == 0.25
        assert s.add_templates([template_row(rng, 0.3, part_touch=None)])
        assert s.check() == []


def test_concurrent_first_opens_migrate_once(tmp_path):
    path = tmp_path / "race.sqlite"

    def open_and_read(_):
        with Store(path) as s:
            return s.schema_version

    with ThreadPoolExecutor(4) as pool:
        assert list(pool.map(open_and_read, range(4))) == [len(migrations())] * 4
    with Store(path) as s:
        assert s.check() == []


def test_database_from_newer_code_is_refused(tmp_path):
    path = tmp_path / "new.sqlite"
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA user_version = 99")
    conn.close()
    with pytest.raises(SchemaTooNew):
        Store(path)


def test_failed_migration_leaves_previous_version(tmp_path):
    path = tmp_path / "a.sqlite"
    conn = sqlite3.connect(path, isolation_level=None)
    migrate(conn, target=1)
    conn.execute("CREATE TABLE jobs (x)")  # makes migration 2 fail half way
    with pytest.raises(sqlite3.OperationalError):
        migrate(conn)
    assert user_version(conn) == 1
    names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
    assert "api_keys" not in names and "jobs_status" not in names
    conn.close()


def test_split_statements_keeps_trigger_bodies_whole():
    stmts = split_statements(migrations()[0].sql)
    triggers = [s for s in stmts if s.startswith("CREATE TRIGGER")]
    assert len(triggers) == 1 and triggers[0].endswith("END;")
    assert all(sqlite3.complete_statement(s) for s in stmts)
    assert split_statements("-- a; b\nSELECT 'x;y';\n") == ["SELECT 'x;y';"]


# --------------------------------------------------------------- pragmas, home


def test_wal_mode_and_foreign_keys_are_on(store, tmp_path):
    assert store.journal_mode == "wal"
    assert store._one("PRAGMA foreign_keys")[0] == 1
    raw = sqlite3.connect(tmp_path / "pg.sqlite")
    assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"  # persistent in the file
    raw.close()


def test_partgrasp_home_is_honoured(tmp_path, monkeypatch):
    home = tmp_path / "data" / "pg"
    monkeypatch.setenv("PARTGRASP_HOME", str(home))
    assert default_home() == home
    assert not home.exists()
    with open_store() as s:
        assert s.path == home / "partgrasp.sqlite"
        assert s.schema_version == len(migrations())
    assert (home / "partgrasp.sqlite").is_file()


def test_default_home_without_env(tmp_path, monkeypatch):
    monkeypatch.delenv("PARTGRASP_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_home() == tmp_path / ".local" / "share" / "partgrasp"


# --------------------------------------------------------------- round trips


def test_categories_round_trip(store):
    assert [c.name for c in store.list_categories()] == sorted(CATEGORIES)
    for name, cat in CATEGORIES.items():
        assert store.get_category(name).to_category() == cat
    with pytest.raises(NotFound):
        store.get_category("teapot")


def test_object_round_trip_is_exact(store, rng):
    v, f, gt = hammer(rng)
    oid = store.add_object(
        name="h1", category="hammer", vertices=v, faces=f, source="generated",
        gt_face_part=gt, params={"seed": np.int64(3), "length": 0.3},
    )
    obj = store.get_object(oid)
    assert store.find_object("h1") == obj
    assert (obj.name, obj.category, obj.source) == ("h1", "hammer", "generated")
    assert (obj.n_vertices, obj.n_faces) == (16, 24)
    np.testing.assert_array_equal(obj.extents, v.max(0) - v.min(0))
    assert obj.params == {"seed": 3, "length": 0.3}
    assert obj.gt_face_part.dtype == np.int32
    np.testing.assert_array_equal(obj.gt_face_part, gt)
    assert obj.gt_part_names == ("head", "handle")
    assert obj.status == "unsegmented" and obj.version == 1
    v2, f2 = store.object_mesh(oid)
    assert v2.dtype == np.float64 and v2.tobytes() == v.tobytes()  # bit-exact
    np.testing.assert_array_equal(f2, f)
    with pytest.raises(NotFound):
        store.get_object(oid + 1)
    with pytest.raises(NotFound):
        store.find_object("nope")


def test_identical_meshes_are_stored_once(store, rng):
    v, f, _ = hammer(rng)
    a = store.add_object(name="a", category="hammer", vertices=v, faces=f, source="imported")
    b = store.add_object(name="b", category="hammer", vertices=v, faces=f, source="imported")
    assert store.get_object(a).mesh_sha256 == store.get_object(b).mesh_sha256
    assert store._one("SELECT count(*) FROM meshes")[0] == 1
    assert store.get_object(a).gt_face_part is None
    store.delete_object(a)
    assert store._one("SELECT count(*) FROM meshes")[0] == 1  # still used by b
    store.delete_object(b)
    assert store._one("SELECT count(*) FROM meshes")[0] == 0


def test_segmentation_and_parts_round_trip(store, rng):
    oid = add_hammer(store, rng)
    seg = np.repeat(np.array([0, 1]), 12)
    sdf = rng.uniform(0.01, 0.05, size=24)
    sid = store.add_segmentation(
        oid, segment=seg, sdf=sdf, params={"k": 2}, mode="sdf_gmm_gc",
        parts=[{"name": "handle", "segment_ids": [0], "tasks": ["handover"]},
               {"name": "head", "segment": 1, "functional_label": "attention",
                "grasp_prohibited": True}],
    )
    row = store.current_segmentation(oid)
    assert row == store.get_segmentation(sid)
    assert (row.object_id, row.mode, row.params, row.n_faces, row.n_segments, row.version) == (
        oid, "sdf_gmm_gc", {"k": 2}, 24, 2, 1)
    assert row.face_segment.dtype == np.int32
    np.testing.assert_array_equal(row.face_segment, seg)
    assert row.face_sdf.tobytes() == sdf.tobytes()
    parts = store.list_parts(sid)
    assert [(p.name, p.segment_ids, p.functional_label, p.grasp_prohibited, p.tasks)
            for p in parts] == [
        ("handle", (0,), "handle", False, ("handover",)),
        ("head", (1,), "attention", True, ("use", "handover")),  # tasks from the vocabulary
    ]
    assert all(p.object_id == oid and p.segmentation_id == sid for p in parts)
    obj = store.get_object(oid)
    assert obj.current_segmentation_id == sid and obj.version == 2 and obj.status == "labelled"
    # a tutor edits the rows read back (e.g. via dataclasses.replace) and saves them
    edited = [dataclasses.replace(parts[0], tasks=("use",)), parts[1]]
    assert store.update_parts(sid, edited, expected_version=1) == 2
    assert store.list_parts(sid)[0].tasks == ("use",)
    assert [p.segment_ids for p in store.list_parts(sid)] == [(0,), (1,)]
    face_part, names = store.face_parts(sid)
    np.testing.assert_array_equal(face_part, obj.gt_face_part)
    assert names == obj.gt_part_names


def test_segmentation_params_may_be_a_dataclass(store, rng):
    @dataclasses.dataclass(frozen=True)
    class Params:
        clusters: int = 5
        smoothing: float = 0.26

    oid = add_hammer(store, rng)
    sid = store.add_segmentation(oid, segment=np.zeros(24, int), sdf=None, params=Params(),
                                 mode="sdf_gmm_gc", make_current=False)
    seg = store.get_segmentation(sid)
    assert seg.params == {"clusters": 5, "smoothing": 0.26} and seg.face_sdf is None
    assert store.get_object(oid).current_segmentation_id is None


def test_hands_round_trip(store):
    h = store.get_hand("parallel")
    assert (h.name, h.urdf_path, h.descriptor) == (
        "parallel", "hands/parallel.urdf", {"joints": ["f1", "f2"]})
    with pytest.raises(AlreadyExists):
        store.add_hand("parallel", urdf_path="x.urdf")
    store.add_hand("parallel", urdf_path="y.urdf", replace=True)
    store.add_hand("barrett", urdf_path="b.urdf")
    assert [x.name for x in store.list_hands()] == ["barrett", "parallel"]
    assert store.get_hand("parallel").urdf_path == "y.urdf"
    with pytest.raises(NotFound):
        store.get_hand("shadow")


def test_grasps_round_trip(store, rng):
    oid = add_hammer(store, rng)
    sid = segment_hammer(store, oid, rng)
    rows = [grasp_row(oid, rng), grasp_row(oid, rng, part_name="head", force_closure=False,
                                           seed=None, segmentation_id=sid,
                                           T_object_part=rigid(rng))]
    ids = store.add_grasps(rows)
    assert len(ids) == 2
    for gid, row in zip(ids, rows, strict=True):
        g = store.get_grasp(gid)
        assert g.T_part_tcp.tobytes() == row["T_part_tcp"].tobytes()
        assert g.joints.tobytes() == row["joints"].tobytes()
        np.testing.assert_array_equal(g.contact_points, row["contact_points"])
        np.testing.assert_array_equal(g.contact_normals, row["contact_normals"])
        assert (g.object_id, g.part_name, g.hand, g.epsilon, g.force_closure, g.seed) == (
            oid, row["part_name"], "parallel", 0.12, row["force_closure"], row["seed"])
    assert store.get_grasp(ids[0]).T_object_part is None
    np.testing.assert_array_equal(store.get_grasp(ids[1]).T_object_part, rows[1]["T_object_part"])
    assert [g.id for g in store.list_grasps(oid, part="head")] == [ids[1]]
    assert [g.id for g in store.list_grasps(hand="parallel")] == ids
    assert store.list_grasps(segmentation_id=sid)[0].segmentation_id == sid


def test_templates_round_trip_and_query_order(store, rng):
    store.add_hand("barrett", urdf_path="b.urdf")
    rows = [
        template_row(rng, 0.3),
        template_row(rng, 0.9, tasks=["handover"]),
        template_row(rng, 0.6, hand="barrett"),
        template_row(rng, 0.7, part_name="head", optimised=False),
        template_row(rng, 0.5, category="mug", part_name="handle"),
    ]
    rows[3].pop("T_part_tcp_initial")
    ids = store.add_templates(rows)
    t = store.get_template(ids[0])
    assert t.T_part_tcp.tobytes() == rows[0]["T_part_tcp"].tobytes()
    assert t.T_part_tcp_initial.tobytes() == rows[0]["T_part_tcp_initial"].tobytes()
    assert (t.transferability, t.q0, t.q1, t.q2, t.sc, t.part_touch, t.optimised, t.seed) == (
        0.3, 0.1, 0.2, 0.9, 0.8, 0.75, True, 5)
    assert (t.functional_label, t.tasks) == ("handle", ("use", "handover"))  # vocabulary default
    head = store.get_template(ids[3])
    np.testing.assert_array_equal(head.T_part_tcp_initial, head.T_part_tcp)
    assert head.functional_label == "action"

    def q(**kw):
        return [x.transferability for x in store.query_templates(**kw)]

    assert q(category="hammer") == [0.9, 0.7, 0.6, 0.3]
    assert q(category="hammer", part="handle") == [0.9, 0.6, 0.3]
    assert q(category="hammer", hand="parallel") == [0.9, 0.7, 0.3]
    assert q(category="hammer", task="handover") == [0.9, 0.7, 0.6, 0.3]
    assert q(category="hammer", task="use") == [0.7, 0.6, 0.3]
    assert q(category="hammer", functional_label="action") == [0.7]
    assert q(category="hammer", limit=2, offset=1) == [0.7, 0.6]
    assert q(category="mug") == [0.5]
    assert store.delete_templates(category="hammer", hand="barrett") == 1
    assert q(category="hammer") == [0.9, 0.7, 0.3]


def test_weights_round_trip_with_global_fallback(store):
    with pytest.raises(NotFound):
        store.get_weights()
    g = store.set_weights([-0.5, 1.0, 0.7], fit_quality=0.81, n_samples=120,
                          data={"categories": ["hammer", "mug"]})
    w = store.get_weights()
    assert w.id == g and w.category is None and w.n_samples == 120
    np.testing.assert_array_equal(w.w, [-0.5, 1.0, 0.7])
    assert (w.fit_quality, w.data) == (0.81, {"categories": ["hammer", "mug"]})
    assert store.get_weights("mug").id == g  # falls back to the global set
    m = store.set_weights(np.array([-0.2, 0.5, 0.9]), fit_quality=0.7, n_samples=10,
                          category="mug")
    assert store.get_weights("mug").id == m and store.get_weights().id == g


def test_evaluations_round_trip(store):
    e = store.add_evaluation("transfer", {"sc_all": 0.61, "sc_top5": 0.83, "curve": [0.9, 0.8]},
                             category="hammer", hand="parallel", params={"top": [5, 10]})
    store.add_evaluation("segmentation", {"accuracy": 0.95})
    rows = store.list_evaluations()
    assert [r.id for r in rows][0] == e and len(rows) == 2
    r = store.list_evaluations(kind="transfer")[0]
    assert (r.category, r.hand, r.metrics, r.params) == (
        "hammer", "parallel", {"sc_all": 0.61, "sc_top5": 0.83, "curve": [0.9, 0.8]},
        {"top": [5, 10]})
    with pytest.raises(ValueError):
        store.add_evaluation("x", {"nan": float("nan")})


def test_job_lifecycle(store):
    a = store.create_job("plan_templates", {"category": "hammer"}, total=10)
    b = store.create_job("segment", {"object": 1})
    job = store.get_job(a)
    assert (job.kind, job.params, job.status, job.progress_done, job.progress_total) == (
        "plan_templates", {"category": "hammer"}, "queued", 0, 10)
    claimed = store.claim_job("worker-1", kinds=["segment"])
    assert claimed.id == b and claimed.status == "running" and claimed.worker == "worker-1"
    claimed = store.claim_job("worker-1")
    assert claimed.id == a
    assert store.claim_job("worker-2") is None
    hb = store.heartbeat(a, done=4)
    assert (hb.progress_done, hb.progress_total, hb.cancel_requested) == (4, 10, False)
    assert store.request_cancel(a).cancel_requested
    assert store.heartbeat(a, done=5).cancel_requested
    done = store.update_job(a, status="cancelled", error="cancelled by user")
    assert done.status == "cancelled" and done.finished
    with pytest.raises(ValueError):
        store.update_job(a, status="running")
    with pytest.raises(ValueError):
        store.heartbeat(a)
    finished = store.update_job(b, status="done", result={"segmentation_id": 3}, progress_done=1)
    assert finished.result == {"segmentation_id": 3}
    c = store.create_job("segment")
    assert store.request_cancel(c).status == "cancelled"  # queued: cancelled at once
    assert [j.id for j in store.list_jobs("cancelled")] == [a, c]
    assert [j.id for j in store.list_jobs(kind="segment")] == [b, c]
    with pytest.raises(ValueError):
        store.update_job(b, colour="red")


def test_stale_running_jobs_fail(tmp_path):
    now = [100.0]
    with Store(tmp_path / "jobs.sqlite", clock=lambda: now[0]) as s:
        j = s.create_job("evaluate")
        s.claim_job("w")  # heartbeat at 100
        now[0] = 150.0
        k = s.create_job("evaluate")
        s.claim_job("w")  # heartbeat at 150
        now[0] = 170.0
        assert s.fail_stale_jobs(timeout_s=60) == [j]
        assert s.get_job(j).status == "failed" and "heartbeat" in s.get_job(j).error
        assert s.get_job(k).status == "running"
        s.heartbeat(k)
        now[0] = 225.0
        assert s.fail_stale_jobs(timeout_s=60) == []  # k's heartbeat at 170 is fresh enough


def test_api_keys(store):
    kid = store.add_api_key("ab" * 32, "tutor", label="alice")
    key = store.find_api_key("ab" * 32)
    assert (key.id, key.role, key.label, key.revoked) == (kid, "tutor", "alice", False)
    assert store.find_api_key("cd" * 32) is None
    with pytest.raises(AlreadyExists):
        store.add_api_key("ab" * 32, "admin")
    with pytest.raises(ValueError):
        store.add_api_key("ef" * 32, "root")
    store.revoke_api_key(kid)
    first = store.find_api_key("ab" * 32).revoked_at
    store.revoke_api_key(kid)
    again = store.find_api_key("ab" * 32)
    assert again.revoked and again.revoked_at == first
    assert [k.id for k in store.list_api_keys()] == [kid]
    with pytest.raises(NotFound):
        store.revoke_api_key(kid + 1)


# ------------------------------------------------------------------ status


def test_object_status_follows_the_pipeline(store, rng):
    oid = add_hammer(store, rng)
    status = lambda: store.get_object(oid).status  # noqa: E731
    assert status() == "unsegmented"
    sid = segment_hammer(store, oid, rng, parts=False)
    assert status() == "segmented"
    both = [{"name": "handle", "segment_ids": [0]}, {"name": "head", "segment": 1}]
    v = store.update_parts(sid, both, expected_version=1)
    assert status() == "labelled"
    store.add_templates([template_row(rng, 0.5, category="mug")])  # other category
    assert status() == "labelled"
    store.add_templates([template_row(rng, 0.5)])
    assert status() == "templates_built"
    assert [o.id for o in store.list_objects("hammer", status="templates_built")] == [oid]
    v = store.update_parts(sid, both[::-1], expected_version=v)
    assert status() == "labelled"  # labels changed after the templates were built
    assert store.list_objects("mug") == []
    assert store.get_object(oid).review == ()


def test_an_object_missing_a_category_part_needs_review_until_every_part_is_named(store, rng):
    oid = add_hammer(store, rng)
    sid = segment_hammer(store, oid, rng, parts=False)
    store.add_templates([template_row(rng, 0.5)])
    v = store.update_parts(sid, [{"name": "handle", "segment_ids": [0, 1]}], expected_version=1)
    obj = store.get_object(oid)
    # needs_review wins over templates_built: the templates predate these labels anyway
    assert obj.status == "needs_review" and obj.missing_parts == ("head",)
    assert obj.review == ("no face is named 'head'",)
    assert [o.id for o in store.list_objects(status="needs_review")] == [oid]
    assert store.list_objects(status="labelled") == []
    both = [{"name": "handle", "segment_ids": [0]}, {"name": "head", "segment": 1}]
    store.update_parts(sid, both, expected_version=v)
    obj = store.get_object(oid)
    assert obj.status == "labelled" and obj.missing_parts == () and obj.review == ()


# ----------------------------------------------------------------- atomicity


def test_add_objects_is_all_or_nothing(store, rng):
    items = []
    for i in range(4):
        v, f, gt = hammer(rng)
        items.append(dict(name=f"h{i}", category="hammer", vertices=v, faces=f,
                          source="generated", gt_face_part=gt))
    items[2]["gt_face_part"] = items[2]["gt_face_part"][:-1]  # wrong length
    with pytest.raises(ValueError):
        store.add_objects(items)
    assert store.list_objects() == []
    assert store._one("SELECT count(*) FROM meshes")[0] == 0
    items[2]["gt_face_part"] = np.zeros(24, dtype=np.int32)
    ids = store.add_objects(items)
    assert [o.id for o in store.list_objects()] == ids and len(ids) == 4


def test_nested_transaction_rolls_back_everything(store, rng):
    with pytest.raises(RuntimeError), store.transaction():
        oid = add_hammer(store, rng)
        segment_hammer(store, oid, rng)
        raise RuntimeError("crash after two writes")
    assert store.list_objects() == []
    assert store._one("SELECT count(*) FROM segmentations")[0] == 0
    with store.transaction():
        oid = add_hammer(store, rng)
        with pytest.raises(ValueError):
            store.add_grasps([grasp_row(oid, rng), grasp_row(oid, rng, T_part_tcp=np.eye(4) * 2)])
    assert [o.id for o in store.list_objects()] == [oid]  # inner failure undone, outer kept
    assert store.list_grasps() == []


def test_invalid_rows_store_nothing(store, rng):
    oid = add_hammer(store, rng)
    with pytest.raises(ValueError, match="not a part"):
        store.add_grasps([grasp_row(oid, rng), grasp_row(oid, rng, part_name="blade")])
    with pytest.raises(NotFound):
        store.add_grasps([grasp_row(oid, rng, hand="shadow")])
    assert store.list_grasps() == []
    bad = template_row(rng, 0.4, q2=1.5)
    with pytest.raises(ValueError, match="q0, q2, sc"):
        store.add_templates([template_row(rng, 0.5), bad])
    for touch in (1.2, -0.1, float("nan"), "0.5"):
        with pytest.raises(ValueError, match=r"rows \[1\]: part_touch must be None or in"):
            store.add_templates([template_row(rng, 0.5), template_row(rng, 0.4,
                                                                       part_touch=touch)])
    T = rigid(rng)
    T[:3, :3] *= 1.01
    with pytest.raises(ValueError, match="not rigid"):
        store.add_templates([template_row(rng, 0.5, T_part_tcp=T)])
    assert store.query_templates(category="hammer") == []
    with pytest.raises(ValueError, match="one id per face"):
        store.add_segmentation(oid, segment=np.zeros(23, int), sdf=None, params={}, mode="x")
    with pytest.raises(ValueError, match="segment 0 is in parts"):
        store.add_segmentation(
            oid, segment=np.zeros(24, int), sdf=None, params={}, mode="x",
            parts=[{"name": "handle", "segment": 0}, {"name": "head", "segment": 0}],
        )
    with pytest.raises(ValueError, match="not a part of"):
        store.add_segmentation(oid, segment=np.zeros(24, int), sdf=None, params={}, mode="x",
                               parts=[{"name": "blade", "segment": 0}])
    assert store.list_segmentations(oid) == [] and store.get_object(oid).version == 1
    with pytest.raises(AlreadyExists):
        add_hammer(store, rng)
    with pytest.raises(NotFound):
        store.add_object(name="t", category="teapot", vertices=np.eye(3), faces=[[0, 1, 2]],
                         source="imported")


# ------------------------------------------------------------ optimistic locks


def test_parts_version_conflict_between_two_tutors(store, rng, tmp_path):
    oid = add_hammer(store, rng)
    sid = segment_hammer(store, oid, rng)
    # the second tutor works through its own connection, as another process would
    with Store(tmp_path / "pg.sqlite") as other:
        seen_a = store.get_segmentation(sid).version
        seen_b = other.get_segmentation(sid).version
        assert seen_a == seen_b == 1
        new = store.update_parts(sid, [{"name": "handle", "segment_ids": [0, 1]}],
                                 expected_version=seen_a)
        assert new == 2
        with pytest.raises(VersionConflict) as err:
            other.update_parts(sid, [{"name": "head", "segment_ids": [1]}],
                               expected_version=seen_b)
        assert err.value.current_version == 2
        parts = other.list_parts(sid)
    assert [(p.name, p.segment_ids) for p in parts] == [("handle", (0, 1))]
    assert store.get_segmentation(sid).version == 2
    with pytest.raises(NotFound):
        store.update_parts(sid + 10, [], expected_version=1)


def test_current_segmentation_version_conflict(store, rng):
    oid = add_hammer(store, rng)
    first = segment_hammer(store, oid, rng)
    second = segment_hammer(store, oid, rng, parts=False)
    seen = store.get_object(oid).version  # 3: created, then two make_current
    assert seen == 3 and store.get_object(oid).current_segmentation_id == second
    assert store.set_current_segmentation(oid, first, expected_version=seen) == seen + 1
    with pytest.raises(VersionConflict) as err:
        store.set_current_segmentation(oid, second, expected_version=seen)
    assert err.value.current_version == seen + 1
    assert store.get_object(oid).current_segmentation_id == first
    other = add_hammer(store, rng, name="hammer_001")
    foreign = segment_hammer(store, other, rng)
    with pytest.raises(ValueError, match="belongs to object"):
        store.set_current_segmentation(oid, foreign, expected_version=seen + 1)
    assert store.set_current_segmentation(oid, None, expected_version=seen + 1) == seen + 2
    assert store.current_segmentation(oid) is None


# ------------------------------------------------------------- foreign keys


def test_foreign_keys_are_enforced(store, rng):
    oid = add_hammer(store, rng)
    sid = segment_hammer(store, oid, rng)
    with pytest.raises(sqlite3.IntegrityError):
        store._conn.execute(
            "INSERT INTO segmentations(object_id, mode, n_faces, n_segments, face_segment,"
            " created_at, updated_at) VALUES (999, 'x', 0, 0, x'', 0, 0)"
        )
    with pytest.raises(sqlite3.IntegrityError):  # part pointing at another object's segmentation
        store._conn.execute(
            "INSERT INTO parts(segmentation_id, object_id, name, segment_ids, functional_label)"
            " VALUES (?, ?, 'handle', '[0]', 'handle')", (sid, oid + 1),
        )
    store.add_templates([template_row(rng, 0.5)])
    with pytest.raises(sqlite3.IntegrityError):
        store._conn.execute("DELETE FROM hands WHERE name = 'parallel'")
    with pytest.raises(sqlite3.IntegrityError):  # the trigger: current seg of another object
        other = add_hammer(store, rng, name="h2")
        store._conn.execute(
            "UPDATE objects SET current_segmentation_id = ? WHERE id = ?", (sid, other)
        )
    store.add_grasps([grasp_row(oid, rng, segmentation_id=sid)])
    store.delete_object(oid)  # cascades to segmentations, parts and grasps
    for table in ("segmentations", "parts", "grasps"):
        assert store._one(f"SELECT count(*) FROM {table}")[0] == 0
    assert store.check() == []


# -------------------------------------------------------------------- check


def _populated(store, rng):
    oid = add_hammer(store, rng)
    sid = segment_hammer(store, oid, rng)
    gid = store.add_grasps([grasp_row(oid, rng, segmentation_id=sid)])[0]
    tid = store.add_templates([template_row(rng, 0.5, source_grasp_id=gid)])[0]
    store.set_weights([-0.5, 1, 1], fit_quality=0.8, n_samples=4)
    store.add_evaluation("transfer", {"sc": 0.5}, category="hammer")
    store.create_job("segment")
    store.add_api_key("ab" * 32, "robot")
    return oid, sid, gid, tid


def test_check_is_clean_on_good_data(store, rng):
    _populated(store, rng)
    assert store.check() == []
    with pytest.raises(RuntimeError), store.transaction():  # check() sees uncommitted writes
        store._conn.execute("UPDATE segmentations SET face_sdf = x'00'")
        assert len(store.check()) == 1
        raise RuntimeError("roll back")
    assert store.check() == []


def test_check_reports_corrupted_rows(store, rng):
    oid, sid, gid, tid = _populated(store, rng)
    conn = store._conn
    conn.execute("UPDATE segmentations SET face_segment = ? WHERE id = ?",
                 (np.zeros(23, "<i4").tobytes(), sid))
    problems = store.check()
    assert len(problems) == 1 and f"segmentation {sid}" in problems[0]
    assert "92 bytes, expected 96" in problems[0]
    conn.execute("UPDATE segmentations SET face_segment = ? WHERE id = ?",
                 (np.full(24, 5, "<i4").tobytes(), sid))
    assert store.check() == [f"segmentation {sid}: segment ids outside [0, 2)"]
    conn.execute("UPDATE segmentations SET face_segment = ? WHERE id = ?",
                 (np.zeros(24, "<i4").tobytes(), sid))
    assert store.check() == []

    bent = np.eye(4)
    bent[0, 1] = 0.1
    conn.execute("UPDATE templates SET T_part_tcp_initial = ? WHERE id = ?",
                 (bent.tobytes(), tid))
    conn.execute("UPDATE parts SET name = 'blade' WHERE segmentation_id = ? AND name = 'head'",
                 (sid,))
    conn.execute("UPDATE grasps SET T_part_tcp = ? WHERE id = ?",
                 (np.diag([1.0, 1, 1, 2]).tobytes(), gid))
    sha = store.get_object(oid).mesh_sha256
    data = bytearray(store.object_mesh_bytes(oid))
    data[-1] ^= 1  # flip one bit of the last face index
    conn.execute("UPDATE meshes SET data = ? WHERE sha256 = ?", (bytes(data), sha))
    conn.execute("PRAGMA foreign_keys = OFF")
    conn.execute("UPDATE grasps SET hand = 'ghost' WHERE id = ?", (gid,))
    conn.execute("PRAGMA foreign_keys = ON")
    text = "\n".join(store.check())
    assert f"template {tid}: T_part_tcp_initial is not rigid" in text
    assert "'blade' is not in the 'hammer' vocabulary" in text
    assert f"grasp {gid}: T_part_tcp is not rigid" in text
    assert f"mesh {sha[:12]}: BLOB does not match its sha256" in text
    assert f"grasps row {gid}: foreign key" in text and "hands" in text
    assert len(store.check()) == 5


def test_counts_follow_the_rows(tmp_path):
    import trimesh

    with Store(tmp_path / "c.sqlite") as store:
        assert store.counts()["objects"] == 0
        store.ensure_categories(CATEGORIES.values())
        box = trimesh.creation.box(extents=(0.1, 0.1, 0.3))
        store.add_object(name="b", category="hammer", vertices=box.vertices, faces=box.faces,
                         source="imported")
        counts = store.counts()
    assert counts["categories"] == len(CATEGORIES)
    assert counts["objects"] == 1 and counts["meshes"] == 1 and counts["grasps"] == 0


def test_a_new_segmentation_continues_the_versions_of_the_earlier_ones(store, rng):
    oid = add_hammer(store, rng)
    first = segment_hammer(store, oid, rng)
    store.update_parts(first, [{"name": "handle", "segment_ids": [0]}], expected_version=1)
    second = segment_hammer(store, oid, rng)
    assert store.get_segmentation(first).version == 2
    assert store.get_segmentation(second).version == 3  # never 1 again for this object
    other = add_hammer(store, rng, name="hammer_001")
    assert store.get_segmentation(segment_hammer(store, other, rng)).version == 1


def test_labelling_an_earlier_segmentation_again_never_reuses_a_version(store, rng):
    """An undo makes segmentation 1 current again and relabels it: its new version is above
    segmentation 2's, so a client that read segmentation 2 and sends only the version still
    conflicts instead of overwriting segmentation 1's labels."""
    oid = add_hammer(store, rng)
    first = segment_hammer(store, oid, rng)  # version 1
    second = segment_hammer(store, oid, rng)  # version 2, current
    store.set_current_segmentation(oid, first, expected_version=store.get_object(oid).version)
    assert store.update_parts(first, [{"name": "head", "segment_ids": [0, 1]}],
                              expected_version=1) == 3  # not 2, segmentation 2's version
    with pytest.raises(VersionConflict) as err:
        store.update_current_parts(oid, [{"name": "handle", "segment_ids": [0]}],
                                   expected_version=2)
    assert (err.value.current_segmentation_id, err.value.current_version) == (first, 3)
    assert [(p.name, p.segment_ids) for p in store.list_parts(first)] == [("head", (0, 1))]
    assert store.get_segmentation(second).version == 2


def test_require_current_names_what_changed(store, rng):
    oid = add_hammer(store, rng)
    with pytest.raises(VersionConflict, match="re-segmented: it has none, not 7") as err:
        store.require_current(oid, 7)
    assert (err.value.current_segmentation_id, err.value.current_version) == (None, 0)
    assert store.require_current(oid, None).id == oid  # seen unsegmented, still is
    first = segment_hammer(store, oid, rng)
    with pytest.raises(VersionConflict, match=rf"its current segmentation is {first}"):
        store.require_current(oid, None)  # a re-run accepted on an unsegmented view
    store.update_parts(first, [], expected_version=1)
    with pytest.raises(VersionConflict, match="at version 2, not 1") as err:
        store.require_current(oid, first, expected_version=1)
    assert (err.value.current_segmentation_id, err.value.current_version) == (first, 2)
    assert store.require_current(oid, first, expected_version=2).current_segmentation_id == first


def test_labels_saved_against_an_earlier_segmentation_conflict(store, rng):
    """A tutor who read segmentation 1 at version 1 cannot overwrite the re-segmentation's
    labels, whether the save names the segmentation or (an older client) only the version."""
    oid = add_hammer(store, rng)
    first = segment_hammer(store, oid, rng)
    second = segment_hammer(store, oid, rng)  # parts: head and handle, version 2
    before = [(p.name, p.segment_ids) for p in store.list_parts(second)]
    stale = [{"name": "handle", "segment_ids": [0, 1]}]
    with pytest.raises(VersionConflict) as err:
        store.update_current_parts(oid, stale, expected_version=1, segmentation_id=first)
    assert (err.value.current_segmentation_id, err.value.current_version) == (second, 2)
    with pytest.raises(VersionConflict) as err:
        store.update_current_parts(oid, stale, expected_version=1)
    assert (err.value.current_segmentation_id, err.value.current_version) == (second, 2)
    assert [(p.name, p.segment_ids) for p in store.list_parts(second)] == before
    assert store.get_segmentation(first).version == 1  # the old one untouched too
    saved = store.update_current_parts(oid, stale, expected_version=2, segmentation_id=second)
    assert (saved.id, saved.version) == (second, 3)
    assert [(p.name, p.segment_ids) for p in store.list_parts(second)] == [("handle", (0, 1))]
    with pytest.raises(NotFound, match="not segmented"):
        store.update_current_parts(add_hammer(store, rng, name="bare"), stale,
                                   expected_version=1)
