"""What a person meets when a request is wrong: messages in the request's own terms (no
pydantic internals), 400 for a body that is not JSON, a hint about the content type, and a
warning for a heading that looks like degrees."""

from __future__ import annotations

import copy
import math

import httpx

from schemas.plan import PlanRequest
from service.inputs.problems import heading_warnings
from tests.problems import assert_problem, example


def test_an_unknown_vehicle_name_lists_the_alternatives(base_url: str) -> None:
    body = {**example("case1"), "vehicle": "nerovv"}
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert problem["detail"] == (
        "vehicle: should be 'nerov' or an object of VehicleIn's fields; got 'nerovv'"
    )
    assert [e["loc"] for e in problem["errors"]] == ["vehicle"]


def test_a_wrong_vehicle_field_is_named_without_the_union(base_url: str) -> None:
    body = {**example("case1"), "vehicle": {"mass": "heavy"}}
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert problem["errors"][0]["loc"] == "vehicle.mass", problem
    assert "VehicleIn" not in problem["detail"] and "literal" not in problem["detail"]


def test_broken_json_is_400_naming_where(base_url: str) -> None:
    resp = httpx.post(
        base_url + "/plan",
        content=b'{"start": {"x": 1,, "y": 2}}',
        headers={"content-type": "application/json"},
        timeout=30,
    )
    problem = assert_problem(resp, 400)
    assert problem["detail"].startswith("body: the body is not valid JSON at character 18 ")
    assert problem["type"] == "/problems/invalid-json"


def test_a_form_encoded_body_gets_a_hint(base_url: str) -> None:
    resp = httpx.post(base_url + "/plan", data={"horizon": "10"}, timeout=30)
    problem = assert_problem(resp, 422)
    assert "Content-Type: application/json" in problem["detail"]
    assert "application/x-www-form-urlencoded" in problem["detail"]


def test_a_json_body_gets_no_content_type_hint(base_url: str) -> None:
    body = {**example("case1"), "horizon": -1}
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert "Content-Type" not in problem["detail"]


def test_a_start_inside_a_keep_out_reads_well(base_url: str) -> None:
    problem = assert_problem(httpx.post(base_url + "/plan", json=example("case3"), timeout=30))
    assert "inside the keep-out of obstacle 'ob3' at t = " in problem["detail"], problem
    assert "''" not in problem["detail"]


def test_a_heading_beyond_a_turn_is_warned_about() -> None:
    body = copy.deepcopy(example("case1"))
    body["start"]["psi"] = 90
    body["goal"]["psi"] = -2 * math.pi  # a full turn exactly: a radian heading, no warning
    warnings = heading_warnings(PlanRequest.model_validate(body))
    assert warnings == [
        "start.psi = 90 rad is more than a full turn: headings are in radians "
        "(if 90 was meant in degrees, it is 1.571 rad)"
    ]
    assert heading_warnings(PlanRequest.model_validate(example("case1"))) == []
