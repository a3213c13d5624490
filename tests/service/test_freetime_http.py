"""A free arrival time over real HTTP: /plan, /jobs, /plot and the 422s of a bad range.

The double integrator (equal masses, no Coriolis, no damping) rest to rest over (10, 5) m
with m = 100 kg has J(T) = 12 m^2 (Lx^2 + Ly^2) / T^3; with time_weight 4500 the optimum of
J(T) + w T is T* = (36 m^2 (Lx^2 + Ly^2) / w)^(1/4) = 10 s, total cost 4 J(T*) = 60000.
Hermite-Simpson is exact on it, so the chosen T is within the search's tolerance (1e-3 of the
range's upper end, asserted at twice that) and the total cost within (1/2) J''(T*) (2 tol)^2.
"""

from __future__ import annotations

import copy
from typing import Any

import httpx
import pytest

from tests.problems import assert_problem, example
from tests.service.test_jobs import accepted, wait

M, LX, LY, W = 100.0, 10.0, 5.0, 4500.0
T_STAR = (36 * M**2 * (LX**2 + LY**2) / W) ** 0.25  # 10 s
BEST = 12 * M**2 * (LX**2 + LY**2) / T_STAR**3 + W * T_STAR  # 60000


def free_body(lower: float = 5.0, upper: float = 20.0, **changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "start": {"x": 0, "y": 0},
        "goal": {"x": LX, "y": LY},
        "horizon": {"min": lower, "max": upper},
        "time_weight": W,
        "vehicle": {"mass": [M, M, 10.0]},
        "method": "both",
        "options": {"nodes": 20, "samples": 41},
    }
    body.update(changes)
    return body


def _post(base_url: str, body: Any, path: str = "/plan") -> httpx.Response:
    return httpx.post(base_url + path, json=body, timeout=120)


def _assert_chosen(plan: dict[str, Any], upper: float) -> None:
    tol = 1e-3 * upper
    assert plan["status"] == "optimal", plan["message"]
    T = plan["horizon"]
    assert abs(T - T_STAR) <= 2 * tol
    assert plan["trajectory"]["t"][-1] == T and plan["controls"]["t"][-1] == T
    assert plan["trajectory"]["x"][-1] == pytest.approx(LX, abs=1e-6)
    energy = plan["energy"]
    assert energy["total_cost"] == pytest.approx(energy["objective"] + W * T, rel=1e-12)
    j2 = 12 * (BEST - W * T_STAR) / T_STAR**2  # J''(T*)
    assert BEST * (1 - 1e-7) <= energy["total_cost"] <= BEST + 0.5 * j2 * (2 * tol) ** 2
    free = plan["solver"]["free_time"]
    assert free["horizon"] == T and free["why"] == "interior" and free["complete"]
    assert free["range"] == [5.0, upper] and free["time_weight"] == W


def test_plan_with_a_range(base_url: str) -> None:
    resp = _post(base_url, free_body())
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    _assert_chosen(plan, 20.0)
    # the indirect cross-check at the chosen T, with its transversality condition
    cross = plan["cross_check"]
    assert cross["relative_gap"] < 1e-6
    T = plan["horizon"]
    j2 = 12 * (BEST - W * T_STAR) / T_STAR**2
    assert abs(cross["hamiltonian_at_T"] + W) <= j2 * abs(T - T_STAR) * 1.1 + 1e-4 * W
    assert cross["transversality_residual"] == pytest.approx(cross["hamiltonian_at_T"] + W)
    check = plan["solver"]["free_time"]["transversality"]
    assert check["applies"] and check["target"] == -W
    assert not any("transversality" in w for w in plan["warnings"])


def test_range_without_the_optimum_and_no_price_on_time(base_url: str) -> None:
    plan = _post(base_url, free_body(12.0, 20.0)).json()
    assert plan["status"] == "optimal" and plan["horizon"] == 12.0
    assert plan["solver"]["free_time"]["why"] == "lower end"
    assert any("lower end" in w for w in plan["warnings"])
    assert plan["cross_check"]["transversality_residual"] != pytest.approx(0, abs=1e-2 * W)
    plan = _post(base_url, free_body(5.0, 20.0, time_weight=0.0)).json()
    assert plan["horizon"] == 20.0 and plan["energy"]["total_cost"] == plan["energy"]["objective"]
    assert any("time_weight 0" in w for w in plan["warnings"])


def test_job_and_plot_with_a_range(base_url: str) -> None:
    body = free_body(method="collocation")
    job = wait(base_url, accepted(base_url, body))
    assert job["status"] == "done", job["error"]
    _assert_chosen(job["result"], 20.0)
    png = httpx.get(f"{base_url}/jobs/{job['id']}/plot", timeout=60)
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    svg = _post(base_url, body, "/plot?format=svg")
    assert svg.status_code == 200 and b"<svg" in svg.content[:2000]


def test_example_free_time(base_url: str) -> None:
    listing = httpx.get(base_url + "/examples", timeout=10).json()["examples"]
    (entry,) = [e for e in listing if e["name"] == "free-time"]
    assert "8 to 16 s" in entry["summary"]
    body = example("free-time")
    body["method"] = "collocation"
    body["options"]["nodes"] = 40
    plan = _post(base_url, body).json()
    assert plan["status"] == "optimal", plan["message"]
    assert 8.0 < plan["horizon"] < 16.0
    assert plan["solver"]["free_time"]["why"] == "interior"
    assert all(c["satisfied"] for c in plan["clearance"])


@pytest.mark.parametrize(
    ("change", "where", "says"),
    [
        ({"horizon": {"min": 12, "max": 8}}, "horizon.max", "min exceeds max"),
        ({"horizon": {"min": 0, "max": 8}}, "horizon.min", "greater than 0"),
        ({"horizon": {"min": -1, "max": 8}}, "horizon.min", "greater than 0"),
        ({"horizon": {"min": 1}}, "horizon.max", "required"),
        ({"horizon": {"min": 1, "max": 8, "step": 1}}, "horizon.step", "not permitted"),
        ({"horizon": {"min": 1, "max": "8"}}, "horizon.max", "valid number"),
        ({"horizon": {"min": 1, "max": 1e9}}, "horizon.max", "AUVPLAN_MAX_HORIZON"),
        ({"horizon": {"min": 1e-9, "max": 8}}, "horizon.min", "AUVPLAN_MIN_HORIZON"),
        ({"horizon": "10"}, "horizon", "valid number"),
        ({"horizon": 1e9}, "horizon", "AUVPLAN_MAX_HORIZON"),
        ({"time_weight": -1.0}, "time_weight", "greater than or equal to 0"),
        ({"time_weight": "1"}, "time_weight", "valid number"),
        ({"method": "ics"}, "body", "horizon: a range (a free arrival time) is not available"),
    ],
)
def test_bad_range_or_weight_is_422(
    base_url: str, change: dict[str, Any], where: str, says: str
) -> None:
    """Each error names the field the client wrote (horizon.min, not a member of the union
    pydantic read it as) and says what is wrong in the model's own words."""
    body = copy.deepcopy(free_body())
    body.update(change)
    problem = assert_problem(_post(base_url, body), 422)
    (error,) = problem["errors"]
    assert error["loc"] == where, problem
    assert says in error["msg"] or says in problem["detail"], problem
    for internal in ("constrained-float", "function-after", "HorizonRange", "~"):
        assert internal not in problem["detail"], problem["detail"]
    assert_problem(_post(base_url, body, "/jobs"), 422)
