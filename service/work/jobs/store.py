"""The job store: one SQLite file, ``jobs.sqlite3`` in the data directory.

* Journal ``WAL`` with ``synchronous=FULL``: every commit is fsynced to the WAL before it
  returns, so a job acknowledged with 202 survives a crash of the process *and* of the machine
  (power loss). ``NORMAL`` would also survive a killed process (the WAL is in the OS cache)
  but may lose the last commits on power loss; jobs are few and long, one fsync each is cheap.
* ``busy_timeout``: a writer waits for another one (another process on the same file) instead
  of failing with "database is locked". Writes that read first use ``BEGIN IMMEDIATE``, so two
  processes cannot both decide on the same row.
* Schema migrations are append-only: ``MIGRATIONS[i]`` takes the schema from version ``i`` to
  ``i + 1``, in one transaction with ``PRAGMA user_version`` (which is transactional), so a
  crash mid-migration leaves the old version. A file of a newer version is refused.
* Ownership: ``owner`` is the id of the API key that submitted the job (``""`` when the
  service serves anonymously). Reads, pages and cancels take the caller's owner and see only
  that owner's jobs; the runner's own reads take none.
* Idempotency: ``(owner, idempotency_key)`` is UNIQUE (each API key has its own keys); a
  submit with a known key returns that job if the request hash matches and raises
  :class:`IdempotencyConflict` if not. The check and the insert are one IMMEDIATE transaction
  and the constraint is the last word, so concurrent identical submits make exactly one job.
  Keys do not expire.

The methods are blocking (short transactions); the service calls them through
``asyncio.to_thread``. One connection, guarded by a lock, is shared by those threads.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

Status = Literal["queued", "running", "done", "failed", "cancelled"]
STATUSES: tuple[Status, ...] = ("queued", "running", "done", "failed", "cancelled")
ACTIVE: tuple[Status, ...] = ("queued", "running")

DB_NAME = "jobs.sqlite3"
BUSY_TIMEOUT_MS = 10_000

MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # 0 -> 1: the jobs table
    (
        """
        CREATE TABLE jobs (
            id TEXT PRIMARY KEY,
            status TEXT NOT NULL
                CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
            request TEXT NOT NULL,
            idempotency_key TEXT UNIQUE,
            request_hash TEXT NOT NULL,
            created_at TEXT NOT NULL,
            started_at TEXT,
            finished_at TEXT,
            result TEXT,
            error TEXT
        )
        """,
        "CREATE INDEX jobs_status ON jobs (status)",
    ),
    # 1 -> 2: progress reports and a count of runs (a job that keeps killing its worker fails)
    (
        "ALTER TABLE jobs ADD COLUMN progress TEXT",
        "ALTER TABLE jobs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0",
    ),
    # 2 -> 3: the owner (an API key's id), and idempotency keys per owner. SQLite cannot drop
    # a column's UNIQUE, so the table is rebuilt; rowids are kept (the queue is by rowid) and
    # the jobs there were are the anonymous owner's.
    (
        """
        CREATE TABLE jobs_v3 (
            id TEXT PRIMARY KEY,
            owner TEXT NOT NULL DEFAULT '',
            status TEXT NOT NULL
                CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
            request TEXT NOT NULL,
            idempotency_key TEXT,
            request_hash TEXT NOT NULL,
            created_at TEXT NOT NULL,
            started_at TEXT,
            finished_at TEXT,
            result TEXT,
            error TEXT,
            progress TEXT,
            attempts INTEGER NOT NULL DEFAULT 0,
            UNIQUE (owner, idempotency_key)
        )
        """,
        "INSERT INTO jobs_v3 (rowid, id, owner, status, request, idempotency_key, request_hash, "
        "created_at, started_at, finished_at, result, error, progress, attempts) "
        "SELECT rowid, id, '', status, request, idempotency_key, request_hash, created_at, "
        "started_at, finished_at, result, error, progress, attempts FROM jobs ORDER BY rowid",
        "DROP TABLE jobs",
        "ALTER TABLE jobs_v3 RENAME TO jobs",
        "CREATE INDEX jobs_status ON jobs (status)",
        "CREATE INDEX jobs_owner ON jobs (owner, created_at)",
    ),
)
SCHEMA_VERSION = len(MIGRATIONS)

_COLUMNS = (
    "id, owner, status, request, idempotency_key, request_hash, created_at, started_at, "
    "finished_at, result, error, progress, attempts"
)


class StoreError(Exception):
    """The store cannot be used (e.g. a schema newer than this code)."""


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


def now() -> str:
    """The current time, ISO 8601 in UTC."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def request_hash(request: dict[str, Any]) -> str:
    """SHA-256 of the request's canonical JSON (keys sorted, no spaces)."""
    return hashlib.sha256(canonical(request).encode()).hexdigest()


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _dumps(value: Any) -> str | None:
    return None if value is None else canonical(value)


