"""What a worker runs for POST /plan: a validated request -> Problem -> plan -> response body.

:func:`plan_body` plans a request and returns the response body (plain JSON data, the fields
of :class:`schemas.plan.PlanResponse`); :func:`run_plan` is the same from a request body (a
job's stored payload, the plot worker, the warm-up); :func:`answer_plan` is what POST /plan
sends to a worker: the request the route validated (not validated again), its problem proven
plannable there (not proven again), the answer serialised to JSON bytes in the worker.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from schemas.plan import PlanRequest
from service.freetime import free_time_body
from service.ics import ics_answer
from service.problems import build_problem, indirect_options, plan_options
from service.responses import Body, json_safe, plan_body_of, to_json
from service.tracking import attach_tracking
from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, PlanResult, Progress, plan_collocation
from solvers.freetime import final_hamiltonian
from solvers.indirect.method import indirect_plan
from solvers.indirect.prepare import start_estimate
from solvers.model.problem import Problem
from solvers.model.vehicle import STATE_NAMES

__all__ = ["answer_plan", "build_problem", "plan_body", "plan_options", "run_plan"]


def run_plan(
    payload: dict[str, Any],
    progress: Progress | None = None,
    received_at: float | None = None,
    budget: Budget | None = None,
) -> dict[str, Any]:
    """Validate a /plan request body, plan and answer (the response body); raises
    ProblemError for bad input. The clock as in :func:`plan_body`."""
    req = PlanRequest.model_validate(payload)
    return plan_body(req, progress, received_at, budget)


def answer_plan(
    req: PlanRequest, progress: Progress | None = None, received_at: float | None = None
) -> bytes:
    """POST /plan in a worker: the answer to a request already validated and proven
    plannable by the route, as JSON bytes."""
    return to_json(plan_body(req, progress, received_at, checked=True))


def plan_body(
    req: PlanRequest,
    progress: Progress | None = None,
    received_at: float | None = None,
    budget: Budget | None = None,
    checked: bool = False,
) -> Body:
    """Plan a validated request and answer (the response body); raises ProblemError for a
    request that cannot be planned (not looked for again with ``checked``: see
    :func:`service.problems.build_problem`).

    The plan's clock is ``budget``, else ``options.max_wall_time`` from ``received_at`` (epoch
    seconds when the request arrived, so the wait for a worker counts; default: now)."""
    if budget is None:
        budget = Budget(req.options.max_wall_time, since=received_at)
    problem = build_problem(req, check=not checked)
    options = plan_options(req)
    if req.method == "ics":
        return _ics_or_fallback(req, problem, options, budget, progress)
    if req.free_horizon:
        # a free arrival time (README "A free arrival time"): T chosen, then answered there
        return free_time_body(req, problem, options, budget, progress, answer_with)
    result = plan_collocation(problem, options, progress, budget)
    return answer_with(req, problem, options, result, budget, progress)


def answer_with(
    req: PlanRequest,
    problem: Problem,
    options: PlanOptions,
    result: PlanResult,
    budget: Budget,
    progress: Progress | None,
) -> Body:
    """The answer from a collocation plan: for methods indirect and both the indirect method
    from it (cross-checked for both), then tracking and the budget's report."""
    if req.method == "collocation" or (req.method == "both" and result.status != "optimal"):
        body = plan_body_of(req, result)
        if req.method == "both":
            body["warnings"].append(
                f"no indirect cross-check: the collocation plan is {result.status}"
            )
    elif not budget.allows(start := start_estimate(problem, indirect_options(req))):
        body = _without_indirect(req, result, budget, start)
    else:
        body = _with_indirect(req, problem, options, result, budget, progress)
    attach_tracking(body, req, problem, result, budget)
    if problem.water is not None:
        w = problem.water
        body["solver"]["current"] = {"x": w.x, "y": w.y, "uniform": w.uniform, "steady": w.steady}
    body["solver"]["budget"] = budget.report()
    body["solver"] = json_safe(body["solver"])
    return body


def _ics_or_fallback(
    req: PlanRequest,
    problem: Problem,
    options: PlanOptions,
    budget: Budget,
    progress: Progress | None,
) -> Body:
    """Method ics: the model's answer, or the indirect method's with a warning when the
    model cannot answer (goal outside its domain, another scenario) or the polish fails."""
    answer = ics_answer(req, problem, options, budget)
    if answer.body is not None:
        return answer.body
    fallback = req.model_copy(update={"method": "indirect"})
    body = plan_body(fallback, progress, budget=budget, checked=True)
    body["warnings"].insert(
        0,
        f"ICS model {req.options.ics_model} not used: {answer.reason}; planned by the "
        "indirect method (collocation warm start) instead",
    )
    body["solver"]["ics"] = json_safe(answer.info)
    return body


