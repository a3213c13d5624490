"""Access over real HTTP: API keys, ownership of jobs, batches and ICS models, per-key rate
limits, a restart, and the start-ups that are refused (servers of these tests' own).

Every hostile request's status is recorded and printed (``-s`` shows the table)."""

from __future__ import annotations

import copy
import hashlib
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.auth import Access, AccessConfigError, RateLimited, TokenBucket, parse_keys
from service.work.jobs.store import IdempotencyConflict, JobStore, connect, migrate
from tests.problems import assert_problem, example
from tests.servers import ROOT, Server, free_port

KEYS = {
    "alpha": "alpha-7f3c9e1d-secret-key",
    "bravo": "bravo-2b8a4f6e-secret-key",
    "charlie": "charlie-9d1e5c3a-secret-key",
}
BURST = 40
RATE = 2.0
#: Hostile case -> the status it got (printed at the end of the module).
STATUSES: dict[str, int] = {}


def _keys_file(path: Path) -> Path:
    lines = ["# API keys of the test service: <key-id> <sha256 of the key>", ""]
    lines += [
        f"{kid} {hashlib.sha256(key.encode()).hexdigest()}  # {kid}'s" for kid, key in KEYS.items()
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def auth(kid: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {KEYS[kid]}"}


def record(case: str, resp: httpx.Response) -> httpx.Response:
    STATUSES[case] = resp.status_code
    return resp


def quick(**changes: Any) -> dict[str, Any]:
    body = example("case1")
    body["method"] = "collocation"
    body["options"] = {**body["options"], "nodes": 30, "samples": 51}
    body.update(changes)
    return body


def poll(url: str, kid: str, path: str) -> dict[str, Any]:
    """GET a resource as ``kid``, waiting out the key's rate limit (a poller does that)."""
    while True:
        resp = httpx.get(url + path, headers=auth(kid), timeout=30)
        if resp.status_code != 429:
            assert resp.status_code == 200, resp.text
            body: dict[str, Any] = resp.json()
            return body
        time.sleep(int(resp.headers["retry-after"]))


def wait_job(url: str, kid: str, job_id: str, timeout: float = 120) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        job = poll(url, kid, f"/jobs/{job_id}")
        if job["status"] not in ("queued", "running"):
            return job
        assert time.monotonic() < deadline, f"job {job_id} still {job['status']}"
        time.sleep(0.5)


def keyed_server(tmp: Path, data: Path | None = None, **env: str) -> Server:
    keys = _keys_file(tmp / "keys.txt")
    return Server(
        data or tmp / "data",
        tmp / "uvicorn.log",
        AUVPLAN_API_KEYS_FILE=str(keys),
        AUVPLAN_RATE_LIMIT=str(RATE),
        AUVPLAN_RATE_BURST=str(BURST),
        **env,
    )


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    server = keyed_server(
        tmp_path_factory.mktemp("access"), AUVPLAN_WORKERS="2", AUVPLAN_QUEUE_SIZE="2"
    )
    try:
        yield server.start().url
    finally:
        server.stop()
        if STATUSES:
            width = max(map(len, STATUSES))
            print("\nhostile case".ljust(width + 1), "status")
            for case, status in STATUSES.items():
                print(case.ljust(width), status)


# -- keys


def test_public_endpoints_need_no_key(url: str) -> None:
    for path in ("/health", "/docs", "/openapi.json", "/", "/static/app.js"):
        assert httpx.get(url + path, timeout=10).status_code == 200, path
    assert httpx.get(url + "/static/swagger/swagger-ui.css", timeout=10).status_code == 200
    schema = httpx.get(url + "/openapi.json", timeout=10).json()
    assert schema["components"]["securitySchemes"]["bearerAuth"] == {
        "type": "http",
        "scheme": "bearer",
        "description": "an API key of the service's keys file (AUVPLAN_API_KEYS_FILE)",
    }
    assert "security" not in schema["paths"]["/health"]["get"]
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            if path != "/health":
                assert operation["security"] == [{"bearerAuth": []}], (method, path)
                assert {"401", "429"} <= operation["responses"].keys(), (method, path)


@pytest.mark.parametrize(
    ("case", "headers"),
    [
        ("no Authorization header", {}),
        ("a wrong key", {"Authorization": "Bearer not-a-key-of-this-service"}),
        ("a key's sha256 digest as the key", None),
        ("a right key in another scheme (Basic)", {"Authorization": f"Basic {KEYS['alpha']}"}),
        ("Bearer without a key", {"Authorization": "Bearer"}),
        (
            "a right key with a character changed",
            {"Authorization": f"Bearer {KEYS['alpha'][:-1]}X"},
        ),
    ],
)
def test_without_a_valid_key_401(url: str, case: str, headers: dict[str, str] | None) -> None:
    if headers is None:
        headers = {"Authorization": f"Bearer {hashlib.sha256(KEYS['alpha'].encode()).hexdigest()}"}
    for method, path, body in (
        ("GET", "/jobs", None),
        ("POST", "/plan", quick()),
        ("POST", "/jobs", {"not": "a plan"}),  # 401 before the body is judged: no oracle
        ("GET", "/ics/models", None),
        ("GET", "/examples", None),
        ("DELETE", "/jobs/" + "0" * 32, None),
    ):
        resp = record(
            f"{case}: {method} {path}",
            httpx.request(method, url + path, json=body, headers=headers, timeout=30),
        )
        problem = assert_problem(resp, 401)
        assert problem["title"] == "Unauthorized" and problem["type"] == "/problems/unauthorized"
        assert resp.headers["www-authenticate"].startswith("Bearer")
        for key in KEYS.values():
            assert key not in resp.text


def test_each_key_is_served(url: str) -> None:
    for kid in KEYS:
        resp = httpx.get(url + "/jobs", headers=auth(kid), timeout=10)
        assert resp.status_code == 200, resp.text
    resp = httpx.post(url + "/plan", json=quick(), headers=auth("alpha"), timeout=60)
    assert resp.status_code == 200 and resp.json()["status"] == "optimal", resp.text[:300]


# -- ownership


def test_jobs_and_batches_belong_to_their_key(url: str) -> None:
    a = httpx.post(
        url + "/jobs", json=quick(), headers={**auth("alpha"), "Idempotency-Key": "k-1"}, timeout=30
    )
    assert a.status_code == 202, a.text
    a_id = a.json()["id"]
    # the same Idempotency-Key under another API key is another key: a new job, not a 422
    b = httpx.post(
        url + "/jobs",
        json=quick(horizon=21.0),
        headers={**auth("bravo"), "Idempotency-Key": "k-1"},
        timeout=30,
    )
    assert b.status_code == 202, b.text
    b_id = b.json()["id"]
    assert b_id != a_id
    replay = httpx.post(
        url + "/jobs", json=quick(), headers={**auth("alpha"), "Idempotency-Key": "k-1"}, timeout=30
    )
    assert replay.status_code == 200 and replay.json()["id"] == a_id
    batch = httpx.post(
        url + "/batch",
        json={"requests": [quick(), quick(horizon=22.0)]},
        headers=auth("bravo"),
        timeout=30,
    )
    assert batch.status_code == 202, batch.text
    batch_ids = [job["id"] for job in batch.json()["jobs"]]

    for kid, job_id, owner in [("bravo", a_id, "alpha")] + [
        ("alpha", i, "bravo") for i in (b_id, *batch_ids)
    ]:
        for method, suffix in (("GET", ""), ("GET", "/plot"), ("DELETE", "")):
            resp = record(
                f"{kid} {method} /jobs/{{{owner}'s job}}{suffix}",
                httpx.request(
                    method, f"{url}/jobs/{job_id}{suffix}", headers=auth(kid), timeout=30
                ),
            )
            problem = assert_problem(resp, 404)
            assert problem["detail"] == f"no job with id {job_id!r}"  # as for an unknown id
    unknown = httpx.get(f"{url}/jobs/{'f' * 32}", headers=auth("alpha"), timeout=10)
    assert assert_problem(unknown, 404)["type"] == "/problems/no-such-job"

    # nothing was cancelled by the other key: every job runs to its end
    assert wait_job(url, "alpha", a_id)["status"] == "done"
    for job_id in (b_id, *batch_ids):
        assert wait_job(url, "bravo", job_id)["status"] == "done"
    pages = {
        kid: httpx.get(url + "/jobs", headers=auth(kid), timeout=10).json()
        for kid in ("alpha", "bravo", "charlie")
    }
    alpha_ids = {job["id"] for job in pages["alpha"]["items"]}
    bravo_ids = {job["id"] for job in pages["bravo"]["items"]}
    assert a_id in alpha_ids and not alpha_ids & {b_id, *batch_ids}
    assert {b_id, *batch_ids} == bravo_ids and a_id not in bravo_ids
    assert pages["bravo"]["total"] == 3 and pages["charlie"] == {
        "items": [],
        "total": 0,
        "limit": 20,
        "offset": 0,
    }
    own = httpx.get(f"{url}/jobs/{a_id}/plot?format=svg", headers=auth("alpha"), timeout=60)
    assert own.status_code == 200 and own.headers["content-type"].startswith("image/svg")


def test_ics_models_belong_to_their_key(url: str) -> None:
    scenario = {k: example("ics")[k] for k in ("start", "horizon", "obstacles")}
    body = {
        "scenario": scenario,
        "goal_region": {"x": [9.5, 10.5], "y": [12.5, 13.5]},
        "samples": 9,
    }
    resp = httpx.post(url + "/ics/models", json=body, headers=auth("alpha"), timeout=30)
    assert resp.status_code == 202, resp.text
    model_id = resp.json()["id"]
    deadline = time.monotonic() + 240
    while (model := poll(url, "alpha", f"/ics/models/{model_id}"))["status"] == "training":
        assert time.monotonic() < deadline, "the model is still training"
        time.sleep(0.5)
    assert model["status"] == "ready", model["error"]

    for method in ("GET", "DELETE"):
        resp = record(
            f"bravo {method} /ics/models/{{alpha's model}}",
            httpx.request(
                method, f"{url}/ics/models/{model_id}", headers=auth("bravo"), timeout=10
            ),
        )
        assert assert_problem(resp, 404)["detail"] == f"no ICS model with id {model_id!r}"
    assert httpx.get(url + "/ics/models", headers=auth("bravo"), timeout=10).json() == {"items": []}
    listed = httpx.get(url + "/ics/models", headers=auth("alpha"), timeout=10).json()["items"]
    assert [m["id"] for m in listed] == [model_id]

    plan = copy.deepcopy(example("ics"))
    plan.update(goal={"x": 10.2, "y": 12.8}, method="ics")
    plan["options"] = {"samples": 51, "ics_model": model_id}
    for path in ("/plan", "/jobs"):
        resp = record(
            f"bravo POST {path} using alpha's model",
            httpx.post(url + path, json=plan, headers=auth("bravo"), timeout=60),
        )
        problem = assert_problem(resp, 422)
        assert problem["detail"] == f"options.ics_model: no ICS model with id {model_id!r}"
    resp = httpx.post(url + "/plan", json=plan, headers=auth("alpha"), timeout=60)
    assert resp.status_code == 200 and resp.json()["solver"]["ics"]["model"] == model_id
    assert (
        httpx.delete(f"{url}/ics/models/{model_id}", headers=auth("alpha"), timeout=10).status_code
        == 204
    )


# -- rates


def test_a_burst_gets_429_while_the_other_keys_are_served(url: str) -> None:
    answers = []
    with httpx.Client(base_url=url, headers=auth("charlie"), timeout=10) as client:
        t0 = time.monotonic()
        for _ in range(BURST + 60):
            answers.append(client.get("/jobs"))
        elapsed = time.monotonic() - t0
    codes = [r.status_code for r in answers]
    assert set(codes) == {200, 429}, codes
    # the bucket's size, plus at most what refilled while the burst was sent
    assert BURST <= codes.count(200) <= BURST + RATE * elapsed + 1, (codes, elapsed)
    first = codes.index(429)
    limited = record("charlie's burst past its bucket: GET /jobs", answers[first])
    problem = assert_problem(limited, 429)
    assert problem["type"] == "/problems/rate-limited" and KEYS["charlie"] not in limited.text
    retry = int(limited.headers["retry-after"])
    assert retry >= 1
    # admission control is behind the bucket: a plan of charlie's is refused before it is judged
    resp = record(
        "charlie POST /plan while limited",
        httpx.post(url + "/plan", json=quick(), headers=auth("charlie"), timeout=30),
    )
    assert_problem(resp, 429)
    for kid in ("alpha", "bravo"):  # their buckets are their own
        assert httpx.get(url + "/jobs", headers=auth(kid), timeout=10).status_code == 200
    time.sleep(retry)
    assert httpx.get(url + "/jobs", headers=auth("charlie"), timeout=10).status_code == 200


def test_token_bucket() -> None:
    bucket = TokenBucket(rate=2.0, burst=3, now=0.0)
    assert [bucket.take(0.0) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert bucket.take(0.0) == pytest.approx(0.5)  # one token at 2/s: half a second
    assert bucket.take(0.25) == pytest.approx(0.25)
    assert bucket.take(0.5) == 0.0
    assert bucket.take(100.0) == 0.0 and bucket.tokens == pytest.approx(2.0)  # capped at 3

    clock = [0.0]
    access = Access({"a": b"\0" * 32, "b": b"\1" * 32}, rate=1.0, burst=2, clock=lambda: clock[0])
    access.admit("a")
    access.admit("a")
    with pytest.raises(RateLimited, match="over its rate") as info:
        access.admit("a")
    assert info.value.retry_after == 1
    access.admit("b")  # another key, another bucket
    clock[0] = 1.0
    access.admit("a")


# -- the keys file


def test_keys_file_lines() -> None:
    digest = "ab" * 32
    keys = parse_keys(f"# comment\n\n  one {digest}\ntwo {digest.upper()}  # trailing\n", "k")
    assert keys == {"one": bytes.fromhex(digest), "two": bytes.fromhex(digest)}
    for text, line, what in [
        (f"one {digest}\n\nonly-one-field\n", 3, "1 fields"),
        (f"one {digest} extra\n", 1, "3 fields"),
        (f"# c\none {digest[:-1]}\n", 2, "not 64 hex digits"),
        (f"bad/id {digest}\n", 1, "key id"),
        (f"one {digest}\none {digest}\n", 2, "appears twice"),
    ]:
        with pytest.raises(AccessConfigError, match=f"line {line}: .*{what}"):
            parse_keys(text, "k")
    with pytest.raises(AccessConfigError, match="holds no keys"):
        parse_keys("# nothing\n", "k")


# -- restarts and start-ups


def test_a_restart_keeps_ownership(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = keyed_server(tmp_path, data).start()
    try:
        headers = {**auth("alpha"), "Idempotency-Key": "same"}
        a_id = httpx.post(server.url + "/jobs", json=quick(), headers=headers, timeout=30).json()[
            "id"
        ]
        b = httpx.post(
            server.url + "/jobs",
            json=quick(),
            headers={**auth("bravo"), "Idempotency-Key": "same"},
            timeout=30,
        )
        b_id = b.json()["id"]
        assert wait_job(server.url, "alpha", a_id)["status"] == "done"
        assert wait_job(server.url, "bravo", b_id)["status"] == "done"
    finally:
        server.stop()
    server = keyed_server(tmp_path, data).start()
    try:
        url = server.url
        assert (
            httpx.get(f"{url}/jobs/{a_id}", headers=auth("alpha"), timeout=10).json()["status"]
            == "done"
        )
        resp = record(
            "bravo GET /jobs/{alpha's job} after a restart",
            httpx.get(f"{url}/jobs/{a_id}", headers=auth("bravo"), timeout=10),
        )
        assert_problem(resp, 404)
        assert [
            j["id"]
            for j in httpx.get(url + "/jobs", headers=auth("alpha"), timeout=10).json()["items"]
        ] == [a_id]
        assert [
            j["id"]
            for j in httpx.get(url + "/jobs", headers=auth("bravo"), timeout=10).json()["items"]
        ] == [b_id]
        replay = httpx.post(url + "/jobs", json=quick(), headers=headers, timeout=30)
        assert replay.status_code == 200 and replay.json()["id"] == a_id
        conflict = httpx.post(url + "/jobs", json=quick(horizon=21.0), headers=headers, timeout=30)
        assert_problem(conflict, 422)
    finally:
        server.stop()


def test_store_migration_keeps_jobs_as_the_anonymous_owners(tmp_path: Path) -> None:
    conn = connect(tmp_path / "jobs.sqlite3")
    assert migrate(conn, target=2) == 2  # a store written before owners
    for i, key in enumerate(("k", None, "z")):
        conn.execute(
            "INSERT INTO jobs (id, status, request, idempotency_key, request_hash, created_at) "
            "VALUES (?, 'queued', '{}', ?, 'h', '2024-01-01T00:00:00+00:00')",
            (f"old{i}", key),
        )
    conn.close()
    store = JobStore(tmp_path)
    jobs, total = store.page(owner="")
    assert total == 3 and {j.owner for j in jobs} == {""}
    assert store.page(owner="alpha") == ([], 0)
    claimed = store.claim()
    assert claimed is not None and claimed.id == "old0"  # the queue's order survived
    # the same idempotency key is free for another owner, taken for the anonymous one
    job, created = store.submit({}, "k", owner="alpha")
    assert created and job.owner == "alpha"
    with pytest.raises(IdempotencyConflict):  # 'h' is not the hash of {}
        store.submit({}, "k")
    assert store.get("old1", owner="alpha") is None and store.get("old1", owner="") is not None
    assert store.cancel("old1", owner="alpha") == (None, None)
    store.close()


def _refused(tmp_path: Path, env: dict[str, str], args: tuple[str, ...] = ()) -> str:
    """Start a server that must refuse to start: its output (it has exited non-zero)."""
    base = Server(tmp_path / "data", tmp_path / "log").env
    proc = subprocess.run(
        [sys.executable, "-m", "uvicorn", "service.main:app", "--port", str(free_port()), *args],
        cwd=ROOT,
        env={**base, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


def test_start_ups_that_are_refused(tmp_path: Path) -> None:
    secret = "sk-live-0123456789abcdef"
    bad = tmp_path / "bad-keys.txt"
    bad.write_text(f"# keys\nalpha {'ab' * 32}\n{secret}\n")
    out = _refused(tmp_path, {"AUVPLAN_API_KEYS_FILE": str(bad)})
    assert f"AUVPLAN_API_KEYS_FILE ({bad}), line 3: 1 fields" in out
    assert secret not in out  # the line is named, its content (maybe a raw key) is not shown

    out = _refused(tmp_path, {"AUVPLAN_API_KEYS_FILE": str(tmp_path / "missing.txt")})
    assert "AUVPLAN_API_KEYS_FILE: cannot read" in out

    for env, args in (({"AUVPLAN_HOST": "0.0.0.0"}, ()), ({}, ("--host", "0.0.0.0"))):
        out = _refused(tmp_path, env, args)
        assert "refusing to serve without API keys on '0.0.0.0'" in out
        assert "AUVPLAN_API_KEYS_FILE" in out and "AUVPLAN_ALLOW_ANONYMOUS=true" in out

    # said explicitly, an anonymous service starts (bound to loopback here: the setting only)
    server = Server(
        tmp_path / "data",
        tmp_path / "uvicorn.log",
        AUVPLAN_HOST="0.0.0.0",
        AUVPLAN_ALLOW_ANONYMOUS="true",
    ).start()
    try:
        assert httpx.get(server.url + "/jobs", timeout=10).status_code == 200
        assert (
            "securitySchemes"
            not in httpx.get(server.url + "/openapi.json", timeout=10).json()["components"]
        )
    finally:
        server.stop()
