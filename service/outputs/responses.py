"""Response bodies of POST /plan, built once as plain JSON data and serialised once.

The bodies have exactly the fields, order and types of :class:`schemas.response.PlanResponse`
(the OpenAPI document's schema; ``tests/service/test_responses.py`` validates them against
it; the ``solver`` report's keys that do not apply are absent): the service builds them
itself from the solvers' results, so they are not validated again by pydantic on the way
out. Numbers are coerced to the schema's types here (``float`` where the schema says number,
``bool`` for booleans), numpy arrays become lists of floats. :func:`to_json` makes the bytes a
worker sends back (pydantic-core's serialiser, in the worker, so the event loop only passes
them on).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic_core import to_json as _core_to_json

from service.inputs.plan_job import Answering
from solvers.direct.planner import PlanResult
from solvers.model.frame import Frame
from solvers.model.vehicle import INPUT_NAMES, STATE_NAMES
from solvers.report import BackstopReport, SolverReport

Body = dict[str, Any]


def plan_body_of(answering: Answering, method: str, horizon: float, result: PlanResult) -> Body:
    """The response body of a plan made by ``method`` on [0, ``horizon``] (s): its trajectory
    and controls sampled at ``answering.samples`` uniform times, energy figures, clearance
    reports, the solver's diagnostics and the warnings (the request's own first).
    ``cross_check``, ``costates`` and ``tracking`` are null; callers fill them in."""
    t = np.linspace(0.0, horizon, answering.samples)
    xs = result.trajectory.states(t)
    us = result.trajectory.controls(t)
    times = t.tolist()
    e = result.energy
    return {
        "status": result.status,
        "message": result.message,
        "method": method,
        "trajectory": {**series(times, STATE_NAMES, xs), **chart_samples(answering.frame, xs)},
        "controls": series(times, INPUT_NAMES, us),
        "energy": {
            "objective": float(e.objective),
            "paper_work": float(e.paper_work),
            "mechanical_work": float(e.mechanical_work),
            "positive_work": float(e.positive_work),
            "total_cost": float(e.objective) + answering.time_weight * horizon,
        },
        "clearance": [
            {
                "name": str(r.name),
                "required": float(r.required),
                "min_distance": float(r.min_distance),
                "at_time": float(r.at_time),
                "satisfied": bool(r.satisfied),
                "lower_bound": float(r.lower_bound),
                "proven": bool(r.proven),
            }
            for r in result.clearance
        ],
        "cross_check": None,
        "costates": None,
        "solver": result.report.as_dict(),
        "tracking": None,
        "warnings": [*answering.warnings, *result.warnings],
        "horizon": horizon,
    }


def chart_samples(frame: Frame | None, xs: np.ndarray) -> Body:
    """With a frame: the states' (6, n) positions in lat and lon (degrees) and the heading
    on the chart (degrees clockwise from true north); nothing without one."""
    if frame is None:
        return {}
    lat, lon = frame.to_geo(xs[0], xs[1])
    heading = frame.true_heading(xs[2], lat, lon)
    return {"lat": lat.tolist(), "lon": lon.tolist(), "heading": heading.tolist()}


def series(times: list[float], names: tuple[str, ...], values: np.ndarray) -> Body:
    """``{"t": times, name_i: values[i]}``: rows of ``values`` (len(names), len(times)) as
    lists of floats."""
    block: Body = {"t": times}
    rows = np.asarray(values, dtype=float).tolist()
    block.update(zip(names, rows, strict=True))
    return block


#: The backstop: POST /plan answers ``time_limit`` itself after BACKSTOP_FACTOR x
#: max_wall_time + BACKSTOP_EXTRA seconds (the plan's own budget ends it well before, as a
#: rule); the one place these numbers are written (the answer's message reads them here).
BACKSTOP_FACTOR = 1.5
BACKSTOP_EXTRA = 0.3


def backstop_seconds(max_wall_time: float) -> float:
    """How long POST /plan waits for its worker's answer (s)."""
    return BACKSTOP_FACTOR * max_wall_time + BACKSTOP_EXTRA


def no_plan_body(method: str, max_wall_time: float, waited: float) -> Body:
    """The ``time_limit`` answer when no plan came from the worker within ``waited`` s: empty
    trajectory and controls, no energy figures, no clearance reports."""
    message = (
        f"no plan could be produced in time: none came within {waited:.3g} s "
        f"({BACKSTOP_FACTOR:g} x max_wall_time {max_wall_time:g} s + "
        f"{BACKSTOP_EXTRA:g} s)"
    )
    return {
        "status": "time_limit",
        "message": message,
        "method": method,
        "trajectory": {"t": [], **{n: [] for n in STATE_NAMES}},
        "controls": {"t": [], **{n: [] for n in INPUT_NAMES}},
        "energy": None,
        "clearance": [],
        "cross_check": None,
        "costates": None,
        "solver": SolverReport(backstop=BackstopReport(waited, max_wall_time)).as_dict(),
        "tracking": None,
        "warnings": [message],
        "horizon": None,
    }


def json_safe(value: Any) -> Any:
    """The same data without NaN or infinity (JSON has no such numbers). They can only arise
    in the diagnostics of a solve that failed, which its status and message say: such a
    diagnostic is left out; anywhere else it would become null (the planners never return
    non-finite trajectories, controls or figures)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {
            k: json_safe(v)
            for k, v in value.items()
            if not (isinstance(v, float) and not math.isfinite(v))
        }
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def to_json(body: Body) -> bytes:
    """The body as compact UTF-8 JSON (a non-finite number that escaped :func:`json_safe`
    becomes null, as JSON has none)."""
    return _core_to_json(body, inf_nan_mode="null")
