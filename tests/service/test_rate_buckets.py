"""Per-key token buckets: this process's, and the shared store's (counted over every
replica; a throw-away PostgreSQL cluster, skipped where it is not installed)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest

from service.auth import Buckets, LocalBuckets
from tests.postgres import Postgres


@pytest.fixture(params=["local", "postgresql"])
def new_buckets(request: pytest.FixtureRequest) -> Iterator[Callable[[], Buckets]]:
    """Makes bucket sets; the shared ones all see one database, the local one is one set."""
    if request.param == "local":
        local = LocalBuckets()
        yield lambda: local
        return
    from service.work.jobs.pg_rates import SharedBuckets
    from service.work.jobs.pg_store import PgJobStore

    url: str = request.getfixturevalue("pg_url")
    stores: list[PgJobStore] = []

    def make() -> Buckets:
        stores.append(PgJobStore(url))  # its own pool: another replica
        return SharedBuckets(stores[-1].pool)

    yield make
    for store in stores:
        store.close()


def test_a_burst_then_the_rate(new_buckets: Callable[[], Buckets]) -> None:
    one, two = new_buckets(), new_buckets()
    rate, burst = 2.0, 4
    takes = [(one if i % 2 else two).take("alpha", rate, burst) for i in range(burst)]
    assert takes == [0.0] * burst  # the burst, over both
    wait = one.take("alpha", rate, burst)
    assert 0 < wait <= 1 / rate + 1e-3
    assert two.take("alpha", rate, burst) > 0  # the other replica sees the same bucket
    assert one.take("bravo", rate, burst) == 0.0  # each key its own
    time.sleep(1 / rate + 0.05)
    assert two.take("alpha", rate, burst) == 0.0  # refilled at the rate
    assert one.take("alpha", rate, burst) > 0


def test_the_store_down_counts_locally(postgres: Postgres, pg_url: str) -> None:
    from service.work.jobs.pg_rates import SharedBuckets
    from service.work.jobs.pg_store import PgJobStore

    store = PgJobStore(pg_url)
    buckets = SharedBuckets(store.pool)
    try:
        assert buckets.take("alpha", 1.0, 1) == 0.0
        assert buckets.take("alpha", 1.0, 1) > 0
        postgres.stop()
        t0 = time.monotonic()
        assert buckets.take("alpha", 1.0, 1) == 0.0  # the local bucket: full
        assert buckets.take("alpha", 1.0, 1) > 0  # and counting
        assert time.monotonic() - t0 < 2  # no request waits for the database
    finally:
        postgres.start()
        store.close()
