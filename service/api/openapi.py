"""The OpenAPI document as generated clients and the docs page need it, made from FastAPI's:
working request examples (the paper's case 1 for plans), images as binary strings with only
the image types listed, a job's ``result`` typed as the /plan response and its ``error`` as the
problem document, the ``Location`` header of a 202 that made one resource, and one tag per
operation (the docs page lists an operation under each of its tags)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "examples"
_REF = "#/components/schemas/"
_BINARY = {"type": "string", "format": "binary"}
_LOCATED = ("/jobs", "/ics/models")  # 202s with a Location header (a batch has many jobs)


def _example(name: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((EXAMPLES_DIR / f"{name}.json").read_text())
    return body


def request_examples() -> dict[tuple[str, str], Any]:
    """Request bodies by (method, path), each one the service answers with 2xx."""
    case1 = _example("case1")
    quick = copy.deepcopy(case1)
    quick["method"] = "collocation"
    ics = _example("ics")
    reference = {
        "t": [0, 2, 4, 6, 8, 10],
        "x": [0, 1, 2, 3, 4, 5],
        "y": [0, 0, 0, 0, 0, 0],
        "psi": [0, 0, 0, 0, 0, 0],
    }
    return {
        ("post", "/plan"): case1,
        ("post", "/plot"): case1,
        ("post", "/jobs"): case1,
        ("post", "/batch"): {"requests": [quick, {**quick, "horizon": 12.0}]},
        ("post", "/track"): {"reference": reference, "tracking": {"dt": 0.01}},
        ("post", "/obstacles"): {"obstacles": case1["obstacles"], "times": [0, 5, 10]},
        ("post", "/current"): {
            "current": {"x": "0.3 + 0.01*y", "y": "0.1*sin(0.5*t)"},
            "x": [0, 5, 10],
            "y": [0, 5, 10],
            "times": [0, 5, 10],
        },
        ("post", "/ics/models"): {
            "scenario": {k: ics[k] for k in ("start", "horizon", "obstacles")},
            "goal_region": {"x": [9.5, 10.5], "y": [12.5, 13.5]},
            "samples": 9,
        },
    }


def _nullable_ref(name: str, description: str) -> dict[str, Any]:
    return {"anyOf": [{"$ref": _REF + name}, {"type": "null"}], "description": description}


def _type_jobs(schemas: dict[str, Any]) -> None:
    for name in ("JobOut", "JobSummary"):
        props = schemas.get(name, {}).get("properties", {})
        if "result" in props:
            props["result"] = {
                "anyOf": [
                    {"$ref": _REF + "PlanResponse"},
                    {"$ref": _REF + "FleetResponse"},
                    {"type": "null"},
                ],
                "description": "the /plan response body (a fleet's for a fleet), once done",
            }
        if "error" in props:
            props["error"] = _nullable_ref("Problem", "problem details, when failed")


def _fix_operation(method: str, path: str, op: dict[str, Any], examples: dict[Any, Any]) -> None:
    tags = op.get("tags")
    if tags and len(tags) > 1:
        op["tags"] = [tags[-1]]  # the route's own tag, not its router's
    example = examples.get((method, path))
    body = op.get("requestBody", {}).get("content", {}).get("application/json")
    if example is not None and body is not None:
        body["example"] = example
    for code, response in op.get("responses", {}).items():
        content: dict[str, Any] = response.get("content", {})
        images = [t for t in content if t.startswith("image/")]
        if images:
            response["content"] = {t: {"schema": dict(_BINARY)} for t in images}
        if code == "202" and path in _LOCATED:
            response.setdefault("headers", {})["Location"] = {
                "description": "where to follow the created resource (GET it to poll)",
                "required": True,
                "schema": {"type": "string"},
            }
    if (method, path) == ("get", "/examples/{name}"):
        content = op["responses"]["200"].setdefault("content", {})
        content["application/json"] = {
            "schema": {"anyOf": [{"$ref": _REF + "PlanRequest"}, {"$ref": _REF + "FleetRequest"}]}
        }


def for_clients(schema: dict[str, Any]) -> dict[str, Any]:
    """Apply the changes of the module docstring to an OpenAPI document (in place)."""
    examples = request_examples()
    for path, operations in schema.get("paths", {}).items():
        for method, op in operations.items():
            _fix_operation(method, path, op, examples)
    _type_jobs(schema.setdefault("components", {}).setdefault("schemas", {}))
    return schema
