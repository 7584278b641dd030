"""Long work as resumable jobs (:mod:`server.jobs`): running one from a command, and
``jobs list|cancel|resume``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from server.commands.common import (
    Subparsers,
    UsageError,
    bounded,
    command,
    group,
    progress_bar,
    settings,
    worker_count,
)
from server.limits import MAX_ID, MAX_WORKERS


def add_job_options(q: argparse.ArgumentParser) -> None:
    """``--hand``, ``--seed``, ``--labels`` and how the job runs (:func:`add_backend_options`)."""
    q.add_argument("--hand", default="panda", help="hand (default: panda)")
    q.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    q.add_argument("--labels", choices=("ground-truth", "stored"),
                   default="ground-truth",
                   help="part labels: the generated objects' ground truth (the "
                        "paper's tutor-corrected parts) or the stored segmentation's "
                        "(default: ground-truth)")
    q.add_argument("--workers", type=worker_count, default=2,
                   help=f"worker processes (default 2; 0 = run in this process; at most "
                        f"{MAX_WORKERS})")
    q.add_argument("--background", action="store_true",
                   help="start the job in the background and return its id (refused while "
                        "$PARTGRASP_MAX_RUNNING_JOBS jobs, default 2, are queued or running)")
    add_backend_options(q)


def add_backend_options(q: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--ray-address``: where the job's units run."""
    q.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="run the units in a local process pool (default) or as Ray tasks "
                        "(needs the 'ray' extra; same results for the same seed)")
    q.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="Ray cluster to join (default: start a local Ray instance)")


def job_params(args: argparse.Namespace, **extra) -> dict:
    """The parameters every job kind takes from :func:`add_job_options`, plus ``extra``."""
    return {"category": args.category, "hand": args.hand, "seed": args.seed,
            "labels": args.labels, **extra}


def store_home(args: argparse.Namespace) -> Path:
    """The data folder of ``--home`` (or ``$PARTGRASP_HOME``, or the default)."""
    from db.store import default_home

    return Path(args.home).expanduser() if args.home else default_home()


def run_job(args: argparse.Namespace, kind: str, params: dict,
            desc: str) -> tuple[dict | None, int]:
    """Record a job of ``kind`` and run it here with a progress bar, or in the background.

    Returns ``(result, 0)`` when it is done here, and ``(None, status)`` when
    there is no result to show: 0 when it was started in the background, 1 when
    it failed or was cancelled (the reason is printed). In the background at
    most ``PARTGRASP_MAX_RUNNING_JOBS`` jobs are queued or running, as over
    REST: beyond, a usage error (one line, exit 2) and nothing is recorded.
    """
    from server import jobs

    home = store_home(args)
    if getattr(args, "background", False):
        limit = settings(args).max_running_jobs
        try:
            job_id = jobs.start_job(home, kind, params, backend=args.backend,
                                    workers=args.workers, ray_address=args.ray_address,
                                    max_running=limit)
        except jobs.TooManyJobs as exc:
            raise UsageError(str(exc)) from None
        print(f"job {job_id} started in the background "
              f"(follow: partgrasp jobs list; stop: partgrasp jobs cancel {job_id})")
        return None, 0
    job_id = jobs.create_job(home, kind, params)
    status = follow_job(args, job_id, desc)
    if status["status"] != "done":
        return None, 1
    return status["result"], 0


def follow_job(args: argparse.Namespace, job_id: int, desc: str) -> dict:
    """Run (or resume) job ``job_id`` in this process with a progress bar; its status.

    Ctrl-C leaves it resumable and exits with status 130.
    """
    from server import jobs

    update, close = progress_bar(0, f"{desc} (job {job_id})")
    try:
        settings = jobs.JobSettings(workers=args.workers, backend=args.backend,
                                    ray_address=args.ray_address)
        status = jobs.run_job(store_home(args), job_id, progress=update, settings=settings)
    except KeyboardInterrupt:
        close()
        print(f"interrupted; resume with: partgrasp jobs resume {job_id}", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        close()
    if status["status"] != "done":
        print(f"job {job_id} {status['status']}" + (f": {status['error']}"
                                                     if status["error"] else ""))
    return status


def cmd_jobs_list(args: argparse.Namespace) -> int:
    from server import jobs

    print(f"{'id':>4} {'kind':<16} {'status':<10} {'progress':>10}  worker")
    for j in jobs.list_jobs(store_home(args)):
        prog = f"{j['done']}/{j['total'] if j['total'] is not None else '?'}"
        alive = " (gone: resume it)" if j["status"] == "running" and not j["alive"] else ""
        print(f"{j['id']:>4} {j['kind']:<16} {j['status']:<10} {prog:>10}  "
              f"{j['worker'] or ''}{alive}")
    return 0


def cmd_jobs_cancel(args: argparse.Namespace) -> int:
    from server import jobs

    bounded(args.id, "ID", 1, MAX_ID)
    s = jobs.cancel_job(store_home(args), args.id, wait=True)  # a detached runner: until gone
    print(f"job {s['id']}: {s['status']}" + (" (cancel requested)" if s["status"] == "running"
                                            else ""))
    return 0


def cmd_jobs_resume(args: argparse.Namespace) -> int:
    from server import jobs

    bounded(args.id, "ID", 1, MAX_ID)
    if args.background:
        limit = settings(args).max_running_jobs
        try:
            jobs.resume_job(store_home(args), args.id, backend=args.backend,
                            workers=args.workers, ray_address=args.ray_address,
                            max_running=limit)
        except jobs.TooManyJobs as exc:
            raise UsageError(str(exc)) from None
        print(f"job {args.id} resumed in the background")
        return 0
    s = follow_job(args, args.id, "resume")
    print(f"job {s['id']}: {s['status']}")
    return 0 if s["status"] == "done" else 1


def add_parsers(sub: Subparsers) -> None:
    """``jobs list|cancel|resume``."""
    jsub = group(sub, "jobs", help="list, cancel or resume background jobs")
    command(jsub, "list", cmd_jobs_list, help="jobs with status and progress")
    c = command(jsub, "cancel", cmd_jobs_cancel,
                help="stop a job: a queued one at once, a detached runner and its workers "
                     "within seconds (SIGTERM, then SIGKILL)")
    c.add_argument("id", type=int)
    c = command(jsub, "resume", cmd_jobs_resume,
                help="resume a job whose process died (checkpointed units are kept)")
    c.add_argument("id", type=int, help="job id (partgrasp jobs list)")
    c.add_argument("--workers", type=worker_count, default=2,
                   help=f"worker processes (default 2; 0 = run in this process; at most "
                        f"{MAX_WORKERS})")
    c.add_argument("--background", action="store_true",
                   help="resume it in a detached process and return at once (refused while "
                        "$PARTGRASP_MAX_RUNNING_JOBS other jobs are queued or running)")
    add_backend_options(c)
