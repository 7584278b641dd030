"""Long-running jobs recorded in the store: template building, evaluation, weight fits.

A job is a row of the store's ``jobs`` table (kind, JSON params, status,
progress, result). Its work is cut into *units* (one template candidate, one
source instance of the evaluation pool, one part's fold optimisation...), run
in phases by a :class:`concurrent.futures.ProcessPoolExecutor`. The parent
process alone talks to SQLite: after every finished unit it writes the unit's
JSON result into the job's ``result`` (``{"units": {key: result}}``) together
with the progress, in one transaction. A job whose process was killed is
resumed with :func:`run_job`: the stored units are skipped and only the missing
ones run; since every unit is a pure function of the job's params and seed,
the resumed job ends with exactly the results of an uninterrupted one. The
final rows (templates, evaluation, weights) are written in the same
transaction that marks the job ``done``, so a crash never stores them twice.

Cancellation sets the store's ``cancel_requested`` flag; the runner sees it at
its next heartbeat (every :attr:`JobSettings.heartbeat_s` seconds), stops the
pool and marks the job ``cancelled``. A detached runner (:func:`spawn`) leads
a process group of its own with its workers; :func:`cancel_job` also sends
that group SIGTERM (the runner marks the job cancelled and ends at once) and
SIGKILL if anything of it is left after :data:`CANCEL_GRACE_S`.

Processes: the parent that spawns a runner reaps it (a thread waits for it,
so a server leaves no zombies); workers are killed by the kernel when their
runner dies (``PR_SET_PDEATHSIG``, Linux), so ``kill -9`` of a runner leaves
no worker behind; runners write to a log file or nowhere, never to a pipe
nobody reads; a runner that stops early kills its workers and their children
and ends with ``os._exit``, not waiting for pool threads that may block.

Admission: :func:`start_job` (and :func:`resume_job`) with ``max_running``
refuses a job with :class:`TooManyJobs` while that many are queued or running.
Every door that starts a detached job passes ``Settings.max_running_jobs``
(``PARTGRASP_MAX_RUNNING_JOBS``): the REST API answers 429 with
``Retry-After``, the UI says so, the CLI's ``--background`` exits 2.

Backends: ``"process"`` (default), a local process pool; ``"ray"``, the same
units as Ray tasks on a Ray cluster (``ray_address``; None starts a local Ray
instance). Ray is the optional extra ``partgrasp[ray]``. The units are the
same pure functions either way, so the results are identical for the same seed.

The kinds and their units are defined in :mod:`server.templates`.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import logging
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.limits import MAX_WORKERS

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]

KINDS = ("templates_build", "evaluate", "weights_fit")
BACKENDS = ("process", "ray")
"""Job kinds :func:`run_job` knows (see :data:`server.templates.JOB_KINDS`)."""


@dataclass(frozen=True)
class JobSettings:
    """Runner settings."""

    workers: int = 2
    """Worker processes (this machine has 2 cores); 0 runs units in the runner itself."""
    heartbeat_s: float = 2.0
    """Seconds between heartbeats (and cancel checks) while units run."""
    backend: str = "process"
    """``"process"`` (local process pool) or ``"ray"``."""
    ray_address: str | None = None
    """Ray cluster address (``ray.init(address=...)``); None starts a local instance."""


SETTINGS = JobSettings()

CANCEL_GRACE_S = 10.0
"""Seconds a cancelled runner's process group has to end after SIGTERM before SIGKILL."""
QUEUED_GRACE_S = 60.0
"""A queued job counts against ``max_running`` for this long (its runner is starting)."""
REMOTE_STALE_S = 60.0
"""A running job on another host counts as running while its heartbeat is this recent."""
RETRY_AFTER_S = 30
"""``Retry-After`` for a job refused by ``max_running``, seconds."""


class TooManyJobs(Exception):
    """``max_running`` jobs are queued or running already (REST: 429 with ``Retry-After``)."""

    def __init__(self, message: str, *, retry_after_s: int = RETRY_AFTER_S) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class Interrupted(BaseException):
    """The runner got SIGTERM (a cancel, or a shutdown): stop now, leave the job resumable."""


def _open(store_path: str | Path):
    """A store from its home folder or its ``.sqlite`` file."""
    from db.store import Store, open_store

    p = Path(store_path)
    return Store(p) if p.suffix == ".sqlite" else open_store(p)


