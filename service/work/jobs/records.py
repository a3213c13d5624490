"""What both job stores share: the job record, the store's errors, the request hash, and the
:class:`Store` protocol that the SQLite store (``service.work.jobs.store``) and the PostgreSQL
store (``service.work.jobs.pg_store``) implement, tested by one contract suite.

Leases: a claimed job is held by one runner (``holder``, an id made at its start) until
``lease_until``; the runner renews the lease while the job runs. A job whose lease has passed
(its runner died, its machine lost power) goes back to the queue, its attempt counted, or fails
once it has been started ``max_attempts`` times. Results, failures and requeues of a holder
that lost its lease are not recorded, so a job never ends twice.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal, Protocol

Status = Literal["queued", "running", "done", "failed", "cancelled"]
STATUSES: tuple[Status, ...] = ("queued", "running", "done", "failed", "cancelled")
ACTIVE: tuple[Status, ...] = ("queued", "running")

#: Seconds a claim holds a job unless renewed (``AUVPLAN_JOB_LEASE`` sets the runner's).
LEASE = 30.0

QUEUED_PROGRESS = {"phase": "queued"}
REQUEUED_PROGRESS = {"phase": "queued", "requeued": True}


class StoreError(Exception):
    """The store cannot be used (a schema newer than this code, a bad database URL)."""


class StoreUnavailable(StoreError):
    """The store's database cannot be reached now (it is down, or every connection is busy);
    the request may be retried later."""


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different request."""

    def __init__(self, key: str, job_id: str) -> None:
        super().__init__(f"Idempotency-Key {key!r} was already used with a different request")
        self.key = key
        self.job_id = job_id


class QueueFull(Exception):
    """As many jobs are queued as allowed."""

    def __init__(self, queued: int) -> None:
        super().__init__(f"{queued} jobs are queued already")
        self.queued = queued


@dataclass(frozen=True)
class Job:
    """One job as stored; times are ISO 8601 in UTC, JSON columns decoded."""

    id: str
    status: Status
    request: dict[str, Any]
    owner: str
    idempotency_key: str | None
    request_hash: str
    created_at: str
    started_at: str | None
    finished_at: str | None
    result: dict[str, Any] | None
    error: dict[str, Any] | None
    progress: dict[str, Any] | None
    attempts: int


#: The columns of :class:`Job`, in its order, as both stores select them.
COLUMNS = (
    "id, owner, status, request, idempotency_key, request_hash, created_at, started_at, "
    "finished_at, result, error, progress, attempts"
)


def now() -> str:
    """The current time, ISO 8601 in UTC."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def request_hash(request: dict[str, Any]) -> str:
    """SHA-256 of the request's canonical JSON (keys sorted, no spaces)."""
    return hashlib.sha256(canonical(request).encode()).hexdigest()


def loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def dumps(value: Any) -> str | None:
    return None if value is None else canonical(value)


def job_of(row: Any) -> Job:
    """A Job from a row that maps the names of :data:`COLUMNS` to their stored values."""
    return Job(
        id=row["id"],
        status=row["status"],
        request=loads(row["request"]),
        owner=row["owner"],
        idempotency_key=row["idempotency_key"],
        request_hash=row["request_hash"],
        created_at=row["created_at"],
        started_at=row["started_at"],
        finished_at=row["finished_at"],
        result=loads(row["result"]),
        error=loads(row["error"]),
        progress=loads(row["progress"]),
        attempts=int(row["attempts"]),
    )


def replay(found: Job, key: str, digest: str) -> Job:
    """The job of a known idempotency key, if the request is the same one."""
    if found.request_hash != digest:
        raise IdempotencyConflict(key, found.id)
    return found


def crashed_error(max_attempts: int) -> dict[str, Any]:
    """The problem of a job whose runs all ended with their runner (``max_attempts`` of them)."""
    return {
        "type": "/problems/job-crashed",
        "title": "Job failed",
        "status": 500,
        "detail": f"the service stopped while running this job {max_attempts} times; "
        "it is not retried again",
    }


class Store(Protocol):
    """A job store. Every method is blocking (short transactions: call it in a thread) and
    commits before it returns; a store whose database is down raises StoreUnavailable."""

    @property
    def progress_target(self) -> str:
        """What a worker process needs to write a job's progress itself (a file or a URL)."""
        ...

    def submit(
        self,
        request: dict[str, Any],
        key: str | None = None,
        max_queued: int | None = None,
        owner: str = "",
    ) -> tuple[Job, bool]:
        """Queue a job of ``owner``; (job, True) if new. A ``key`` this owner used before:
        (that job, False) for the same request, IdempotencyConflict for another. QueueFull
        when ``max_queued`` jobs are queued already (a replay is answered even then)."""
        ...

    def submit_many(
        self, requests: list[dict[str, Any]], max_queued: int | None = None, owner: str = ""
    ) -> list[Job]:
        """Queue several jobs in one transaction: all, or none (QueueFull)."""
        ...

    def get(self, job_id: str, owner: str | None = None) -> Job | None:
        """The job; None if there is none, or it is not ``owner``'s (when given)."""
        ...

    def page(self, limit: int = 20, offset: int = 0, owner: str = "") -> tuple[list[Job], int]:
        """A page of ``owner``'s jobs, newest first, and their total count."""
        ...

    def count(self, status: Status) -> int: ...

    def queue_position(self, job: Job) -> int:
        """How many queued jobs run before this queued one (0: it is next)."""
        ...

    def claim(
        self, time_limit: float | None = None, holder: str = "", lease: float = LEASE
    ) -> Job | None:
        """Take the oldest queued job for ``holder`` for ``lease`` s: running, one more
        attempt. Two claimers never take the same job."""
        ...

    def renew(self, holder: str, job_ids: list[str], lease: float = LEASE) -> set[str]:
        """Extend ``holder``'s leases of these running jobs by ``lease`` s from now; the ids
        it still holds (a job cancelled, or expired and taken by another, is not among them)."""
        ...

    def finish(self, job_id: str, result: dict[str, Any], holder: str | None = None) -> bool:
        """Record a running job's result; False (nothing written) if it is not running any
        more, or (``holder`` given) is not that holder's."""
        ...

    def fail(self, job_id: str, error: dict[str, Any], holder: str | None = None) -> bool:
        """Mark a running job failed with a problem-details ``error`` (as finish)."""
        ...

    def requeue(self, job_id: str, count_attempt: bool = True, holder: str | None = None) -> bool:
        """Put a running job back in the queue at its old place; ``count_attempt=False``: the
        run that stopped was not the job's fault."""
        ...

    def cancel(self, job_id: str, owner: str | None = None) -> tuple[Job | None, Status | None]:
        """Cancel a queued or running job: (the job now, its status before, or None if it was
        not cancelled now: unknown, another owner's, or ended already)."""
        ...

    def expire(self, max_attempts: int) -> tuple[int, int]:
        """Running jobs whose lease has passed go back to the queue, or fail once started
        ``max_attempts`` times; (requeued, failed)."""
        ...

    def recover(self, max_attempts: int) -> tuple[int, int]:
        """At a runner's start: the jobs no live runner holds, as :meth:`expire` (SQLite, one
        service per file: every running job; PostgreSQL: those whose lease has passed)."""
        ...

    def close(self) -> None: ...
