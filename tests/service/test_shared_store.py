"""Replicas on one PostgreSQL store, over real HTTP: servers these tests start on a
throw-away cluster (skipped where PostgreSQL is not installed). Jobs found and cancelled
through any replica, one job per idempotency key, a replica killed mid-job, the database
stopped and started again, and start-ups refused for a bad database URL."""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.postgres import Postgres
from tests.problems import assert_problem, example
from tests.servers import Server, free_port
from tests.service.test_access import _keys_file, _refused, auth
from tests.service.test_jobs import _outlived, accepted, get, quick, slow, submit, wait
from tests.service.test_jobs import own_server as own_server  # the fixture


def replica(own_server: Any, tmp_path: Path, url: str, name: str, **env: str) -> Server:
    """A server of its own data directory on the shared store at ``url``."""
    server: Server = own_server(tmp_path / name, AUVPLAN_DATABASE_URL=url, **env)
    return server


def test_replicas_share_jobs_and_keys(own_server: Any, tmp_path: Path, pg_url: str) -> None:
    one = replica(own_server, tmp_path, pg_url, "one").start()
    two = replica(own_server, tmp_path, pg_url, "two").start()
    assert httpx.get(one.url + "/health", timeout=10).json()["jobs_store"] == "postgresql"
    job_id = accepted(one.url, quick())
    done = wait(two.url, job_id, timeout=60)  # found, and followed, through the other
    assert done["status"] == "done", done["error"]
    assert done["result"]["status"] == "optimal" and done["attempts"] == 1

    # the same key sent to both replicas at once: one job
    key = uuid.uuid4().hex
    barrier = threading.Barrier(8)
    answers: list[httpx.Response] = []

    def post(url: str) -> None:
        barrier.wait()
        answers.append(submit(url, quick(nodes=33), key))

    threads = [threading.Thread(target=post, args=(s.url,)) for s in (one, two) * 4]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(r.status_code for r in answers) == [200] * 7 + [202], [r.text for r in answers]
    assert len({r.json()["id"] for r in answers}) == 1

    # a queued job cancelled through the other replica never runs
    blocker = accepted(one.url, slow())
    queued = accepted(one.url, quick(nodes=34))
    resp = httpx.delete(f"{two.url}/jobs/{queued}", timeout=30)
    assert resp.status_code == 200 and resp.json()["status"] == "cancelled", resp.text
    # a running job cancelled through the replica that does not run it: stopped at its
    # runner's next lease renewal (the lease is 30 s: within 10 s)
    wait(one.url, blocker, until=("running",), timeout=30)
    resp = httpx.delete(f"{two.url}/jobs/{blocker}", timeout=30)
    assert resp.status_code == 200 and resp.json()["status"] == "cancelled"
    page = httpx.get(one.url + "/jobs", params={"limit": 100}, timeout=10).json()
    assert page["total"] == 4
    assert get(two.url, queued)["started_at"] is None


def test_a_killed_replicas_job_is_finished_by_another(
    own_server: Any, tmp_path: Path, pg_url: str
) -> None:
    lease = "4"
    one = replica(own_server, tmp_path, pg_url, "one", AUVPLAN_JOB_LEASE=lease).start()
    body = quick(nodes=200)
    job_id = accepted(one.url, body)
    wait(one.url, job_id, until=("running",), timeout=30)
    children = one.kill()
    assert not _outlived(children), "worker processes outlived the killed replica"
    killed = time.monotonic()
    two = replica(own_server, tmp_path, pg_url, "two", AUVPLAN_JOB_LEASE=lease).start()
    done = wait(two.url, job_id, timeout=120)
    assert done["status"] == "done", done["error"]
    assert done["result"]["status"] == "optimal"
    assert done["attempts"] == 2  # the killed run counted
    print(f"lease {lease} s: killed to done elsewhere in {time.monotonic() - killed:.1f} s")


def test_database_down_then_back(
    own_server: Any, tmp_path: Path, pg_url: str, postgres: Postgres
) -> None:
    server = replica(own_server, tmp_path, pg_url, "one", AUVPLAN_JOB_LEASE="60").start()
    url = server.url
    running = accepted(url, quick(nodes=400))
    wait(url, running, until=("running",), timeout=30)
    queued = [accepted(url, quick(nodes=40 + i)) for i in range(2)]
    assert httpx.get(url + "/ics/models", timeout=30).status_code == 200  # its connection open
    postgres.stop()
    try:
        t0 = time.monotonic()
        for resp in (
            httpx.get(f"{url}/jobs/{queued[0]}", timeout=30),
            httpx.get(f"{url}/jobs", timeout=30),
            submit(url, quick(nodes=50)),
            httpx.delete(f"{url}/jobs/{queued[1]}", timeout=30),
        ):
            body = assert_problem(resp, 503)
            assert body["type"] == "/problems/store-unavailable", body
            assert "store cannot be reached now" in body["detail"]
            assert int(resp.headers["retry-after"]) >= 1
        assert time.monotonic() - t0 < 4 * 10  # each well within a request's timeout
        plan = httpx.post(url + "/plan", json=example("case1"), timeout=120)
        assert plan.status_code == 200, plan.text  # planning needs no store
        time.sleep(2)
    finally:
        postgres.start()
    back = time.monotonic()
    while httpx.get(f"{url}/jobs/{queued[0]}", timeout=30).status_code == 503:
        assert time.monotonic() - back < 20, "the store was not used again once back"
        time.sleep(0.2)
    print(f"database back: job routes answer again after {time.monotonic() - back:.1f} s")
    models = httpx.get(url + "/ics/models", timeout=30)  # the dropped connection opened again
    assert models.status_code == 200, models.text
    jobs = {job_id: wait(url, job_id, timeout=120) for job_id in [running, *queued]}
    for job_id, job in jobs.items():
        assert job["status"] == "done", (job_id, job["error"])
        assert job["attempts"] == 1, job  # none lost, none run twice
    page = httpx.get(url + "/jobs", params={"limit": 100}, timeout=10).json()
    assert page["total"] == 3


