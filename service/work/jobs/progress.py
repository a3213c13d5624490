"""Progress of a running job, written by the worker process that runs it.

The worker opens the job store's SQLite file itself (WAL lets it write while the service
reads) and records the planner's progress reports (phase, IPOPT or Newton iterations so far)
in the job's ``progress`` column, only while the job is ``running``. Progress is best effort:
a write that fails (store busy, file gone) is skipped, never fails the solve.
"""

from __future__ import annotations

import json
import sqlite3
import time
from typing import Any

#: Do not write more often than this (seconds); the last report before the end is kept.
MIN_INTERVAL = 0.2


class StoreProgress:
    """A progress callback for one job: ``progress({"phase": ..., ...})``."""

    def __init__(self, db_path: str, job_id: str) -> None:
        self.db_path = db_path
        self.job_id = job_id
        self._last = 0.0

    def __call__(self, update: dict[str, Any]) -> None:
        now = time.monotonic()
        if now - self._last < MIN_INTERVAL:
            return
        self._last = now
        try:
            conn = sqlite3.connect(self.db_path, timeout=1.0)
            try:
                with conn:
                    conn.execute(
                        "UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running'",
                        (json.dumps(update, allow_nan=False), self.job_id),
                    )
            finally:
                conn.close()
        except (sqlite3.Error, ValueError):
            return


def run_plan_job(payload: dict[str, Any], db_path: str, job_id: str) -> dict[str, Any]:
    """What a worker runs for a job: the plan, reporting its progress to the store."""
    from service.work.fleet import run_request

    return run_request(payload, StoreProgress(db_path, job_id))