def _job(row: sqlite3.Row) -> Job:
    return Job(
        id=row["id"],
        status=row["status"],
        request=_loads(row["request"]),
        owner=row["owner"],
        idempotency_key=row["idempotency_key"],
        request_hash=row["request_hash"],
        created_at=row["created_at"],
        started_at=row["started_at"],
        finished_at=row["finished_at"],
        result=_loads(row["result"]),
        error=_loads(row["error"]),
        progress=_loads(row["progress"]),
        attempts=int(row["attempts"]),
    )


def connect(path: Path) -> sqlite3.Connection:
    """A connection with the store's pragmas (autocommit: transactions are explicit)."""
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=10)
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if str(mode).lower() != "wal":
        raise StoreError(f"cannot put {path} in WAL mode (got {mode!r})")
    conn.execute("PRAGMA synchronous = FULL")
    conn.execute("PRAGMA foreign_keys = ON")
    return conn


def migrate(conn: sqlite3.Connection, target: int = SCHEMA_VERSION) -> int:
    """Bring the schema to version ``target``, one transaction per step; the new version."""
    while True:
        conn.execute("BEGIN IMMEDIATE")
        try:
            version = int(conn.execute("PRAGMA user_version").fetchone()[0])
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"the job store has schema version {version}; this service knows up to "
                    f"{SCHEMA_VERSION}"
                )
            if version >= target:
                conn.execute("COMMIT")
                return version
            for statement in MIGRATIONS[version]:
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {version + 1}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise


