"""The reproducers of what a client must be able to trust (issue 13), in-process where the
plan's own interpolant is needed for an independent dense check, over real HTTP otherwise."""

from __future__ import annotations

import asyncio
import copy
from typing import Any

import httpx
import numpy as np
import pytest

from schemas.plan import PlanRequest
from service.inputs.problems import build_problem, plan_options
from solvers.certify.clearance import CLEARANCE_RTOL, check_clearance
from solvers.direct.planner import plan_collocation
from solvers.interpolant import PiecewisePolynomial
from tests.problems import assert_problem, example, obstacle
from tests.servers import Server


def _body(obstacles: list[dict[str, Any]], **options: Any) -> dict[str, Any]:
    return {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 10, "y": 10},
        "horizon": 10,
        "limits": {"X": 700},
        "method": "collocation",
        "obstacles": obstacles,
        "options": {"reuse_solutions": False, **options},
    }


def _plan_and_scan(body: dict[str, Any]) -> tuple[Any, float]:
    """Plan in-process; the true minimum distance of the plan's interpolant by a dense scan
    (2e6 points over [0, T] and 2e5 in the millisecond about the reported closest time)."""
    req = PlanRequest.model_validate(body)
    problem = build_problem(req)
    result = plan_collocation(problem, plan_options(req))
    (ob,) = problem.obstacles
    (rep,) = result.clearance
    t = np.concatenate(
        [
            np.linspace(0, 10, 2_000_001),
            np.clip(rep.at_time + np.linspace(-1e-3, 1e-3, 200_001), 0, 10),
        ]
    )
    p, o = result.trajectory.states(t), ob.position(t)
    return result, float(np.min(np.hypot(p[0] - o[0], p[1] - o[1])))


RAMP = {"x": "1 + 8*min(max((t - 5.0123)*1000, 0), 1)", "y": "6", "clearance": 1.5}
STEP = {"x": "1 + 8*min(max((t-5)*1e6, 0), 1)", "y": "6", "clearance": 1.5}
SPIN = {"x": "5 + cos(100000*t)", "y": "5 + sin(100000*t)", "clearance": 1}


@pytest.mark.parametrize("obstacle", [RAMP, STEP], ids=["ramp", "step"])
def test_a_brief_fast_motion_gets_no_false_certificate(obstacle: dict[str, Any]) -> None:
    result, true_min = _plan_and_scan(_body([obstacle], samples=4001))
    (rep,) = result.clearance
    assert rep.lower_bound <= true_min + 1e-12
    assert rep.lower_bound <= rep.min_distance <= true_min + 1e-6
    if result.status == "optimal":
        assert true_min >= 1.5 * (1 - CLEARANCE_RTOL), (true_min, rep)
    else:  # a message with true figures: the distance reached and a positive shortfall
        assert f"{rep.min_distance:.6g} m" in result.message
        assert "short of the clearance" in result.message and "by -" not in result.message


def test_a_path_clear_of_a_spinning_obstacle_is_proven_clear() -> None:
    """The obstacle circles (5, 5) at radius 1 and 1e5 rad/s; a path passing 2.028 m from
    (5, 5) is 1.028 m from it at best: proven, not rejected."""
    ob = obstacle("ob1", SPIN["x"], SPIN["y"], SPIN["clearance"])
    breaks = np.linspace(0.0, 10.0, 101)
    # a straight line from (0, 0) to (10, 10) shifted 2.028 m off (5, 5), as cubic pieces
    off = 2.028 / np.sqrt(2)
    start, end = np.array([off, -off]), np.array([10 + off, 10 - off])
    h = np.diff(breaks)
    p0 = start[None, :] + (end - start)[None, :] * (breaks[:-1, None] / 10)
    slope = (end - start)[None, :] / 10 * h[:, None]
    coeffs = np.stack([p0, slope, np.zeros_like(p0), np.zeros_like(p0)], axis=2)
    rep = check_clearance(PiecewisePolynomial(breaks, coeffs), ob)
    assert rep.satisfied and rep.proven, rep
    assert 1.0 <= rep.lower_bound <= 1.028 + 1e-9 and rep.min_distance == pytest.approx(
        1.028, abs=1e-6
    )


