"""The job routes' answers and the batch request: POST /jobs, GET /jobs, GET /jobs/{id},
POST /batch."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from schemas.plan import PlanRequest

JobStatus = Literal["queued", "running", "done", "failed", "cancelled"]


class JobCreated(BaseModel):
    id: str = Field(description="the job's id (32 hex digits)")
    status: JobStatus


class JobSummary(BaseModel):
    id: str
    status: JobStatus
    created_at: str = Field(description="ISO 8601, UTC")
    started_at: str | None = Field(description="when the current or last run started")
    finished_at: str | None
    error: dict[str, Any] | None = Field(description="problem details, when failed")
    progress: dict[str, Any] | None = Field(
        description="phase (queued, solving, done...), queue position or elapsed seconds"
    )
    attempts: int = Field(description="how many times the job was started")


class JobOut(JobSummary):
    result: dict[str, Any] | None = Field(description="the /plan response body, once done")


class JobPage(BaseModel):
    items: list[JobSummary] = Field(description="newest first, without results")
    total: int
    limit: int
    offset: int


MAX_BATCH = 100


class BatchRequest(BaseModel):
    """Many /plan requests, queued as one job each."""

    model_config = {"extra": "forbid"}

    requests: list[PlanRequest] = Field(min_length=1, max_length=MAX_BATCH)


class BatchCreated(BaseModel):
    jobs: list[JobCreated] = Field(description="one job per request, in request order")
