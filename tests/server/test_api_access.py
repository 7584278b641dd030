"""Health, landing page, docs, API keys and roles (401 / 403), categories and hands."""

import pytest

from server.auth import HEADER, ROLE_RANK, hash_key


def test_health_landing_and_docs_need_no_key(api):
    c = api.client
    health = c.get("/health").json()
    assert health["status"] == "ok" and health["schema_version"] >= 3 and health["ui"] is False
    page = c.get("/")
    assert page.status_code == 200 and 'href="/docs"' in page.text and 'href="/ui"' in page.text
    assert 'href="/reports/"' in page.text
    assert c.get("/assets/style.css").status_code == 200
    assert c.get("/docs").status_code == 200
    paths = c.get("/openapi.json").json()["paths"]
    for p in ("/api/v1/categories", "/api/v1/hands", "/api/v1/objects", "/api/v1/templates",
              "/api/v1/transfer", "/api/v1/jobs", "/api/v1/keys"):
        assert p in paths
    assert c.get("/ui").status_code == 503  # no UI in this process: said so, not faked
    assert "No evaluation results" in c.get("/reports/").text
    assert c.get("/reports/../../etc/passwd").status_code == 404


def test_reports_folder_is_served(api):
    folder = api.settings.resolved_reports_dir()
    folder.mkdir(parents=True)
    (folder / "loo.json").write_text('{"success": 0.8}')
    assert "loo.json" in api.client.get("/reports/").text
    assert api.client.get("/reports/loo.json").json() == {"success": 0.8}


def test_missing_invalid_and_revoked_keys_get_401(api):
    c = api.client
    assert c.get("/api/v1/categories").status_code == 401
    r = c.get("/api/v1/categories", headers={HEADER: "pg_not-a-key"})
    assert r.status_code == 401 and "X-API-Key" in r.json()["detail"]
    key_id = api.store.find_api_key(hash_key(api.keys["robot"])).id
    assert api.get("/api/v1/categories").status_code == 200
    api.store.revoke_api_key(key_id)
    assert api.get("/api/v1/categories").status_code == 401


@pytest.mark.parametrize("role, method, url, allowed", [
    ("robot", "get", "/api/v1/keys", False),
    ("tutor", "get", "/api/v1/keys", False),
    ("admin", "get", "/api/v1/keys", True),
    ("robot", "delete", "/api/v1/objects/1", False),
    ("tutor", "delete", "/api/v1/objects/1", False),
    ("robot", "post", "/api/v1/jobs", False),
])
def test_roles(api, role, method, url, allowed):
    kw = {"json": {"kind": "evaluate", "params": {}}} if method == "post" else {}
    r = getattr(api, method)(url, role, **kw)
    if allowed:
        assert r.status_code == 200
    else:
        assert r.status_code == 403, r.text
        assert f"yours is a {role} key" in r.json()["detail"]


def test_role_order():
    assert ROLE_RANK["robot"] < ROLE_RANK["tutor"] < ROLE_RANK["admin"]


def test_keys_api_makes_lists_and_revokes(api):
    r = api.post("/api/v1/keys", "admin", json={"role": "robot", "label": "arm 2"})
    assert r.status_code == 201
    made = r.json()
    key = made["key"]
    assert key.startswith("pg_") and made["role"] == "robot" and made["revoked"] is False
    # only the hash is stored, and the key works
    assert api.store.find_api_key(hash_key(key)).id == made["id"]
    assert api.client.get("/api/v1/hands", headers={HEADER: key}).status_code == 200
    listed = api.get("/api/v1/keys", "admin").json()
    assert [k["label"] for k in listed] == ["test robot", "test tutor", "test admin", "arm 2"]
    assert all("key" not in k for k in listed)
    assert api.delete(f"/api/v1/keys/{made['id']}", "admin").status_code == 204
    assert api.client.get("/api/v1/hands", headers={HEADER: key}).status_code == 401
    assert api.delete("/api/v1/keys/999", "admin").status_code == 404
    assert api.post("/api/v1/keys", "admin", json={"role": "root"}).status_code == 422


def test_categories_and_hands(api):
    cats = {c["name"]: c for c in api.get("/api/v1/categories").json()}
    assert set(cats) == {"hammer", "screwdriver", "flashlight", "spray_bottle", "mug"}
    mug = api.get("/api/v1/categories/mug").json()
    assert [p["name"] for p in mug["parts"]] == ["body", "handle"]
    assert mug["parts"][1]["functional_label"] == "handle"
    assert "container" in mug["functional_labels"]
    assert api.get("/api/v1/categories/chair").status_code == 404
    hands = {h["name"]: h for h in api.get("/api/v1/hands").json()}
    assert hands["panda"]["joint_names"] == ["panda_finger_joint1", "panda_finger_joint2"]
    assert hands["panda"]["n_fingers"] == 2 and hands["barrett_bh8"]["n_fingers"] == 3
    assert api.get("/api/v1/hands/panda").json()["preshape"] == [0.04, 0.04]
    assert api.get("/api/v1/hands/shadow").status_code == 404
