"""Jobs: a killed evaluation resumes to the uninterrupted result; templates; weights; cancel."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from db import NotFound
from db.store import open_store
from planner.dataset import generate_object
from planner.transferability import MIN_FIT_GRASPS
from server import cli, jobs, pipeline
from tests.planner.bars import ringed_bar


def _make_home(path, n=3):
    objs = [generate_object("hammer", i, 0, resolution=24) for i in range(n)]
    with open_store(path) as store:
        pipeline.store_generated(store, objs)
        pipeline.ensure_hands(store)
    return path


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The CLI's evaluation of 3 hammers run to the end in one process."""
    home = _make_home(tmp_path_factory.mktemp("full"))
    out = home / "ev.json"
    # 3 hammers x 2 parts x 4 grasps: enough for the pool's weights fit (MIN_FIT_GRASPS)
    rc = cli.main(["--home", str(home), "evaluate", "--category", "hammer", "--json", str(out),
                   "--report", str(home / "rep"), "--grasps-per-instance", "4",
                   "--workers", "0"])
    assert rc == 0
    return home, json.loads(out.read_text())


def _strip_ids(s: dict) -> dict:
    s = json.loads(json.dumps(s))
    s.pop("evaluation_id", None)
    s["weights"].pop("id", None)
    return s


def test_evaluate_cli_writes_json_and_report(uninterrupted):
    home, s = uninterrupted
    assert {p["part"] for p in s["parts"]} == {"head", "handle"}
    for p in s["parts"]:
        assert p["instances"] == 3 and p["folds"] == 3
        for k in ("success_all", "success_top5", "success_top5_optimised"):
            assert 0.0 <= p[k] <= 1.0
    assert (home / "rep" / "index.html").is_file()
    with open_store(home) as store:
        assert len(store.list_evaluations(kind="leave_one_out")) == 1
        w = store.get_weights("hammer")
        assert w.category == "hammer"
        assert w.n_samples == len(w.data["q"]) >= MIN_FIT_GRASPS  # fitted on the pool, kept
        assert len(w.data["interval"]) == 3
        np.testing.assert_allclose(w.w, s["weights"]["w"])


def test_killed_job_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted):
    _, expected = uninterrupted
    home = _make_home(tmp_path / "killed")
    params = {"category": "hammer", "grasps_per_instance": 4, "seed": 0,
              "labels": "ground-truth", "hand": "panda"}
    job_id = jobs.create_job(home, "evaluate", params)
    proc = jobs.spawn(home, job_id)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            st = jobs.job_status(home, job_id)
            if st["done"] >= 1:
                break
            assert proc.poll() is None, "the job process ended before a unit finished"
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    st = jobs.job_status(home, job_id)
    assert st["status"] == "running" and not st["alive"]
    kept = st["done"]
    assert 1 <= kept < 8  # 6 pool units + 1 weights step + 2 optimisations = 9
    seen = []
    final = jobs.run_job(home, job_id, progress=lambda d, t: seen.append(d),
                         settings=jobs.JobSettings(workers=0))
    assert final["status"] == "done"
    assert seen[0] >= kept  # checkpointed units were not run again
    assert _strip_ids(final["result"]) == _strip_ids(expected)
    with open_store(home) as store:
        assert len(store.list_evaluations()) == 1  # stored once
    # A finished job is returned as it is.
    assert jobs.run_job(home, job_id)["status"] == "done"


