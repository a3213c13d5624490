"""Asynchronous jobs over real HTTP (the suite's server, or servers these tests start), and the
SQLite job store itself."""

from __future__ import annotations

import asyncio
import copy
import os
import signal
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.work.jobs.store import (
    SCHEMA_VERSION,
    IdempotencyConflict,
    JobStore,
    QueueFull,
    StoreError,
    connect,
    migrate,
)
from tests.problems import assert_problem, example
from tests.servers import Server, children_of

FINAL = ("done", "failed", "cancelled")


def quick(nodes: int = 30, **changes: Any) -> dict[str, Any]:
    """Case 1 by collocation on a coarse grid: well under a second once a worker is warm."""
    body = example("case1")
    body["method"] = "collocation"
    body["options"] = {**body["options"], "nodes": nodes, "samples": 51}
    body.update(changes)
    return body


def slow() -> dict[str, Any]:
    """Case 1 by both methods on a fine grid: well over ten seconds (every start on the fine
    grid, none from an earlier solution)."""
    body = example("case1")
    body["options"] = {
        **body["options"],
        "nodes": 800,
        "samples": 51,
        "screening": False,
        "reuse_solutions": False,
    }
    return body


def submit(url: str, body: Any, key: str | None = None) -> httpx.Response:
    headers = {"Idempotency-Key": key} if key else {}
    return httpx.post(url + "/jobs", json=body, headers=headers, timeout=30)


def accepted(url: str, body: Any, key: str | None = None) -> str:
    resp = submit(url, body, key)
    assert resp.status_code == 202, resp.text
    job_id: str = resp.json()["id"]
    return job_id


def get(url: str, job_id: str) -> dict[str, Any]:
    resp = httpx.get(f"{url}/jobs/{job_id}", timeout=30)
    assert resp.status_code == 200, resp.text
    job: dict[str, Any] = resp.json()
    return job


def wait(url: str, job_id: str, timeout: float = 60, until: tuple[str, ...] = FINAL) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        job = get(url, job_id)
        if job["status"] in until:
            return job
        assert time.monotonic() < deadline, f"job {job_id} still {job['status']}"
        time.sleep(0.1)


# -- servers of these tests' own (own data directory and settings; killed at will)


def _outlived(pids: list[int], timeout: float = 20) -> list[int]:
    """Those of ``pids`` still alive after ``timeout`` s (killed then, so none is left)."""
    deadline = time.monotonic() + timeout
    while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    stray = [pid for pid in pids if _alive(pid)]
    for pid in stray:
        os.kill(pid, signal.SIGKILL)
    return stray


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture
def own_server(tmp_path: Path) -> Iterator[Any]:
    """A factory of Servers (started by the test); all stopped at the end."""
    servers: list[Server] = []

    def make(data_dir: Path | None = None, **env: str) -> Server:
        server = Server(data_dir or tmp_path / "data", tmp_path / "uvicorn.log", **env)
        servers.append(server)
        return server

    yield make
    for server in servers:
        server.stop()


# -- on the suite's server


def test_submit_poll_done(base_url: str) -> None:
    body = quick()
    resp = submit(base_url, body)
    assert resp.status_code == 202, resp.text
    created = resp.json()
    assert created["status"] == "queued" and len(created["id"]) == 32
    assert resp.headers["location"] == f"/jobs/{created['id']}"
    job = wait(base_url, created["id"])
    assert job["status"] == "done", job["error"]
    assert job["error"] is None and job["attempts"] == 1
    assert job["created_at"] <= job["started_at"] <= job["finished_at"]
    assert job["finished_at"].endswith("+00:00")
    result = job["result"]
    assert result["status"] == "optimal", result["message"]
    plan = httpx.post(base_url + "/plan", json=body, timeout=120).json()
    assert result.keys() == plan.keys()
    for block in ("trajectory", "controls", "energy"):
        assert result[block].keys() == plan[block].keys()
    assert len(result["trajectory"]["x"]) == body["options"]["samples"]
    assert result["energy"]["objective"] == pytest.approx(plan["energy"]["objective"], rel=1e-6)

    page = httpx.get(base_url + "/jobs", params={"limit": 5}, timeout=10).json()
    assert page["limit"] == 5 and page["offset"] == 0 and page["total"] >= 1
    assert page["items"][0]["id"] == created["id"]  # newest first
    assert "result" not in page["items"][0]
    times = [item["created_at"] for item in page["items"]]
    assert times == sorted(times, reverse=True)
    assert_problem(httpx.get(base_url + "/jobs", params={"limit": 0}, timeout=10), 422)


