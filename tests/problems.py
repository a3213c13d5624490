"""Shared scenario factories for the tests."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import httpx

from solvers.model.problem import Problem
from solvers.model.vehicle import VehicleParams
from solvers.motion import compile_law
from solvers.obstacles import MovingCircle, moving_circle

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PROBLEM_JSON = "application/problem+json"
# what must never show in an error body: tracebacks, source paths, the checkout's location
_LEAKS = re.compile(r"Traceback|File \"|\.py\b|site-packages|" + re.escape(str(EXAMPLES.parent)))


def assert_problem(resp: httpx.Response, status: int | None = None) -> dict[str, Any]:
    """A problem+json (RFC 9457) body without internals, of the given status (or any 4xx)."""
    if status is None:
        assert 400 <= resp.status_code < 500, (resp.status_code, resp.text[:300])
    else:
        assert resp.status_code == status, (resp.status_code, resp.text[:300])
    assert resp.headers["content-type"].startswith(PROBLEM_JSON), resp.headers
    body: dict[str, Any] = resp.json()
    assert {"type", "title", "status", "detail"} <= body.keys()
    assert body["status"] == resp.status_code
    assert not _LEAKS.search(resp.text), resp.text[:300]
    return body


def example(name: str) -> dict[str, Any]:
    """A request body from examples/ (the paper's cases)."""
    data: dict[str, Any] = json.loads((EXAMPLES / f"{name}.json").read_text())
    return data


def double_integrator(mass: float = 100.0) -> VehicleParams:
    """Equal surge and sway mass, no Coriolis, no damping: m x'' = X, m y'' = Y."""
    return VehicleParams(
        mass=(mass, mass, 10.0),
        coriolis=(0.0, 0.0, 0.0),
        linear_damping=(0.0, 0.0, 0.0),
        quadratic_damping=(0.0, 0.0, 0.0),
    )


def obstacle(name: str, x: str | float, y: str | float, clearance: float) -> MovingCircle:
    return moving_circle(name, compile_law(x), compile_law(y), clearance)


def case1(clearance: float = 4.0) -> Problem:
    """The paper's case 1 (clearance not stated in the paper; 4 m here)."""
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 10, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(obstacle("ob1", "2.1*t", "11 - 2.1*t", clearance),),
        limits=(700.0, None, None),
    )


def rest_to_rest(lx: float, ly: float, horizon: float, mass: float = 100.0) -> Problem:
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(lx, ly, 0, 0, 0, 0),
        horizon=horizon,
        vehicle=double_integrator(mass),
    )
