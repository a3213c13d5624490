"""Hardening: configured limits, body size, clean errors for hostile input, overload."""

from __future__ import annotations

import asyncio
import copy
import json
import pickle
import re
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError

from schemas.plan import PlanRequest
from service.config import Settings
from service.inputs.request_bounds import BoundExceeded, check_request_bounds
from service.main import create_app
from tests.conftest import ROOT
from tests.problems import PROBLEM_JSON, assert_problem, example

LEAKS = re.compile(r"Traceback|File \"|\.py\b|site-packages|" + re.escape(str(ROOT)))


def small(**changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 5, "y": 1},
        "horizon": 5.0,
        "method": "collocation",
        "options": {"nodes": 10, "samples": 11, "max_starts": 1},
    }
    options = {**body["options"], **changes.pop("options", {})}
    body.update(changes, options=options)
    return body


# -- limits, in process (no worker is reached: a request over a limit never takes one) -------

LIMITED = Settings(
    max_obstacles=2,
    max_nodes=50,
    max_samples=101,
    max_horizon=100,
    max_expression_length=20,
    warm_up=False,
)


class InProcess:
    """Requests to an app in this process (no server, no lifespan: no workers)."""

    def __init__(self, settings: Settings) -> None:
        self.app = create_app(settings)
        self.app.state.pool = self.app.state.jobs = None  # never reached by these requests

    def post(self, url: str, **kw: Any) -> httpx.Response:
        async def call() -> httpx.Response:
            transport = httpx.ASGITransport(app=self.app, raise_app_exceptions=False)
            async with httpx.AsyncClient(transport=transport, base_url="http://app") as client:
                return await client.post(url, **kw)

        return asyncio.run(call())


@pytest.fixture(scope="module")
def limited() -> InProcess:
    return InProcess(LIMITED)


OBSTACLE = {"x": "3 + 0.1*t", "y": 0, "clearance": 0.5}


@pytest.mark.parametrize("path", ["/plan", "/plot", "/jobs"])
@pytest.mark.parametrize(
    ("changes", "loc", "setting"),
    [
        ({"options": {"nodes": 51}}, "options.nodes", "AUVPLAN_MAX_NODES"),
        ({"options": {"samples": 102}}, "options.samples", "AUVPLAN_MAX_SAMPLES"),
        ({"horizon": 100.5}, "horizon", "AUVPLAN_MAX_HORIZON"),
        ({"horizon": 5e-324}, "horizon", "AUVPLAN_MIN_HORIZON"),
        ({"obstacles": [OBSTACLE] * 3}, "obstacles", "AUVPLAN_MAX_OBSTACLES"),
        (
            {"obstacles": [{**OBSTACLE, "x": "3 + 0.1*t" + " + 0" * 5}]},
            "obstacles[0].x",
            "AUVPLAN_MAX_EXPRESSION_LENGTH",
        ),
        ({"start": {"x": 0, "y": 1.7e308}}, "start.y", "AUVPLAN_MAX_MAGNITUDE"),
        ({"limits": {"X": 1e300}}, "limits.X", "AUVPLAN_MAX_MAGNITUDE"),
    ],
)
def test_a_limit_names_the_field_the_limit_and_the_setting(
    limited: InProcess, path: str, changes: dict[str, Any], loc: str, setting: str
) -> None:
    problem = assert_problem(limited.post(path, json=small(**changes)), 422)
    assert problem["type"] == "/problems/limit-exceeded"
    assert problem["detail"].startswith(f"{loc}: ") and setting in problem["detail"]
    (error,) = problem["errors"]
    assert error["loc"] == loc and error["setting"] == setting


def test_limit_message_reads_well(limited: InProcess) -> None:
    problem = assert_problem(limited.post("/plan", json=small(options={"nodes": 60})), 422)
    assert problem["detail"] == "options.nodes: 60 exceeds the limit of 50 (AUVPLAN_MAX_NODES)"


def test_a_batch_names_the_request_over_the_limit(limited: InProcess) -> None:
    body = {"requests": [small(), small(options={"nodes": 51})]}
    problem = assert_problem(limited.post("/batch", json=body), 422)
    assert problem["detail"].startswith("requests[1].options.nodes: 51 exceeds the limit of 50")


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        ({"obstacles": [OBSTACLE] * 3, "times": [0]}, "obstacles"),
        ({"obstacles": [{**OBSTACLE, "x": "t" + " + t" * 10}], "times": [0]}, "obstacles[0].x"),
        ({"obstacles": [], "times": [0.0] * 102}, "times"),
    ],
)
def test_obstacles_endpoint_has_the_limits_too(limited: InProcess, body: Any, loc: str) -> None:
    problem = assert_problem(limited.post("/obstacles", json=body), 422)
    assert problem["detail"].startswith(f"{loc}: ")