def _me() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _alive(worker: str | None) -> bool:
    """Whether the process named ``host:pid`` runs (only known for this host)."""
    if not worker or ":" not in worker:
        return False
    host, _, pid = worker.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie (killed child not yet reaped) counts as gone.
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0]
        return state != "Z"
    except OSError:
        return True


# -- worker side ----------------------------------------------------------------------------

_WORKER_SIMS = None


def _worker_sims():
    global _WORKER_SIMS
    if _WORKER_SIMS is None:
        from planner.transfer import SimCache

        _WORKER_SIMS = SimCache(capacity=24)
    return _WORKER_SIMS


PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """Worker initializer: SIGKILL from the kernel when the runner dies (Linux), and exit now
    if it already has (the signal is only armed from here on). SIGTERM sent to the runner's
    group is left to the runner, which then kills its workers itself."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the runner's group kill remains
            log.debug("prctl(PR_SET_PDEATHSIG) unavailable")
    if os.getppid() != parent:
        os._exit(1)


def _run_unit(fn: Callable[..., Any], args: tuple, kwargs: dict) -> Any:
    """Run one unit in a worker, reusing that process's simulations."""
    return fn(*args, sims=_worker_sims(), **kwargs)


# -- public API -------------------------------------------------------------------------------


def create_job(store_path: str | Path, kind: str, params: dict, *,
               max_running: int | None = None) -> int:
    """Record a queued job (params checked by its kind); return its id.

    ``max_running``: refuse with :class:`TooManyJobs` while that many jobs are
    queued or running (:func:`active_jobs`); counted and recorded in one
    transaction, so concurrent callers cannot both take the last place.
    """
    from server.templates import JOB_KINDS

    if kind not in JOB_KINDS:
        raise ValueError(f"unknown job kind {kind!r} (known: {', '.join(JOB_KINDS)})")
    params = JOB_KINDS[kind].check_params(dict(params))
    with _open(store_path) as store, store.transaction():
        if max_running is not None:
            admit(store, max_running)
        return store.create_job(kind, params)


def admit(store, max_running: int, *, exclude: int | None = None) -> None:
    """Raise :class:`TooManyJobs` if ``max_running`` jobs other than ``exclude`` hold a place
    (:func:`active_jobs`). Call it in the transaction that records or restarts the job."""
    active = [j for j in active_jobs(store) if j.id != exclude]
    if len(active) >= max_running:
        raise TooManyJobs(
            f"{len(active)} jobs are queued or running (jobs "
            f"{', '.join(str(j.id) for j in active)}), the most allowed "
            f"(PARTGRASP_MAX_RUNNING_JOBS = {max_running}); retry when one has ended")


def active_jobs(store) -> list:
    """The jobs that hold a place: running with a live runner, or queued in the last
    :data:`QUEUED_GRACE_S` seconds (their runner is starting). ``JobRow`` s by id."""
    now = time.time()
    out = []
    for j in store.list_jobs():
        if j.status == "queued" and now - j.created_at < QUEUED_GRACE_S:
            out.append(j)
        elif j.status == "running":
            host = (j.worker or "").rpartition(":")[0]
            if host == socket.gethostname():
                live = _alive(j.worker)
            else:
                live = now - (j.heartbeat_at or j.updated_at) < REMOTE_STALE_S
            if live:
                out.append(j)
    return out


def start_job(store_path: str | Path, kind: str, params: dict, *,
              log_file: str | Path | None = None, backend: str = "process",
              workers: int = SETTINGS.workers, ray_address: str | None = None,
              max_running: int | None = None) -> int:
    """Record a job and run it in the background (a detached ``python -m server.jobs``).

    Returns the job id at once; follow it with :func:`job_status`. ``backend``,
    ``workers`` and ``ray_address`` are the runner's :class:`JobSettings`;
    ``max_running`` as :func:`create_job`.
    """
    job_id = create_job(store_path, kind, params, max_running=max_running)
    spawn(store_path, job_id, log_file=log_file, backend=backend, workers=workers,
          ray_address=ray_address)
    return job_id


def resume_job(store_path: str | Path, job_id: int, *, log_file: str | Path | None = None,
               backend: str = "process", workers: int = SETTINGS.workers,
               ray_address: str | None = None,
               max_running: int | None = None) -> subprocess.Popen:
    """Resume job ``job_id`` in a detached runner (:func:`spawn`); its handle.

    ``max_running`` as :func:`create_job`, the job itself not counted: a
    resumed runner holds a place like a new one. ``NotFound`` for an unknown job.
    """
    with _open(store_path) as store, store.transaction():
        store.get_job(job_id)
        if max_running is not None:
            admit(store, max_running, exclude=job_id)
    return spawn(store_path, job_id, log_file=log_file, backend=backend, workers=workers,
                 ray_address=ray_address)


