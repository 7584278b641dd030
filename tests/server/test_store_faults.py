"""A damaged, truncated, foreign or full store: ``db check`` reports it, the CLI says one line,
``serve`` refuses it, the REST API answers JSON (never text/plain) and ``/health`` says why.

The damage is real: a copy of a store with a byte range overwritten, truncated, replaced by
a text file, a mesh BLOB altered with SQL; a full disk is SQLite's own SQLITE_FULL from
``PRAGMA max_page_count`` on the server's connection.
"""

from __future__ import annotations

import shutil
import sqlite3

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db import DB_FILENAME, StoreDamaged, open_store
from db.faults import classify, probe, quick_check
from server import cli, serve
from server.app import create_app
from server.auth import HEADER, create_key
from server.settings import Settings


def _meshes(store) -> list[bytes]:
    return [store.object_mesh_bytes(o.id) for o in store.list_objects()]


@pytest.fixture(scope="module")
def sound(tmp_path_factory):
    """A closed store with two objects (meshes of 320 faces and of 1), checked clean."""
    import trimesh

    home = tmp_path_factory.mktemp("sound")
    with open_store(home) as store:
        from server import pipeline

        pipeline.ensure_categories(store)
        ball = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
        store.add_object(name="ball", category="mug", vertices=ball.vertices,
                         faces=ball.faces, source="imported")
        store.add_object(name="stick", category="screwdriver",
                         vertices=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]) * 0.1,
                         faces=[[0, 1, 2]], source="imported")
        assert store.check() == []
    return home


def _copy(sound, tmp_path, name="copy"):
    home = tmp_path / name
    shutil.copytree(sound, home)
    return home, home / DB_FILENAME


def _root_page(db_file, table: str) -> int:
    conn = sqlite3.connect(db_file)
    try:
        page = conn.execute("SELECT rootpage FROM sqlite_master WHERE name = ?",
                            (table,)).fetchone()[0]
        size = conn.execute("PRAGMA page_size").fetchone()[0]
    finally:
        conn.close()
    return (page - 1) * size, size


def _overwrite(db_file, offset: int, data: bytes) -> None:
    with open(db_file, "r+b") as f:
        f.seek(offset)
        f.write(data)


def _cli(capsys, home, *argv):
    code = cli.main(["--home", str(home), *argv])
    out, err = capsys.readouterr()
    return code, out, err


# -- db check and db info --------------------------------------------------------------------


