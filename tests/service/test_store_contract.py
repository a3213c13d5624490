"""One contract, two job stores: every test here runs on the SQLite store and on the
PostgreSQL store (a throw-away cluster; skipped where PostgreSQL is not installed)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from service.work.jobs.records import (
    IdempotencyConflict,
    QueueFull,
    Store,
    StoreError,
)
from service.work.jobs.store import JobStore

Factory = Callable[[], Store]


@pytest.fixture(params=["sqlite", "postgresql"])
def new_store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Factory]:
    """Makes stores on one location (a file, a database): each its own connection(s)."""
    made: list[Store] = []
    if request.param == "sqlite":

        def make() -> Store:
            made.append(JobStore(tmp_path))
            return made[-1]
    else:
        from service.work.jobs.pg_store import PgJobStore

        url: str = request.getfixturevalue("pg_url")

        def make() -> Store:
            made.append(PgJobStore(url))
            return made[-1]

    yield make
    for store in made:
        store.close()


def run_together(n: int, work: Callable[[int], Any]) -> list[Any]:
    """``work(i)`` for i < n in n threads released at once; their results in order."""
    barrier = threading.Barrier(n)
    out: list[Any] = [None] * n
    errors: list[BaseException] = []

    def one(i: int) -> None:
        barrier.wait()
        try:
            out[i] = work(i)
        except BaseException as exc:  # re-raised below, in the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return out


def test_submit_replay_conflict_and_bound(new_store: Factory) -> None:
    store = new_store()
    a, created = store.submit({"n": 1}, "k1")
    assert created and a.status == "queued" and a.attempts == 0 and a.request == {"n": 1}
    b, created = store.submit({"n": 1}, "k1")
    assert not created and b.id == a.id
    with pytest.raises(IdempotencyConflict):
        store.submit({"n": 2}, "k1")
    other, created = store.submit({"n": 2}, "k1", owner="alpha")  # keys are per owner
    assert created and other.id != a.id and other.owner == "alpha"
    with pytest.raises(QueueFull):
        store.submit({"n": 3}, max_queued=2)
    assert store.submit({"n": 1}, "k1", max_queued=2)[0].id == a.id  # a replay, even full
    with pytest.raises(QueueFull):
        store.submit_many([{"n": 4}], max_queued=2)
    assert store.count("queued") == 2  # nothing of the refused batch
    many = store.submit_many([{"n": 5}, {"n": 6}], owner="alpha")
    assert [j.request for j in many] == [{"n": 5}, {"n": 6}]
    page, total = store.page(limit=2, owner="alpha")
    assert total == 3 and [j.id for j in page] == [many[1].id, many[0].id]
    assert store.get(a.id, owner="alpha") is None and store.get(a.id, owner="") == a
    assert store.queue_position(a) == 0 and store.queue_position(many[1]) == 3


def test_lifecycle_from_another_connection(new_store: Factory) -> None:
    """What one replica writes, another reads; a cancel discards a late result."""
    one, two = new_store(), new_store()
    first, _ = one.submit({"n": 1})
    second, _ = one.submit({"n": 2})
    job = two.claim(time_limit=5, holder="r2")
    assert job is not None and job.id == first.id and job.status == "running"
    assert job.attempts == 1 and job.progress is not None and job.progress["time_limit"] == 5
    assert not one.finish(first.id, {"x": 1}, holder="r1")  # not r1's
    assert two.finish(first.id, {"x": 1}, holder="r2")
    done = one.get(first.id)
    assert done is not None and done.status == "done" and done.result == {"x": 1}
    assert not two.finish(first.id, {"x": 2}, holder="r2")  # never ends twice
    running = one.claim(holder="r1")
    assert running is not None and running.id == second.id
    cancelled, before = two.cancel(second.id)
    assert before == "running" and cancelled is not None and cancelled.status == "cancelled"
    assert one.renew("r1", [second.id]) == set()  # its runner learns it at the next renewal
    assert not one.finish(second.id, {"x": 3}, holder="r1")
    assert two.cancel(second.id) == (cancelled, None)
    assert two.cancel(first.id)[1] is None and two.cancel("nope") == (None, None)
    assert one.claim() is None


def test_requeue_keeps_the_place_and_counts_as_asked(new_store: Factory) -> None:
    store = new_store()
    jobs = [store.submit({"n": i})[0] for i in range(3)]
    job = store.claim(holder="r")
    assert job is not None and job.id == jobs[0].id
    assert store.requeue(job.id, count_attempt=False, holder="r")
    again = store.claim(holder="r")
    assert again is not None and again.id == jobs[0].id and again.attempts == 1
    assert not store.requeue(job.id, holder="someone else")
    assert store.requeue(job.id, holder="r")
    third = store.claim(holder="r")
    assert third is not None and third.id == jobs[0].id and third.attempts == 2


def test_two_claimers_never_take_the_same_job(new_store: Factory) -> None:
    stores = [new_store() for _ in range(4)]
    ids = {j.id for j in stores[0].submit_many([{"n": i} for i in range(40)])}

    def drain(i: int) -> list[str]:
        taken = []
        while (job := stores[i % 4].claim(holder=f"r{i}")) is not None:
            taken.append(job.id)
        return taken

    taken = run_together(8, drain)
    everything = [job_id for ids_of_one in taken for job_id in ids_of_one]
    assert sorted(everything) == sorted(ids)  # each job once, none left
    assert stores[0].count("running") == 40


def test_concurrent_submits_of_one_key_make_one_job(new_store: Factory) -> None:
    stores = [new_store() for _ in range(4)]
    got = run_together(16, lambda i: stores[i % 4].submit({"n": 3}, "k2")[0].id)
    assert len(set(got)) == 1
    page, total = stores[0].page(limit=100)
    assert total == 1 and page[0].id == got[0]


def test_an_expired_lease_returns_the_job_counted(new_store: Factory) -> None:
    store, other = new_store(), new_store()
    job, _ = store.submit({"n": 1})
    first = store.claim(holder="dead", lease=0.3)
    assert first is not None and first.attempts == 1
    assert other.expire(max_attempts=3) == (0, 0)  # the lease holds yet
    time.sleep(0.5)
    assert other.expire(max_attempts=3) == (1, 0)
    back = other.get(job.id)
    assert back is not None and back.status == "queued" and back.attempts == 1
    second = other.claim(holder="alive", lease=30)
    assert second is not None and second.id == job.id and second.attempts == 2
    assert not store.finish(job.id, {"late": True}, holder="dead")  # the dead one's result
    assert store.renew("dead", [job.id]) == set()
    assert other.renew("alive", [job.id]) == {job.id}
    assert other.finish(job.id, {"x": 1}, holder="alive")

    # a job whose every run loses its lease fails at max_attempts
    doomed, _ = store.submit({"n": 2})
    for attempt in (1, 2):
        claimed = store.claim(holder="dead", lease=0.1)
        assert claimed is not None and claimed.attempts == attempt
        time.sleep(0.2)
        assert store.expire(max_attempts=2) == ((1, 0) if attempt == 1 else (0, 1))
    failed = store.get(doomed.id)
    assert failed is not None and failed.status == "failed" and failed.error is not None
    assert "not retried" in failed.error["detail"]


def test_renewal_keeps_a_lease(new_store: Factory) -> None:
    store = new_store()
    job, _ = store.submit({"n": 1})
    assert store.claim(holder="r", lease=0.4) is not None
    for _ in range(4):
        time.sleep(0.2)
        assert store.renew("r", [job.id], lease=0.4) == {job.id}
        assert store.expire(max_attempts=3) == (0, 0)
    assert store.renew("r", []) == set()


def test_a_newer_schema_is_refused(new_store: Factory, request: pytest.FixtureRequest) -> None:
    store = new_store()
    store.submit({"n": 1})
    if isinstance(store, JobStore):
        store._conn.execute("PRAGMA user_version = 99")
    else:
        with store._pool.connection() as conn:
            conn.execute("UPDATE auvplan_schema SET version = 99")
    with pytest.raises(StoreError, match="schema version 99"):
        new_store()
