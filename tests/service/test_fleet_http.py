"""Fleets through a real server: vehicles swapping places head-on and across a square, a fleet
among a moving obstacle and a zone, and the fleet's bad inputs.

Every pair's distance is scanned independently of the certificate at the answer's samples
(each a value of the plans' own interpolants) and must never be below the separation; each
vehicle's controls are integrated again by the test's own model (solve_ivp) and must follow
its trajectory; the answer's closest pair is where the scan finds it.
"""

from __future__ import annotations

import copy
import itertools
import time
from typing import Any

import httpx
import numpy as np
import pytest

from tests.currents import still_water
from tests.service.test_currents_http import resimulated_gap

SAMPLES = 4001


def state(x: float, y: float) -> dict[str, float]:
    return {"x": x, "y": y}


def fleet(
    vehicles: list[tuple[str, tuple[float, float], tuple[float, float]]], **extra: Any
) -> dict[str, Any]:
    body: dict[str, Any] = {
        "vehicles": [{"name": n, "start": state(*a), "goal": state(*b)} for n, a, b in vehicles],
        "separation": 3.0,
        "horizon": 10.0,
        "options": {"samples": SAMPLES, "max_wall_time": 120},
    }
    body.update(extra)
    return body


def post(base_url: str, body: dict[str, Any]) -> httpx.Response:
    return httpx.post(base_url + "/plan", json=body, timeout=300)


def positions(answer: dict[str, Any]) -> dict[str, np.ndarray]:
    return {
        v["name"]: np.vstack([v["plan"]["trajectory"]["x"], v["plan"]["trajectory"]["y"]])
        for v in answer["vehicles"]
    }


def assert_fleet_proven(answer: dict[str, Any], separation: float) -> None:
    """Optimal, every pair scanned never below the separation, every vehicle re-simulated."""
    assert answer["status"] == "optimal", answer["message"]
    assert all(p["satisfied"] and p["proven"] for p in answer["pairs"])
    pos = positions(answer)
    n = len(pos)
    assert len(answer["pairs"]) == n * (n - 1) // 2
    least = np.inf
    for a, b in itertools.combinations(pos, 2):
        d = np.hypot(*(pos[a] - pos[b]))
        assert d.min() >= separation * (1 - 1e-6), (a, b, d.min())
        least = min(least, float(d.min()))
    closest = answer["closest"]
    assert least >= closest["lower_bound"] - 1e-9  # the proof's bound is below every sample
    assert closest["min_distance"] == pytest.approx(least, abs=1e-3)
    for v in answer["vehicles"]:
        plan = v["plan"]
        assert plan["status"] == "optimal", (v["name"], plan["message"])
        assert resimulated_gap(plan, still_water) < 1e-3, v["name"]
    energies = [v["plan"]["energy"]["objective"] for v in answer["vehicles"]]
    assert answer["total_energy"] == pytest.approx(sum(energies))


def test_two_vehicles_swap_places_head_on(base_url: str) -> None:
    body = fleet([("a", (0, 0), (10, 10)), ("b", (10, 10), (0, 0))])
    resp = post(base_url, body)
    assert resp.status_code == 200, resp.text[:500]
    answer = resp.json()
    assert_fleet_proven(answer, 3.0)
    assert answer["scheme"] == "joint" and sorted(answer["order"]) == ["a", "b"]
    # both share the detour: the pair's rows at the points keep 1 % more than the separation
    assert answer["closest"]["min_distance"] == pytest.approx(3.03, abs=2e-3)
    only = post(base_url, {**body, "scheme": "prioritized"}).json()
    assert_fleet_proven(only, 3.0)
    assert only["scheme"] == "prioritized"
    # alone they would meet in the middle: the separation is active
    assert only["closest"]["min_distance"] == pytest.approx(3.0, abs=1e-3)
    assert answer["total_energy"] < only["total_energy"]


def test_four_vehicles_swap_across_a_square(base_url: str) -> None:
    s = 12.0
    corners = [(0.0, 0.0), (s, 0.0), (s, s), (0.0, s)]
    vehicles = [(f"v{i}", corners[i], corners[(i + 2) % 4]) for i in range(4)]
    answer = post(base_url, fleet(vehicles, horizon=12.0)).json()
    assert_fleet_proven(answer, 3.0)


def test_a_fleet_among_a_moving_obstacle_and_a_zone(base_url: str) -> None:
    zone = {"type": "Polygon", "coordinates": [[[4, -6], [7, -6], [7, -3], [4, -3], [4, -6]]]}
    body = fleet(
        [("a", (0, 0), (10, 10)), ("b", (10, 10), (0, 0))],
        obstacles=[{"name": "ob1", "x": "2.1*t", "y": "11 - 2.1*t", "clearance": 2.0}],
        zones=[{"name": "pier", "geometry": zone, "clearance": 1.0}],
    )
    answer = post(base_url, body).json()
    assert_fleet_proven(answer, 3.0)
    for v in answer["vehicles"]:
        names = {c["name"] for c in v["plan"]["clearance"]}
        assert {"ob1", "pier"} <= names
        assert all(c["satisfied"] for c in v["plan"]["clearance"])
        # an independent scan of the moving obstacle from its law's text
        tr = v["plan"]["trajectory"]
        t = np.asarray(tr["t"])
        d = np.hypot(np.asarray(tr["x"]) - 2.1 * t, np.asarray(tr["y"]) - 11 + 2.1 * t)
        assert d.min() >= 2.0 * (1 - 1e-6)


def _problem(resp: httpx.Response) -> dict[str, Any]:
    assert resp.status_code == 422, resp.text[:300]
    assert resp.headers["content-type"].startswith("application/problem+json")
    return dict(resp.json())


