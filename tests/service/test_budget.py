"""max_wall_time is held over real HTTP: a plan that runs out answers ``time_limit`` (HTTP
200, a schema-valid body) within 1.5 x max_wall_time + 0.5 s, never a 5xx.

The reproducers of issue #13 and a property test over random mesh sizes, budgets, methods,
schemes and scenarios run on a server of their own (one worker, warmed up as in production),
so that the NLP structures they build do not crowd the suite's server.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.response import PlanResponse
from tests.problems import example
from tests.servers import Server

#: The requirement: the answer comes within this (s) of max_wall_time x 1.5.
SLACK = 0.5
#: Worst elapsed / bound seen by this module's requests (printed at the end).
_SEEN: list[tuple[float, float, str]] = []


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory, local_server: bool) -> Iterator[str]:
    if not local_server:
        pytest.skip("needs a server of its own (AUVPLAN_BASE_URL is set)")
    root = tmp_path_factory.mktemp("budget-server")
    server = Server(root / "data", root / "uvicorn.log", AUVPLAN_QUEUE_SIZE="1")
    server.env.pop("AUVPLAN_WARM_UP")  # warmed up, as in production
    try:
        yield server.start().url
    finally:
        server.stop()
        if _SEEN:
            worst = max(_SEEN)
            print(f"\nbudget: worst elapsed / (1.5 T + 0.5) = {worst[0]:.2f} ({worst[2]})")


def plan_within_budget(url: str, body: dict[str, Any]) -> dict[str, Any]:
    """POST /plan; assert 200, a PlanResponse, a time_limit or optimal status (with its
    certificates), within 1.5 x max_wall_time + SLACK."""
    budget = float(body["options"]["max_wall_time"])
    t0 = time.perf_counter()
    resp = httpx.post(url + "/plan", json=body, timeout=60)
    elapsed = time.perf_counter() - t0
    bound = 1.5 * budget + SLACK
    label = f"{body.get('method')} nodes {body['options'].get('nodes')} T {budget:g}"
    _SEEN.append((elapsed / bound, elapsed, label))
    assert resp.status_code == 200, (resp.status_code, resp.text[:500])
    plan: dict[str, Any] = resp.json()
    PlanResponse.model_validate(plan)
    assert elapsed <= bound, (elapsed, bound, plan["status"], plan["message"])
    assert plan["status"] in {"optimal", "time_limit", "not_converged", "infeasible"}, plan
    if plan["status"] == "optimal":
        assert plan["clearance"] and all(c["satisfied"] for c in plan["clearance"])
        tolerance = body["options"].get("dynamics_tolerance", 0.01)
        assert plan["solver"]["dynamics_max_position_gap"] <= tolerance
        assert plan["energy"] is not None
    return plan


def test_fine_mesh_with_one_second_is_a_time_limit_not_a_500(url: str) -> None:
    body = example("case1")
    body["options"] = {"nodes": 1234, "max_wall_time": 1}
    plan = plan_within_budget(url, body)
    assert plan["status"] in {"time_limit", "optimal"}


def test_1999_nodes_both_methods_in_three_seconds(url: str) -> None:
    body = example("case1")
    body["method"] = "both"
    body["options"] = {"nodes": 1999, "max_wall_time": 3}
    plan = plan_within_budget(url, body)
    assert plan["status"] in {"time_limit", "optimal"}
    assert plan["solver"]["budget"]["max_wall_time"] == 3


def test_two_obstacles_in_two_seconds(url: str) -> None:
    body = example("case2")
    body["options"] = {"max_wall_time": 2}
    plan = plan_within_budget(url, body)
    assert plan["status"] in {"time_limit", "optimal"}


def test_backstop_answers_when_the_worker_is_busy(url: str) -> None:
    # the only worker is busy with a long plan: the short request behind it waits, and
    # the route answers it at 1.5 x 0.4 + 0.3 s, without a plan
    long = example("case1")
    long["method"] = "collocation"
    long["options"] = {"nodes": 1700, "max_wall_time": 3, "reuse_solutions": False}
    first: list[httpx.Response] = []
    worker = threading.Thread(
        target=lambda: first.append(httpx.post(url + "/plan", json=long, timeout=60))
    )
    worker.start()
    time.sleep(0.5)
    short = example("case1")
    short["options"] = {"nodes": 30, "max_wall_time": 0.4}
    t0 = time.perf_counter()
    resp = httpx.post(url + "/plan", json=short, timeout=60)
    elapsed = time.perf_counter() - t0
    worker.join()
    assert resp.status_code == 200, resp.text[:300]
    plan = resp.json()
    PlanResponse.model_validate(plan)
    assert plan["status"] == "time_limit"
    assert plan["message"].startswith("no plan could be produced in time")
    assert plan["trajectory"]["t"] == [] and plan["energy"] is None
    assert 0.9 <= elapsed <= 1.5 * 0.4 + SLACK
    assert first[0].status_code == 200 and first[0].json()["status"] in {"time_limit", "optimal"}


CASES = {"one obstacle": example("case1"), "two obstacles": example("case2")}


@settings(max_examples=14, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    nodes=st.integers(10, 2000),
    budget=st.floats(0.2, 4.0).map(lambda b: round(b, 2)),
    method=st.sampled_from(["collocation", "indirect", "both"]),
    scheme=st.sampled_from(["hermite-simpson", "radau"]),
    case=st.sampled_from(sorted(CASES)),
)
def test_any_budget_is_held(
    url: str, nodes: int, budget: float, method: str, scheme: str, case: str
) -> None:
    body = {**CASES[case], "method": method}
    body["options"] = {"nodes": nodes, "max_wall_time": budget, "scheme": scheme}
    plan_within_budget(url, body)
