"""Water currents over real HTTP: the closed form through /plan (both methods), a
position- and time-dependent current re-simulated from the returned samples by an independent
model, /jobs and /plot, and the 422s of a bad current.

The oracles are tests/currents.py's (see tests/solvers/test_currents.py for when psi = 0 is
optimal). The returned controls are samples; re-simulated they are interpolated linearly, so
the re-simulation has an interpolation floor, measured on a still-water plan re-simulated in
still water the same way (~1e-5 m at 2001 samples over 15 s) and allowed a few times over.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import httpx
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tests.currents import Field, min_energy_plane, relative_velocity_rhs, still_water
from tests.problems import assert_problem, example
from tests.service.test_jobs import accepted, wait

MASS, DAMPING = 150.0, 60.0
T = 20.0
VEHICLE = {
    "mass": [MASS, MASS, 40.0],
    "coriolis": [0, 0, 0],
    "linear_damping": [DAMPING, DAMPING, 60.0],
    "quadratic_damping": [0, 0, 0],
}
# as in tests/solvers/test_currents.py (measured there: objective 8e-11 and 2e-10, the
# collocation controls 1e-3 of their peak)
OBJECTIVE_RTOL = 1e-9
INDIRECT_RTOL = 1e-9
CONTROL_RTOL = 5e-3
STATE_NAMES = ("x", "y", "psi", "u", "v", "r")


def _post(base_url: str, body: Any, path: str = "/plan") -> httpx.Response:
    return httpx.post(base_url + path, json=body, timeout=120)


def closed_form_body(current: tuple[float, float], **changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "start": {"x": 0, "y": 0, "psi": 0, "u": 0, "v": 0, "r": 0},
        "goal": {"x": 40, "y": 0, "psi": 0, "u": 0, "v": 0, "r": 0},
        "horizon": T,
        "vehicle": VEHICLE,
        "current": {"x": current[0], "y": current[1]},
        "method": "both",
        "options": {"nodes": 100, "samples": 201},
    }
    body.update(changes)
    return body


def _state(side: dict[str, float]) -> tuple[float, ...]:
    return tuple(float(side.get(k, 0.0)) for k in STATE_NAMES)


def assert_closed_form(body: dict[str, Any], plan: dict[str, Any]) -> float:
    """The plan against the closed form; returns the closed form's J."""
    assert plan["status"] == "optimal", plan["message"]
    current = (float(body["current"]["x"]), float(body["current"]["y"]))
    start, goal = _state(body["start"]), _state(body["goal"])
    ox, oy = min_energy_plane(MASS, DAMPING, current, start, goal, T)
    best = ox.cost + oy.cost
    assert plan["energy"]["objective"] == pytest.approx(best, rel=OBJECTIVE_RTOL)
    controls, traj = plan["controls"], plan["trajectory"]
    t = np.asarray(controls["t"])
    exact = np.vstack([ox.control(t), oy.control(t)])
    got = np.vstack([controls["X"], controls["Y"]])
    assert np.max(np.abs(got - exact)) <= CONTROL_RTOL * np.max(np.abs(exact))
    assert max(abs(z) for z in controls["Z"]) < 1e-3
    assert max(abs(p) for p in traj["psi"]) < 1e-6 and max(abs(r) for r in traj["r"]) < 1e-6
    # over ground at the goal: at rest here means holding station in the current
    assert traj["u"][-1] == pytest.approx(goal[3], abs=1e-9)
    assert traj["v"][-1] == pytest.approx(goal[4], abs=1e-9)
    return best


@pytest.mark.parametrize("current", [(0.4, 0.0), (-0.4, 0.0)])
def test_closed_form_both_methods(base_url: str, current: tuple[float, float]) -> None:
    body = closed_form_body(current)
    resp = _post(base_url, body)
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    best = assert_closed_form(body, plan)
    cross = plan["cross_check"]
    assert cross is not None, plan["warnings"]
    assert cross["indirect_objective"] == pytest.approx(best, rel=INDIRECT_RTOL)
    assert cross["collocation_objective"] == plan["energy"]["objective"]


def test_closed_form_job_and_plot(base_url: str) -> None:
    """A current in /jobs answers the closed form too, and /plot draws it."""
    body = closed_form_body((0.0, 0.4), method="collocation")
    body["start"]["v"] = 0.4  # drifting with the crossing current (psi = 0 is optimal)
    body["goal"].update({"y": 0.4 * T, "v": 0.4})
    job = wait(base_url, accepted(base_url, body))
    assert job["status"] == "done", job["error"]
    assert_closed_form(body, job["result"])
    png = httpx.get(f"{base_url}/jobs/{job['id']}/plot", timeout=60)
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    svg = _post(base_url, body, "/plot?format=svg")
    assert svg.status_code == 200 and b"<svg" in svg.content[:2000]


# ------------------------------------------------- a current that depends on x, y and t (NEROV)

CURRENT: dict[str, str | float] = {"x": "0.3 + 0.02*y", "y": "-0.01*x + 0.1*sin(0.2*t)"}
NEROV_T = 15.0


