"""The jobs router over server.jobs: start, read progress, cancel; bad params get 422.

The job processes are not spawned here (``server.jobs.spawn`` is replaced), so
jobs stay queued and the tests check the router's wiring, not the work.
"""

import pytest


@pytest.fixture
def no_spawn(monkeypatch):
    from server import jobs

    spawned = []
    monkeypatch.setattr(jobs, "spawn", lambda path, job_id, **kw: spawned.append(job_id))
    return spawned


def test_start_read_and_cancel(api, no_spawn):
    r = api.post("/api/v1/jobs", "tutor", json={"kind": "templates_build",
                                               "params": {"category": "mug", "per_part": 3}})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["kind"] == "templates_build" and job["status"] == "queued"
    assert job["params"]["category"] == "mug" and job["params"]["per_part"] == 3
    assert no_spawn == [job["id"]]
    api.store.claim_job("w1")
    api.store.heartbeat(job["id"], done=2, total=5)
    got = api.get(f"/api/v1/jobs/{job['id']}").json()
    assert (got["status"], got["progress_done"], got["progress_total"]) == ("running", 2, 5)
    assert got["result"] is None
    assert [j["id"] for j in api.get("/api/v1/jobs", params={"status": "running"}).json()] == [
        job["id"]]
    assert api.post(f"/api/v1/jobs/{job['id']}/cancel", "robot").status_code == 403
    r = api.post(f"/api/v1/jobs/{job['id']}/cancel", "tutor")
    assert r.status_code == 202 and r.json()["cancel_requested"] is True


def test_queued_job_is_cancelled_at_once(api, no_spawn):
    job = api.post("/api/v1/jobs", "tutor", json={"kind": "evaluate",
                                                 "params": {"category": "all"}}).json()
    assert api.post(f"/api/v1/jobs/{job['id']}/cancel", "tutor").json()["status"] == "cancelled"


@pytest.mark.parametrize("body, words", [
    ({"kind": "templates_build", "params": {}}, "needs a category"),
    ({"kind": "templates_build", "params": {"category": "chair"}}, "unknown category 'chair'"),
    ({"kind": "templates_build", "params": {"category": "mug", "per_part": [1]}}, "params"),
    ({"kind": "templates_build", "params": {"category": "mug", "per_part": 0}}, "per_part"),
    ({"kind": "evaluate", "params": {"category": "mug", "top_fraction": 2}}, "top_fraction"),
    ({"kind": "dance", "params": {}}, "kind"),
])
def test_bad_jobs_get_422_and_nothing_is_stored(api, no_spawn, body, words):
    r = api.post("/api/v1/jobs", "tutor", json=body)
    assert r.status_code == 422 and words in str(r.json()["detail"])
    assert api.store.counts()["jobs"] == 0 and no_spawn == []


def test_missing_jobs(api):
    assert api.get("/api/v1/jobs/42").status_code == 404
    assert api.post("/api/v1/jobs/42/cancel", "tutor").status_code == 404
    assert api.get("/api/v1/jobs", params={"status": "sleeping"}).status_code == 422