def test_defaults_accept_the_schema_maxima() -> None:
    law = "t" + " " * 499  # 500 characters, the most the parser takes
    req = PlanRequest.model_validate(
        small(
            horizon=3600,
            obstacles=[{"x": law, "y": 0, "clearance": 1}] * 16,
            options={"nodes": 2000, "samples": 20001},
        )
    )
    check_request_bounds(req, Settings())


def test_a_setting_may_only_lower_a_schema_bound() -> None:
    for too_high in [
        {"max_nodes": 2001},
        {"max_samples": 20002},
        {"max_obstacles": 17},
        {"max_expression_length": 501},
    ]:
        with pytest.raises(ValidationError):
            Settings.model_validate(too_high)


def test_limit_exceeded_crosses_a_process_boundary() -> None:
    exc = BoundExceeded(("options", "nodes"), 60, 50, "AUVPLAN_MAX_NODES")
    again = pickle.loads(pickle.dumps(exc))
    assert (again.loc, again.message, again.setting) == (exc.loc, exc.message, exc.setting)


def test_an_internal_error_is_problem_json_without_internals() -> None:
    app = create_app(Settings(warm_up=False))

    @app.get("/boom")
    async def boom() -> None:
        raise RuntimeError(f"secret detail in {Path(__file__)}")

    async def call() -> httpx.Response:
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://app") as client:
            return await client.get("/boom")

    resp = asyncio.run(call())
    assert resp.status_code == 500
    assert resp.headers["content-type"].startswith(PROBLEM_JSON)
    assert "secret" not in resp.text and not LEAKS.search(resp.text)
    assert resp.json()["detail"] == "internal error (RuntimeError)"


def test_openapi_documents_problem_json_errors() -> None:
    schema = create_app(Settings(warm_up=False)).openapi()
    plan = schema["paths"]["/plan"]["post"]["responses"]
    for code in ("400", "413", "422", "503"):
        assert list(plan[code]["content"]) == [PROBLEM_JSON], code
    assert plan["503"]["headers"]["Retry-After"]["required"] is True
    assert "HTTPValidationError" not in schema["components"]["schemas"]


# -- body size, over real HTTP -----------------------------------------------------------------


def test_oversized_body_is_413_with_content_length(base_url: str) -> None:
    body = json.dumps({**small(), "padding": "x" * 1_100_000}).encode()
    resp = httpx.post(
        base_url + "/plan", content=body, headers={"content-type": "application/json"}, timeout=30
    )
    assert resp.request.headers["content-length"] == str(len(body))
    assert_problem(resp, 413)


def test_oversized_body_is_413_when_chunked(base_url: str) -> None:
    """No Content-Length: the size is only found while reading (it was a 400 before)."""

    def chunks() -> Iterator[bytes]:
        yield b'{"start": {"x": 0, "y": 0}, "padding": "'
        for _ in range(40):
            yield b"x" * 65536
        yield b'"}'

    resp = httpx.post(
        base_url + "/plan",
        content=chunks(),
        headers={"content-type": "application/json"},
        timeout=30,
    )
    assert "content-length" not in resp.request.headers
    assert resp.request.headers["transfer-encoding"] == "chunked"
    assert_problem(resp, 413)


def test_a_small_chunked_body_is_read_whole(base_url: str) -> None:
    raw = json.dumps(small(horizon=0)).encode()
    resp = httpx.post(
        base_url + "/plan",
        content=iter([raw[:7], raw[7:20], raw[20:]]),
        headers={"content-type": "application/json"},
        timeout=30,
    )
    assert "horizon" in assert_problem(resp, 422)["detail"]  # parsed: the schema's 422, not a 400


# -- hostile input: every answer a 4xx problem+json without internals --------------------------

JSON = {"content-type": "application/json"}
DEEP_LAW = "sin(" * 40 + "t" + ")" * 40

