"""Glue between the HTTP schemas and the solvers: request -> Problem -> plan -> response.

:func:`run_plan` is what a worker process runs; it takes and returns plain data (JSON-able
dicts) so it crosses the process boundary cheaply.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from schemas.plan import AVAILABLE_METHODS, PlanRequest, PlanResponse, VehicleIn
from solvers.motion import compile_law
from solvers.planner import PlanOptions, PlanResult, plan_collocation
from solvers.problem import Obstacle, Problem, ProblemError, check_problem
from solvers.vehicle import NEROV, STATE_NAMES, VehicleParams


class MethodNotAvailable(ProblemError):
    """A method the service does not offer (yet)."""


def vehicle_params(vehicle: str | VehicleIn) -> VehicleParams:
    if isinstance(vehicle, VehicleIn):
        return VehicleParams(
            mass=vehicle.mass,
            coriolis=vehicle.coriolis,
            linear_damping=vehicle.linear_damping,
            quadratic_damping=vehicle.quadratic_damping,
        )
    return NEROV


def build_problem(req: PlanRequest) -> Problem:
    """The solver-side problem of a validated request; raises ProblemError if unplannable."""
    if req.method not in AVAILABLE_METHODS:
        raise MethodNotAvailable(
            ("method",),
            f"method {req.method!r} is not available yet; available: "
            + ", ".join(repr(m) for m in AVAILABLE_METHODS),
        )
    if req.tracking is not None:
        raise MethodNotAvailable(("tracking",), "tracking is not available yet")
    obstacles = tuple(
        Obstacle(
            name=ob.name or f"ob{i + 1}",
            x=compile_law(ob.x),
            y=compile_law(ob.y),
            clearance=ob.clearance,
        )
        for i, ob in enumerate(req.obstacles)
    )
    problem = Problem(
        start=req.start.as_tuple(),
        goal=req.goal.as_tuple(),
        horizon=req.horizon,
        obstacles=obstacles,
        limits=(req.limits.X, req.limits.Y, req.limits.Z),
        vehicle=vehicle_params(req.vehicle),
    )
    check_problem(problem)
    return problem


def plan_options(req: PlanRequest) -> PlanOptions:
    o = req.options
    return PlanOptions(
        nodes=o.nodes,
        scheme=o.scheme,
        samples=o.samples,
        max_wall_time=o.max_wall_time,
        max_starts=o.max_starts,
        max_refinements=o.max_refinements,
        dynamics_tolerance=o.dynamics_tolerance,
    )


def to_response(req: PlanRequest, result: PlanResult) -> PlanResponse:
    T = req.horizon
    t = np.linspace(0.0, T, req.options.samples)
    xs = result.trajectory.states(t)
    us = result.trajectory.controls(t)
    traj: dict[str, Any] = {"t": t.tolist()}
    traj.update({name: xs[i].tolist() for i, name in enumerate(STATE_NAMES)})
    e = result.energy
    return PlanResponse.model_validate(
        {
            "status": result.status,
            "message": result.message,
            "method": req.method,
            "trajectory": traj,
            "controls": {
                "t": t.tolist(),
                "X": us[0].tolist(),
                "Y": us[1].tolist(),
                "Z": us[2].tolist(),
            },
            "energy": {
                "objective": e.objective,
                "paper_work": e.paper_work,
                "mechanical_work": e.mechanical_work,
                "positive_work": e.positive_work,
            },
            "clearance": [
                {
                    "name": r.name,
                    "required": r.required,
                    "min_distance": r.min_distance,
                    "at_time": r.at_time,
                    "satisfied": r.satisfied,
                    "lower_bound": r.lower_bound,
                }
                for r in result.clearance
            ],
            "solver": result.solver,
            "warnings": result.warnings,
        }
    )


def run_plan(payload: dict[str, Any]) -> dict[str, Any]:
    """Validate, plan and answer; runs in a worker process. Raises ProblemError for bad input."""
    req = PlanRequest.model_validate(payload)
    problem = build_problem(req)
    result = plan_collocation(problem, plan_options(req))
    return to_response(req, result).model_dump(mode="json")