def test_templates_build_stores_ordered_templates_and_replaces_them(tmp_path):
    home = _make_home(tmp_path / "tpl")
    with open_store(home) as store:
        store.set_weights([-1.0, 10.0, 1.0], fit_quality=0.5, n_samples=10)
    params = {"category": "hammer", "per_part": 2, "optimize": True, "maxeval": 6}
    for _ in range(2):
        job_id = jobs.create_job(home, "templates_build", params)
        st = jobs.run_job(home, job_id, settings=jobs.JobSettings(workers=0))
        assert st["status"] == "done"
    r = st["result"]
    with open_store(home) as store:
        rows = store.query_templates(category="hammer", part="handle")
        assert len(rows) == r["per_part"]["handle"] >= 1  # rebuilt, not duplicated
        assert len(store.query_templates(category="hammer")) == r["templates"]
        T = [t.transferability for t in rows]
        assert T == sorted(T, reverse=True)
        for t in rows:
            assert t.optimised and t.seed == 0 and t.functional_label == "handle"
            assert t.transferability == pytest.approx(-t.q0 + 10 * t.q1 + t.q2)
            np.testing.assert_array_equal(t.T_part_tcp[:3, :3], t.T_part_tcp_initial[:3, :3])


def test_templates_build_rejects_candidates_that_land_on_another_part(tmp_path, capsys):
    # Two "hammers" of one bar: the head is the middle 6 cm of one and the two 3 cm
    # ends of the other, both centred on z = 0.15 (same part frame). Every head
    # grasp of one lands, in force closure, on the other's handle.
    bar = ringed_bar()
    z = bar.triangles_center[:, 2]
    heads = {"bar_middle": np.abs(z - 0.15) < 0.03, "bar_ends": (z < 0.03) | (z > 0.27)}
    with open_store(tmp_path) as store:
        pipeline.ensure_categories(store)
        pipeline.ensure_hands(store)
        store.add_objects([dict(name=name, category="hammer", vertices=bar.vertices,
                                faces=bar.faces, source="generated",
                                gt_face_part=np.where(head, 0, 1),
                                gt_part_names=["head", "handle"]) for name, head in heads.items()])
        store.set_weights([-1.0, 1.0, 1.0], fit_quality=0.5, n_samples=10)
    job_id = jobs.create_job(tmp_path, "templates_build", {"category": "hammer", "per_part": 3})
    r = jobs.run_job(tmp_path, job_id, settings=jobs.JobSettings(workers=0))["result"]
    assert r["per_part"]["head"] == 0 and r["rejected_off_part"]["head"] >= 1
    with open_store(tmp_path) as store:
        rows = store.query_templates(category="hammer")
        assert len(rows) == r["templates"] == r["per_part"]["handle"]
        assert all(t.part_touch >= 0.5 for t in rows)  # measured, stored, read back
    assert cli.main(["--home", str(tmp_path), "templates", "list", "--category", "hammer"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[-2:] == ["touch", "opt"]
    assert [float(x.split()[-2]) for x in lines[1:]] == [
        pytest.approx(t.part_touch, abs=0.005) for t in rows]


def test_a_weights_fit_on_too_few_grasps_is_refused_in_one_line(tmp_path, capsys):
    home = _make_home(tmp_path / "few", n=2)  # 2 parts x 2 hammers x 2 grasps = 8 at most
    assert cli.main(["--home", str(home), "weights", "fit", "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"partgrasp: error: the weights fit needs at least {MIN_FIT_GRASPS} grasps "
                   "(MIN_FIT_GRASPS) and 'all' gives at most 8 (4 part instances x 2 grasps): "
                   "raise --grasps-per-instance or label more objects"]
    with open_store(home) as store:
        with pytest.raises(NotFound):
            store.get_weights()


def test_weights_fit_prints_the_weights_with_their_intervals(tmp_path, capsys):
    home = _make_home(tmp_path / "fit", n=2)
    assert cli.main(["--home", str(home), "weights", "fit", "--workers", "0",
                     "--grasps-per-instance", "6"]) == 0
    out = capsys.readouterr().out.splitlines()
    with open_store(home) as store:
        w = store.get_weights()
    fit = w.data
    assert fit["n_samples"] == w.n_samples >= MIN_FIT_GRASPS and len(fit["q"]) == w.n_samples
    assert fit["transfers"] == w.n_samples  # two instances per part: one transfer each
    assert out[1].startswith(f"95 % bootstrap intervals ({fit['resamples']} resamples, seed 0)")
    for line, x, (lo, hi) in zip(out[2:5], w.w, fit["interval"], strict=True):
        assert line.split()[-3:] == [f"{x:+.4f}", f"[{lo:+.4f},", f"{hi:+.4f}]"]
        assert lo <= x <= hi


def test_templates_build_without_weights_and_too_few_candidates_fails(tmp_path):
    home = _make_home(tmp_path / "now", n=2)
    job_id = jobs.create_job(home, "templates_build", {"category": "hammer", "per_part": 1})
    with pytest.raises(ValueError, match="weights fit"):
        jobs.run_job(home, job_id, settings=jobs.JobSettings(workers=0))
    assert jobs.job_status(home, job_id)["status"] == "failed"


def test_cancel_and_bad_kind(tmp_path):
    home = _make_home(tmp_path / "c", n=2)
    job_id = jobs.create_job(home, "weights_fit", {})
    assert jobs.cancel_job(home, job_id)["status"] == "cancelled"
    assert jobs.run_job(home, job_id)["status"] == "cancelled"
    with pytest.raises(ValueError, match="unknown job kind"):
        jobs.create_job(home, "nope", {})
    with pytest.raises(KeyError):
        jobs.create_job(home, "evaluate", {"category": "teapot"})


def test_background_jobs_get_the_workers_and_ray_address_asked_for(tmp_path, monkeypatch):
    home = _make_home(tmp_path / "bg", n=1)
    started = []

    class Popen:  # records the detached runner's command line instead of starting it
        def __init__(self, argv, **kw):
            started.append(argv)

        def wait(self):  # what the reaper thread calls
            return 0

    monkeypatch.setattr(jobs.subprocess, "Popen", Popen)
    assert cli.main(["--home", str(home), "weights", "fit", "--background", "--workers", "0",
                     "--ray-address", "10.0.0.1:6379"]) == 0
    assert cli.main(["--home", str(home), "jobs", "resume", "1", "--background",
                     "--workers", "3"]) == 0
    assert started[0][-6:] == ["--backend", "process", "--workers", "0",
                               "--ray-address", "10.0.0.1:6379"]
    assert started[1][-4:] == ["--backend", "process", "--workers", "3"]
    with pytest.raises(ValueError, match="workers must be >= 0"):
        jobs.spawn(home, 1, workers=-1)


def test_a_negative_worker_count_is_refused_before_any_job_is_recorded(tmp_path, capsys):
    home = _make_home(tmp_path / "neg", n=1)
    for argv in (["weights", "fit", "--background", "--workers", "-1"],
                 ["jobs", "resume", "1", "--workers", "two"]):
        with pytest.raises(SystemExit) as info:
            cli.main(["--home", str(home), *argv])
        assert info.value.code == 2
        assert "argument --workers:" in capsys.readouterr().err
    with open_store(home) as store:
        assert store.list_jobs() == []
    with pytest.raises(SystemExit) as info:  # the detached runner checks it too
        jobs.main([str(home), "1", "--workers", "-2"])
    assert info.value.code == 2


def test_ray_backend_gives_the_process_pool_result(tmp_path):
    homes = [_make_home(tmp_path / b, n=2) for b in ("proc", "ray")]
    params = {"category": "hammer", "per_part": 3}
    results, templates = [], []
    for home, settings in zip(homes, (jobs.JobSettings(workers=2),
                                      jobs.JobSettings(workers=2, backend="ray")), strict=True):
        with open_store(home) as store:
            store.set_weights([-1.0, 10.0, 1.0], fit_quality=0.5, n_samples=10)
        job_id = jobs.create_job(home, "templates_build", params)
        st = jobs.run_job(home, job_id, settings=settings)
        assert st["status"] == "done"
        results.append(st["result"])
        with open_store(home) as store:
            templates.append([(t.part_name, t.transferability, t.part_touch)
                              for t in store.query_templates(category="hammer")])
    assert results[0] == results[1]
    assert templates[0] == templates[1]
    assert results[0]["templates"] == len(templates[0]) >= 1