HOSTILE: list[tuple[str, str, str, Any, dict[str, str], int]] = [
    # (name, method, path, body (bytes, or JSON-able), headers, expected status)
    ("empty body", "POST", "/plan", b"", JSON, 422),
    ("truncated JSON", "POST", "/plan", b'{"start": {', JSON, 400),
    ("JSON null", "POST", "/plan", b"null", JSON, 422),
    ("JSON array", "POST", "/plan", b"[]", JSON, 422),
    ("JSON string", "POST", "/plan", b'"plan"', JSON, 422),
    ("NaN and Infinity tokens", "POST", "/plan", b'{"horizon": NaN, "x": -Infinity}', JSON, 422),
    ("a 5000-digit integer", "POST", "/plan", b'{"horizon": ' + b"9" * 5000 + b"}", JSON, 400),
    ("100000 nested arrays", "POST", "/plan", b"[" * 100_000 + b"]" * 100_000, JSON, 400),
    ("invalid UTF-8", "POST", "/plan", b'{"start": "\xff\xfe"}', JSON, 400),
    ("text/plain body", "POST", "/plan", b"start=0", {"content-type": "text/plain"}, 422),
    (
        "form body",
        "POST",
        "/plan",
        b"a=1",
        {"content-type": "application/x-www-form-urlencoded"},
        422,
    ),
    (
        "code in a law",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "x": "__import__('os')"}]),
        {},
        422,
    ),
    (
        "attribute access in a law",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "x": "t.real"}]),
        {},
        422,
    ),
    (
        "a 501-character law",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "x": "t" + " " * 500}]),
        {},
        422,
    ),
    (
        "a law nested 40 deep",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "x": DEEP_LAW}]),
        {},
        422,
    ),
    ("a power tower", "POST", "/plan", small(obstacles=[{**OBSTACLE, "y": "9**9**9"}]), {}, 422),
    (
        "a law of an unknown name",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "y": "x*t"}]),
        {},
        422,
    ),
    (
        "a NUL in a name",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "name": "a\x00b"}]),
        {},
        200,
    ),
    ("17 obstacles", "POST", "/plan", small(obstacles=[OBSTACLE] * 17), {}, 422),
    ("a horizon of 1e308", "POST", "/plan", small(horizon=1e308), {}, 422),
    ("a denormal horizon", "POST", "/plan", small(horizon=5e-324), {}, 422),
    ("a start at 1.7e308", "POST", "/plan", small(start={"x": 1.7e308, "y": 0}), {}, 422),
    (
        "a denormal clearance",
        "POST",
        "/plan",
        small(obstacles=[{**OBSTACLE, "clearance": 5e-324}]),
        {},
        422,
    ),
    ("a zero mass", "POST", "/plan", small(vehicle={"mass": [0, 1, 1]}), {}, 422),
    ("nodes as text", "POST", "/plan", small(options={"nodes": "many"}), {}, 422),
    ("an unknown field", "POST", "/plan", small(surprise=True), {}, 422),
    ("an unknown method", "POST", "/plan", small(method="magic"), {}, 422),
    ("tracking of 10^7 steps", "POST", "/plan", small(tracking={"dt": 1e-6}), {}, 422),
    ("a plot format of gif", "POST", "/plot?format=gif", small(), {}, 422),
    (
        "20002 obstacle times",
        "POST",
        "/obstacles",
        {"obstacles": [], "times": [0] * 20002},
        {},
        422,
    ),
    (
        "a boolean as a law",
        "POST",
        "/obstacles",
        {"obstacles": [{"x": True, "y": 0}], "times": [0]},
        {},
        422,
    ),
    ("an empty batch", "POST", "/batch", {"requests": []}, {}, 422),
    ("a batch of 101", "POST", "/batch", {"requests": [small(horizon=0)] * 101}, {}, 422),
    (
        "a reference going back in time",
        "POST",
        "/track",
        {"reference": {"t": [0, 2, 1, 3], "x": [0] * 4, "y": [0] * 4}},
        {},
        422,
    ),
    (
        "a 300-character Idempotency-Key",
        "POST",
        "/jobs",
        small(horizon=0),
        {"Idempotency-Key": "k" * 300},
        422,
    ),
    ("GET /jobs?limit=0", "GET", "/jobs?limit=0", None, {}, 422),
    ("GET /jobs?offset=-1", "GET", "/jobs?offset=-1", None, {}, 422),
    ("GET /jobs?offset=10^30", "GET", "/jobs?offset=" + "1" + "0" * 30, None, {}, 422),
    ("a 2000-character job id", "GET", "/jobs/" + "a" * 2000, None, {}, 404),
    ("a job id with ../", "GET", "/jobs/..%2F..%2Fetc%2Fpasswd", None, {}, 404),
    ("an unknown example", "GET", "/examples/%00", None, {}, 404),
    (
        "a static path escaping its folder",
        "GET",
        "/static/..%2F..%2Fservice%2Fmain.py",
        None,
        {},
        404,
    ),
    ("an unknown path", "GET", "/nowhere", None, {}, 404),
    ("DELETE /plan", "DELETE", "/plan", None, {}, 405),
    ("GET /plan", "GET", "/plan", None, {}, 405),
    ("PUT /jobs", "PUT", "/jobs", None, {}, 405),
]