def test_db_check_reports_a_damaged_page_as_findings(sound, tmp_path, capsys):
    home, db_file = _copy(sound, tmp_path)
    offset, size = _root_page(db_file, "meshes")
    _overwrite(db_file, offset, bytes(range(256)) * (size // 256))  # garbage b-tree page
    code, out, err = _cli(capsys, home, "db", "check")
    assert code == 1 and err == "", err
    lines = out.splitlines()
    assert lines[-1].endswith("problem(s)")
    page = offset // size + 1
    assert f"problem: integrity_check: Page {page}: btreeInitPage() returns error code 11" in lines
    assert any(ln.startswith("problem: meshes check:") and "malformed" in ln for ln in lines)
    assert not any(ln.startswith("problem: objects check") for ln in lines)  # objects read fine
    assert quick_check(db_file) != []


def test_db_check_lists_a_mesh_whose_blob_no_longer_matches_its_hash(sound, tmp_path, capsys):
    home, db_file = _copy(sound, tmp_path)
    conn = sqlite3.connect(db_file)
    sha, data = conn.execute("SELECT sha256, data FROM meshes WHERE n_faces > 1").fetchone()
    altered = bytearray(data)
    altered[-5] ^= 0xFF  # a vertex index byte of the last face
    with conn:
        conn.execute("UPDATE meshes SET data = ? WHERE sha256 = ?", (bytes(altered), sha))
    conn.close()
    code, out, _ = _cli(capsys, home, "db", "check")
    assert code == 1
    assert f"problem: mesh {sha[:12]}: BLOB does not match its sha256 content hash" in out
    assert out.splitlines()[-1].endswith(": 1 problem(s)")
    with open_store(home) as store:
        oid = store.find_object("ball").id
        with pytest.raises(StoreDamaged, match=f"object {oid} does not match its sha256"):
            store.object_mesh(oid)  # never decoded and handed out
        assert store.object_mesh_bytes(store.find_object("stick").id)  # the other is fine


@pytest.mark.parametrize("damage", ["truncated", "not a database", "header"])
def test_db_info_and_check_on_a_file_that_is_not_a_store_say_one_line(sound, tmp_path, capsys,
                                                                       damage):
    home, db_file = _copy(sound, tmp_path)
    if damage == "truncated":
        with open(db_file, "r+b") as f:
            f.truncate(db_file.stat().st_size // 3)
    elif damage == "not a database":
        db_file.write_text("name,value\nthis is a CSV file,1\n")
    else:
        _overwrite(db_file, 0, b"\x00" * 100)  # the 100-byte file header
    code, out, err = _cli(capsys, home, "db", "info")
    assert code == 1 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("partgrasp: error: "), err
    assert "Traceback" not in err and ("malformed" in err or "not a database" in err)
    code, out, err = _cli(capsys, home, "db", "check")
    assert code == 1 and err == ""
    assert out.splitlines()[0].startswith("problem: ")
    code, _, err = _cli(capsys, home, "objects", "list")
    assert code == 1 and len(err.splitlines()) == 1


# -- serve -----------------------------------------------------------------------------------


def test_serve_refuses_a_store_that_fails_quick_check(sound, tmp_path, capsys, monkeypatch):
    home, db_file = _copy(sound, tmp_path)
    offset, size = _root_page(db_file, "meshes")
    _overwrite(db_file, offset, b"\xff" * size)
    started = []
    monkeypatch.setattr(serve, "start_ui", lambda settings: started.append(settings))
    code, _, err = _cli(capsys, home, "serve", "--api-port", "0", "--ui-port", "0")
    assert code == 1 and len(err.splitlines()) == 1, err
    assert "fails PRAGMA quick_check" in err and "--skip-db-check" in err
    assert started == []  # neither the UI nor the API started
    args = cli.build_parser().parse_args(["--home", str(home), "serve", "--skip-db-check"])
    from server.commands.serve import server_settings

    assert server_settings(args).check_db is False
    assert quick_check(sound / DB_FILENAME) == []


# -- the REST API ----------------------------------------------------------------------------


def _client(home, **settings):
    app = create_app(Settings(home=home, **settings))
    client = TestClient(app, raise_server_exceptions=False)
    return app, client


def test_a_damaged_store_answers_json_500s_and_health_503(sound, tmp_path):
    home, db_file = _copy(sound, tmp_path)
    with open_store(home) as store:
        key = create_key(store, "robot")[1]
        ids = [o.id for o in store.list_objects()]
    offset, size = _root_page(db_file, "meshes")
    _overwrite(db_file, offset, b"\xff" * size)
    app, client = _client(home)
    with client:
        r = client.get(f"/api/v1/objects/{ids[0]}/mesh", headers={HEADER: key})
        assert r.status_code == 500 and r.headers["content-type"] == "application/json"
        assert "the store is damaged" in r.json()["detail"] and "db check" in r.json()["detail"]
        h = client.get("/health")
        assert h.status_code == 503 and h.json()["status"] == "unavailable"
        assert "malformed" in h.json()["detail"]
        assert {p["kind"] for p in h.json()["problems"]} == {"damaged"}
        ok = client.get(f"/api/v1/objects/{ids[0]}", headers={HEADER: key})
        assert ok.status_code == 200  # the objects table is intact and still served


def test_a_mesh_that_does_not_match_its_hash_is_never_served(sound, tmp_path):
    home, db_file = _copy(sound, tmp_path)
    with open_store(home) as store:
        key = create_key(store, "robot")[1]
        oid = store.find_object("stick").id
    conn = sqlite3.connect(db_file)
    data, sha = conn.execute("SELECT data, sha256 FROM meshes WHERE n_faces = 1").fetchone()
    with conn:
        conn.execute("UPDATE meshes SET data = ? WHERE sha256 = ?",
                     (data.replace(b"ply", b"plz", 1), sha))
    conn.close()
    app, client = _client(home)
    with client:
        r = client.get(f"/api/v1/objects/{oid}/mesh", headers={HEADER: key})
        assert r.status_code == 500 and r.headers["content-type"] == "application/json"
        assert "does not match its sha256" in r.json()["detail"]
        assert b"plz" not in r.content


def test_a_full_disk_is_a_json_503_stores_nothing_and_health_says_so(tmp_path):
    import trimesh

    from planner.mesh_io import mesh_to_ply_bytes

    home = tmp_path / "home"
    app, client = _client(home, max_upload_bytes=200_000)
    with client:
        store = app.state.store()
        tutor = {HEADER: create_key(store, "tutor")[1]}

        ball = trimesh.creation.icosphere(subdivisions=4, radius=1.0)  # 5120 faces, ~130 kB

        def upload(name):  # a mesh of its own each time (meshes are stored once per content)
            r = 0.03 + 0.001 * len(store.list_objects())
            ply = mesh_to_ply_bytes(np.asarray(ball.vertices) * r, np.asarray(ball.faces))
            return client.post("/api/v1/objects", headers=tutor, data={
                "category": "mug", "name": name}, files={"file": ("b.ply", ply)})

        assert upload("kept").status_code == 201
        assert client.get("/health").status_code == 200
        pages = store._conn.execute("PRAGMA page_count").fetchone()[0]
        store._conn.execute(f"PRAGMA max_page_count = {pages}")  # the disk is full now
        r = upload("lost")
        assert r.status_code == 503, r.text
        assert r.status_code == 503 and r.headers["content-type"] == "application/json"
        assert r.json()["detail"] == "the store cannot be written: database or disk is full"
        assert "retry-after" in r.headers
        h = client.get("/health")
        assert h.status_code == 503 and "database or disk is full" in h.json()["detail"]
        assert [o.name for o in store.list_objects()] == ["kept"]  # nothing half-written
        store._conn.execute("PRAGMA max_page_count = 1073741823")  # space again
        assert client.get("/health").status_code == 503  # until a write succeeds
        assert upload("later").status_code == 201
        assert client.get("/health").json()["status"] == "ok"
        assert [o.name for o in store.list_objects()] == ["kept", "later"]
        assert store.check() == []


def test_an_unhandled_error_is_a_json_500(tmp_path, monkeypatch):
    from server.api import categories

    app, client = _client(tmp_path / "home")

    def broken(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(categories, "category_out", broken)
    with client:
        key = create_key(app.state.store(), "robot")[1]
        r = client.get("/api/v1/categories", headers={HEADER: key})
    assert r.status_code == 500 and r.headers["content-type"] == "application/json"
    assert r.json() == {"detail": "internal error (RuntimeError); the server log has the "
                                  "details"}


def test_health_probe_reads_each_table_and_the_free_space(sound, tmp_path):
    home, db_file = _copy(sound, tmp_path)
    seen = probe(db_file)
    assert (seen.faults, seen.write_lock) == ([], "ok")
    assert seen.schema_version >= 3
    low = probe(db_file, min_free_bytes=2**62)
    assert [f.kind for f in low.faults] == ["full"] and "bytes free" in low.faults[0].message
    conn = sqlite3.connect(db_file)
    conn.execute("BEGIN IMMEDIATE")  # another writer holds the lock
    try:
        assert probe(db_file, busy_timeout_s=0.05).write_lock == "busy"
    finally:
        conn.rollback()
        conn.close()
    offset, size = _root_page(db_file, "templates")
    _overwrite(db_file, offset, b"\xff" * size)
    assert [f.kind for f in probe(db_file).faults] == ["damaged"]
    assert probe(tmp_path / "missing.sqlite").faults[0].message.endswith("is missing")


def test_storage_errors_are_classified_by_sqlite_code():
    conn = sqlite3.connect(":memory:")
    conn.execute("CREATE TABLE t (x)")
    conn.execute("PRAGMA max_page_count = 1")
    with pytest.raises(sqlite3.Error) as full:
        conn.execute("INSERT INTO t VALUES (zeroblob(100000))")
    assert classify(full.value).kind == "full"
    assert classify(StoreDamaged("x")).kind == "damaged"
    assert classify(ValueError("x")) is None
