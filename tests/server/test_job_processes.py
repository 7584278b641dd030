"""Job processes: a cancel leaves no process of the job, ``kill -9`` of a runner leaves no
worker behind, finished runners are reaped, and at most ``max_running`` jobs run at once."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from db.store import open_store
from planner.dataset import generate_object
from server import cli, jobs, pipeline

PARAMS = {"category": "hammer", "grasps_per_instance": 3}
"""An evaluation of 3 hammers: seconds per unit with 2 workers, long enough to catch it."""


@pytest.fixture(scope="module")
def hammers(tmp_path_factory):
    home = tmp_path_factory.mktemp("hammers")
    with open_store(home) as store:
        pipeline.store_generated(store, [generate_object("hammer", i, 0, resolution=24)
                                         for i in range(3)])
        pipeline.ensure_hands(store)
    return home


def _until(cond, what: str, timeout: float = 120.0):
    deadline = time.monotonic() + timeout
    while not (value := cond()):
        assert time.monotonic() < deadline, what
        time.sleep(0.05)
    return value


def _state(pid: int) -> str | None:
    """The process state letter (``Z`` for a zombie), None once it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return None


def _start_with_workers(home) -> tuple[int, object, list[int]]:
    job_id = jobs.create_job(home, "evaluate", PARAMS)
    proc = jobs.spawn(home, job_id, workers=2)
    group = _until(lambda: len(g := jobs.group_processes(proc.pid)) >= 3 and g,
                   "the runner started its 2 workers")
    assert proc.pid in group and os.getpgid(proc.pid) == proc.pid  # it leads its group
    return job_id, proc, [p for p in group if p != proc.pid]


def test_cancel_stops_every_process_of_the_job_and_the_runner_is_reaped(hammers):
    job_id, proc, workers = _start_with_workers(hammers)
    status = jobs.cancel_job(hammers, job_id, wait=True)
    assert jobs.group_processes(proc.pid) == []  # runner, workers and their helpers
    assert all(_state(w) in (None, "Z") for w in workers)
    assert status["status"] == "cancelled" and status["cancel_requested"]
    _until(lambda: proc.returncode is not None, "the reaper thread waited for the runner")
    assert _state(proc.pid) is None  # no zombie of this process left
    with open_store(hammers) as store:
        assert store.check() == []


def test_kill_9_of_a_runner_leaves_no_worker(hammers):
    job_id, proc, workers = _start_with_workers(hammers)
    os.kill(proc.pid, signal.SIGKILL)
    _until(lambda: all(_state(w) in (None, "Z") for w in workers),
           "the workers died with their runner (PR_SET_PDEATHSIG)", timeout=30)
    _until(lambda: proc.returncode == -signal.SIGKILL, "the runner was reaped")
    st = jobs.job_status(hammers, job_id)
    assert st["status"] == "running" and not st["alive"]  # resumable, as before
    assert jobs.cancel_job(hammers, job_id)["status"] == "running"  # nothing to signal
    with open_store(hammers) as store:
        assert store.check() == []


def test_a_finished_runner_is_no_zombie(hammers):
    # a small build that finishes, on stored weights (fitting them needs 20 grasps)
    with open_store(hammers) as store:
        store.set_weights([-1.0, 1.0, 1.0], fit_quality=0.5, n_samples=10)
    job_id = jobs.create_job(hammers, "templates_build", {"category": "hammer", "per_part": 1})
    proc = jobs.spawn(hammers, job_id, workers=0)
    _until(lambda: jobs.job_status(hammers, job_id)["status"] == "done", "the job finished")
    _until(lambda: proc.returncode is not None, "the runner was reaped")
    assert proc.returncode == 0 and _state(proc.pid) is None


def test_running_jobs_are_bounded(tmp_path, monkeypatch):
    home = tmp_path / "home"
    monkeypatch.setattr(jobs, "spawn", lambda *a, **k: None)  # jobs stay queued
    first = jobs.start_job(home, "weights_fit", {}, max_running=2)
    second = jobs.start_job(home, "weights_fit", {}, max_running=2)
    with pytest.raises(jobs.TooManyJobs, match=rf"jobs {first}, {second}\), the most allowed"):
        jobs.start_job(home, "weights_fit", {}, max_running=2)
    with open_store(home) as store:
        assert [j.id for j in store.list_jobs()] == [first, second]  # the refused one: none
        store.request_cancel(first)
    assert jobs.start_job(home, "weights_fit", {}, max_running=2) == second + 1
    assert jobs.start_job(home, "weights_fit", {}) == second + 2  # no bound given: none


def test_post_jobs_beyond_the_limit_gets_429_with_retry_after(api, monkeypatch):
    monkeypatch.setattr(jobs, "spawn", lambda *a, **k: None)
    body = {"kind": "templates_build", "params": {"category": "mug"}}
    limit = api.settings.max_running_jobs
    for _ in range(limit):
        assert api.post("/api/v1/jobs", "tutor", json=body).status_code == 202
    r = api.post("/api/v1/jobs", "tutor", json=body)
    assert r.status_code == 429 and r.headers["retry-after"] == str(jobs.RETRY_AFTER_S)
    assert "PARTGRASP_MAX_RUNNING_JOBS" in r.json()["detail"]
    assert api.store.counts()["jobs"] == limit


def test_cli_background_jobs_beyond_the_limit_are_one_line_and_exit_2(tmp_path, monkeypatch,
                                                                      capsys):
    home = str(tmp_path / "home")
    monkeypatch.setattr(jobs, "spawn", lambda *a, **k: None)  # jobs stay queued
    monkeypatch.setenv("PARTGRASP_MAX_RUNNING_JOBS", "1")
    assert cli.main(["--home", home, "weights", "fit", "--background"]) == 0
    capsys.readouterr()
    for argv in (["templates", "build", "--category", "hammer", "--background"],
                 ["evaluate", "--category", "all", "--background"],
                 ["weights", "fit", "--background"]):
        assert cli.main(["--home", home, *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("partgrasp: error: 1 jobs are queued")
        assert "(jobs 1), the most allowed (PARTGRASP_MAX_RUNNING_JOBS = 1)" in err
    with open_store(home) as store:
        assert [j.id for j in store.list_jobs()] == [1]  # nothing recorded
    second = jobs.create_job(home, "weights_fit", {})  # recorded by a foreground run
    assert cli.main(["--home", home, "jobs", "resume", str(second), "--background"]) == 2
    assert "PARTGRASP_MAX_RUNNING_JOBS = 1" in capsys.readouterr().err
    with open_store(home) as store:
        store.request_cancel(second)  # a queued job: cancelled at once, its place free
    assert cli.main(["--home", home, "jobs", "resume", "1", "--background"]) == 0  # not itself
    monkeypatch.setenv("PARTGRASP_MAX_RUNNING_JOBS", "0")
    assert cli.main(["--home", home, "weights", "fit", "--background"]) == 2
    assert capsys.readouterr().err.startswith(
        "partgrasp: error: PARTGRASP_MAX_RUNNING_JOBS: Input should be greater than or equal")
