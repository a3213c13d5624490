"""Real HTTP against a running server (started by the suite, or AUVPLAN_BASE_URL)."""

from __future__ import annotations

import asyncio
import copy
import json
from typing import Any

import httpx
import pytest

from tests.problems import PROBLEM_JSON, assert_problem, example


def _post(base_url: str, body: Any, **kw: Any) -> httpx.Response:
    return httpx.post(base_url + "/plan", json=body, timeout=120, **kw)


def test_health_and_docs(base_url: str) -> None:
    health = httpx.get(base_url + "/health", timeout=10)
    assert health.status_code == 200 and health.json()["status"] == "ok"
    docs = httpx.get(base_url + "/docs", timeout=10)
    assert docs.status_code == 200 and "swagger" in docs.text.lower()
    # the page's assets are served by the service itself (no CDN)
    assert "cdn." not in docs.text
    asset = httpx.get(base_url + "/static/swagger/swagger-ui-bundle.js", timeout=10)
    assert asset.status_code == 200 and len(asset.content) > 100_000
    schema = httpx.get(base_url + "/openapi.json", timeout=10).json()
    assert "/plan" in schema["paths"]


def test_case1_over_http(base_url: str) -> None:
    body = example("case1")
    resp = _post(base_url, body)
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "optimal", plan["message"]
    assert plan["method"] == "both"
    cross = plan["cross_check"]
    assert cross["relative_gap"] <= 5e-3
    assert cross["relative_gap"] == pytest.approx(
        abs(cross["indirect_objective"] - cross["collocation_objective"])
        / cross["collocation_objective"]
    )
    assert cross["collocation_objective"] == pytest.approx(plan["energy"]["objective"])
    assert plan["solver"]["indirect"]["status"] == "optimal"
    assert len(plan["costates"]["t"]) == len(plan["costates"]["u"]) == body["options"]["samples"]
    n = body["options"]["samples"]
    for key in ("t", "x", "y", "psi", "u", "v", "r"):
        assert len(plan["trajectory"][key]) == n
    for key in ("t", "X", "Y", "Z"):
        assert len(plan["controls"][key]) == n
    assert plan["trajectory"]["t"][0] == 0 and plan["trajectory"]["t"][-1] == body["horizon"]
    assert plan["trajectory"]["x"][-1] == pytest.approx(10, abs=1e-6)
    assert set(plan["energy"]) == {
        "objective",
        "paper_work",
        "mechanical_work",
        "positive_work",
        "total_cost",
    }
    assert plan["horizon"] == body["horizon"]
    assert plan["energy"]["total_cost"] == plan["energy"]["objective"]  # time_weight 0
    (clear,) = plan["clearance"]
    assert clear["name"] == "ob1" and clear["satisfied"] and clear["min_distance"] >= 4 * (1 - 1e-6)
    solver = plan["solver"]
    assert solver["dynamics_max_position_gap"] < 0.01
    assert solver["starts_tried"] >= 1 and solver["starts_converged"] >= 1
    assert max(abs(x) for x in plan["controls"]["X"]) <= 700 * (1 + 1e-6)


def test_limits_hold_between_collocation_points_over_http(base_url: str) -> None:
    """Issue 13: with an obstacle circling the goal the control quadratics used to overshoot
    |X| <= 700 by 25 % between the points while the plan said optimal."""
    body = example("case1")
    body["method"] = "collocation"
    body["obstacles"] = [
        {
            "name": "c",
            "x": "10 + 2.5*cos(20*t + 0.3)",
            "y": "10 + 2.5*sin(20*t + 0.3)",
            "clearance": 1,
        }
    ]
    body["options"].update({"samples": 4001})
    resp = _post(base_url, body)
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "optimal", plan["message"]
    assert plan["solver"]["control_limit_excess"] == 0.0
    peak = max(abs(x) for x in plan["controls"]["X"])
    assert 700 * (1 - 1e-3) <= peak <= 700
    assert not any("limit" in w for w in plan["warnings"])


