"""docker-compose.yml's two API replicas on their one PostgreSQL store, through the proxy
(scripts/containers/test.sh sets the variables): jobs found by every GET whichever replica
answers, one job for one key sent to both at once, a replica killed (SIGKILL of its
container) while it runs a job and the other finishing it, and PostgreSQL stopped for a while
and started again. Skipped unless the containers and the proxy are named."""

from __future__ import annotations

import os
import threading
import time
import uuid
from typing import Any

import httpx
import pytest

from tests.problems import assert_problem, example
from tests.service.test_container import container, engine, quick, wait_healthy

ENGINE = os.environ.get("AUVPLAN_CONTAINER_ENGINE", "")
PROJECT = os.environ.get("AUVPLAN_COMPOSE_PROJECT", "")
PROXY = os.environ.get("AUVPLAN_PROXY_URL", "")
pytestmark = pytest.mark.skipif(
    not (ENGINE and PROJECT and PROXY and os.environ.get("AUVPLAN_BASE_URL")),
    reason="needs the service in containers behind the proxy (make container-test)",
)
#: What nginx answers while the replica it picked is down (it does not retry the other).
PROXY_DOWN = (502, 503, 504)


def job_through_proxy(job_id: str) -> dict[str, Any] | None:
    """The job as the proxy answers it; None if the replica it picked is down."""
    try:
        resp = httpx.get(f"{PROXY}/jobs/{job_id}", timeout=10)
    except httpx.HTTPError:
        return None
    if resp.status_code in PROXY_DOWN:
        return None
    assert resp.status_code == 200, resp.text
    job: dict[str, Any] = resp.json()
    return job


def done_through_proxy(job_id: str, timeout: float = 300) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        job = job_through_proxy(job_id)
        if job is not None and job["status"] in ("done", "failed", "cancelled"):
            return job
        assert time.monotonic() < deadline, f"job {job_id}: {job}"
        time.sleep(0.5)


def body(nodes: int) -> dict[str, Any]:
    out = quick()
    out["options"] = {**out["options"], "nodes": nodes}
    return out


def test_jobs_through_the_proxy_are_found_by_every_get() -> None:
    ids = []
    for i in range(4):
        resp = httpx.post(f"{PROXY}/jobs", json=body(30 + i), timeout=30)
        assert resp.status_code == 202, resp.text
        ids.append(resp.json()["id"])
    for job_id in ids:  # each GET lands on either replica
        for _ in range(6):
            job = job_through_proxy(job_id)
            assert job is not None and job["id"] == job_id
    for job_id in ids:
        job = done_through_proxy(job_id)
        assert job["status"] == "done", job["error"]
        assert job["result"]["status"] == "optimal" and job["attempts"] == 1


def test_one_key_sent_to_both_replicas_at_once_makes_one_job(base_url: str) -> None:
    key = uuid.uuid4().hex
    urls = [PROXY] * 10 + [base_url] * 2  # the proxy spreads them over both replicas
    barrier = threading.Barrier(len(urls))
    answers: list[httpx.Response] = []

    def post(url: str) -> None:
        barrier.wait()
        headers = {"Idempotency-Key": key}
        answers.append(httpx.post(f"{url}/jobs", json=body(35), headers=headers, timeout=60))

    threads = [threading.Thread(target=post, args=(u,)) for u in urls]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    codes = sorted(r.status_code for r in answers)
    assert codes == [200] * (len(urls) - 1) + [202], [r.text for r in answers]
    assert len({r.json()["id"] for r in answers}) == 1
    assert done_through_proxy(answers[0].json()["id"])["status"] == "done"


def test_a_replica_killed_mid_job_has_its_job_finished_by_the_other(base_url: str) -> None:
    other = container("auvplan-2")
    engine("stop", "-t", "20", other)  # so that the first replica takes the job
    victim = container("auvplan")
    try:
        slow = example("case1")  # both methods on a fine grid, every start fresh: a while
        slow["options"] = {
            **slow["options"],
            "nodes": 800,
            "samples": 51,
            "screening": False,
            "reuse_solutions": False,
            "max_wall_time": 300,  # two runs of it may share the one Dask worker
        }
        resp = httpx.post(f"{base_url}/jobs", json=slow, timeout=30)
        assert resp.status_code == 202, resp.text
        job_id = resp.json()["id"]
        deadline = time.monotonic() + 60
        while httpx.get(f"{base_url}/jobs/{job_id}", timeout=10).json()["status"] != "running":
            assert time.monotonic() < deadline, "the job did not start"
            time.sleep(0.2)
        engine("start", other)
        time.sleep(5)  # the other replica on its way up
        assert httpx.get(f"{base_url}/jobs/{job_id}", timeout=10).json()["status"] == "running"
        engine("kill", "--signal", "KILL", victim)
        killed = time.monotonic()
        job = done_through_proxy(job_id, timeout=900)
        took = time.monotonic() - killed
        assert job["status"] == "done", job["error"]
        assert job["result"]["status"] in ("optimal", "acceptable")
        assert job["attempts"] == 2, job  # the killed run counted
        print(f"replica killed mid-job: done by the other {took:.1f} s later (lease 10 s)")
    finally:
        engine("start", victim)
        wait_healthy(base_url)