def sheared_field(x: float, y: float, t: float) -> tuple[Any, Any, Any]:
    """CURRENT by hand: V, its Jacobian in (x, y), its t-rate."""
    vel = np.array([0.3 + 0.02 * y, -0.01 * x + 0.1 * math.sin(0.2 * t)])
    jac = np.array([[0.0, 0.02], [-0.01, 0.0]])
    return vel, jac, np.array([0.0, 0.02 * math.cos(0.2 * t)])


def nerov_body(current: dict[str, str | float] | None) -> dict[str, Any]:
    return {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 15, "y": 10},
        "horizon": NEROV_T,
        "current": current,
        "method": "collocation",
        "options": {"nodes": 100, "samples": 2001},
    }


def resimulated_gap(plan: dict[str, Any], field: Field) -> float:
    """Largest position gap (m) at the samples between the returned trajectory and the
    returned controls (interpolated linearly) integrated by the oracle's model in ``field``."""
    c, traj = plan["controls"], plan["trajectory"]
    tc = np.asarray(c["t"])
    tau = np.vstack([c["X"], c["Y"], c["Z"]])

    def controls(t: float) -> Any:
        return np.array([np.interp(t, tc, row) for row in tau])

    t = np.asarray(traj["t"])
    x = np.vstack([traj[k] for k in STATE_NAMES])
    rhs = relative_velocity_rhs(field, controls)
    sol = solve_ivp(rhs, (t[0], t[-1]), x[:, 0], method="DOP853", rtol=1e-10, atol=1e-10, t_eval=t)
    assert sol.success, sol.message
    return float(np.max(np.hypot(*(sol.y[:2] - x[:2]))))


def test_position_dependent_current_resimulated(base_url: str) -> None:
    still = _post(base_url, nerov_body(None)).json()
    moving = _post(base_url, nerov_body(CURRENT)).json()
    assert still["status"] == moving["status"] == "optimal", (still["message"], moving["message"])
    floor = resimulated_gap(still, still_water)
    gap = resimulated_gap(moving, sheared_field)
    assert gap <= 5 * max(floor, 1e-6), (gap, floor)
    assert resimulated_gap(moving, still_water) > 0.5
    # the service's own re-simulation (with the current) agrees
    assert moving["solver"]["dynamics_max_position_gap"] < 1e-3
    assert moving["solver"]["current"] == {**CURRENT, "uniform": False, "steady": False}
    assert "current" not in still["solver"] or still["solver"]["current"] is None


# ------------------------------------------------------------------------------ tracking


def tracked(base_url: str, tracking: dict[str, Any]) -> dict[str, Any]:
    body = nerov_body({"x": 0.3, "y": -0.1})
    body["options"]["samples"] = 51
    body["tracking"] = tracking
    resp = _post(base_url, body)
    assert resp.status_code == 200, resp.text[:300]
    block: dict[str, Any] = resp.json()["tracking"]
    return block


def test_tracking_plant_is_in_the_request_current_by_default(base_url: str) -> None:
    default = tracked(base_url, {})
    explicit = tracked(base_url, {"current": {"x": 0.3, "y": -0.1}})
    still = tracked(base_url, {"current": {"x": 0, "y": 0}})
    assert default["rms_position_error"] == explicit["rms_position_error"]
    assert default["rms_position_error"] != still["rms_position_error"]


def test_tracking_current_may_depend_on_position(base_url: str) -> None:
    block = tracked(base_url, {"current": {"x": "0.3 + 0.001*x", "y": -0.1}})
    assert block["max_position_error"] < 1.0


# ------------------------------------------------------------------------------ the 422s


@pytest.mark.parametrize(
    ("current", "where"),
    [
        ({"x": "import os", "y": 0}, "current.x"),
        ({"x": 0, "y": "z + 1"}, "current.y"),
        ({"x": "x**t", "y": 0}, "current.x"),
        ({"x": "__import__('os')", "y": 0}, "current.x"),
        ({"x": [0.1], "y": 0}, "current.x"),
        ({"x": 0, "y": "1/x"}, "current.y"),  # infinite at the start, x = 0
        ({"x": "100*sin(y)", "y": 0}, "current.x"),  # faster than any sea
        ({"x": 0, "y": 0, "z": 1}, "current.z"),
        ({"x": "nan", "y": 0}, "current.x"),
    ],
)
def test_bad_current_is_422(base_url: str, current: dict[str, Any], where: str) -> None:
    body = closed_form_body((0.0, 0.0))
    body["current"] = current
    problem = assert_problem(_post(base_url, body), 422)
    assert where in problem["detail"], problem["detail"]
    assert_problem(_post(base_url, body, "/jobs"), 422)


def test_ics_with_a_current_is_422(base_url: str) -> None:
    body = example("ics")
    body["method"] = "ics"
    body["current"] = {"x": 0.2, "y": 0}
    problem = assert_problem(_post(base_url, body), 422)
    assert "current" in problem["detail"], problem["detail"]


@pytest.mark.parametrize("law", ["2.1*t + x", "11 - y"])
def test_position_stays_out_of_obstacle_laws(base_url: str, law: str) -> None:
    """x and y are names only in a current: an obstacle law with them is still a 422."""
    body = copy.deepcopy(example("case1"))
    body["current"] = {"x": "0.1*x", "y": 0}
    body["obstacles"][0]["x"] = law
    problem = assert_problem(_post(base_url, body), 422)
    assert "obstacles[0].x" in problem["detail"], problem["detail"]
