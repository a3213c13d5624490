"""Progress of a running job, written by the worker process that runs it.

The worker opens the job store itself (the SQLite file, whose WAL lets it write while the
service reads; or the PostgreSQL database, one connection for the job) and records the
planner's progress reports (phase, IPOPT or Newton iterations so far) in the job's
``progress`` column, only while the job is ``running``. Progress is best effort: a write
that fails (store busy or down, file gone) is skipped, never fails the solve.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import time
from typing import Any

#: Do not write more often than this (seconds); the last report before the end is kept.
MIN_INTERVAL = 0.2
#: After a failed PostgreSQL write, skip reports for this long (s): a down server must not
#: slow the solve by a connection timeout per report.
PAUSE_AFTER_FAILURE = 10.0


def _is_url(target: str) -> bool:
    return target.startswith(("postgresql://", "postgres://"))


class StoreProgress:
    """A progress callback for one job: ``progress({"phase": ..., ...})``; ``target`` is the
    store's SQLite file or its PostgreSQL URL."""

    def __init__(self, target: str, job_id: str) -> None:
        self.target = target
        self.job_id = job_id
        self._last = 0.0
        self._pg: Any = None  # a psycopg connection, opened at the first report
        self._paused_until = 0.0

    def __call__(self, update: dict[str, Any]) -> None:
        now = time.monotonic()
        if now - self._last < MIN_INTERVAL:
            return
        self._last = now
        try:
            text = json.dumps(update, allow_nan=False)
        except ValueError:
            return
        if _is_url(self.target):
            self._write_pg(text)
        else:
            self._write_sqlite(text)

    def _write_sqlite(self, text: str) -> None:
        try:
            conn = sqlite3.connect(self.target, timeout=1.0)
            try:
                with conn:
                    conn.execute(
                        "UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running'",
                        (text, self.job_id),
                    )
            finally:
                conn.close()
        except sqlite3.Error:
            return

    def _write_pg(self, text: str) -> None:
        import psycopg

        if time.monotonic() < self._paused_until:
            return
        try:
            if self._pg is None or self._pg.closed:
                self._pg = psycopg.connect(self.target, autocommit=True, connect_timeout=2)
            self._pg.execute(
                "UPDATE jobs SET progress = %s WHERE id = %s AND status = 'running'",
                (text, self.job_id),
            )
        except psycopg.Error:
            self.close()
            self._paused_until = time.monotonic() + PAUSE_AFTER_FAILURE

    def close(self) -> None:
        if self._pg is not None:
            with contextlib.suppress(Exception):  # best effort, as every write
                self._pg.close()
            self._pg = None


def run_plan_job(payload: dict[str, Any], target: str, job_id: str) -> dict[str, Any]:
    """What a worker runs for a job: the plan, reporting its progress to the store."""
    from service.work.fleet import run_request

    progress = StoreProgress(target, job_id)
    try:
        return run_request(payload, progress)
    finally:
        progress.close()
