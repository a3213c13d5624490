"""Charts and zones through a real server: examples/harbour.json answers optimal, positions come
back in lat/lon, and every bad geometry or position is a 422 naming its field."""

from __future__ import annotations

import copy
from typing import Any

import httpx
import numpy as np
import pytest
import shapely
from shapely.geometry import shape

from solvers.model.frame import Frame
from tests.problems import assert_problem, example

SQUARE = {"type": "Polygon", "coordinates": [[[4, 4], [7, 4], [7, 7], [4, 7], [4, 4]]]}


def _quick(body: dict[str, Any]) -> dict[str, Any]:
    body = copy.deepcopy(body)
    body["method"] = "collocation"
    return body


def _with_zone(geometry: dict[str, Any], **extra: Any) -> dict[str, Any]:
    body = _quick(example("case1"))
    body["obstacles"] = []
    body["zones"] = [{"name": "pier", "geometry": geometry, "clearance": 1.0}]
    body.update(extra)
    return body


def test_the_harbour_plans_optimal_out_through_the_gap(base_url: str) -> None:
    req = example("harbour")
    resp = httpx.post(base_url + "/plan", json=req, timeout=180)
    assert resp.status_code == 200, resp.text[:500]
    body = resp.json()
    assert body["status"] == "optimal", body["message"]
    names = {c["name"]: c for c in body["clearance"]}
    assert {"vessel", "breakwater", "pier", "island", "region"} <= names.keys()
    assert all(c["satisfied"] and c["proven"] for c in body["clearance"])
    tr = body["trajectory"]
    # the answer's lat/lon are the plane's positions mapped back (pyproj, independently here)
    o = req["frame"]["origin"]
    x, y = Frame(o["lat"], o["lon"]).to_local(tr["lat"], tr["lon"])
    assert np.max(np.hypot(x - np.array(tr["x"]), y - np.array(tr["y"]))) < 1e-3
    assert tr["lat"][0] == pytest.approx(req["start"]["lat"], abs=1e-9)
    assert all(0 <= h < 360 for h in tr["heading"])
    # an independent scan of the breakwater in lon/lat: the path crosses it only through the gap
    bw = shape(req["zones"][0]["geometry"])
    line = shapely.LineString(list(zip(tr["lon"], tr["lat"], strict=True)))
    assert not line.intersects(bw)
    # the indirect method has no costate term for zones: said, not silently skipped
    assert any("no costate term" in w for w in body["warnings"])
    assert body["cross_check"]["checked_by_collocation_only"] == [
        "breakwater",
        "pier",
        "island",
        "region",
    ]
    assert body["cross_check"]["indirect_objective"] is None


def test_a_plan_without_a_frame_has_no_chart_positions(base_url: str) -> None:
    body = httpx.post(base_url + "/plan", json=_with_zone(SQUARE), timeout=120).json()
    assert body["status"] == "optimal", body["message"]
    assert not {"lat", "lon", "heading"} & body["trajectory"].keys()
    (zone,) = body["clearance"]
    assert zone["name"] == "pier" and zone["satisfied"]
    assert zone["lower_bound"] <= zone["min_distance"]


BOWTIE = {"type": "Polygon", "coordinates": [[[4, 4], [7, 7], [7, 4], [4, 7], [4, 4]]]}
TWO_POINTS = {"type": "Polygon", "coordinates": [[[4, 4], [7, 7], [4, 4], [7, 7], [4, 4]]]}
OPEN = {"type": "Polygon", "coordinates": [[[4, 4], [7, 4], [7, 7], [4, 7], [4, 5]]]}
POINT = {"type": "Point", "coordinates": [4, 4]}


@pytest.mark.parametrize(
    ("body", "where", "what"),
    [
        (_with_zone(BOWTIE), "zones[0].geometry", "Self-intersection"),
        (_with_zone(TWO_POINTS), "zones[0].geometry.coordinates[0]", "3 distinct"),
        (_with_zone(OPEN), "zones[0].geometry.coordinates[0]", "closed"),
        (_with_zone(POINT), "zones[0].geometry", "Polygon"),
        (
            _with_zone({"type": "Polygon", "coordinates": [[[-1, -1], [1, -1], [1, 1], [-1, -1]]]}),
            "start",
            "pier",
        ),
        (
            _with_zone(
                SQUARE,
                region={
                    "geometry": {
                        "type": "Polygon",
                        "coordinates": [[[-4, -4], [12, -4], [12, 14], [-4, 14], [-4, -4]]],
                    },
                    "margin": 3.0,
                },
            ),
            "goal",
            "margin",
        ),
    ],
)
def test_bad_zones_are_422_naming_the_field(
    base_url: str, body: dict[str, Any], where: str, what: str
) -> None:
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    locs = [e.get("loc") for e in problem.get("errors", [])]
    text = problem["detail"] + " " + " ".join(str(e) for e in problem.get("errors", []))
    assert any(str(loc).startswith(where) for loc in locs) or where in text, problem
    assert what in text, problem


def test_chart_positions_need_a_frame_and_stay_near_it(base_url: str) -> None:
    body = _quick(example("case1"))
    body["start"] = {"lat": 59.9, "lon": 10.7}
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert "needs a frame" in str(problem)
    body["frame"] = {"origin": {"lat": 59.0, "lon": 10.7}}  # the start 100 km north of it
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert "start" in str(problem) and "km from the frame's origin" in str(problem)
