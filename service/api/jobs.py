"""Asynchronous jobs: POST /jobs, GET /jobs, GET /jobs/{id}, DELETE /jobs/{id}.

See ``service.work.jobs`` for the store, the runner and what survives a restart.
"""

from __future__ import annotations

import asyncio
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import JSONResponse, Response

from schemas.fleet import FleetRequest
from schemas.jobs import (
    BatchCreated,
    BatchRequest,
    JobCreated,
    JobOut,
    JobPage,
)
from service.api.dependencies import AppSettings, PlanBody, Pool, admit
from service.auth import Caller
from service.errors import ServiceBusy, problem_response
from service.inputs.fleet import fleet_job
from service.outputs.fleet_plot import render_fleet
from service.outputs.plotting import MEDIA_TYPES, render_plan
from service.work.jobs import IdempotencyConflict, Job, JobService, QueueFull
from solvers.model.problem import ProblemError

router = APIRouter(prefix="/jobs", tags=["jobs"])
#: POST /batch: many jobs at once (the jobs resource's other way in).
batch_router = APIRouter(prefix="/batch", tags=["jobs"])

IDEMPOTENCY_HEADER = "Idempotency-Key"
#: Largest offset of GET /jobs (SQLite integers are 64-bit; no store holds this many jobs).
MAX_OFFSET = 10**12


_PROBLEMS: dict[int | str, dict[str, Any]] = {
    404: {"description": "no such job (application/problem+json)"},
    503: {"description": "the job store cannot be reached now; see Retry-After"},
}
_SUBMIT_PROBLEMS: dict[int | str, dict[str, Any]] = {
    200: {"model": JobCreated, "description": "a replay: this Idempotency-Key's job"},
    413: {"description": "request body too large"},
    422: {
        "description": "input that cannot be planned, or an Idempotency-Key used before "
        "with a different body (application/problem+json)"
    },
    503: {
        "description": "too many jobs queued (or shutting down), or the job store cannot be "
        "reached; see Retry-After"
    },
}


def get_jobs(request: Request) -> JobService:
    jobs: JobService = request.app.state.jobs
    return jobs


Jobs = Annotated[JobService, Depends(get_jobs)]


def _progress(jobs: JobService, job: Job) -> dict[str, Any] | None:
    progress = dict(job.progress or {})
    if job.status == "queued":
        progress["position"] = jobs.store.queue_position(job)
    elif job.status == "running" and job.started_at:
        started = datetime.fromisoformat(job.started_at)
        progress["elapsed"] = round((datetime.now(UTC) - started).total_seconds(), 3)
    return progress or None


def _summary(jobs: JobService, job: Job) -> dict[str, Any]:
    return {
        "id": job.id,
        "status": job.status,
        "created_at": job.created_at,
        "started_at": job.started_at,
        "finished_at": job.finished_at,
        "error": job.error,
        "progress": _progress(jobs, job),
        "attempts": job.attempts,
    }


def _full(jobs: JobService, job: Job) -> dict[str, Any]:
    return {**_summary(jobs, job), "result": job.result}


def _not_found(job_id: str) -> JSONResponse:
    return problem_response(404, f"no job with id {job_id!r}", type_="/problems/no-such-job")


@router.post(
    "",
    status_code=202,
    response_model=JobCreated,
    responses=_SUBMIT_PROBLEMS,
)
async def submit_job(
    req: PlanBody,
    jobs: Jobs,
    settings: AppSettings,
    owner: Caller,
    idempotency_key: Annotated[
        str | None,
        Header(
            alias=IDEMPOTENCY_HEADER,
            min_length=1,
            max_length=255,
            description="the same key with the same body gives the same job",
        ),
    ] = None,
) -> Any:
    """Queue a /plan request as a job; 202 with its id and ``Location: /jobs/{id}``.

    The job is committed before the answer. With an ``Idempotency-Key`` already used: the
    same body answers 200 with that job, a different body 422 (each API key has its own)."""
    if isinstance(req, FleetRequest):  # a fleet (docs/guide/fleet.md)
        fleet_job(req, settings, owner)
    else:
        admit(req, owner, settings)  # reject what cannot be planned now, not in the job
    if not jobs.runner.accepting:
        raise ServiceBusy(jobs.runner.retry_after)
    try:
        job, created = await asyncio.to_thread(
            jobs.store.submit,
            req.model_dump(mode="json"),
            idempotency_key,
            jobs.max_queued,
            owner,
        )
    except QueueFull as exc:
        raise ServiceBusy(jobs.runner.retry_after) from exc
    except IdempotencyConflict as exc:
        return problem_response(
            422,
            f"{IDEMPOTENCY_HEADER}: {exc}; use a new key for a new request",
            type_="/problems/idempotency-conflict",
            extra={
                "errors": [
                    {
                        "loc": f"header.{IDEMPOTENCY_HEADER}",
                        "msg": "already used with a different request body",
                        "type": "idempotency_conflict",
                    }
                ]
            },
        )
    if created:
        jobs.runner.notify()
    headers = {"Location": f"/jobs/{job.id}"}
    if not created:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(
        {"id": job.id, "status": job.status}, status_code=202 if created else 200, headers=headers
    )