def test_screening_and_reuse_options_over_http(base_url: str) -> None:
    """Without reuse and without screening, every start is a guess on the full mesh; with
    screening (the default) the guesses run on a fifth of the mesh first, and the plan is the
    same."""
    body = example("case1")
    body["method"] = "collocation"
    body["options"].update({"nodes": 60, "samples": 31, "reuse_solutions": False})
    plain = copy.deepcopy(body)
    plain["options"]["screening"] = False
    a, b = _post(base_url, body), _post(base_url, plain)
    assert a.status_code == b.status_code == 200, (a.text, b.text)
    sa, sb = a.json()["solver"], b.json()["solver"]
    assert not any(x["guess"].startswith("remembered") for x in sa["starts"] + sb["starts"])
    assert sa["screening_intervals"] == 12 and sb["screening_intervals"] == 0
    assert {x["intervals"] for x in sa["starts"]} == {12, 60}
    assert {x["intervals"] for x in sb["starts"]} == {60}
    assert [o["guess"] for o in sa["screened_out"]] == ["ob1:right"]
    assert a.json()["energy"]["objective"] == pytest.approx(
        b.json()["energy"]["objective"], rel=1e-7
    )


@pytest.mark.parametrize(
    ("mutate", "where"),
    [
        (lambda b: b["obstacles"][0].__setitem__("x", "2.1*t + x"), "obstacles[0].x"),
        (lambda b: b["obstacles"][0].__setitem__("x", "__import__('os')"), "obstacles[0].x"),
        (lambda b: b["obstacles"][0].__setitem__("y", "9**9**9"), "obstacles[0].y"),
        (lambda b: b.__setitem__("horizon", 0), "horizon"),
        (lambda b: b.__setitem__("surprise", 1), "surprise"),
        (lambda b: b["obstacles"][0].__setitem__("clearance", -1), "obstacles[0].clearance"),
        (lambda b: b.__setitem__("method", "magic"), "method"),
        (lambda b: b["options"].__setitem__("nodes", 1), "options.nodes"),
    ],
)
def test_invalid_input_is_422_naming_the_field(base_url: str, mutate: Any, where: str) -> None:
    body = copy.deepcopy(example("case1"))
    mutate(body)
    problem = assert_problem(_post(base_url, body), 422)
    assert where in problem["detail"]


def test_nan_token_is_422(base_url: str) -> None:
    raw = '{"start": {"x": 0, "y": 0}, "goal": {"x": NaN, "y": 1}, "horizon": Infinity}'
    resp = httpx.post(
        base_url + "/plan", content=raw, headers={"content-type": "application/json"}, timeout=30
    )
    problem = assert_problem(resp, 422)
    assert "goal.x" in problem["detail"] and "horizon" in problem["detail"]


def test_malformed_json_is_400(base_url: str) -> None:
    resp = httpx.post(
        base_url + "/plan", content="{", headers={"content-type": "application/json"}, timeout=30
    )
    assert "not valid JSON at character 1" in assert_problem(resp, 400)["detail"]


def test_start_inside_keep_out(base_url: str) -> None:
    body = example("case1")
    body["start"] = {"x": 1, "y": 10}
    problem = assert_problem(_post(base_url, body), 422)
    assert "ob1" in problem["detail"] and "t = 0" in problem["detail"]
    assert "distance" in problem["detail"]


def test_case3_as_stated_is_unplannable(base_url: str) -> None:
    """The paper's case 3 ends 2.24 m from obstacle 3, whose clearance is 3 m."""
    problem = assert_problem(_post(base_url, example("case3")), 422)
    assert "ob3" in problem["detail"] and "t = 10" in problem["detail"]


def test_method_not_available_yet(base_url: str) -> None:
    body = example("case1")
    body["method"] = "ics"
    problem = assert_problem(_post(base_url, body), 422)
    assert "not available" in problem["detail"]


def test_oversized_body_is_413(base_url: str) -> None:
    body = example("case1")
    body["padding"] = "x" * 2_000_000
    assert_problem(_post(base_url, body), 413)


def test_unknown_path_is_problem_json(base_url: str) -> None:
    assert_problem(httpx.get(base_url + "/nowhere", timeout=10), 404)