def spawn(store_path: str | Path, job_id: int, *, log_file: str | Path | None = None,
          backend: str = "process", workers: int = SETTINGS.workers,
          ray_address: str | None = None) -> subprocess.Popen:
    """Run (or resume) job ``job_id`` in a detached process; return its handle."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not 0 <= int(workers) <= MAX_WORKERS:
        raise ValueError(f"workers must be >= 0 and at most {MAX_WORKERS}, got {workers}")
    argv = [sys.executable, "-m", "server.jobs", str(store_path), str(int(job_id)),
            "--backend", backend, "--workers", str(int(workers))]
    if ray_address:
        argv += ["--ray-address", str(ray_address)]
    out = open(log_file, "ab") if log_file else subprocess.DEVNULL  # noqa: SIM115
    try:
        # its own session: the runner leads a process group with its workers
        proc = subprocess.Popen(
            argv, stdout=out, stderr=out, stdin=subprocess.DEVNULL, start_new_session=True)
    finally:
        if log_file:
            out.close()
    threading.Thread(target=proc.wait, name=f"partgrasp-reap-job-{job_id}", daemon=True).start()
    return proc


def cancel_job(store_path: str | Path, job_id: int, *, grace_s: float = CANCEL_GRACE_S,
               wait: bool = False) -> dict:
    """Ask a job to stop (a queued one is cancelled at once); return its status.

    A running job whose runner leads its own process group on this host (a
    detached runner) is also sent SIGTERM, and SIGKILL after ``grace_s`` if
    any process of the group is left; ``wait`` blocks until then, else a
    thread finishes it. A runner in someone's foreground sees the flag at its
    next heartbeat.
    """
    with _open(store_path) as store:
        job = store.request_cancel(job_id)
    group = _runner_group(job.worker) if job.status == "running" else None
    if group is not None:
        _signal_group(group, signal.SIGTERM)
        if wait:
            _finish_cancel(store_path, job_id, group, grace_s)
        else:
            threading.Thread(target=_finish_cancel, args=(store_path, job_id, group, grace_s),
                             name=f"partgrasp-cancel-job-{job_id}", daemon=True).start()
    return job_status(store_path, job_id)


def _runner_group(worker: str | None) -> int | None:
    """The process group of a live runner ``host:pid`` of this host that leads its own
    session (as :func:`spawn` starts them), else None (never someone else's group)."""
    if not _alive(worker) or worker.rpartition(":")[0] != socket.gethostname():
        return None
    pid = int(worker.rpartition(":")[2])
    try:
        return pid if os.getsid(pid) == pid else None
    except OSError:
        return None


def _signal_group(group: int, sig: int) -> None:
    try:
        os.killpg(group, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _processes() -> list[tuple[int, str, int, int]] | None:
    """``(pid, state, ppid, process group)`` of every process (Linux ``/proc``; None elsewhere)."""
    proc = Path("/proc")
    if not proc.is_dir():
        return None
    out = []
    for entry in proc.iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                out.append((int(entry.name), fields[0], int(fields[1]), int(fields[2])))
            except (OSError, ValueError, IndexError):  # it ended meanwhile
                continue
    return out


def group_processes(group: int) -> list[int]:
    """Pids of the live (not zombie) processes of process group ``group``.

    Without ``/proc``: ``[group]`` while the group has any process, else ``[]``.
    """
    table = _processes()
    if table is None:
        try:
            os.killpg(group, 0)
        except (ProcessLookupError, PermissionError):
            return []
        return [group]
    return [pid for pid, state, _, pgrp in table if pgrp == group and state != "Z"]


def _finish_cancel(store_path: str | Path, job_id: int, group: int, grace_s: float) -> None:
    """Wait for a signalled runner's group to end, SIGKILL what is left, mark the job cancelled."""
    deadline = time.monotonic() + grace_s
    while group_processes(group) and time.monotonic() < deadline:
        time.sleep(0.05)
    if group_processes(group):
        log.warning("job %d: its processes outlived SIGTERM by %g s; killing them", job_id,
                    grace_s)
        _signal_group(group, signal.SIGKILL)
    with _open(store_path) as store:
        try:  # the runner marks it itself; if it was killed first, do it here
            if store.get_job(job_id).status == "running":
                store.update_job(job_id, status="cancelled")
        except ValueError:
            pass


def job_status(store_path: str | Path, job_id: int) -> dict:
    """``{"id", "kind", "status", "done", "total", "result", "error", "cancel_requested",
    "worker", "alive"}``; ``result`` is the final result once done (None before)."""
    with _open(store_path) as store:
        j = store.get_job(job_id)
    result = j.result if j.status == "done" else None
    return {"id": j.id, "kind": j.kind, "status": j.status, "done": j.progress_done,
            "total": j.progress_total, "result": result, "error": j.error,
            "cancel_requested": j.cancel_requested, "worker": j.worker,
            "alive": _alive(j.worker) if j.status == "running" else False,
            "params": j.params}


def list_jobs(store_path: str | Path) -> list[dict]:
    """Every job's status (without results)."""
    with _open(store_path) as store:
        ids = [j.id for j in store.list_jobs()]
    out = []
    for i in ids:
        s = job_status(store_path, i)
        s.pop("result")
        out.append(s)
    return out


def run_job(store_path: str | Path, job_id: int, *, progress: Progress | None = None,
            settings: JobSettings = SETTINGS) -> dict:
    """Run (or resume) job ``job_id`` in the foreground; return :func:`job_status`.

    A queued job starts; a ``running`` job whose process is gone (killed,
    crashed) is resumed from its checkpointed units; a finished job is
    returned as it is. Raises ``ValueError`` if another live process runs it.
    ``progress(done, total)`` is called as units finish.
    """
    from server.templates import JOB_KINDS

    if settings.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {settings.backend!r}")
    with _open(store_path) as store:
        job = store.get_job(job_id)
        if job.finished:
            return job_status(store_path, job_id)
        if job.status == "running" and _alive(job.worker) and job.worker != _me():
            raise ValueError(f"job {job_id} is being run by process {job.worker}")
        if job.cancel_requested:
            store.update_job(job_id, status="cancelled")
            return job_status(store_path, job_id)
        store.update_job(job_id, status="running", worker=_me())
        done: dict[str, Any] = {}
        if isinstance(job.result, dict) and isinstance(job.result.get("units"), dict):
            done = dict(job.result["units"])
        try:
            spec = JOB_KINDS[job.kind](store, job.params, job_id=job_id)
            status = _run_phases(store, job_id, spec, done, progress, settings)
            if status == "done":
                with store.transaction():
                    result = spec.finish(store, done)
                    store.update_job(job_id, status="done", result=result,
                                     progress_done=len(done))
        except BaseException as exc:
            if isinstance(exc, Exception):
                msg = f"{type(exc).__name__}: {exc}"
                if isinstance(exc, ValueError):
                    # Bad input (e.g. a refused weights fit): the caller shows the message
                    # once; the detached runner logs it at INFO.
                    log.info("job %d failed: %s", job_id, msg)
                    log.debug("job %d failed", job_id, exc_info=True)
                else:
                    log.exception("job %d failed", job_id)
                # a job asked to stop may fail on the way (its pool being killed): cancelled
                cancelled = store.get_job(job_id).cancel_requested
                try:
                    store.update_job(job_id, status="cancelled" if cancelled else "failed",
                                     error=msg[:2000])
                except ValueError:
                    pass
            raise
    return job_status(store_path, job_id)


def _run_phases(store, job_id: int, spec, done: dict, progress: Progress | None,
                settings: JobSettings) -> str:
    """Run every phase's missing units; return ``"done"`` or ``"cancelled"``."""
    total = len(done)

    def checkpoint() -> bool:
        """Store the units and progress; True if a cancel was requested."""
        with store.transaction():
            store.update_job(job_id, result={"units": done}, progress_done=len(done),
                             progress_total=max(total, len(done)))
            job = store.heartbeat(job_id)
        if progress is not None:
            progress(len(done), max(total, len(done)))
        return job.cancel_requested

    executor = None
    completed = False
    try:
        for phase in spec.phases:
            units = spec.units(phase, done)
            total = len(done) + sum(1 for key, *_ in units if key not in done)
            total += spec.remaining_estimate(phase)
            todo = [u for u in units if u[0] not in done]
            if checkpoint():
                return _cancel(store, job_id)
            inline = [u for u in todo if u[1] is None]
            for key, _, value in inline:  # phases computed in the runner (cheap)
                done[key] = value()
            if inline and checkpoint():
                return _cancel(store, job_id)
            todo = [u for u in todo if u[1] is not None]
            if not todo:
                continue
            if settings.backend == "ray":
                if _run_ray(todo, done, checkpoint, settings):
                    return _cancel(store, job_id)
                continue
            if settings.workers <= 0:
                for key, fn, (args, kwargs) in todo:
                    done[key] = fn(*args, **kwargs)
                    if checkpoint():
                        return _cancel(store, job_id)
                continue
            if executor is None:
                executor = cf.ProcessPoolExecutor(
                    max_workers=settings.workers,
                    mp_context=multiprocessing.get_context("fork"),
                    initializer=_die_with_parent, initargs=(os.getpid(),))
            futures = {executor.submit(_run_unit, fn, args, kwargs): key
                       for key, fn, (args, kwargs) in todo}
            pending = set(futures)
            while pending:
                finished, pending = cf.wait(pending, timeout=settings.heartbeat_s,
                                            return_when=cf.FIRST_COMPLETED)
                for fut in finished:
                    done[futures[fut]] = fut.result()
                if checkpoint():
                    for fut in pending:
                        fut.cancel()
                    return _cancel(store, job_id)
        completed = True
        return "done"
    finally:
        if executor is not None:
            if not completed:  # cancelled or interrupted: do not wait for running units
                _kill_tree([p.pid for p in list((executor._processes or {}).values())])
            executor.shutdown(wait=completed, cancel_futures=True)


def _kill_tree(pids: list[int]) -> None:
    """SIGKILL processes and all their descendants (a worker's forked helpers too; without
    ``/proc`` the processes alone)."""
    children: dict[int, list[int]] = {}
    for pid, _, ppid, _ in _processes() or ():
        children.setdefault(ppid, []).append(pid)
    todo, seen = list(pids), set()
    while todo:
        pid = todo.pop()
        if pid in seen:
            continue
        seen.add(pid)
        todo.extend(children.get(pid, ()))
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _run_ray(todo: list, done: dict, checkpoint: Callable[[], bool],
             settings: JobSettings) -> bool:
    """Run units as Ray tasks; True if cancelled. Starts (and stops) a local Ray if needed."""
    try:
        import ray
    except ImportError:  # pragma: no cover - depends on the installation
        raise ValueError("the ray backend needs Ray: pip install 'partgrasp[ray]'") from None
    own = not ray.is_initialized()
    if own:
        kw = {"address": settings.ray_address} if settings.ray_address else {
            "num_cpus": max(settings.workers, 1)}
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kw)
    try:
        task = ray.remote(num_cpus=1)(_run_unit)
        refs = {task.remote(fn, args, kwargs): key for key, fn, (args, kwargs) in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=settings.heartbeat_s)
            for ref in ready:
                done[refs[ref]] = ray.get(ref)
            if checkpoint():
                for ref in pending:
                    ray.cancel(ref, force=True)
                return True
        return False
    finally:
        if own:
            ray.shutdown()


def _cancel(store, job_id: int) -> str:
    store.update_job(job_id, status="cancelled")
    return "cancelled"


def main(argv: list[str] | None = None) -> int:
    """``python -m server.jobs STORE JOB_ID [--backend B] [--workers N] [--ray-address A]``.

    Runs one job (:func:`start_job` starts it so).
    """
    import argparse

    ap = argparse.ArgumentParser(prog="python -m server.jobs")
    ap.add_argument("store")
    ap.add_argument("job_id", type=int)
    ap.add_argument("--backend", choices=BACKENDS, default="process")
    ap.add_argument("--workers", type=int, default=SETTINGS.workers)
    ap.add_argument("--ray-address", default=None)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if not 0 <= args.workers <= MAX_WORKERS:
        ap.error(f"--workers must be >= 0 and at most {MAX_WORKERS}, got {args.workers}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    settings = JobSettings(workers=args.workers, backend=args.backend,
                           ray_address=args.ray_address)

    def interrupted(signum, frame):
        raise Interrupted()

    signal.signal(signal.SIGTERM, interrupted)
    try:
        run_job(args.store, args.job_id, settings=settings)
    except Interrupted:
        with _open(args.store) as store:
            job = store.get_job(args.job_id)
            if job.status == "running" and job.cancel_requested:
                store.update_job(args.job_id, status="cancelled")
        log.info("job %d: stopped by SIGTERM", args.job_id)
        return 1
    return 0


def _exit(status: int) -> None:
    """End the runner now: no waiting for pool threads that a stopped pool may leave blocked."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


if __name__ == "__main__":
    try:
        status = main()
    except SystemExit as exc:
        status = exc.code if isinstance(exc.code, int) else 2
    except BaseException:
        log.exception("job runner failed")
        status = 1
    _exit(status)