def test_the_database_stopped_for_a_while_then_started(base_url: str) -> None:
    db = container("db")
    ids = []
    for i in range(4):
        resp = httpx.post(f"{base_url}/jobs", json=body(40 + i), timeout=30)
        assert resp.status_code == 202, resp.text
        ids.append(resp.json()["id"])
    engine("kill", "--signal", "INT", db)  # PostgreSQL's fast shutdown: it is down
    try:
        t0 = time.monotonic()
        down = httpx.get(f"{base_url}/jobs/{ids[0]}", timeout=30)
        problem = assert_problem(down, 503)
        assert problem["type"] == "/problems/store-unavailable", problem
        assert "store cannot be reached now" in problem["detail"]
        assert time.monotonic() - t0 < 10  # well within the request's timeout
        plan = httpx.post(f"{base_url}/plan", json=body(30), timeout=120)
        assert plan.status_code == 200, plan.text  # planning needs no store
    finally:
        engine("start", db)
    deadline = time.monotonic() + 120
    while httpx.get(f"{base_url}/jobs/{ids[0]}", timeout=30).status_code == 503:
        assert time.monotonic() < deadline, "the store was not used again once back"
        time.sleep(0.5)
    jobs = [done_through_proxy(job_id) for job_id in ids]
    assert [j["status"] for j in jobs] == ["done"] * 4, [j["error"] for j in jobs]
    page = httpx.get(f"{base_url}/jobs", params={"limit": 100}, timeout=10).json()
    assert {j["id"] for j in page["items"]} >= set(ids)  # none lost


def test_a_fleet_session_resumes_on_the_other_replica_through_the_proxy() -> None:
    """A fleet's WS /replan session opened through the proxy, then its connection dropped:
    resumed through the proxy (the record in the one PostgreSQL) until a connection lands on
    the other replica, which answers ``resumed`` with the last answer and plans the next
    update for every vehicle. (A session writes its record beside each answer it sends: a
    resume that comes before the write resumes the answer before, and says so in ``seq``.)"""
    import json

    from websockets.sync.client import connect

    from tests.service.test_fleet_replan_ws import least_distance, plans, swap
    from tests.service.test_replan_ws import state_at

    ws_url = PROXY.replace("http", "ws", 1) + "/replan"
    request = swap()
    request["options"] = {**request["options"], "nodes": 40}
    with connect(ws_url, open_timeout=30, max_size=2**24) as ws:
        ws.send(json.dumps({"type": "start", "request": request, "deadline": 5.0}))
        first = json.loads(ws.recv(timeout=240))
        assert first["type"] == "plan" and first["status"] == "optimal", first
        states = [{"name": n, "state": state_at(p, 2.0)} for n, p in plans(first).items()]
        ws.send(json.dumps({"type": "update", "t": 2.0, "vehicles": states}))
        step = json.loads(ws.recv(timeout=120))
        assert step["seq"] == 1 and step["status"] in ("optimal", "kept"), step["message"]
    for _ in range(12):
        with connect(ws_url, open_timeout=30, max_size=2**24) as ws:
            ws.send(json.dumps({"type": "resume", "session": first["session"]}))
            resumed = json.loads(ws.recv(timeout=240))
            assert resumed["type"] == "resumed" and resumed["seq"] in (0, 1), resumed
            if resumed["server"] == first["server"] or resumed["seq"] == 0:
                time.sleep(0.5)
                continue
            assert resumed["last"]["vehicles"] == step["vehicles"]
            states = [{"name": n, "state": state_at(p, 4.0)} for n, p in plans(step).items()]
            ws.send(json.dumps({"type": "update", "t": 4.0, "vehicles": states}))
            again = json.loads(ws.recv(timeout=120))
            assert again["seq"] == 2 and again["status"] == "optimal", again["message"]
            assert least_distance(again) >= 3.0 * (1 - 1e-6)
            return
    pytest.fail(f"every resume landed on {first['server']}")
