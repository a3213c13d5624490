"""One connection per process to the shared PostgreSQL store, for the small tables that are
not the jobs' (ICS models, uploaded forecasts): opened on first use, in autocommit with rows
as dicts, and again after it breaks; a store that cannot be reached raises StoreUnavailable
naming which part of the store it was (the routes answer 503)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, TypeVar

import psycopg
from psycopg.rows import dict_row

from service.work.jobs.records import StoreUnavailable

T = TypeVar("T")
#: Seconds a new connection may take.
CONNECT_TIMEOUT = 3
Connection = psycopg.Connection[dict[str, Any]]


class PgRows:
    """The rows of one part of the store at ``url`` (``what`` names it in errors)."""

    what = "the store"

    def __init__(self, url: str) -> None:
        self.url = url
        self._lock = threading.Lock()
        self._conn: Connection | None = None

    def _run(self, work: Callable[[Connection], T]) -> T:
        """``work`` on this process's connection, one caller at a time. A connection the
        server dropped while it sat idle (a restart) is opened again once and ``work`` run on
        the new one: autocommit statements on a dead connection never ran."""
        with self._lock:
            for again in (False, True):
                fresh = self._conn is None or self._conn.closed
                try:
                    if self._conn is None or self._conn.closed:
                        self._conn = psycopg.connect(
                            self.url,
                            autocommit=True,
                            row_factory=dict_row,
                            connect_timeout=CONNECT_TIMEOUT,
                        )
                    return work(self._conn)
                except psycopg.OperationalError as exc:
                    dropped = self._conn is not None and self._conn.broken and not fresh
                    if self._conn is not None:
                        self._conn.close()
                    self._conn = None
                    if dropped and not again:
                        continue
                    why = " ".join(str(exc).split())
                    raise StoreUnavailable(f"{self.what}: {why}") from exc
            raise AssertionError("unreachable")

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