def test_a_plan_around_a_spinning_obstacle_is_planned_and_proven() -> None:
    """The constraint points see the spinning obstacle at arbitrary phases (aliasing): the
    verifier finds the dips, the planner constrains the obstacle's swept disks instead, and
    the plan is proven clear."""
    result, true_min = _plan_and_scan(_body([SPIN]))
    (rep,) = result.clearance
    assert result.status == "optimal", result.message
    assert result.solver["swept_keep_outs"] == ["ob1"]
    assert rep.satisfied and 1.0 * (1 - CLEARANCE_RTOL) <= rep.lower_bound <= true_min + 1e-12


def test_clearance_reports_carry_the_proof_over_http(base_url: str) -> None:
    body = _body([{"x": "2.1*t", "y": "11 - 2.1*t", "clearance": 4.0}], nodes=60, samples=41)
    resp = httpx.post(base_url + "/plan", json=body, timeout=120)
    assert resp.status_code == 200, resp.text[:300]
    plan = resp.json()
    (clear,) = plan["clearance"]
    assert plan["status"] == "optimal" and clear["satisfied"] and clear["proven"]
    assert 4.0 * (1 - CLEARANCE_RTOL) <= clear["lower_bound"] <= clear["min_distance"]
    # the returned samples never come closer than the proven bound
    t = np.array(plan["trajectory"]["t"])
    d = np.hypot(
        np.array(plan["trajectory"]["x"]) - 2.1 * t,
        np.array(plan["trajectory"]["y"]) - (11 - 2.1 * t),
    )
    assert d.min() >= clear["lower_bound"] - 1e-9


def test_overflowing_and_singular_laws_are_422_wherever_they_fall(base_url: str) -> None:
    body = _body([{"x": "5 + exp(100*t - 500)", "y": "5", "clearance": 1}])
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=60), 422)
    assert "exp(100*t - 500)" in problem["detail"] and "t = 5.1" in problem["detail"]
    assert "1e+06" in problem["detail"] or "1e+07" in problem["detail"]  # the limit
    details = []
    for where in ("5", "5.123457"):
        body = _body([{"x": f"sqrt(abs(t-{where}))", "y": "5", "clearance": 1}])
        problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=60), 422)
        at = float(problem["detail"].split("near t = ")[1].split(" s")[0])
        assert at == pytest.approx(float(where), abs=1e-5), problem["detail"]
        details.append(problem["detail"].replace(where, "T0").split("near t")[0])
    assert details[0] == details[1]  # the same verdict for the same kind of point


async def _both(url: str, a: dict[str, Any], b: dict[str, Any]) -> list[dict[str, Any]]:
    async with httpx.AsyncClient(timeout=300) as client:
        ra, rb = await asyncio.gather(client.post(url, json=a), client.post(url, json=b))
    assert ra.status_code == rb.status_code == 200, (ra.text[:300], rb.text[:300])
    return [ra.json(), rb.json()]


def test_the_same_request_gets_the_same_plan_from_any_worker(tmp_path: Any) -> None:
    """Case 2 from a fresh worker and from one that planned other goals of the same scenario
    (the default memory): one objective."""
    case2 = example("case2")
    case2["method"] = "collocation"
    moved = copy.deepcopy(case2)
    moved["goal"].update({"x": 10.3, "y": 11.8})
    server = Server(
        tmp_path / "data", tmp_path / "log", AUVPLAN_WORKERS="2", AUVPLAN_QUEUE_SIZE="4"
    )
    try:
        url = server.start().url + "/plan"
        first = asyncio.run(_both(url, case2, moved))  # one worker each
        second = asyncio.run(_both(url, moved, case2))  # the other way round, as it falls
        third = asyncio.run(_both(url, case2, case2))
    finally:
        server.stop()
    objectives = [r["energy"]["objective"] for r in (first[0], second[1], *third)]
    assert all(r["status"] == "optimal" for r in (first[0], second[1], *third))
    assert max(objectives) == pytest.approx(min(objectives), rel=1e-7), objectives
    assert not any(r["solver"]["history_dependent"] for r in (first[0], second[1], *third))
