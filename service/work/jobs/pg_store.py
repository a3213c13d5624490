"""The job store on PostgreSQL (``AUVPLAN_DATABASE_URL=postgresql://…``), shared by every
replica of the service, through psycopg 3 and a ``psycopg_pool`` connection pool.

* The same contract as the SQLite store (:class:`service.work.jobs.records.Store`); the JSON
  columns are the same canonical text, times the same ISO text; the queue's order is ``seq``.
* Claims: ``UPDATE … WHERE id = (SELECT id … ORDER BY seq LIMIT 1 FOR UPDATE SKIP LOCKED)``,
  so claimers on many replicas never wait for, nor take, the same row. Lease times are the
  database's clock (``now()``, the transaction's start), so replicas' clocks need not agree.
* Idempotency: ``UNIQUE (owner, idempotency_key)`` and ``INSERT … ON CONFLICT DO NOTHING``:
  concurrent submits of one key through any replicas make exactly one job. The queue bound
  (``max_queued``) is counted before the insert: with several replicas it may be passed by
  as many submits as arrive at the same instant.
* Migrations as the SQLite store's: append-only, one transaction each, under an advisory lock
  (replicas starting together migrate once); a database of a newer schema is refused.
* Down: a statement that cannot get a connection within ``POOL_TIMEOUT`` s, or whose
  connection breaks, raises StoreUnavailable (the routes answer 503); the pool checks a
  connection before lending it and reconnects once the server is back.
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import psycopg
from psycopg.conninfo import conninfo_to_dict
from psycopg.rows import dict_row
from psycopg_pool import ConnectionPool, PoolTimeout

from service.work.jobs.records import (
    ACTIVE,
    COLUMNS,
    LEASE,
    QUEUED_PROGRESS,
    REQUEUED_PROGRESS,
    Job,
    QueueFull,
    Status,
    StoreError,
    StoreUnavailable,
    canonical,
    crashed_error,
    dumps,
    job_of,
    now,
    replay,
    request_hash,
)

log = logging.getLogger("service.work.jobs")

URL_SETTING = "AUVPLAN_DATABASE_URL"
#: Seconds to wait for a pooled connection before StoreUnavailable (well under a request's).
POOL_TIMEOUT = 5.0
#: Seconds a new connection may take; a statement's limit (ms) on the server.
CONNECT_TIMEOUT = 3
STATEMENT_TIMEOUT_MS = 10_000
_LOCK_ID = 0x61757670  # "auvp": the advisory lock migrations hold

MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # 0 -> 1: jobs, as the SQLite store's version 4
    (
        """
        CREATE TABLE jobs (
            seq bigint GENERATED ALWAYS AS IDENTITY UNIQUE,
            id text PRIMARY KEY,
            owner text NOT NULL DEFAULT '',
            status text NOT NULL
                CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
            request text NOT NULL,
            idempotency_key text,
            request_hash text NOT NULL,
            created_at text NOT NULL,
            started_at text,
            finished_at text,
            result text,
            error text,
            progress text,
            attempts integer NOT NULL DEFAULT 0,
            lease_holder text,
            lease_until timestamptz,
            UNIQUE (owner, idempotency_key)
        )
        """,
        "CREATE INDEX jobs_queue ON jobs (seq) WHERE status = 'queued'",
        "CREATE INDEX jobs_lease ON jobs (lease_until) WHERE status = 'running'",
        "CREATE INDEX jobs_owner ON jobs (owner, created_at)",
    ),
    # 1 -> 2: the API keys' token buckets (service.work.jobs.pg_rates)
    (
        """
        CREATE TABLE rate_buckets (
            key_id text PRIMARY KEY,
            tokens double precision NOT NULL,
            stamp timestamptz NOT NULL,
            taken boolean NOT NULL
        )
        """,
    ),
    # 2 -> 3: ICS models, their status, report and weights (service.work.pg_models)
    (
        """
        CREATE TABLE ics_models (
            id text PRIMARY KEY,
            owner text NOT NULL DEFAULT '',
            status text NOT NULL CHECK (status IN ('training', 'ready', 'failed')),
            created_at text NOT NULL,
            finished_at text,
            error text,
            request text NOT NULL,
            report text,
            weights bytea,
            lease_until timestamptz
        )
        """,
        "CREATE INDEX ics_models_owner ON ics_models (owner, created_at)",
    ),
    # 3 -> 4: the last plan of each replanning session (service.work.session_store)
    (
        """
        CREATE TABLE replan_sessions (
            id text PRIMARY KEY,
            owner text NOT NULL,
            seq integer NOT NULL,
            record text NOT NULL,
            updated_at timestamptz NOT NULL DEFAULT now()
        )
        """,
        "CREATE INDEX replan_sessions_age ON replan_sessions (updated_at)",
    ),
    # 4 -> 5: uploaded forecasts, their records and files (service.forecasts.pg_datasets)
    (
        """
        CREATE TABLE datasets (
            id text PRIMARY KEY,
            owner text NOT NULL,
            created_at text NOT NULL,
            record text NOT NULL,
            body bytea NOT NULL
        )
        """,
        "CREATE INDEX datasets_owner ON datasets (owner, created_at)",
    ),
)
SCHEMA_VERSION = len(MIGRATIONS)

_INSERT = (
    "INSERT INTO jobs (id, owner, status, request, idempotency_key, request_hash, created_at, "
    "progress) VALUES (%s, %s, 'queued', %s, %s, %s, %s, %s)"
)
_FREE = "lease_holder = NULL, lease_until = NULL"
_UNAVAILABLE = (psycopg.OperationalError, PoolTimeout)


def describe(url: str) -> str:
    """The URL's host, port and database, for messages (never its password)."""
    try:
        parts = conninfo_to_dict(url)
    except psycopg.ProgrammingError:
        return "?"
    host = parts.get("host") or "localhost"
    return f"{host}:{parts.get('port') or 5432}/{parts.get('dbname') or parts.get('user') or ''}"