def test_unknown_job_and_bad_body(base_url: str) -> None:
    for method in ("GET", "DELETE"):
        resp = httpx.request(method, f"{base_url}/jobs/{uuid.uuid4().hex}", timeout=10)
        assert "no job" in assert_problem(resp, 404)["detail"]
    # early 422s, as for /plan: nothing is queued
    bad = quick()
    bad["obstacles"][0]["x"] = "2.1*t + x"
    assert "obstacles[0].x" in assert_problem(submit(base_url, bad), 422)["detail"]
    inside = quick()
    inside["obstacles"][0]["x"] = 0
    inside["obstacles"][0]["y"] = 0
    assert_problem(submit(base_url, inside), 422)


def test_cancel_queued_job_never_runs(base_url: str) -> None:
    workers = httpx.get(base_url + "/health", timeout=10).json()["workers"]
    blockers = [accepted(base_url, quick(nodes=200)) for _ in range(workers)]
    target = accepted(base_url, quick(nodes=31))
    after = accepted(base_url, quick(nodes=32))
    resp = httpx.delete(f"{base_url}/jobs/{target}", timeout=10)
    assert resp.status_code == 200, resp.text
    assert resp.json()["status"] == "cancelled" and resp.json()["progress"]["was"] == "queued"
    for job_id in [*blockers, after]:
        assert wait(base_url, job_id)["status"] == "done"
    job = get(base_url, target)
    assert job["status"] == "cancelled"
    assert job["started_at"] is None and job["attempts"] == 0 and job["result"] is None
    # cancelling again is a no-op; a job that ended cannot be cancelled
    assert httpx.delete(f"{base_url}/jobs/{target}", timeout=10).status_code == 200
    assert_problem(httpx.delete(f"{base_url}/jobs/{after}", timeout=10), 409)


def test_idempotency(base_url: str) -> None:
    key = uuid.uuid4().hex
    body = quick(nodes=33)
    first = submit(base_url, body, key)
    assert first.status_code == 202, first.text
    again = submit(base_url, copy.deepcopy(body), key)
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    assert again.headers["location"] == first.headers["location"]
    other = quick(nodes=34)
    problem = assert_problem(submit(base_url, other, key), 422)
    assert "Idempotency-Key" in problem["detail"]
    assert_problem(submit(base_url, body, "x" * 300), 422)  # the header's own limits

    async def burst(n: int) -> list[httpx.Response]:
        fresh = uuid.uuid4().hex
        async with httpx.AsyncClient(base_url=base_url, timeout=30) as client:
            return list(
                await asyncio.gather(
                    *(
                        client.post(
                            "/jobs", json=quick(nodes=35), headers={"Idempotency-Key": fresh}
                        )
                        for _ in range(n)
                    )
                )
            )

    responses = asyncio.run(burst(8))
    assert sorted(r.status_code for r in responses) == [200] * 7 + [202]
    ids = {r.json()["id"] for r in responses}
    assert len(ids) == 1
    print(f"idempotency: {len(responses)} concurrent submits -> {len(ids)} job")
    for job_id in {first.json()["id"], *ids}:
        assert wait(base_url, job_id)["status"] == "done"


# -- on servers of their own