def _without_indirect(req: PlanRequest, result: PlanResult, budget: Budget, needed: float) -> Body:
    """Methods indirect and both when what is left of the budget is not enough for the
    indirect method's first Newton iteration (``needed`` s, with its build): the collocation
    plan (for indirect: ``time_limit``, it is not the method's answer)."""
    left = budget.remaining()
    budget.cut("indirect method", needed=round(needed, 3))
    body = plan_body_of(req, result)
    why = (
        f"the indirect method did not start: of max_wall_time ({budget.seconds:g} s), "
        f"{left:.2g} s were left, its first Newton iteration needs about {needed:.2g} s"
    )
    body["solver"]["indirect"] = {"status": "time_limit", "message": why}
    if req.method == "both":
        body["warnings"].append(f"no indirect cross-check: {why}")
    else:
        body["status"] = "time_limit"
        body["message"] = (
            f"{why} by its collocation warm start; shown is that collocation plan "
            f"({result.status}: {result.message})"
        )
    return body


def _with_indirect(
    req: PlanRequest,
    problem: Problem,
    options: PlanOptions,
    result: PlanResult,
    budget: Budget,
    progress: Progress | None,
) -> Body:
    """Methods indirect and both: the indirect solve from the collocation plan, and for both
    the cross-check of the two."""
    # a collocation plan that failed is no warm start: start the indirect method cold
    use_warm = req.options.warm_start == "collocation" and result.status == "optimal"
    warm = result if use_warm else None
    indirect, solution = indirect_plan(
        problem, warm, options, indirect_options(req), progress=progress, budget=budget
    )
    if indirect.status == "optimal":
        # H(T) = dJ/dT: the transversality check of a free arrival time
        indirect.solver["hamiltonian_at_T"] = final_hamiltonian(problem, solution)
    if req.method == "indirect":
        indirect.solver["collocation_warm_start"] = {
            "status": result.status,
            "objective": result.energy.objective,
            "used": warm is not None,
        }
        body = plan_body_of(req, indirect)
    else:
        body = plan_body_of(req, result)
        body["solver"]["indirect"] = {
            "status": indirect.status,
            "message": indirect.message,
            **indirect.solver,
        }
        if indirect.status == "optimal":
            body["cross_check"] = cross_check(req, result, indirect)
        else:
            body["warnings"].append(
                f"the indirect cross-check is {indirect.status}: {indirect.message}"
            )
    if np.all(np.isfinite(solution.costates)):
        # sampled at the same options.samples uniform times as the trajectory
        body["costates"] = {"t": np.asarray(solution.times, dtype=float).tolist()}
        body["costates"].update(
            zip(STATE_NAMES, np.asarray(solution.costates, dtype=float).tolist(), strict=True)
        )
    return body


def cross_check(
    req: PlanRequest, collocation: PlanResult, indirect: PlanResult
) -> dict[str, float | None]:
    """The two methods against each other: objectives, relative gap, largest position gap;
    the indirect H(T) (= dJ/dT) and H(T) + time_weight (0 at a free arrival time's interior
    optimum)."""
    t = np.linspace(0.0, req.horizon_upper, max(req.options.samples, 1001))
    a = collocation.trajectory.states(t)[:2]
    b = indirect.trajectory.states(t)[:2]
    jc, ji = float(collocation.energy.objective), float(indirect.energy.objective)
    return {
        "collocation_objective": jc,
        "indirect_objective": ji,
        "relative_gap": abs(ji - jc) / max(abs(jc), 1e-300),
        "max_position_gap": float(np.max(np.hypot(*(a - b)))),
        **transversality(indirect.solver.get("hamiltonian_at_T"), req.time_weight),
    }


def transversality(hamiltonian: float | None, time_weight: float) -> dict[str, float | None]:
    """cross_check's H(T) and H(T) + time_weight (null without a converged indirect solve)."""
    if hamiltonian is None:
        return {"hamiltonian_at_T": None, "transversality_residual": None}
    return {
        "hamiltonian_at_T": float(hamiltonian),
        "transversality_residual": float(hamiltonian) + time_weight,
    }