@router.get("", response_model=JobPage)
async def list_jobs(
    jobs: Jobs,
    owner: Caller,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> Any:
    """The caller's jobs, newest first, a page at a time (without their results)."""
    page, total = await asyncio.to_thread(jobs.store.page, limit, offset, owner)
    items = await asyncio.to_thread(lambda: [_summary(jobs, job) for job in page])
    return {"items": items, "total": total, "limit": limit, "offset": offset}


@router.get("/{job_id}", response_model=JobOut, responses=_PROBLEMS)
async def get_job(job_id: str, jobs: Jobs, owner: Caller) -> Any:
    """A job: its status, its result once done, its error (problem details) if failed.
    Another API key's job is 404, as one that does not exist."""
    job = await asyncio.to_thread(jobs.store.get, job_id, owner)
    if job is None:
        return _not_found(job_id)
    return await asyncio.to_thread(_full, jobs, job)  # a queued job's position: a query


@router.delete(
    "/{job_id}",
    response_model=JobOut,
    responses={**_PROBLEMS, 409: {"description": "the job has ended (done or failed)"}},
)
async def cancel_job(job_id: str, jobs: Jobs, owner: Caller) -> Any:
    """Cancel a queued or running job (a running one's worker is stopped); 200 with the job.
    Cancelling a cancelled job again is a no-op; a job that has ended answers 409."""
    job, before = await asyncio.to_thread(jobs.store.cancel, job_id, owner)
    if job is None:
        return _not_found(job_id)
    if before is None and job.status != "cancelled":
        return problem_response(
            409,
            f"job {job_id} has ended ({job.status}); there is nothing to cancel",
            type_="/problems/job-ended",
            extra={"title": "Conflict"},
        )
    if before == "running":
        await jobs.runner.abort(job_id)  # here; another replica's at its next lease renewal
    return _full(jobs, job)


@batch_router.post(
    "",
    status_code=202,
    response_model=BatchCreated,
    responses={
        422: {"description": "a request that cannot be planned (names requests[i])"},
        503: {"description": "the batch would overfill the job queue; see Retry-After"},
    },
)
async def submit_batch(
    batch: BatchRequest,
    jobs: Jobs,
    settings: AppSettings,
    owner: Caller,
) -> Any:
    """Queue many plan requests at once (all or none); poll each job at /jobs/{id}."""
    for i, req in enumerate(batch.requests):
        try:
            admit(req, owner, settings)
        except ProblemError as exc:
            exc.loc = ("requests", i, *exc.loc)  # the same error (and type), at its request
            raise
    if not jobs.runner.accepting:
        raise ServiceBusy(jobs.runner.retry_after)
    payloads = [req.model_dump(mode="json") for req in batch.requests]
    try:
        created = await asyncio.to_thread(jobs.store.submit_many, payloads, jobs.max_queued, owner)
    except QueueFull as exc:
        raise ServiceBusy(jobs.runner.retry_after) from exc
    jobs.runner.notify()
    return JSONResponse(
        {"jobs": [{"id": job.id, "status": job.status} for job in created]}, status_code=202
    )


@router.get(
    "/{job_id}/plot",
    responses={
        200: {
            "content": {"image/png": {}, "image/svg+xml": {}},
            "description": "the plan drawn (a fleet's: every vehicle's path and every pair's "
            "distance over time against the separation)",
        },
        404: {"description": "no such job"},
        409: {"description": "the job has no plan (yet)"},
        503: {"description": "all workers busy; see Retry-After"},
    },
)
async def plot_job(
    job_id: str,
    jobs: Jobs,
    owner: Caller,
    pool: Pool,
    fmt: Annotated[Literal["png", "svg"], Query(alias="format")] = "png",
) -> Any:
    """A finished job's plan drawn (as POST /plot draws a plan or a fleet), rendered in a
    worker."""
    job = await asyncio.to_thread(jobs.store.get, job_id, owner)
    if job is None:
        return _not_found(job_id)
    if job.status != "done" or job.result is None:
        return problem_response(
            409,
            f"job {job_id} is {job.status}: there is no plan to draw yet",
            type_="/problems/job-not-done",
            extra={"title": "Conflict"},
        )
    render = render_fleet if "vehicles" in job.request else render_plan
    image = await pool.run(render, job.request, job.result, fmt)
    return Response(content=image, media_type=MEDIA_TYPES[fmt])