def test_bad_fleets_are_422s_naming_which(base_url: str) -> None:
    close = fleet([("a", (0, 0), (10, 10)), ("b", (1, 1), (0, 10))])
    text = str(_problem(post(base_url, close)))
    assert "'a' and 'b'" in text and "start" in text and "vehicles" in text

    ends = fleet([("a", (0, 0), (10, 10)), ("b", (10, 0), (11, 11))])
    text = str(_problem(post(base_url, ends)))
    assert "goal" in text and "'a' and 'b'" in text

    twice = fleet([("a", (0, 0), (10, 10)), ("a", (10, 10), (0, 0))])
    text = str(_problem(post(base_url, twice)))
    assert "'a'" in text and "already" in text

    many = fleet([(f"v{i}", (5.0 * i, 0), (5.0 * i, 10)) for i in range(9)])
    text = str(_problem(post(base_url, many)))
    assert "9 vehicles" in text and "AUVPLAN_MAX_VEHICLES" in text

    lone = fleet([("a", (0, 0), (10, 10))])
    assert "vehicles" in str(_problem(post(base_url, lone)))

    stranger = copy.deepcopy(close)
    stranger["vehicles"][1]["start"] = state(20, 20)
    stranger["pairs"] = [{"vehicles": ["a", "c"], "separation": 4.0}]
    assert "'c'" in str(_problem(post(base_url, stranger)))


def test_a_single_plan_is_still_a_single_plan(base_url: str) -> None:
    body = {"start": state(0, 0), "goal": state(10, 10), "horizon": 10.0, "method": "collocation"}
    answer = post(base_url, body).json()
    assert answer["status"] == "optimal" and "trajectory" in answer and "vehicles" not in answer
    bad = dict(body, goal={"x": 1})
    problem = _problem(post(base_url, bad))
    assert "goal" in str(problem) and "~" not in str(problem)


def test_a_fleet_as_a_job(base_url: str) -> None:
    body = fleet([("a", (0, 0), (10, 10)), ("b", (10, 10), (0, 0))])
    resp = httpx.post(base_url + "/jobs", json=body, timeout=30)
    assert resp.status_code == 202, resp.text[:500]
    location = resp.headers["location"]
    deadline = time.monotonic() + 300
    while (job := httpx.get(base_url + location, timeout=30).json())["status"] in (
        "queued",
        "running",
    ):
        assert time.monotonic() < deadline
        time.sleep(0.5)
    assert job["status"] == "done", job
    assert_fleet_proven(job["result"], 3.0)
    # drawn (tests/service/test_fleet_plot.py reads the picture); exported as one collection
    picture = httpx.get(base_url + location + "/plot", timeout=120)
    assert picture.status_code == 200 and picture.headers["content-type"] == "image/png"
    export = httpx.get(base_url + location + "/export/geojson", timeout=120)
    assert export.status_code == 200, export.text[:300]
    paths = {
        f["properties"]["vehicle"]: f
        for f in export.json()["features"]
        if f["properties"]["kind"] == "path"
    }
    assert paths.keys() == {"a", "b"}
    for v in job["result"]["vehicles"]:
        xy = np.asarray(paths[v["name"]]["geometry"]["coordinates"])
        assert np.allclose(xy[:, 0], v["plan"]["trajectory"]["x"])
    one = httpx.get(base_url + location + "/export/ros-path", params={"vehicle": "b"}, timeout=120)
    assert one.status_code == 200, one.text[:300]
    assert len(one.json()["poses"]) == SAMPLES
    nobody = httpx.get(base_url + location + "/export/ros-path", timeout=30)
    assert "vehicle" in str(_problem(nobody))
    # a bad fleet is refused before it is queued
    close = fleet([("a", (0, 0), (10, 10)), ("b", (1, 1), (0, 10))])
    assert httpx.post(base_url + "/jobs", json=close, timeout=30).status_code == 422


def test_a_fleets_waypoints_keep_clear_of_the_other_vehicles(base_url: str) -> None:
    """The fleet's GeoJSON: every vehicle's waypoints are checked against the other vehicles
    (their answered tracks); scanned here, each vehicle's legs flown at their plan times keep
    the separation from the other's path."""
    body = fleet([("a", (0, 0), (10, 10)), ("b", (10, 10), (0, 0))])
    resp = httpx.post(
        base_url + "/export/geojson", json=body, params={"tolerance": 0.2}, timeout=300
    )
    assert resp.status_code == 200, resp.text[:300]
    features = resp.json()["features"]
    own = {(f["properties"]["vehicle"], f["properties"]["kind"]): f
           for f in features if "vehicle" in f["properties"]}  # fmt: skip
    assert {k for _, k in own} == {"path", "waypoints", "start", "goal"}
    for me, other in (("a", "b"), ("b", "a")):
        legs, path = own[(me, "waypoints")], own[(other, "path")]
        t_legs = np.asarray(legs["properties"]["t"])
        p_legs = np.asarray(legs["geometry"]["coordinates"]).T
        t = np.linspace(t_legs[0], t_legs[-1], 20001)
        px, py = np.interp(t, t_legs, p_legs[0]), np.interp(t, t_legs, p_legs[1])
        t_path = np.asarray(path["properties"]["t"])
        q = np.asarray(path["geometry"]["coordinates"]).T
        qx, qy = np.interp(t, t_path, q[0]), np.interp(t, t_path, q[1])
        assert np.min(np.hypot(px - qx, py - qy)) >= 3.0 - 1e-3, me
    missing = httpx.post(base_url + "/export/ros-path", json=body, timeout=30)
    assert "vehicle" in str(_problem(missing))
    stranger = httpx.post(
        base_url + "/export/geojson", json=body, params={"vehicle": "c"}, timeout=30
    )
    assert "'c'" in str(_problem(stranger))
