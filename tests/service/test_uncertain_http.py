"""Uncertain tracks through a real server: sigma = 0 is today's plan, a widened keep-out's
clearance entry is clearance + k sigma at the closest approach, the indirect method says it
has no term for it, and a sigma list of the wrong length is a 422 naming the track."""

from __future__ import annotations

import copy
from typing import Any

import httpx
import numpy as np
import pytest

from tests.problems import assert_problem, example


def _case1_track(**track: Any) -> dict[str, Any]:
    body = copy.deepcopy(example("case1"))
    body["method"] = "collocation"
    t = np.linspace(0.0, 10.0, 9)
    body["obstacles"][0] = {
        "name": "ob1",
        "track": {"t": t.tolist(), "x": (2.1 * t).tolist(), "y": (11 - 2.1 * t).tolist(), **track},
        "clearance": 4.0,
    }
    return body


def _plan(base_url: str, body: dict[str, Any]) -> dict[str, Any]:
    resp = httpx.post(base_url + "/plan", json=body, timeout=180)
    assert resp.status_code == 200, resp.text[:500]
    answer: dict[str, Any] = resp.json()
    return answer


def test_sigma_zero_is_todays_plan_and_sigma_widens_the_keep_out(base_url: str) -> None:
    today = _plan(base_url, _case1_track())
    zero = _plan(base_url, _case1_track(sigma=[0.0] * 9))
    assert today["status"] == zero["status"] == "optimal"
    assert zero["energy"]["objective"] == pytest.approx(today["energy"]["objective"], rel=1e-12)
    body = _case1_track(sigma=[0.2] * 9, growth=0.05)
    body["options"]["uncertainty_factor"] = 1.5
    wide = _plan(base_url, body)
    assert wide["status"] == "optimal", wide["message"]
    (entry,) = wide["clearance"]
    assert entry["required"] == pytest.approx(4.0 + 1.5 * 0.2, rel=1e-12)  # t* within the track
    assert entry["satisfied"] and entry["proven"]
    assert entry["lower_bound"] >= entry["required"] * (1 - 1e-6)
    assert wide["energy"]["objective"] > today["energy"]["objective"]


def test_the_indirect_method_has_no_term_for_a_widening_keep_out(base_url: str) -> None:
    body = _case1_track(sigma=[0.2] * 9)
    body["method"] = "both"
    answer = _plan(base_url, body)
    assert answer["status"] == "optimal"
    assert answer["solver"]["indirect"]["status"] == "not_run"
    assert any("ob1" in w and "costate" in w for w in answer["warnings"]), answer["warnings"]


def test_a_sigma_of_the_wrong_length_is_a_422(base_url: str) -> None:
    body = _case1_track(sigma=[0.2] * 3)
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert any(
        e["loc"] == "obstacles[0].track" and "sigma" in e["msg"] for e in problem["errors"]
    ), problem
    body = _case1_track(growth=-1.0)
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert any(e["loc"] == "obstacles[0].track.growth" for e in problem["errors"]), problem
    body = copy.deepcopy(example("case1"))
    body["options"]["uncertainty_factor"] = -1
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert any(e["loc"] == "options.uncertainty_factor" for e in problem["errors"]), problem


def test_a_start_inside_the_widened_keep_out_is_a_422(base_url: str) -> None:
    """A static track 5 m from the start with clearance 2 m: clear as reported, inside once
    widened by k sigma = 2 x 2 m."""
    body = copy.deepcopy(example("case1"))
    body["method"] = "collocation"
    body["obstacles"] = [
        {
            "name": "buoy",
            "track": {"t": [0.0, 10.0], "x": [-5.0, -5.0], "y": [0.0, 0.0], "sigma": [2.0, 2.0]},
            "clearance": 2.0,
        }
    ]
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=60), 422)
    assert any(e["loc"] == "start" and "widened keep-out" in e["msg"] for e in problem["errors"]), (
        problem
    )
    body["options"]["uncertainty_factor"] = 0  # as reported: plannable
    assert _plan(base_url, body)["status"] == "optimal"


def test_the_page_gets_the_widening_radius_from_obstacles(base_url: str) -> None:
    track = {"t": [0.0, 10.0], "x": [0.0, 5.0], "y": [0.0, 0.0], "sigma": [0.5, 1.0], "growth": 0.2}
    req = {"obstacles": [{"name": "c", "track": {**track, "extrapolate": "constant_velocity"},
                          "clearance": 2.0}], "times": [0.0, 5.0, 10.0, 20.0]}  # fmt: skip
    body = httpx.post(base_url + "/obstacles", json=req, timeout=30).json()
    (ob,) = body["obstacles"]
    assert ob["radius"] == pytest.approx([3.0, 3.5, 4.0, 4.0 + 2 * 0.2 * 10])
    req["uncertainty_factor"] = 0
    (ob,) = httpx.post(base_url + "/obstacles", json=req, timeout=30).json()["obstacles"]
    assert ob["radius"] is None