def check_url(url: str, wait: float = 0.0) -> None:
    """StoreError naming the setting when ``url`` is not a PostgreSQL URL that connects
    (within ``wait`` s: a database starting beside the service is waited for)."""
    if not url.startswith(("postgresql://", "postgres://")):
        raise StoreError(f"{URL_SETTING}: expected a postgresql:// URL, got {url.split(':')[0]!r}")
    try:
        parts = conninfo_to_dict(url)
    except psycopg.ProgrammingError as exc:
        reason = " ".join(str(exc).split())
        raise StoreError(f"{URL_SETTING}: not a valid URL: {reason}") from None
    ports = str(parts.get("port") or "5432").split(",")
    if not all(p.isdigit() and 0 < int(p) < 65536 for p in ports):
        raise StoreError(f"{URL_SETTING}: not a valid URL: port {parts['port']!r} is not a port")
    deadline = time.monotonic() + wait
    while True:
        try:
            psycopg.connect(url, connect_timeout=CONNECT_TIMEOUT).close()
            return
        except psycopg.OperationalError as exc:
            if time.monotonic() >= deadline:
                reason = " ".join(str(exc).split())
                raise StoreError(
                    f"{URL_SETTING}: cannot connect to {describe(url)}: {reason}"
                ) from None
            log.info("waiting for the database at %s: %s", describe(url), exc)
            time.sleep(1.0)
        except psycopg.Error as exc:
            reason = " ".join(str(exc).split())
            raise StoreError(
                f"{URL_SETTING}: cannot connect to {describe(url)}: {reason}"
            ) from None


def migrate(pool: ConnectionPool[Any], target: int = SCHEMA_VERSION) -> int:
    """Bring the schema to ``target``, one transaction per step; the version reached."""
    while True:
        with pool.connection() as conn, conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_LOCK_ID,))
            conn.execute(
                "CREATE TABLE IF NOT EXISTS auvplan_schema (only_row boolean PRIMARY KEY "
                "DEFAULT true CHECK (only_row), version integer NOT NULL)"
            )
            row = conn.execute("SELECT version FROM auvplan_schema").fetchone()
            version = 0 if row is None else int(row["version"])
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"the job store has schema version {version}; this service knows up to "
                    f"{SCHEMA_VERSION}"
                )
            if version >= target:
                return version
            for statement in MIGRATIONS[version]:
                conn.execute(statement)
            conn.execute(
                "INSERT INTO auvplan_schema (version) VALUES (%s) ON CONFLICT (only_row) "
                "DO UPDATE SET version = EXCLUDED.version",
                (version + 1,),
            )


def open_pool(url: str, size: int = 8, wait: float = 0.0) -> ConnectionPool[Any]:
    """A checked pool of up to ``size`` connections (autocommit: transactions are explicit),
    once the database answers (within ``wait`` s)."""
    check_url(url, wait)
    pool: ConnectionPool[Any] = ConnectionPool(
        url,
        min_size=1,
        max_size=size,
        open=False,
        timeout=POOL_TIMEOUT,
        check=ConnectionPool.check_connection,
        # a connection attempt backs off (1, 2, 4 s...) only this long, then the next request
        # starts afresh: a server back after an hour is used within seconds
        reconnect_timeout=POOL_TIMEOUT,
        name="auvplan-store",
        kwargs={
            "autocommit": True,
            "row_factory": dict_row,
            "connect_timeout": CONNECT_TIMEOUT,
            "options": f"-c statement_timeout={STATEMENT_TIMEOUT_MS}",
        },
    )
    try:
        pool.open(wait=True, timeout=POOL_TIMEOUT * 2)
    except PoolTimeout:
        pool.close()
        raise StoreError(f"{URL_SETTING}: cannot connect to {describe(url)}") from None
    return pool


