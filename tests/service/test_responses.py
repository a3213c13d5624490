"""The /plan answer as the service builds it: once, without pydantic on the way out, so it
must be exactly what the schema says; and the request validated once (in the route)."""

from __future__ import annotations

import json
import pickle
from typing import Any

import httpx
import jsonschema_rs
import pytest

from schemas.plan import PlanRequest
from schemas.response import PlanResponse
from service.inputs import plan_job as jobs
from service.inputs import problems
from service.inputs.plan_job import plan_job
from service.outputs.responses import json_safe, no_plan_body, to_json
from service.work import planning

SMALL: dict[str, Any] = {
    "start": {"x": 0, "y": 0},
    "goal": {"x": 4, "y": 3},
    "horizon": 6,
    "obstacles": [{"name": "rock", "x": "2 + 0.1*t", "y": 1, "clearance": 1}],
    "limits": {"X": 700},
    "options": {"nodes": 20, "samples": 11, "max_starts": 1},
}


def _strictly_equal(a: Any, b: Any, where: str = "body") -> None:
    """Equal values of equal JSON types (4 and 4.0 differ), dicts in the same key order."""
    assert type(a) is type(b), (where, a, b)
    if isinstance(a, dict):
        assert list(a) == list(b), (where, list(a), list(b))
        for k in a:
            _strictly_equal(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _strictly_equal(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def _as_pydantic_would(body: dict[str, Any]) -> dict[str, Any]:
    """The body through PlanResponse and back, as the service answered before it skipped
    that step (its JSON types: a float field holds a float; the solver report's keys that do
    not apply are absent, not null)."""
    model = PlanResponse.model_validate(body)
    out: dict[str, Any] = json.loads(json.dumps(model.model_dump(exclude_unset=True)))
    return out


@pytest.fixture(scope="module")
def response_schema(base_url: str) -> jsonschema_rs.Validator:
    document = httpx.get(base_url + "/openapi.json", timeout=10).json()
    schema = {
        "$ref": "#/components/schemas/PlanResponse",
        "components": document["components"],
    }
    return jsonschema_rs.Draft202012Validator(schema)


#: Beside the method: a free arrival time and a current (the report's free_time, current).
FREE_IN_CURRENT = {"horizon": {"min": 5, "max": 8}, "time_weight": 1e3, "current": {"x": 0.1}}


@pytest.mark.parametrize(
    ("method", "more"),
    [("collocation", {}), ("both", {}), ("indirect", {}), ("both", FREE_IN_CURRENT)],
)
def test_plan_answer_is_what_the_schema_says(
    base_url: str, response_schema: jsonschema_rs.Validator, method: str, more: dict[str, Any]
) -> None:
    body = {**SMALL, "method": method, "tracking": {"dt": 0.05}, **more}
    resp = httpx.post(base_url + "/plan", json=body, timeout=120)
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"] == "application/json"
    data = resp.json()
    errors = [e.message for e in response_schema.iter_errors(data)]
    assert not errors, errors[:5]
    assert data["status"] == "optimal", data["message"]
    _strictly_equal(data, _as_pydantic_would(data))
    assert (data["cross_check"] is None) == (method != "both")
    assert data["tracking"] is not None and data["tracking"]["reference"] == "smooth"


def test_no_plan_answer_is_what_the_schema_says(
    response_schema: jsonschema_rs.Validator,
) -> None:
    req = PlanRequest.model_validate(SMALL)
    data = json.loads(to_json(no_plan_body(req.method, req.options.max_wall_time, 12.3)))
    assert not list(response_schema.iter_errors(data))
    _strictly_equal(data, _as_pydantic_would(data))
    assert data["status"] == "time_limit" and data["energy"] is None


def test_json_is_compact_utf8_and_has_no_non_finite_numbers() -> None:
    raw = to_json({"a": [1.5, float("nan")], "b": "ü", "c": float("inf")})
    assert raw == '{"a":[1.5,null],"b":"ü","c":null}'.encode()
    assert json_safe({"kept": 1.0, "dropped": float("nan"), "list": [float("inf")]}) == {
        "kept": 1.0,
        "list": [None],
    }


def test_the_worker_neither_validates_nor_translates_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """POST /plan validates the request, translates it (a PlanJob) and proves it plannable in
    the route; the worker gets the job (pickled) and answers without doing any of it again."""
    req = PlanRequest.model_validate({**SMALL, "method": "collocation"})
    crossed = pickle.loads(pickle.dumps(plan_job(req)))
    assert crossed.problem.obstacles[0].name == "rock"
    checks: list[object] = []
    real_check = problems.check_problem
    monkeypatch.setattr(problems, "check_problem", lambda p: checks.append(p) or real_check(p))

    def refuse(*_: Any, **__: Any) -> Any:
        raise AssertionError("validated or translated again")

    monkeypatch.setattr(PlanRequest, "model_validate", refuse)
    monkeypatch.setattr(PlanRequest, "model_validate_json", refuse)
    for name in ("build_problem", "method_options"):
        monkeypatch.setattr(jobs, name, refuse)
    monkeypatch.setattr(planning, "plan_job", refuse)
    data = json.loads(planning.answer_plan(crossed))
    assert checks == []
    assert data["status"] == "optimal" and len(data["trajectory"]["t"]) == 11
    # a stored job's payload is validated, translated and checked, as before
    monkeypatch.undo()
    monkeypatch.setattr(problems, "check_problem", lambda p: checks.append(p) or real_check(p))
    again = planning.run_plan(req.model_dump(mode="json"))
    assert len(checks) == 1
    assert again["energy"] == pytest.approx(data["energy"], rel=1e-6)


def test_an_invalid_request_still_names_the_field(base_url: str) -> None:
    body = {**SMALL, "options": {**SMALL["options"], "nodes": "many"}}
    resp = httpx.post(base_url + "/plan", json=body, timeout=30)
    assert resp.status_code == 422
    assert resp.json()["errors"][0]["loc"] == "options.nodes"


def test_the_schema_mirrors_the_solver_report() -> None:
    """Every figure of the solvers' report has its field in the response schema, in the order
    the report writes it (so a body through the schema keeps its key order)."""
    from dataclasses import fields

    from schemas import report as out
    from solvers import report as rep

    flat = [
        rep.SearchReport,
        rep.ChosenReport,
        rep.IndirectReport,
        rep.NlpReport,
        rep.VerificationReport,
    ]
    order = list(out.PlanFigures.model_fields)
    for stage in flat:
        names = [f.name for f in fields(stage)]
        assert set(names) <= set(order), (stage, set(names) - set(order))
        if stage is not rep.SearchReport:  # its backend and linear_solver come first
            assert sorted(names, key=order.index) == names, stage
    nested = {
        rep.BudgetReport: out.BudgetOut,
        rep.IcsReport: out.IcsOut,
        rep.EvaluationReport: out.EvaluationOut,
        rep.TransversalityReport: out.TransversalityOut,
        rep.FreeTimeReport: out.FreeTimeOut,
        rep.CurrentReport: out.CurrentOut,
        rep.BackstopReport: out.BackstopOut,
        rep.WarmStartReport: out.WarmStartOut,
    }
    for stage, model in nested.items():
        assert [f.name for f in fields(stage)] == list(model.model_fields), stage
    assert {"budget", "ics", "terminal_error"} <= set(out.PlanFigures.model_fields)
    extra = ["indirect", "current", "free_time", "backstop"]
    assert list(out.SolverReport.model_fields)[-4:] == extra