def test_crash_loses_no_acknowledged_job(own_server: Any) -> None:
    server = own_server().start()
    ids = [accepted(server.url, quick(nodes=30 + i)) for i in range(6)]
    wait(server.url, ids[0], until=("running",), timeout=30)
    before = {job_id: get(server.url, job_id)["status"] for job_id in ids}
    children = server.kill()
    assert "running" in before.values() and "queued" in before.values(), before
    # the pool's processes are killed with their parent
    assert not _outlived(children), "worker processes outlived the killed server"

    server.start()
    after = {job_id: wait(server.url, job_id) for job_id in ids}
    assert set(after) == set(ids)
    for job_id, job in after.items():
        assert job["status"] == "done", (job_id, job["error"])
        assert job["result"]["status"] == "optimal"
    interrupted = [j for j in ids if before[j] == "running"]
    assert all(after[j]["attempts"] == 2 for j in interrupted)
    states = [before[j] for j in ids]
    print(f"crash: {len(ids)} acknowledged {states}; after restart {len(after)} done")
    page = httpx.get(server.url + "/jobs", params={"limit": 100}, timeout=10).json()
    assert page["total"] == len(ids)
    assert "interrupted job(s) queued again" in server.log_path.read_text()


def test_queue_full_time_limit_and_cancel_running(own_server: Any) -> None:
    server = own_server(AUVPLAN_MAX_QUEUED_JOBS="2", AUVPLAN_JOB_TIME_LIMIT="6").start()
    url = server.url
    running = accepted(url, slow())
    wait(url, running, until=("running",), timeout=10)
    key = uuid.uuid4().hex
    queued = [accepted(url, quick(nodes=40), key), accepted(url, quick(nodes=41))]
    busy = submit(url, quick(nodes=42))
    assert_problem(busy, 503)
    assert int(busy.headers["retry-after"]) >= 1
    # a replay is answered even when the queue is full
    assert submit(url, quick(nodes=40), key).json()["id"] == queued[0]

    # the slow job overruns its time limit: failed, its worker replaced, the queue goes on
    job = wait(url, running, timeout=30)
    assert job["status"] == "failed" and job["result"] is None
    assert job["error"]["type"] == "/problems/job-timeout"
    assert "time limit of 6 s" in job["error"]["detail"]
    for job_id in queued:
        assert wait(url, job_id, timeout=30)["status"] == "done"

    # cancelling a running job stops its worker; the next job runs on a fresh one
    victim = accepted(url, slow())
    wait(url, victim, until=("running",), timeout=10)
    t0 = time.monotonic()
    resp = httpx.delete(f"{url}/jobs/{victim}", timeout=30)
    assert resp.status_code == 200 and resp.json()["status"] == "cancelled", resp.text
    nxt = accepted(url, quick(nodes=43))
    assert (done := wait(url, nxt, timeout=30))["status"] == "done", done["error"]
    # it did not wait for the cancelled solve, which alone takes well over ten seconds (the
    # bound leaves room for a fresh worker's start on a loaded machine)
    assert time.monotonic() - t0 < 9
    cancelled = get(url, victim)
    assert cancelled["status"] == "cancelled" and cancelled["result"] is None


def test_graceful_shutdown(own_server: Any, tmp_path: Path) -> None:
    server = own_server(
        AUVPLAN_WORKERS="2", AUVPLAN_JOB_SHUTDOWN_GRACE="15", AUVPLAN_WARM_UP="1"
    ).start()
    # a grace long enough for the short job even on a busy machine, and a long job far
    # longer than the grace (2000 intervals, both methods)
    longest = slow()
    longest["options"]["nodes"] = 2000
    long = accepted(server.url, longest)
    short = accepted(server.url, quick(nodes=30))
    for job_id in (long, short):
        wait(server.url, job_id, until=("running",), timeout=10)
    assert server.proc is not None
    children = children_of(server.proc.pid)
    t0 = time.monotonic()
    server.stop()  # SIGTERM
    assert time.monotonic() - t0 < 15 + 10
    assert not _outlived(children, timeout=5), "stray worker processes"
    store = JobStore(tmp_path / "data")
    # the job that ended within the grace was recorded; the other one is queued again,
    # and that interrupted run does not count against it
    done, requeued = store.get(short), store.get(long)
    assert done is not None and done.status == "done" and done.attempts == 1
    assert requeued is not None and requeued.status == "queued" and requeued.attempts == 0
    assert requeued.started_at is None and requeued.result is None
    store.close()