def test_busy_is_503_with_retry_after(base_url: str, local_server: bool) -> None:
    if not local_server:
        pytest.skip("depends on the worker and queue sizes of the suite's own server")
    body = example("case1")
    body["options"]["nodes"] = 300

    async def burst() -> list[httpx.Response]:
        async with httpx.AsyncClient(timeout=120) as client:
            return list(
                await asyncio.gather(
                    *(client.post(base_url + "/plan", json=body) for _ in range(4))
                )
            )

    responses = asyncio.run(burst())
    codes = sorted(r.status_code for r in responses)
    assert 200 in codes and 503 in codes, codes
    busy = next(r for r in responses if r.status_code == 503)
    assert busy.headers["content-type"].startswith(PROBLEM_JSON)
    assert int(busy.headers["retry-after"]) >= 1


def test_time_limit_is_reported_not_hidden(base_url: str) -> None:
    body = example("case2")
    body["options"]["max_wall_time"] = 0.1
    resp = _post(base_url, body)
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "time_limit"
    # stopped by IPOPT, failed verification, or (the NLP not built in time) no IPOPT run
    reasons = ("Maximum_WallTime_Exceeded", "verification", "no plan could be produced")
    assert any(r in plan["message"] for r in reasons), plan["message"]
    assert len(plan["trajectory"]["t"]) == body["options"]["samples"]


def test_plan_with_tracking(base_url: str) -> None:
    body = example("case1")
    body["tracking"] = {"bandwidth": 8.5, "kd": [1, 1, 1], "dt": 0.014}
    plan = _post(base_url, body).json()
    assert plan["status"] == "optimal"
    tr = plan["tracking"]
    assert tr["reference"] == "smooth"
    assert len(tr["t"]) == len(tr["x"]) == len(tr["X"]) > 700
    assert tr["rms_position_error"] < 0.01
    assert tr["energy_spent"] == pytest.approx(plan["energy"]["objective"], rel=0.02)
    assert max(abs(x) for x in tr["X"]) <= 700 * (1 + 1e-9)


def test_track_a_posted_reference(base_url: str) -> None:
    plan = _post(base_url, example("case1")).json()
    ref = {k: plan["trajectory"][k] for k in ("t", "x", "y", "psi")}
    resp = httpx.post(
        base_url + "/track",
        json={"reference": ref, "limits": {"X": 700}, "tracking": {"dt": 0.014}},
        timeout=60,
    )
    assert resp.status_code == 200, resp.text
    tr = resp.json()
    assert tr["rms_position_error"] < 0.01
    assert tr["planned_energy"] == pytest.approx(plan["energy"]["objective"], rel=0.02)


def test_track_rejects_a_bad_reference(base_url: str) -> None:
    ref = {"t": [0, 1, 1, 2], "x": [0, 1, 2, 3], "y": [0, 0, 0, 0]}
    problem = assert_problem(httpx.post(base_url + "/track", json={"reference": ref}), 422)
    assert "reference.t" in problem["detail"] and "increasing" in problem["detail"]


def test_tracking_step_count_is_bounded(base_url: str) -> None:
    body = example("case1")
    body["tracking"] = {"dt": 1e-6}
    problem = assert_problem(_post(base_url, body), 422)
    assert "tracking.dt" in problem["detail"]


def _nulls(value: Any, path: str = "") -> list[str]:
    if value is None:
        return [path]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _nulls(v, f"{path}.{k}")]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in _nulls(v, f"{path}[{i}]")]
    return []


def test_a_failed_indirect_solve_reports_only_finite_numbers(base_url: str) -> None:
    """Case 2 is extreme (a goal only clear between sweeps of a 60 rad/s obstacle): whatever
    the indirect method makes of it, the body is strict JSON with no null or NaN numbers."""
    body = example("case2")
    body["method"] = "indirect"
    resp = _post(base_url, body)
    assert resp.status_code == 200
    plan = json.loads(resp.text)  # strict: NaN or Infinity tokens would fail here
    for block in ("trajectory", "controls", "energy", "clearance", "solver"):
        assert _nulls(plan[block]) == [], block
    if plan["status"] != "optimal":
        assert plan["message"]
