"""Bounded worker memory: the RSS measure, workers retired past the limit without losing a task
(the pool itself, with tasks that hold memory on purpose), and the same over real HTTP."""

from __future__ import annotations

import asyncio
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError

from service.config import Settings
from service.work.recycling import rss_mb
from service.work.workers import WorkerPool
from tests.servers import Server

_HELD: list[bytearray] = []  # memory a task keeps in its worker, as the solver caches do


def _hold(mb: int) -> int:
    """Keep ``mb`` MB (touched) in this worker; return its pid."""
    _HELD.append(bytearray(os.urandom(1)) * (mb * 2**20))
    return os.getpid()


def _pid() -> int:
    return os.getpid()


def _fail_after_holding(mb: int) -> None:
    _hold(mb)
    raise ValueError("the task's own error")


def _mark_warm() -> None:
    os.environ["AUVPLAN_TEST_WARMED"] = "yes"
    marker = os.environ.get("AUVPLAN_TEST_WARM_MARKER")
    if marker:
        Path(marker + ".tmp").write_text(str(os.getpid()))
        os.replace(marker + ".tmp", marker)


def _warmed() -> str | None:
    return os.environ.get("AUVPLAN_TEST_WARMED")


def _vm_rss_mb() -> float:
    """The kernel's own figure (/proc/self/status, kB), independent of statm."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def test_rss_is_the_kernels_figure_and_follows_allocation() -> None:
    assert abs(rss_mb() - _vm_rss_mb()) < 2
    before = rss_mb()
    block = bytearray(os.urandom(1)) * (200 * 2**20)  # 200 MB, every page written
    grown = rss_mb() - before
    assert 190 < grown < 215, grown
    del block


def test_the_setting_reads_the_environment_and_refuses_a_negative_limit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("AUVPLAN_WORKER_MAX_RSS_MB", "512")
    assert Settings().worker_max_rss_mb == 512
    monkeypatch.setenv("AUVPLAN_WORKER_MAX_RSS_MB", "-1")
    with pytest.raises(ValidationError, match="worker_max_rss_mb"):
        Settings()


@pytest.fixture
def pool_of() -> Iterator[Any]:
    pools: list[WorkerPool] = []

    def make(workers: int, max_rss_mb: float, **kw: Any) -> WorkerPool:
        pool = WorkerPool(workers, queue_size=16, retry_after=1, max_rss_mb=max_rss_mb, **kw)
        pools.append(pool)
        return pool

    yield make
    for pool in pools:
        pool.shutdown()


def _until(predicate: Any, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.05)


def _process_count(pool: WorkerPool) -> int:
    return len(pool._executor._processes)  # type: ignore[attr-defined]


def test_without_a_limit_a_worker_is_kept(pool_of: Any) -> None:
    pool = pool_of(1, 0)

    async def run() -> list[int]:
        return [await pool.run(_hold, 50) for _ in range(4)]

    pids = asyncio.run(run())
    assert len(set(pids)) == 1
    memory = pool.memory()
    assert memory["recycled"] == 0 and memory["max_rss_mb"] == 0
    [worker] = memory["workers"]
    assert worker["pid"] == pids[0] and worker["tasks"] == 4
    assert worker["rss_mb"] > 200  # four blocks of 50 MB held


def test_a_worker_past_the_limit_is_replaced_after_delivering(pool_of: Any) -> None:
    pool = pool_of(1, 0)
    baseline = asyncio.run(pool.run(_pid))
    base_rss = pool.memory()["workers"][0]["rss_mb"]
    pool.shutdown()
    pool = pool_of(1, base_rss + 100)  # a limit 100 MB above a fresh worker

    async def run() -> list[int]:
        small = [await pool.run(_hold, 10) for _ in range(3)]  # 30 MB: stays
        big = await pool.run(_hold, 150)  # past the limit: delivered, then the worker retires
        after = await pool.run(_pid)
        return [*small, big, after]

    pids = asyncio.run(run())
    assert baseline not in pids  # (another pool)
    assert len(set(pids[:4])) == 1 and pids[4] != pids[0], pids
    memory = pool.memory()
    assert memory["recycled"] == 1
    assert memory["last_recycled_rss_mb"] > base_rss + 100
    [worker] = memory["workers"]
    assert worker["pid"] == pids[4] and worker["tasks"] == 1
    assert worker["rss_mb"] < base_rss + 50  # the fresh worker does not hold the blocks
    assert _process_count(pool) == 1


def test_concurrent_tasks_all_succeed_while_every_worker_retires(pool_of: Any) -> None:
    """Each task leaves its worker over the limit: every worker retires after every task, with
    tasks queued behind it and running beside it; none fails, the pool stays full."""
    pool = pool_of(2, 1)

    async def run() -> list[Any]:
        plain = [pool.run(_hold, 20) for _ in range(8)]
        limited = [pool.run_limited(60, _hold, 20) for _ in range(4)]
        return await asyncio.gather(*plain, *limited, return_exceptions=True)

    results = asyncio.run(run())
    assert all(isinstance(r, int) for r in results), results
    assert len(set(results)) == 12  # every task ran in a worker of its own
    _until(lambda: pool.memory()["recycled"] == 12)
    _until(lambda: _process_count(pool) == 2)
    assert pool.in_flight == 0


def test_a_failing_task_keeps_its_own_error_when_its_worker_retires(pool_of: Any) -> None:
    pool = pool_of(1, 1)

    async def run() -> tuple[BaseException, int, int]:
        first = await pool.run(_pid)
        with pytest.raises(ValueError, match="the task's own error") as caught:
            await pool.run(_fail_after_holding, 20)
        return caught.value, first, await pool.run(_pid)

    _, first, after = asyncio.run(run())
    assert after != first
    _until(lambda: pool.memory()["recycled"] == 2)


def test_an_idle_replacement_warms_up_first(
    pool_of: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "warmed"
    monkeypatch.setenv("AUVPLAN_TEST_WARM_MARKER", str(marker))  # inherited by the workers
    pool = pool_of(1, 1)
    pool._executor._warm_up = _mark_warm  # (the service's own warm-up is a plan: slow here)
    first = asyncio.run(pool.run(_warmed))  # the first worker is not a replacement
    _until(marker.exists)  # its replacement, idle, warms up
    assert pool.memory()["workers"][0]["pid"] == int(marker.read_text())
    assert (first, asyncio.run(pool.run(_warmed))) == (None, "yes")


def test_a_replacement_warming_up_still_stops_at_shutdown(pool_of: Any) -> None:
    """The shutdown sentinel can reach a replacement while it looks for a waiting task: it
    stops (rather than warming up and waiting for tasks that never come)."""
    pool = pool_of(1, 1)
    pool._executor._warm_up = _mark_warm
    asyncio.run(pool.run(_pid))  # the worker retires: a replacement starts
    done = threading.Event()
    stopper = threading.Thread(target=lambda: (pool.shutdown(), done.set()), daemon=True)
    stopper.start()
    assert done.wait(60), "shutdown hung"


def test_a_replacement_with_a_task_waiting_serves_it_before_warming(pool_of: Any) -> None:
    pool = pool_of(1, 1)
    pool._executor._warm_up = _mark_warm

    async def run() -> list[Any]:
        return list(await asyncio.gather(*(pool.run(_warmed) for _ in range(2))))

    # the second task waits in the queue when the first worker retires: its replacement takes
    # it at once, before any warm-up
    assert asyncio.run(run()) == [None, None]


# -- over real HTTP


def _plan(nodes: int) -> dict[str, Any]:
    return {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 10, "y": 4},
        "horizon": 10.0,
        "obstacles": [{"x": "5 + 0.2*t", "y": "1 + 0.1*t", "clearance": 1.0}],
        "method": "collocation",
        "options": {"nodes": nodes, "samples": 21, "max_starts": 1},
    }


def test_recycling_over_http_fails_no_request(tmp_path: Path) -> None:
    """A 1 MB limit: every plan leaves its worker over it, so each worker retires after one
    plan, with a second request queued behind it. Every request answers 200 and /health
    counts the recycled workers."""
    server = Server(
        tmp_path / "data",
        tmp_path / "uvicorn.log",
        AUVPLAN_WORKER_MAX_RSS_MB="1",
        AUVPLAN_QUEUE_SIZE="4",
    ).start()
    try:
        health = httpx.get(server.url + "/health", timeout=10).json()
        assert health["status"] == "ok"
        assert health["memory"]["max_rss_mb"] == 1 and health["memory"]["recycled"] == 0
        statuses: list[tuple[int, str]] = []

        def post(nodes: int) -> None:
            r = httpx.post(server.url + "/plan", json=_plan(nodes), timeout=120)
            statuses.append((r.status_code, r.json().get("status", r.text[:200])))

        threads = [threading.Thread(target=post, args=(n,)) for n in (20, 24)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        post(20)
        assert statuses == [(200, "optimal")] * 3, statuses

        def recycled() -> int:
            memory = httpx.get(server.url + "/health", timeout=10).json()["memory"]
            return int(memory["recycled"])

        _until(lambda: recycled() == 3)
        memory = httpx.get(server.url + "/health", timeout=10).json()["memory"]
        assert memory["last_recycled_rss_mb"] > 100  # a worker that has planned
        [worker] = memory["workers"]
        assert worker["tasks"] == 0 and worker["rss_mb"] is None  # the fresh replacement
    finally:
        server.stop()


def test_health_reports_the_default_limit_and_each_workers_rss(base_url: str) -> None:
    httpx.post(base_url + "/plan", json=_plan(20), timeout=120).raise_for_status()
    health = httpx.get(base_url + "/health", timeout=10).json()
    assert health["status"] == "ok"
    memory = health["memory"]
    if os.environ.get("AUVPLAN_BASE_URL") is None:
        assert memory["max_rss_mb"] == 1024
    assert len(memory["workers"]) == health["workers"]
    for worker in memory["workers"]:
        assert worker["tasks"] >= 1 and worker["rss_mb"] > 100, worker
