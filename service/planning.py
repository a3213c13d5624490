"""Glue between the HTTP schemas and the solvers: request -> Problem -> plan -> response.

:func:`run_plan` is what a worker process runs; it takes and returns plain data (JSON-able
dicts) so it crosses the process boundary cheaply.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from schemas.plan import (
    AVAILABLE_METHODS,
    PlanRequest,
    PlanResponse,
    TrackingIn,
    TrackingOut,
    VehicleIn,
)
from schemas.track import TrackRequest
from solvers.interpolant import PiecewisePolynomial
from solvers.motion import compile_law
from solvers.planner import PlanOptions, PlanResult, plan_collocation
from solvers.problem import Obstacle, Problem, ProblemError, check_problem
from solvers.tracking import TrackingResult, track
from solvers.vehicle import INPUT_NAMES, NEROV, STATE_NAMES, VehicleParams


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


def run_tracking(
    spec: TrackingIn,
    states: PiecewisePolynomial,
    start: tuple[float, ...],
    model: VehicleParams,
    limits: tuple[float | None, float | None, float | None],
    planned_energy: float | None,
) -> TrackingOut:
    """Simulate the Slotine-Li controller on a reference; the response block."""
    current = None
    if spec.current is not None:
        cx, cy = spec.current.x, spec.current.y
        current = (
            compile_law(cx) if isinstance(cx, str) else float(cx),
            compile_law(cy) if isinstance(cy, str) else float(cy),
        )
    kd = (spec.kd,) * 3 if isinstance(spec.kd, float) else spec.kd
    off = spec.initial_offset
    res: TrackingResult = track(
        states,
        start,
        model=model,
        plant=None if spec.plant is None else vehicle_params(spec.plant),
        bandwidth=spec.bandwidth,
        kd=kd,
        dt=spec.dt,
        reference=spec.reference,
        segments=spec.segments,
        limits=limits if spec.saturate else (None, None, None),
        initial_offset=(off.x, off.y, off.psi),
        current=current,
        planned_energy=planned_energy,
    )
    block: dict[str, Any] = {"t": res.t.tolist()}
    block.update({name: res.states[i].tolist() for i, name in enumerate(STATE_NAMES)})
    block.update({name: res.controls[i].tolist() for i, name in enumerate(INPUT_NAMES)})
    for name in (
        "rms_position_error",
        "max_position_error",
        "final_position_error",
        "rms_heading_error",
        "max_heading_error",
        "energy_spent",
        "planned_energy",
        "saturation_fraction",
        "max_input_jump",
    ):
        block[name] = float(getattr(res, name))
    block["reference"] = res.reference
    return TrackingOut.model_validate(block)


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
    response = to_response(req, result)
    if req.tracking is not None:
        response.tracking = run_tracking(
            req.tracking,
            result.trajectory.states,
            problem.start,
            problem.vehicle,
            problem.limits,
            result.energy.objective,
        )
    return response.model_dump(mode="json")


def spline_reference(req: TrackRequest) -> PiecewisePolynomial:
    """A posted reference (t, x, y, psi) as a C2 cubic spline, shape (3,) per time."""
    ref = req.reference
    t = np.asarray(ref.t, dtype=float)
    psi = np.zeros_like(t) if ref.psi is None else np.asarray(ref.psi, dtype=float)
    values = np.vstack([ref.x, ref.y, psi]).T  # (n, 3)
    cs = CubicSpline(t, values, axis=0, bc_type="not-a-knot")
    h = np.diff(t)
    # scipy: c[m, k, i] multiplies (t - t_k)**(3 - m); ours: coeffs[k, i, j] multiplies s**j
    coeffs = np.stack([cs.c[3 - j] * (h**j)[:, None] for j in range(4)], axis=2)
    return PiecewisePolynomial(t, coeffs)


def run_track(payload: dict[str, Any]) -> dict[str, Any]:
    """POST /track in a worker: track a posted reference with the Slotine-Li controller."""
    req = TrackRequest.model_validate(payload)
    reference = spline_reference(req)
    if req.start is not None:
        start = req.start.as_tuple()
    else:
        eta = reference(0.0)
        eta_dot = reference(0.0, 1)
        c, s = np.cos(eta[2]), np.sin(eta[2])
        start = (
            float(eta[0]),
            float(eta[1]),
            float(eta[2]),
            float(c * eta_dot[0] + s * eta_dot[1]),
            float(-s * eta_dot[0] + c * eta_dot[1]),
            float(eta_dot[2]),
        )
    limits = (req.limits.X, req.limits.Y, req.limits.Z)
    block = run_tracking(req.tracking, reference, start, vehicle_params(req.vehicle), limits, None)
    return block.model_dump(mode="json")
