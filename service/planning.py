"""Glue between the HTTP schemas and the solvers: request -> Problem -> plan -> response.

:func:`run_plan` is what a worker process runs; it takes and returns plain data (JSON-able
dicts) so it crosses the process boundary cheaply.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from schemas.plan import (
    AVAILABLE_METHODS,
    Controls,
    Costates,
    CrossCheck,
    PlanRequest,
    PlanResponse,
    TrackingIn,
    TrackingOut,
    Trajectory,
    VehicleIn,
)
from schemas.track import TrackRequest
from solvers.budget import Budget
from solvers.indirect import IndirectOptions, indirect_plan, start_estimate
from solvers.interpolant import PiecewisePolynomial
from solvers.motion import compile_law
from solvers.planner import PlanOptions, PlanResult, Progress, plan_collocation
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
    if req.method == "ics":
        from service.ics import check_ics_request

        check_ics_request(req)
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
        reuse_solutions=o.reuse_solutions,
        screening=o.screening,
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


#: Seconds per controller step of a tracking simulation (measured: about 42 us on a 2-core
#: machine, with the simulator's build); updated by every simulation.
_TRACK_STEP_SECONDS = [6e-5]


def attach_tracking(
    response: PlanResponse,
    req: PlanRequest,
    problem: Problem,
    plan: PlanResult,
    budget: Budget | None = None,
) -> None:
    """Simulate the request's tracking block (if any) on the returned plan; not when the
    simulation is expected to take longer than what is left of ``budget`` (then a warning
    says so, and the budget records the cut; the plan's status is the plan's)."""
    if req.tracking is None:
        return
    steps = max(1, int(np.ceil(req.horizon / req.tracking.dt)))
    expected = steps * _TRACK_STEP_SECONDS[0]
    if budget is not None and not budget.allows(expected):
        budget.cut("tracking", steps=steps, expected=round(expected, 3))
        response.warnings.append(
            f"tracking was not simulated: its {steps} steps take about {expected:.2g} s and "
            f"{budget.remaining():.2g} s of max_wall_time were left"
        )
        return
    t0 = time.perf_counter()
    response.tracking = run_tracking(
        req.tracking,
        plan.trajectory.states,
        problem.start,
        problem.vehicle,
        problem.limits,
        plan.energy.objective,
    )
    per_step = (time.perf_counter() - t0) / steps
    _TRACK_STEP_SECONDS[0] = 0.5 * _TRACK_STEP_SECONDS[0] + 0.5 * per_step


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
                    "proven": r.proven,
                }
                for r in result.clearance
            ],
            "solver": result.solver,
            "warnings": [*heading_warnings(req), *result.warnings],
        }
    )


def heading_warnings(req: PlanRequest) -> list[str]:
    """A warning for each start or goal heading beyond one turn (|psi| > 2 pi rad): most
    likely degrees where radians are meant (such a heading is planned as given)."""
    out = []
    for key in ("start", "goal"):
        psi = getattr(getattr(req, key, None), "psi", None)
        if isinstance(psi, int | float) and abs(psi) > 2 * math.pi:
            out.append(
                f"{key}.psi = {psi:g} rad is more than a full turn: headings are in radians "
                f"(if {psi:g} was meant in degrees, it is {math.radians(psi):.4g} rad)"
            )
    return out


def indirect_options(req: PlanRequest) -> IndirectOptions:
    """The indirect method's settings (its clock is the plan's budget, passed separately)."""
    o = req.options
    return IndirectOptions(
        segments=o.segments,
        substeps=o.substeps,
        eps_final=o.barrier_final,
        eps_start=max(o.barrier_final, IndirectOptions.eps_start),
        samples=o.samples,
        max_wall_time=o.max_wall_time,
    )


def cross_check(
    req: PlanRequest, collocation: PlanResult, indirect: PlanResult
) -> dict[str, float]:
    """The two methods against each other: objectives, relative gap, largest position gap."""
    t = np.linspace(0.0, req.horizon, max(req.options.samples, 1001))
    a = collocation.trajectory.states(t)[:2]
    b = indirect.trajectory.states(t)[:2]
    jc, ji = collocation.energy.objective, indirect.energy.objective
    return {
        "collocation_objective": jc,
        "indirect_objective": ji,
        "relative_gap": abs(ji - jc) / max(abs(jc), 1e-300),
        "max_position_gap": float(np.max(np.hypot(*(a - b)))),
    }


def run_plan(
    payload: dict[str, Any],
    progress: Progress | None = None,
    received_at: float | None = None,
    budget: Budget | None = None,
) -> dict[str, Any]:
    """Validate, plan and answer; runs in a worker process. Raises ProblemError for bad input.

    The plan's clock is ``budget``, else ``options.max_wall_time`` from ``received_at`` (epoch
    seconds when the request arrived, so the wait for a worker counts; default: now)."""
    req = PlanRequest.model_validate(payload)
    if budget is None:
        budget = Budget(req.options.max_wall_time, since=received_at)
    problem = build_problem(req)
    options = plan_options(req)
    if req.method == "ics":
        from service.ics import run_ics

        return run_ics(req, problem, options, budget)
    result = plan_collocation(problem, options, progress, budget)
    if req.method == "collocation" or (req.method == "both" and result.status != "optimal"):
        response = to_response(req, result)
        if req.method == "both":
            response.warnings.append(
                f"no indirect cross-check: the collocation plan is {result.status}"
            )
    elif not budget.allows(start := start_estimate(problem, indirect_options(req))):
        response = _without_indirect(req, result, budget, start)
    else:
        response = _with_indirect(req, problem, options, result, budget, progress)
    attach_tracking(response, req, problem, result, budget)
    response.solver["budget"] = budget.report()
    response.solver = json_safe(response.solver)  # before pydantic turns NaN into null
    return json_safe(response.model_dump(mode="json"))


def _without_indirect(
    req: PlanRequest, result: PlanResult, budget: Budget, needed: float
) -> PlanResponse:
    """Methods indirect and both when what is left of the budget is not enough for the
    indirect method's first Newton iteration (``needed`` s, with its build): the collocation
    plan (for indirect: ``time_limit``, it is not the method's answer)."""
    left = budget.remaining()
    budget.cut("indirect method", needed=round(needed, 3))
    response = to_response(req, result)
    why = (
        f"the indirect method did not start: of max_wall_time ({budget.seconds:g} s), "
        f"{left:.2g} s were left, its first Newton iteration needs about {needed:.2g} s"
    )
    response.solver["indirect"] = {"status": "time_limit", "message": why}
    if req.method == "both":
        response.warnings.append(f"no indirect cross-check: {why}")
    else:
        response.status = "time_limit"
        response.message = (
            f"{why} by its collocation warm start; shown is that collocation plan "
            f"({result.status}: {result.message})"
        )
    return response


def _with_indirect(
    req: PlanRequest,
    problem: Problem,
    options: PlanOptions,
    result: PlanResult,
    budget: Budget,
    progress: Progress | None,
) -> PlanResponse:
    """Methods indirect and both: the indirect solve from the collocation plan, and for both
    the cross-check of the two."""
    # a collocation plan that failed is no warm start: start the indirect method cold
    use_warm = req.options.warm_start == "collocation" and result.status == "optimal"
    warm = result if use_warm else None
    indirect, solution = indirect_plan(
        problem, warm, options, indirect_options(req), progress=progress, budget=budget
    )
    # sampled at the same options.samples uniform times as the trajectory
    costates: dict[str, Any] = {"t": solution.times.tolist()}
    costates.update({name: solution.costates[i].tolist() for i, name in enumerate(STATE_NAMES)})
    if req.method == "indirect":
        indirect.solver["collocation_warm_start"] = {
            "status": result.status,
            "objective": result.energy.objective,
            "used": warm is not None,
        }
        response = to_response(req, indirect)
    else:
        response = to_response(req, result)
        response.solver["indirect"] = {
            "status": indirect.status,
            "message": indirect.message,
            **indirect.solver,
        }
        if indirect.status == "optimal":
            response.cross_check = CrossCheck.model_validate(cross_check(req, result, indirect))
        if indirect.status != "optimal":
            response.warnings.append(
                f"the indirect cross-check is {indirect.status}: {indirect.message}"
            )
    if np.all(np.isfinite(solution.costates)):
        response.costates = Costates.model_validate(costates)
    return response


def no_plan_response(req: PlanRequest, waited: float) -> dict[str, Any]:
    """The ``time_limit`` answer when no plan came from the worker within ``waited`` s: empty
    trajectory and controls, no energy figures, no clearance reports."""
    empty: dict[str, list[float]] = {"t": []}
    message = (
        f"no plan could be produced in time: none came within {waited:.3g} s "
        f"(1.5 x max_wall_time {req.options.max_wall_time:g} s + 0.3 s)"
    )
    response = PlanResponse(
        status="time_limit",
        message=message,
        method=req.method,
        trajectory=Trajectory.model_validate({**empty, **{n: [] for n in STATE_NAMES}}),
        controls=Controls.model_validate({**empty, **{n: [] for n in INPUT_NAMES}}),
        energy=None,
        clearance=[],
        solver={"backstop": {"waited": waited, "max_wall_time": req.options.max_wall_time}},
        warnings=[message],
    )
    return dict(response.model_dump(mode="json"))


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
    return json_safe(block.model_dump(mode="json"))


def json_safe(value: Any) -> Any:
    """The same data without NaN or infinity (JSON has no such numbers). They can only arise
    in the diagnostics of a solve that failed, which its status and message say: such a
    diagnostic is left out; anywhere else it would become null (the planners never return
    non-finite trajectories, controls or figures)."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {
            k: json_safe(v)
            for k, v in value.items()
            if not (isinstance(v, float) and not np.isfinite(v))
        }
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value
