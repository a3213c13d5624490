"""Obstacles as sampled tracks over real HTTP: /plan, /jobs, /plot, /obstacles and the 422s."""

from __future__ import annotations

import copy
from typing import Any

import httpx
import numpy as np
import pytest

from schemas.plan import PlanRequest
from service.config import Settings
from service.inputs.request_bounds import BoundExceeded, check_request_bounds
from tests.problems import assert_problem, example
from tests.service.test_jobs import accepted, wait


def _quick(body: dict[str, Any]) -> dict[str, Any]:
    body = copy.deepcopy(body)
    body["method"] = "collocation"
    body["options"] = {"nodes": 40, "samples": 51, "max_wall_time": 30}
    return body


def _linear_track(times: list[float], **extra: Any) -> dict[str, Any]:
    """case 1's obstacle (x = 2.1 t, y = 11 - 2.1 t) as samples at ``times``."""
    t = np.asarray(times)
    return {"t": times, "x": (2.1 * t).tolist(), "y": (11 - 2.1 * t).tolist(), **extra}


def _with_track(track: dict[str, Any]) -> dict[str, Any]:
    body = _quick(example("case1"))
    body["obstacles"] = [{"name": "ob1", "track": track, "clearance": 4.0}]
    return body


def test_plan_with_a_track_is_the_laws_plan(base_url: str) -> None:
    law = httpx.post(base_url + "/plan", json=_quick(example("case1")), timeout=120).json()
    body = _with_track(_linear_track([0.0, 2.5, 5.0, 7.5, 10.0]))
    track = httpx.post(base_url + "/plan", json=body, timeout=120).json()
    assert law["status"] == track["status"] == "optimal", track["message"]
    assert track["energy"]["objective"] == pytest.approx(law["energy"]["objective"], rel=1e-9)
    assert track["clearance"][0]["satisfied"] and track["clearance"][0]["proven"]
    assert track["clearance"][0]["lower_bound"] == pytest.approx(
        law["clearance"][0]["lower_bound"], abs=1e-9
    )
    assert not any("track" in w for w in track["warnings"])


def test_example_track_plans_and_plots(base_url: str) -> None:
    body = example("track")
    assert "track" in body["obstacles"][0]
    plan = httpx.post(base_url + "/plan", json=_quick(body), timeout=120).json()
    assert plan["status"] == "optimal", plan["message"]
    assert plan["clearance"][0]["satisfied"]
    resp = httpx.post(base_url + "/plot", json=_quick(body), timeout=120)
    assert resp.status_code == 200, resp.text[:300]
    assert resp.headers["content-type"] == "image/png" and resp.content[:4] == b"\x89PNG"


def test_job_with_an_extrapolated_track_warns(base_url: str) -> None:
    body = _with_track(_linear_track([0.0, 3.0, 6.0], extrapolate="constant_velocity"))
    job = wait(base_url, accepted(base_url, body), timeout=120)
    assert job["status"] == "done", job["error"]
    result = job["result"]
    assert result["status"] == "optimal", result["message"]
    (warning,) = [w for w in result["warnings"] if "track" in w]
    assert "ob1" in warning and "[6, 10] s" in warning and "constant velocity" in warning
    # extrapolating a straight line at its velocity is the line: the law's objective
    law = httpx.post(base_url + "/plan", json=_quick(example("case1")), timeout=120).json()
    assert result["energy"]["objective"] == pytest.approx(law["energy"]["objective"], rel=1e-9)


def test_obstacles_endpoint_evaluates_the_interpolant(base_url: str) -> None:
    track = _linear_track([0.0, 4.0, 10.0])
    resp = httpx.post(
        base_url + "/obstacles",
        json={"obstacles": [{"track": track, "clearance": 4.0}], "times": [0.0, 1.0, 9.5]},
        timeout=30,
    )
    assert resp.status_code == 200, resp.text
    (ob,) = resp.json()["obstacles"]
    assert ob["x"] == pytest.approx([0.0, 2.1, 19.95], abs=1e-12)
    assert ob["y"] == pytest.approx([11.0, 8.9, -8.95], abs=1e-12)
    outside = {"obstacles": [{"track": track}], "times": [11.0]}
    body = assert_problem(httpx.post(base_url + "/obstacles", json=outside, timeout=30), 422)
    assert "obstacles[0].track" in body["detail"]


@pytest.mark.parametrize(
    ("track", "where", "what"),
    [
        ({"t": [0.0], "x": [0.0], "y": [0.0]}, "obstacles[0].track.t", "at least 2"),
        ({"t": [0.0, 5.0, 5.0], "x": [0, 1, 2], "y": [0, 1, 2]}, "obstacles[0].track", "strictly"),
        ({"t": [0, 5, 10], "x": [0, 1], "y": [0, 1, 2]}, "obstacles[0].track", "2 x values"),
        ({"t": [1.0, 10.0], "x": [0.0, 1.0], "y": [0.0, 1.0]}, "obstacles[0].track", "covers"),
        ({"t": [0.0, 9.0], "x": [0.0, 1.0], "y": [0, 1]}, "obstacles[0].track", "[0, 9] s"),
        (
            {"t": [0.0, 10.0], "x": [0.0, 1.0], "y": [0, 1], "extrapolate": "linear"},
            "obstacles[0].track.extrapolate",
            "constant_velocity",
        ),
    ],
)
def test_bad_tracks_are_422_naming_the_field(
    base_url: str, track: dict[str, Any], where: str, what: str
) -> None:
    resp = httpx.post(base_url + "/plan", json=_with_track(track), timeout=30)
    body = assert_problem(resp, 422)
    assert where in body["detail"] and what in body["detail"], body["detail"]


def test_laws_and_track_together_or_neither_are_422(base_url: str) -> None:
    body = _with_track(_linear_track([0.0, 10.0]))
    body["obstacles"][0]["x"] = "2.1*t"
    detail = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)["detail"]
    assert "obstacles[0]" in detail and "not both" in detail
    body["obstacles"][0] = {"x": "2.1*t", "clearance": 4.0}
    detail = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)["detail"]
    assert "missing the motion law y" in detail


def test_track_sample_count_is_a_setting() -> None:
    req = PlanRequest.model_validate(_with_track(_linear_track([0.0, 2.0, 4.0, 6.0, 10.0])))
    check_request_bounds(req, Settings(max_track_samples=5))
    with pytest.raises(BoundExceeded) as info:
        check_request_bounds(req, Settings(max_track_samples=4))
    assert info.value.loc == ("obstacles", 0, "track", "t")
    assert info.value.setting == "AUVPLAN_MAX_TRACK_SAMPLES"