def test_dask_backend_same_objective(
    own_server: Any, base_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # the cluster's worker processes inherit it
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        server = own_server(AUVPLAN_DASK_SCHEDULER=cluster.scheduler_address).start()
        body = quick(nodes=36)
        remote = wait(server.url, accepted(server.url, body), timeout=60)
        local = wait(base_url, accepted(base_url, body), timeout=60)
        server.stop()
    assert remote["status"] == local["status"] == "done", remote["error"]
    ours, theirs = remote["result"]["energy"], local["result"]["energy"]
    assert ours["objective"] == pytest.approx(theirs["objective"], rel=1e-9)


# -- the store, at the SQLite level


def test_store_migrations(tmp_path: Path) -> None:
    path = tmp_path / "jobs.sqlite3"
    conn = connect(path)
    assert migrate(conn, target=1) == 1  # a store written by the first schema
    conn.execute(
        "INSERT INTO jobs (id, status, request, request_hash, created_at) "
        "VALUES ('old', 'queued', '{}', 'h', '2024-01-01T00:00:00+00:00')"
    )
    conn.close()
    store = JobStore(tmp_path)
    assert store.path == path
    pragmas = {
        name: store._conn.execute(f"PRAGMA {name}").fetchone()[0]
        for name in ("user_version", "journal_mode", "synchronous", "busy_timeout")
    }
    assert pragmas == {
        "user_version": SCHEMA_VERSION,
        "journal_mode": "wal",
        "synchronous": 2,  # FULL
        "busy_timeout": 10_000,
    }
    old = store.get("old")
    assert old is not None and old.status == "queued" and old.attempts == 0
    store.close()
    assert JobStore(tmp_path).get("old") is not None  # reopening migrates nothing twice

    newer = sqlite3.connect(path)
    newer.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    newer.close()
    with pytest.raises(StoreError, match="schema version"):
        JobStore(tmp_path)


def test_store_idempotency_and_lifecycle(tmp_path: Path) -> None:
    store = JobStore(tmp_path)
    a, created = store.submit({"n": 1}, "k1")
    assert created and a.status == "queued"
    b, created = store.submit({"n": 1}, "k1")
    assert not created and b.id == a.id
    with pytest.raises(IdempotencyConflict):
        store.submit({"n": 2}, "k1")
    with pytest.raises(sqlite3.IntegrityError, match="UNIQUE"):
        store._conn.execute(
            "INSERT INTO jobs (id, status, request, idempotency_key, request_hash, created_at) "
            "VALUES ('x', 'queued', '{}', 'k1', 'h', 'now')"
        )

    # concurrent identical submits through separate connections: exactly one job
    stores = [JobStore(tmp_path) for _ in range(4)]
    barrier = threading.Barrier(16)
    got: list[str] = []

    def one(s: JobStore) -> None:
        barrier.wait()
        got.append(s.submit({"n": 3}, "k2")[0].id)

    threads = [threading.Thread(target=one, args=(stores[i % 4],)) for i in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for s in stores:
        s.close()
    assert len(got) == 16 and len(set(got)) == 1
    (count,) = store._conn.execute(
        "SELECT count(*) FROM jobs WHERE idempotency_key = 'k2'"
    ).fetchone()
    assert count == 1

    # a bounded queue; a replay is still answered
    with pytest.raises(QueueFull):
        store.submit({"n": 4}, max_queued=2)
    assert store.submit({"n": 1}, "k1", max_queued=2)[0].id == a.id

    # claim, crash, recover; cancel discards a late result
    job = store.claim()
    assert job is not None and job.id == a.id and job.attempts == 1
    assert store.recover(max_attempts=3) == (1, 0)
    again = store.claim()
    assert again is not None and again.id == a.id and again.attempts == 2
    assert store.recover(max_attempts=2) == (0, 1)
    failed = store.get(a.id)
    assert failed is not None and failed.status == "failed" and failed.error is not None
    assert "not retried" in failed.error["detail"]
    nxt = store.claim()
    assert nxt is not None
    cancelled, before = store.cancel(nxt.id)
    assert before == "running" and cancelled is not None and cancelled.status == "cancelled"
    assert not store.finish(nxt.id, {"status": "optimal"})
    final = store.get(nxt.id)
    assert final is not None and final.result is None and final.status == "cancelled"
    page, total = store.page(limit=10)
    assert total == 2 and [j.id for j in page] == [nxt.id, a.id]
    store.close()


def test_batch_and_job_plot(base_url: str) -> None:
    """POST /batch queues one job per request (all or none); a done job can be drawn."""
    bodies = [quick(), quick(nodes=20)]
    resp = httpx.post(base_url + "/batch", json={"requests": bodies}, timeout=30)
    assert resp.status_code == 202, resp.text
    ids = [j["id"] for j in resp.json()["jobs"]]
    assert len(ids) == 2 and len(set(ids)) == 2
    # not done yet, or done: a job without a plan answers 409, with one a PNG
    done = [wait(base_url, job_id) for job_id in ids]
    assert [d["status"] for d in done] == ["done", "done"]
    assert done[1]["result"]["solver"]["intervals"] >= 20
    png = httpx.get(f"{base_url}/jobs/{ids[0]}/plot", timeout=60)
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    svg = httpx.get(f"{base_url}/jobs/{ids[0]}/plot?format=svg", timeout=60)
    assert svg.status_code == 200 and b"<svg" in svg.content[:2000]
    # a batch with one unplannable request is refused whole, naming it
    bad = quick()
    bad["start"] = {"x": 1, "y": 10}
    before = httpx.get(base_url + "/jobs", timeout=30).json()["total"]
    problem = assert_problem(
        httpx.post(base_url + "/batch", json={"requests": [quick(), bad]}, timeout=30), 422
    )
    assert "requests[1]" in problem["detail"] and "ob1" in problem["detail"]
    assert httpx.get(base_url + "/jobs", timeout=30).json()["total"] == before
    assert_problem(httpx.get(f"{base_url}/jobs/{'0' * 32}/plot", timeout=30), 404)


def test_plot_of_unfinished_job_is_409(base_url: str) -> None:
    job_id = accepted(base_url, slow())
    try:
        assert_problem(httpx.get(f"{base_url}/jobs/{job_id}/plot", timeout=30), 409)
    finally:
        httpx.delete(f"{base_url}/jobs/{job_id}", timeout=30)


def test_progress_while_running(base_url: str) -> None:
    """A running job reports the planner's phase and its IPOPT iterations so far."""
    if httpx.get(f"{base_url}/health", timeout=10).json()["jobs_backend"] != "local":
        pytest.skip(
            "progress is reported by the local backend only (a Dask worker may not "
            "see the job store)"
        )
    body = quick(nodes=400)
    body["method"] = "both"
    job_id = accepted(base_url, body)
    seen: dict[str, Any] = {}
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline:
            job = get(base_url, job_id)
            progress = job.get("progress") or {}
            if job["status"] == "running" and "ipopt_iterations" in progress:
                seen = progress
                break
            if job["status"] in FINAL:
                break
            time.sleep(0.05)
    finally:
        httpx.delete(f"{base_url}/jobs/{job_id}", timeout=30)
    assert seen, "no progress was reported while the job ran"
    assert seen["phase"].startswith("collocation")
    assert seen["ipopt_iterations"] > 0 and 1 <= seen["starts_done"] <= seen["starts"]