@pytest.mark.parametrize(
    ("url", "says"),
    [
        ("mysql://x@localhost/db", "expected a postgresql:// URL, got 'mysql'"),
        ("postgresql://u@127.0.0.1:notaport/db", "not a valid URL: port 'notaport' is not"),
        ("postgresql://u@h/db?bogus=1", 'not a valid URL: invalid URI query parameter: "bogus"'),
        (None, "AUVPLAN_DATABASE_URL: cannot connect to 127.0.0.1:"),
    ],
)
def test_a_bad_database_url_stops_start_up(tmp_path: Path, url: str | None, says: str) -> None:
    if url is None:  # nothing listens there
        url = f"postgresql://auvplan:secret-pw@127.0.0.1:{free_port()}/jobs"
    out = _refused(tmp_path, {"AUVPLAN_DATABASE_URL": url})
    assert says in out, out
    assert "Traceback" not in out and "secret-pw" not in out, out
    assert sum("start-up refused" in line for line in out.splitlines()) == 1, out


def test_a_keys_rate_over_two_replicas_is_its_rate(
    own_server: Any, tmp_path: Path, pg_url: str
) -> None:
    keys = _keys_file(tmp_path / "keys.txt")
    env = {"AUVPLAN_API_KEYS_FILE": str(keys), "AUVPLAN_RATE_LIMIT": "0.05"}
    burst = 6
    env["AUVPLAN_RATE_BURST"] = str(burst)
    one = replica(own_server, tmp_path, pg_url, "one", **env).start()
    two = replica(own_server, tmp_path, pg_url, "two", **env).start()
    codes = [
        httpx.get((one, two)[i % 2].url + "/jobs", headers=auth("alpha"), timeout=10).status_code
        for i in range(burst + 2)
    ]
    assert codes == [200] * burst + [429, 429], codes  # as one replica would count
    other = httpx.get(two.url + "/jobs", headers=auth("bravo"), timeout=10)
    assert other.status_code == 200  # each key its own bucket


def test_a_model_trained_through_one_replica_is_used_by_the_other(
    own_server: Any, tmp_path: Path, pg_url: str
) -> None:
    from tests.service.test_ics_http import REGION, _plan_body, _scenario, _wait_ready

    one = replica(own_server, tmp_path, pg_url, "one").start()
    two = replica(own_server, tmp_path, pg_url, "two").start()
    body = {"scenario": _scenario(), "goal_region": REGION, "samples": 9}
    resp = httpx.post(one.url + "/ics/models", json=body, timeout=30)
    assert resp.status_code == 202, resp.text
    model_id = resp.json()["id"]
    model = _wait_ready(two.url, model_id)  # followed through the other replica
    assert model["status"] == "ready", model["error"]
    assert model["report"]["samples"] == 9
    listed = httpx.get(two.url + "/ics/models", timeout=10).json()["items"]
    assert [m["id"] for m in listed] == [model_id]
    assert not (tmp_path / "two" / "ics" / f"{model_id}.npz").exists()
    plans = [
        httpx.post(s.url + "/plan", json=_plan_body(model_id, (10.2, 12.8)), timeout=60)
        for s in (two, one)
    ]
    for plan in plans:
        assert plan.status_code == 200, plan.text
        assert plan.json()["solver"]["ics"]["used"] is True
    assert plans[0].json()["trajectory"] == plans[1].json()["trajectory"]  # the same weights
    assert (tmp_path / "two" / "ics" / f"{model_id}.npz").exists()  # the other's copy

    # a training whose replica dies is failed once its lease has passed, by any replica
    resp = httpx.post(one.url + "/ics/models", json={**body, "samples": 400}, timeout=30)
    interrupted = resp.json()["id"]
    assert not _outlived(one.kill())
    from service.work.pg_models import PgModels

    models = PgModels(pg_url)  # as if its lease had passed
    models._run(lambda c: c.execute("UPDATE ics_models SET lease_until = now() - interval '1s'"))
    models.close()
    three = replica(own_server, tmp_path, pg_url, "three").start()
    failed = httpx.get(f"{three.url}/ics/models/{interrupted}", timeout=10).json()
    assert failed["status"] == "failed" and "stopped" in failed["error"]
    assert httpx.delete(f"{two.url}/ics/models/{model_id}", timeout=10).status_code == 204
    assert_problem(httpx.get(f"{three.url}/ics/models/{model_id}", timeout=10), 404)
