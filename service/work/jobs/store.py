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

import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from service.work.jobs.records import (
    ACTIVE,
    COLUMNS,
    LEASE,
    QUEUED_PROGRESS,
    REQUEUED_PROGRESS,
    STATUSES,
    IdempotencyConflict,
    Job,
    QueueFull,
    Status,
    StoreError,
    canonical,
    crashed_error,
    dumps,
    job_of,
    now,
    replay,
    request_hash,
)

__all__ = [
    "ACTIVE",
    "SCHEMA_VERSION",
    "STATUSES",
    "IdempotencyConflict",
    "Job",
    "JobStore",
    "QueueFull",
    "Status",
    "StoreError",
    "connect",
    "migrate",
    "request_hash",
]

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
    # 3 -> 4: leases (the runner that holds a running job, until when: Unix time, s)
    (
        "ALTER TABLE jobs ADD COLUMN lease_holder TEXT",
        "ALTER TABLE jobs ADD COLUMN lease_until REAL",
    ),
)
SCHEMA_VERSION = len(MIGRATIONS)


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
        row = conn.execute(f"SELECT {COLUMNS} FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return job_of(row)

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
                        return replay(found, key, digest), False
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
                        dumps(QUEUED_PROGRESS),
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
            return replay(found, key, digest), False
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
                        dumps(QUEUED_PROGRESS),
                    ),
                )
                ids.append(job_id)
            jobs = [self._get(conn, job_id) for job_id in ids]
        return [job for job in jobs if job is not None]

    def _by_key(self, conn: sqlite3.Connection, owner: str, key: str) -> Job | None:
        row = conn.execute(
            f"SELECT {COLUMNS} FROM jobs WHERE owner = ? AND idempotency_key = ?", (owner, key)
        ).fetchone()
        return None if row is None else job_of(row)

    def get(self, job_id: str, owner: str | None = None) -> Job | None:
        """The job ``job_id``; None if there is none, or it is not ``owner``'s (when given)."""
        with self._lock:
            return self._get(self._conn, job_id, owner)

    def page(self, limit: int = 20, offset: int = 0, owner: str = "") -> tuple[list[Job], int]:
        """A page of ``owner``'s jobs, newest first, and their total count."""
        with self._lock:
            rows = self._conn.execute(
                f"SELECT {COLUMNS} FROM jobs WHERE owner = ? "
                "ORDER BY created_at DESC, rowid DESC LIMIT ? OFFSET ?",
                (owner, limit, offset),
            ).fetchall()
            total = self._conn.execute(
                "SELECT count(*) FROM jobs WHERE owner = ?", (owner,)
            ).fetchone()[0]
        return [job_of(r) for r in rows], int(total)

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

    # -- the runner's side (leases: see service.work.jobs.records)

    @property
    def progress_target(self) -> str:
        return str(self.path)

    def claim(
        self, time_limit: float | None = None, holder: str = "", lease: float = LEASE
    ) -> Job | None:
        """Take the oldest queued job for ``holder`` (for ``lease`` s): it becomes running,
        one more attempt. The IMMEDIATE transaction keeps two claimers apart."""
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
                "attempts = attempts + 1, lease_holder = ?, lease_until = ? WHERE id = ?",
                (started, dumps(progress), holder, time.time() + lease, row["id"]),
            )
            return self._get(conn, row["id"])

    def renew(self, holder: str, job_ids: list[str], lease: float = LEASE) -> set[str]:
        if not job_ids:
            return set()
        marks = ", ".join("?" * len(job_ids))
        with self._write() as conn:
            conn.execute(
                f"UPDATE jobs SET lease_until = ? WHERE status = 'running' AND "
                f"lease_holder = ? AND id IN ({marks})",
                (time.time() + lease, holder, *job_ids),
            )
            rows = conn.execute(
                f"SELECT id FROM jobs WHERE status = 'running' AND lease_holder = ? "
                f"AND id IN ({marks})",
                (holder, *job_ids),
            ).fetchall()
        return {row["id"] for row in rows}

    def finish(self, job_id: str, result: dict[str, Any], holder: str | None = None) -> bool:
        """Record a running job's result; False (and nothing written) if it is not running
        any more (cancelled meanwhile: the result is discarded) or not ``holder``'s."""
        return self._end(job_id, "done", holder, result=result)

    def fail(self, job_id: str, error: dict[str, Any], holder: str | None = None) -> bool:
        """Mark a running job failed with a problem-details ``error``."""
        return self._end(job_id, "failed", holder, error=error)

    def _end(
        self,
        job_id: str,
        status: Status,
        holder: str | None,
        result: dict[str, Any] | None = None,
        error: dict[str, Any] | None = None,
    ) -> bool:
        with self._write() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = ?, finished_at = ?, result = ?, error = ?, "
                "progress = ?, lease_holder = NULL, lease_until = NULL "
                "WHERE id = ? AND status = 'running' AND (? IS NULL OR lease_holder = ?)",
                (
                    status,
                    now(),
                    dumps(result),
                    dumps(error),
                    dumps({"phase": status}),
                    job_id,
                    holder,
                    holder,
                ),
            )
            return cur.rowcount == 1

    def requeue(self, job_id: str, count_attempt: bool = True, holder: str | None = None) -> bool:
        """Put a running job back in the queue (at its old place: the queue is by age).
        ``count_attempt=False``: the run that stopped was not the job's fault."""
        with self._write() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = 'queued', started_at = NULL, progress = ?, "
                "attempts = attempts - ?, lease_holder = NULL, lease_until = NULL "
                "WHERE id = ? AND status = 'running' AND (? IS NULL OR lease_holder = ?)",
                (dumps(REQUEUED_PROGRESS), 0 if count_attempt else 1, job_id, holder, holder),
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
                "UPDATE jobs SET status = 'cancelled', finished_at = ?, progress = ?, "
                "lease_holder = NULL, lease_until = NULL WHERE id = ?",
                (now(), dumps({"phase": "cancelled", "was": job.status}), job_id),
            )
            return self._get(conn, job_id), job.status

    def expire(self, max_attempts: int) -> tuple[int, int]:
        """Running jobs whose lease has passed: queued again, or failed after
        ``max_attempts`` starts. (requeued, failed)."""
        return self._release("lease_until < ?", (time.time(),), max_attempts)

    def recover(self, max_attempts: int) -> tuple[int, int]:
        """At start-up (one service per file): every job left ``running`` by a service that
        died goes back to the queue, or fails once started ``max_attempts`` times."""
        return self._release("1 = 1", (), max_attempts)

    def _release(self, which: str, args: tuple[Any, ...], max_attempts: int) -> tuple[int, int]:
        free = "lease_holder = NULL, lease_until = NULL"
        with self._write() as conn:
            failed = conn.execute(
                f"UPDATE jobs SET status = 'failed', finished_at = ?, error = ?, progress = ?, "
                f"{free} WHERE status = 'running' AND {which} AND attempts >= ?",
                (
                    now(),
                    dumps(crashed_error(max_attempts)),
                    dumps({"phase": "failed"}),
                    *args,
                    max_attempts,
                ),
            ).rowcount
            requeued = conn.execute(
                f"UPDATE jobs SET status = 'queued', started_at = NULL, progress = ?, {free} "
                f"WHERE status = 'running' AND {which}",
                (dumps(REQUEUED_PROGRESS), *args),
            ).rowcount
        return int(requeued), int(failed)
