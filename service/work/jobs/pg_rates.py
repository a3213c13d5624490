"""The API keys' token buckets in the shared PostgreSQL store: a key's rate is counted over
every replica, so its quota is its quota whatever the number of replicas.

A take is one statement: an ``INSERT … ON CONFLICT DO UPDATE`` that refills the bucket by the
time since its last take (the database's clock), takes a token if there is one and says
whether it did; the row lock serialises the takes of one key across replicas.

The store down: the takes fall back to this replica's own buckets (each replica then counts
alone) for ``PAUSE`` s at a time, so planning goes on and a request never waits for the
database to answer a rate.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import psycopg
from psycopg_pool import ConnectionPool, PoolTimeout

from service.auth import Buckets, LocalBuckets

log = logging.getLogger("service.auth")

#: Seconds to wait for a connection before this request's rate is counted locally.
CONNECT_WAIT = 0.5
#: Seconds the local buckets are used after the store failed to answer.
PAUSE = 5.0

# the bucket refilled since its stamp: tokens (at most burst) before this take
_REFILLED = (
    "least(%(burst)s, b.tokens + %(rate)s * "
    "extract(epoch FROM clock_timestamp() - b.stamp)::double precision)"
)
_TAKE = f"""
INSERT INTO rate_buckets AS b (key_id, tokens, stamp, taken)
VALUES (%(key)s, %(burst)s - 1, clock_timestamp(), true)
ON CONFLICT (key_id) DO UPDATE SET
    tokens = CASE WHEN {_REFILLED} >= 1 THEN {_REFILLED} - 1 ELSE {_REFILLED} END,
    taken = {_REFILLED} >= 1,
    stamp = clock_timestamp()
RETURNING tokens, taken
"""


class SharedBuckets:
    """:class:`service.auth.Buckets` in the shared store (``rate_buckets``)."""

    blocking = True

    def __init__(self, pool: ConnectionPool[Any], fallback: Buckets | None = None) -> None:
        self.pool = pool
        self.fallback = fallback if fallback is not None else LocalBuckets()
        self._local_until = 0.0

    def take(self, key_id: str, rate: float, burst: int) -> float:
        if time.monotonic() < self._local_until:
            return self.fallback.take(key_id, rate, burst)
        try:
            with self.pool.connection(timeout=CONNECT_WAIT) as conn:
                row = conn.execute(_TAKE, {"key": key_id, "rate": rate, "burst": burst}).fetchone()
        except (psycopg.OperationalError, PoolTimeout) as exc:
            log.warning("rate of %s counted by this replica alone for %g s: %s", key_id, PAUSE, exc)
            self._local_until = time.monotonic() + PAUSE
            return self.fallback.take(key_id, rate, burst)
        tokens, taken = float(row["tokens"]), bool(row["taken"])
        return 0.0 if taken else (1 - tokens) / rate