@pytest.mark.parametrize(
    ("method", "path", "body", "headers", "status"),
    [pytest.param(*case[1:], id=case[0]) for case in HOSTILE],
)
def test_hostile_input_gets_a_clean_problem(
    base_url: str, method: str, path: str, body: Any, headers: dict[str, str], status: int
) -> None:
    content = body if isinstance(body, bytes) or body is None else json.dumps(body).encode()
    headers = {"content-type": "application/json", **headers} if content is not None else headers
    resp = httpx.request(method, base_url + path, content=content, headers=headers, timeout=60)
    if status == 200:  # accepted and planned: still no 5xx
        assert resp.status_code == 200, resp.text[:300]
        return
    assert_problem(resp, status)
    if status == 405:
        assert resp.headers["allow"]


# -- overload ----------------------------------------------------------------------------------


def _second_long() -> dict[str, Any]:
    """Case 1 by collocation on a medium mesh: about a second on a warm worker."""
    body = copy.deepcopy(example("case1"))
    body["method"] = "collocation"
    body["options"] = {**body["options"], "nodes": 60, "samples": 51}
    return body


def test_a_burst_far_beyond_capacity_gets_only_200_and_503(
    base_url: str, local_server: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    """30 solves at once against 1 worker + a queue of 1: each is planned or refused with 503
    and Retry-After; none fails or loses its connection. Meanwhile GET /health answers fast."""
    if not local_server:
        pytest.skip("depends on the worker and queue sizes of the suite's own server")
    body = _second_long()

    async def burst() -> tuple[list[httpx.Response | BaseException], list[float], int]:
        limits = httpx.Limits(max_connections=64, max_keepalive_connections=64)
        async with httpx.AsyncClient(timeout=120, limits=limits) as client:
            tasks = [
                asyncio.create_task(client.post(base_url + "/plan", json=body)) for _ in range(30)
            ]
            latencies: list[float] = []
            busy = 0
            async with httpx.AsyncClient(timeout=10) as probe:
                deadline = time.monotonic() + 60
                while not all(t.done() for t in tasks) and time.monotonic() < deadline:
                    start = time.perf_counter()
                    health = await probe.get(base_url + "/health")
                    elapsed = time.perf_counter() - start
                    assert health.status_code == 200
                    if health.json()["in_flight"] >= 1:  # measured while the worker is busy
                        latencies.append(elapsed)
                        busy = max(busy, health.json()["in_flight"])
                    await asyncio.sleep(0.05)
            results = await asyncio.gather(*tasks, return_exceptions=True)
            return list(results), latencies, busy

    results, latencies, busy = asyncio.run(burst())
    errors = [r for r in results if isinstance(r, BaseException)]
    assert not errors, errors  # no dropped connection, no timeout
    responses = [r for r in results if isinstance(r, httpx.Response)]
    codes = [r.status_code for r in responses]
    assert set(codes) <= {200, 503}, codes
    assert codes.count(200) >= 1 and codes.count(503) >= 1, codes
    for r in responses:
        if r.status_code == 503:
            assert_problem(r, 503)
            assert int(r.headers["retry-after"]) >= 1
        else:
            assert r.json()["status"] == "optimal"
    assert latencies, "the worker was never seen busy"
    worst = max(latencies)
    with capsys.disabled():
        print(
            f"\nburst: {codes.count(200)} x 200, {codes.count(503)} x 503 (busy up to {busy}); "
            f"/health while busy: median {statistics.median(latencies) * 1000:.1f} ms, "
            f"max {worst * 1000:.1f} ms over {len(latencies)} probes"
        )
    assert worst < 0.5