class PgJobStore:
    """Jobs in PostgreSQL; see the module docstring."""

    def __init__(
        self, url: str, pool: ConnectionPool[Any] | None = None, wait: float = 0.0
    ) -> None:
        self.url = url
        self.progress_target = url
        self._pool = pool if pool is not None else open_pool(url, wait=wait)
        self._own_pool = pool is None
        try:
            migrate(self._pool)
        except BaseException:
            self.close()
            raise

    @property
    def pool(self) -> ConnectionPool[Any]:
        """The store's connections (shared with the rate buckets and the models)."""
        return self._pool

    def close(self) -> None:
        if self._own_pool:
            self._pool.close()

    @contextmanager
    def _tx(self) -> Iterator[psycopg.Connection[Any]]:
        """A transaction: committed when the block ends; StoreUnavailable when down."""
        try:
            with self._pool.connection() as conn, conn.transaction():
                yield conn
        except _UNAVAILABLE as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise StoreUnavailable(f"the job store ({describe(self.url)}): {reason}") from exc

    @staticmethod
    def _get(conn: psycopg.Connection[Any], job_id: str, owner: str | None = None) -> Job | None:
        row = conn.execute(f"SELECT {COLUMNS} FROM jobs WHERE id = %s", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return job_of(row)

    @staticmethod
    def _by_key(conn: psycopg.Connection[Any], owner: str, key: str) -> Job | None:
        row = conn.execute(
            f"SELECT {COLUMNS} FROM jobs WHERE owner = %s AND idempotency_key = %s", (owner, key)
        ).fetchone()
        return None if row is None else job_of(row)

    @staticmethod
    def _queued(conn: psycopg.Connection[Any]) -> int:
        row = conn.execute("SELECT count(*) AS n FROM jobs WHERE status = 'queued'").fetchone()
        return int(row["n"]) if row else 0

    # -- submitting and reading

    def submit(
        self,
        request: dict[str, Any],
        key: str | None = None,
        max_queued: int | None = None,
        owner: str = "",
    ) -> tuple[Job, bool]:
        digest = request_hash(request)
        with self._tx() as conn:
            if key is not None and (found := self._by_key(conn, owner, key)) is not None:
                return replay(found, key, digest), False
            if max_queued is not None and (queued := self._queued(conn)) >= max_queued:
                raise QueueFull(queued)
            job_id = uuid.uuid4().hex
            cur = conn.execute(
                _INSERT + " ON CONFLICT (owner, idempotency_key) DO NOTHING RETURNING id",
                (job_id, owner, canonical(request), key, digest, now(), dumps(QUEUED_PROGRESS)),
            )
            if cur.fetchone() is None and key is not None:
                # another replica inserted this key first: the constraint decided
                found = self._by_key(conn, owner, key)
                if found is not None:
                    return replay(found, key, digest), False
            job = self._get(conn, job_id)
        if job is None:
            raise StoreError(f"job {job_id} vanished after its insert")
        return job, True

    def submit_many(
        self, requests: list[dict[str, Any]], max_queued: int | None = None, owner: str = ""
    ) -> list[Job]:
        with self._tx() as conn:
            if max_queued is not None:
                queued = self._queued(conn)
                if queued + len(requests) > max_queued:
                    raise QueueFull(queued)
            ids = [uuid.uuid4().hex for _ in requests]
            with conn.cursor() as cur:
                cur.executemany(
                    _INSERT,
                    [
                        (
                            i,
                            owner,
                            canonical(r),
                            None,
                            request_hash(r),
                            now(),
                            dumps(QUEUED_PROGRESS),
                        )
                        for i, r in zip(ids, requests, strict=True)
                    ],
                )
            jobs = [self._get(conn, job_id) for job_id in ids]
        return [job for job in jobs if job is not None]

    def get(self, job_id: str, owner: str | None = None) -> Job | None:
        with self._tx() as conn:
            return self._get(conn, job_id, owner)

    def page(self, limit: int = 20, offset: int = 0, owner: str = "") -> tuple[list[Job], int]:
        with self._tx() as conn:
            rows = conn.execute(
                f"SELECT {COLUMNS} FROM jobs WHERE owner = %s "
                "ORDER BY created_at DESC, seq DESC LIMIT %s OFFSET %s",
                (owner, limit, offset),
            ).fetchall()
            total = conn.execute(
                "SELECT count(*) AS n FROM jobs WHERE owner = %s", (owner,)
            ).fetchone()
        return [job_of(r) for r in rows], int(total["n"]) if total else 0

    def count(self, status: Status) -> int:
        with self._tx() as conn:
            row = conn.execute(
                "SELECT count(*) AS n FROM jobs WHERE status = %s", (status,)
            ).fetchone()
        return int(row["n"]) if row else 0

    def queue_position(self, job: Job) -> int:
        with self._tx() as conn:
            row = conn.execute(
                "SELECT count(*) AS n FROM jobs WHERE status = 'queued' AND seq < "
                "(SELECT seq FROM jobs WHERE id = %s)",
                (job.id,),
            ).fetchone()
        return int(row["n"]) if row else 0

    # -- the runner's side

    def claim(
        self, time_limit: float | None = None, holder: str = "", lease: float = LEASE
    ) -> Job | None:
        started = now()
        progress = {"phase": "solving", "since": started, "time_limit": time_limit}
        with self._tx() as conn:
            row = conn.execute(
                "UPDATE jobs SET status = 'running', started_at = %s, progress = %s, "
                "attempts = attempts + 1, lease_holder = %s, "
                "lease_until = now() + make_interval(secs => %s) "
                "WHERE id = (SELECT id FROM jobs WHERE status = 'queued' ORDER BY seq "
                f"LIMIT 1 FOR UPDATE SKIP LOCKED) RETURNING {COLUMNS}",
                (started, dumps(progress), holder, lease),
            ).fetchone()
        return None if row is None else job_of(row)

    def renew(self, holder: str, job_ids: list[str], lease: float = LEASE) -> set[str]:
        if not job_ids:
            return set()
        with self._tx() as conn:
            rows = conn.execute(
                "UPDATE jobs SET lease_until = now() + make_interval(secs => %s) "
                "WHERE status = 'running' AND lease_holder = %s AND id = ANY(%s) RETURNING id",
                (lease, holder, job_ids),
            ).fetchall()
        return {row["id"] for row in rows}

    def finish(self, job_id: str, result: dict[str, Any], holder: str | None = None) -> bool:
        return self._end(job_id, "done", holder, result=result)

    def fail(self, job_id: str, error: dict[str, Any], holder: str | None = None) -> bool:
        return self._end(job_id, "failed", holder, error=error)

    def _end(
        self,
        job_id: str,
        status: Status,
        holder: str | None,
        result: dict[str, Any] | None = None,
        error: dict[str, Any] | None = None,
    ) -> bool:
        with self._tx() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = %s, finished_at = %s, result = %s, error = %s, "
                f"progress = %s, {_FREE} WHERE id = %s AND status = 'running' "
                "AND (%s::text IS NULL OR lease_holder = %s)",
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
        with self._tx() as conn:
            cur = conn.execute(
                "UPDATE jobs SET status = 'queued', started_at = NULL, progress = %s, "
                f"attempts = attempts - %s, {_FREE} WHERE id = %s AND status = 'running' "
                "AND (%s::text IS NULL OR lease_holder = %s)",
                (dumps(REQUEUED_PROGRESS), 0 if count_attempt else 1, job_id, holder, holder),
            )
            return cur.rowcount == 1

    def cancel(self, job_id: str, owner: str | None = None) -> tuple[Job | None, Status | None]:
        with self._tx() as conn:
            row = conn.execute(
                f"SELECT {COLUMNS} FROM jobs WHERE id = %s FOR UPDATE", (job_id,)
            ).fetchone()
            job = None if row is None else job_of(row)
            if job is None or (owner is not None and job.owner != owner):
                return None, None
            if job.status not in ACTIVE:
                return job, None
            conn.execute(
                f"UPDATE jobs SET status = 'cancelled', finished_at = %s, progress = %s, {_FREE} "
                "WHERE id = %s",
                (now(), dumps({"phase": "cancelled", "was": job.status}), job_id),
            )
            return self._get(conn, job_id), job.status

    def expire(self, max_attempts: int) -> tuple[int, int]:
        with self._tx() as conn:
            failed = conn.execute(
                "UPDATE jobs SET status = 'failed', finished_at = %s, error = %s, progress = %s, "
                f"{_FREE} WHERE status = 'running' AND lease_until < now() AND attempts >= %s",
                (
                    now(),
                    dumps(crashed_error(max_attempts)),
                    dumps({"phase": "failed"}),
                    max_attempts,
                ),
            ).rowcount
            requeued = conn.execute(
                f"UPDATE jobs SET status = 'queued', started_at = NULL, progress = %s, {_FREE} "
                "WHERE status = 'running' AND lease_until < now()",
                (dumps(REQUEUED_PROGRESS),),
            ).rowcount
        return int(requeued), int(failed)

    def recover(self, max_attempts: int) -> tuple[int, int]:
        """Other replicas may be running jobs: only those whose lease has passed."""
        return self.expire(max_attempts)
