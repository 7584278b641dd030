"""Jobs: start a template build or an evaluation, read its progress, cancel it.

The work runs in :mod:`server.jobs` (its own worker processes on the same
store file); this router only starts, reads and cancels jobs.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query

from server.api.deps import AUTH_RESPONSES, Robot, SettingsDep, StoreDep, Tutor, Unavailable
from server.api.models import ErrorOut, JobIn, JobOut, job_out
from server.limits import MAX_ID

router = APIRouter(prefix="/jobs", tags=["jobs"], responses=AUTH_RESPONSES)

JobId = Annotated[int, Path(ge=1, le=MAX_ID, description="job id")]
_NOT_FOUND = {404: {"model": ErrorOut}}
JobStatus = Literal["queued", "running", "done", "failed", "cancelled"]  # db.rows.JOB_STATUSES


def _runner():
    try:
        from server import jobs
    except ImportError as exc:
        raise Unavailable(f"the job runner (server.jobs) is not available: {exc}") from None
    return jobs


@router.post("", response_model=JobOut, status_code=202,
             responses={422: {"model": ErrorOut}, 429: {"model": ErrorOut},
                        503: {"model": ErrorOut}})
def start_job(body: JobIn, store: StoreDep, settings: SettingsDep, _: Tutor) -> JobOut:
    """Start a ``templates_build`` or ``evaluate`` job; poll ``GET /jobs/{id}`` for progress.

    At most ``PARTGRASP_MAX_RUNNING_JOBS`` jobs are queued or running: beyond, 429 with
    ``Retry-After`` (nothing is recorded; the job is not queued)."""
    runner = _runner()
    try:
        job_id = runner.start_job(store.path, body.kind, dict(body.params),
                                  max_running=settings.max_running_jobs)
    except (KeyError, TypeError) as exc:  # e.g. an unknown category or a list for a number
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise ValueError(f"bad {body.kind} params: {message}") from None
    return job_out(store.get_job(job_id))


@router.get("", response_model=list[JobOut])
def list_jobs(
    store: StoreDep, _: Robot,
    status: JobStatus | None = None,
    kind: Annotated[str | None, Query(max_length=64)] = None,
) -> list[JobOut]:
    """Jobs by id, optionally of one status and/or kind."""
    return [job_out(j) for j in store.list_jobs(status, kind=kind)]


@router.get("/{job_id}", response_model=JobOut, responses=_NOT_FOUND)
def get_job(job_id: JobId, store: StoreDep, _: Robot) -> JobOut:
    """A job's status and progress (``progress_done`` of ``progress_total``)."""
    return job_out(store.get_job(job_id))


@router.post("/{job_id}/cancel", response_model=JobOut, status_code=202,
             responses={**_NOT_FOUND, 503: {"model": ErrorOut}})
def cancel_job(job_id: JobId, store: StoreDep, _: Tutor) -> JobOut:
    """Ask a job to stop: a queued one is cancelled at once, a running one soon after."""
    store.get_job(job_id)  # 404 before touching the runner
    _runner().cancel_job(store.path, job_id)
    return job_out(store.get_job(job_id))