class JobStore:
    """Jobs in SQLite; see the module docstring."""

    def __init__(self, data_dir: str | Path) -> None:
        self.dir = Path(data_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / DB_NAME
        self._lock = threading.Lock()
        self._conn = connect(self.path)
        migrate(self._conn)

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """An IMMEDIATE transaction: committed when the block ends, rolled back on error."""
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")

    def _get(self, conn: sqlite3.Connection, job_id: str, owner: str | None = None) -> Job | None:
        row = conn.execute(f"SELECT {_COLUMNS} FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return _job(row)

    # -- submitting and reading

    def submit(
        self,
        request: dict[str, Any],
        key: str | None = None,
        max_queued: int | None = None,
        owner: str = "",
    ) -> tuple[Job, bool]:
        """Queue a job of ``owner``, committed when this returns; (job, True) if new. With a
        ``key`` this owner used before: (that job, False) when the request is the same, else
        IdempotencyConflict. QueueFull when ``max_queued`` jobs are queued already (a replay
        is answered even then)."""
        digest = request_hash(request)
        try:
            with self._write() as conn:
                if key is not None:
                    found = self._by_key(conn, owner, key)
                    if found is not None:
                        return self._replay(found, key, digest), False
                if max_queued is not None:
                    queued = conn.execute(
                        "SELECT count(*) FROM jobs WHERE status = 'queued'"
                    ).fetchone()[0]
                    if queued >= max_queued:
                        raise QueueFull(int(queued))
                job_id = uuid.uuid4().hex
                conn.execute(
                    "INSERT INTO jobs (id, owner, status, request, idempotency_key, "
                    "request_hash, created_at, progress) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?)",
                    (
                        job_id,
                        owner,
                        canonical(request),
                        key,
                        digest,
                        now(),
                        _dumps({"phase": "queued"}),
                    ),
                )
                job = self._get(conn, job_id)
        except sqlite3.IntegrityError:
            # the UNIQUE key: another writer inserted the same key first (cannot happen under
            # IMMEDIATE, but the constraint, not the code path, is what guarantees one job)
            with self._lock:
                found = self._by_key(self._conn, owner, key) if key is not None else None
            if found is None or key is None:
                raise
            return self._replay(found, key, digest), False
        assert job is not None
        return job, True

    def submit_many(
        self, requests: list[dict[str, Any]], max_queued: int | None = None, owner: str = ""
    ) -> list[Job]:
        """Queue several jobs of ``owner`` in one transaction: all are committed when this
        returns, or none (QueueFull when they would take the queue past ``max_queued``)."""
        with self._write() as conn:
            if max_queued is not None:
                queued = conn.execute(
                    "SELECT count(*) FROM jobs WHERE status = 'queued'"
                ).fetchone()[0]
                if queued + len(requests) > max_queued:
                    raise QueueFull(int(queued))
            ids = []
            for request in requests:
                job_id = uuid.uuid4().hex
                conn.execute(
                    "INSERT INTO jobs (id, owner, status, request, idempotency_key, "
                    "request_hash, created_at, progress) VALUES (?, ?, 'queued', ?, NULL, ?, ?, ?)",
                    (
                        job_id,
                        owner,
                        canonical(request),
                        request_hash(request),
                        now(),
                        _dumps({"phase": "queued"}),
                    ),
                )
                ids.append(job_id)
            jobs = [self._get(conn, job_id) for job_id in ids]
        return [job for job in jobs if job is not None]

    def _by_key(self, conn: sqlite3.Connection, owner: str, key: str) -> Job | None:
        row = conn.execute(
            f"SELECT {_COLUMNS} FROM jobs WHERE owner = ? AND idempotency_key = ?", (owner, key)
        ).fetchone()
        return None if row is None else _job(row)

    @staticmethod
    def _replay(found: Job, key: str, digest: str) -> Job:
        if found.request_hash != digest:
            raise IdempotencyConflict(key, found.id)
        return found

    def get(self, job_id: str, owner: str | None = None) -> Job | None:
        """The job ``job_id``; None if there is none, or it is not ``owner``'s (when given)."""
        with self._lock:
            return self._get(self._conn, job_id, owner)

    def page(self, limit: int = 20, offset: int = 0, owner: str = "") -> tuple[list[Job], int]:
        """A page of ``owner``'s jobs, newest first, and their total count."""
        with self._lock:
            rows = self._conn.execute(
                f"SELECT {_COLUMNS} FROM jobs WHERE owner = ? "
                "ORDER BY created_at DESC, rowid DESC LIMIT ? OFFSET ?",
                (owner, limit, offset),
            ).fetchall()
            total = self._conn.execute(
                "SELECT count(*) FROM jobs WHERE owner = ?", (owner,)
            ).fetchone()[0]
        return [_job(r) for r in rows], int(total)

    def count(self, status: Status) -> int:
        with self._lock:
            n = self._conn.execute(
                "SELECT count(*) FROM jobs WHERE status = ?", (status,)
            ).fetchone()[0]
        return int(n)

    def queue_position(self, job: Job) -> int:
        """How many queued jobs run before this queued one (0: it is next)."""
        with self._lock:
            n = self._conn.execute(
                "SELECT count(*) FROM jobs WHERE status = 'queued' AND rowid < "
                "(SELECT rowid FROM jobs WHERE id = ?)",
                (job.id,),
            ).fetchone()[0]
        return int(n)

    # -- the runner's side

    def claim(self, time_limit: float | None = None) -> Job | None:
        """Take the oldest queued job: it becomes running, one more attempt."""
        with self._write() as conn:
            row = conn.execute(
                "SELECT id FROM jobs WHERE status = 'queued' ORDER BY rowid LIMIT 1"
            ).fetchone()
            if row is None:
                return None
            started = now()
            progress = {"phase": "solving", "since": started, "time_limit": time_limit}
            conn.execute(
                "UPDATE jobs SET status = 'running', started_at = ?, progress = ?, "
                "attempts = attempts + 1 WHERE id = ?",
                (started, _dumps(progress), row["id"]),
            )
            return self._get(conn, row["id"])

    def finish(self, job_id: str, result: dict[str, Any]) -> bool:
        """Record a running job's result; False (and nothing written) if it is not running
        any more (cancelled meanwhile: the result is discarded)."""
        return self._end(job_id, "done", result=result)

    def fail(self, job_id: str, error: dict[str, Any]) -> bool:
        """Mark a running job failed with a problem-details ``error``."""
        return self._end(job_id, "failed", error=error)

    def _end(
        self,
        job_id: str,
        status: Status,
        result: dict[str, Any] | None = None,
        error: dict[str, Any] | None = None,
    ) -> bool:
        with self._write() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = ?, finished_at = ?, result = ?, error = ?, "
                "progress = ? WHERE id = ? AND status = 'running'",
                (status, now(), _dumps(result), _dumps(error), _dumps({"phase": status}), job_id),
            )
            return cur.rowcount == 1

    def requeue(self, job_id: str, count_attempt: bool = True) -> bool:
        """Put a running job back in the queue (at its old place: the queue is by age).
        ``count_attempt=False``: the run that stopped was not the job's fault."""
        with self._write() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = 'queued', started_at = NULL, progress = ?, "
                "attempts = attempts - ? WHERE id = ? AND status = 'running'",
                (_dumps({"phase": "queued", "requeued": True}), 0 if count_attempt else 1, job_id),
            )
            return cur.rowcount == 1

    def cancel(self, job_id: str, owner: str | None = None) -> tuple[Job | None, Status | None]:
        """Cancel a queued or running job (of ``owner``, when given): (the job as it is now,
        its status before or None if it was not cancelled now: unknown, another owner's, or
        it had ended already)."""
        with self._write() as conn:
            job = self._get(conn, job_id, owner)
            if job is None or job.status not in ACTIVE:
                return job, None
            conn.execute(
                "UPDATE jobs SET status = 'cancelled', finished_at = ?, progress = ? WHERE id = ?",
                (now(), _dumps({"phase": "cancelled", "was": job.status}), job_id),
            )
            return self._get(conn, job_id), job.status

    def recover(self, max_attempts: int) -> tuple[int, int]:
        """At start-up: jobs left ``running`` by a service that died go back to the queue, or
        fail once they have been started ``max_attempts`` times. (requeued, failed)."""
        error = {
            "type": "/problems/job-crashed",
            "title": "Job failed",
            "status": 500,
            "detail": f"the service stopped while running this job {max_attempts} times; "
            "it is not retried again",
        }
        with self._write() as conn:
            failed = conn.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, error = ?, progress = ? "
                "WHERE status = 'running' AND attempts >= ?",
                (now(), _dumps(error), _dumps({"phase": "failed"}), max_attempts),
            ).rowcount
            requeued = conn.execute(
                "UPDATE jobs SET status = 'queued', started_at = NULL, progress = ? "
                "WHERE status = 'running'",
                (_dumps({"phase": "queued", "requeued": True}),),
            ).rowcount
        return int(requeued), int(failed)
