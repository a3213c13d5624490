"""What a worker runs for POST /plan: a validated request -> Problem -> plan -> response body.

:func:`plan_body` plans a request and returns the response body (plain JSON data, the fields
of :class:`schemas.response.PlanResponse`); :func:`run_plan` is the same from a request body (a
job's stored payload, the plot worker, the warm-up); :func:`answer_plan` is what POST /plan
sends to a worker: the request the route validated (not validated again), its problem proven
plannable there (not proven again), the answer serialised to JSON bytes in the worker.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from schemas.plan import PlanRequest
from service.forecasts.use import speed_warnings
from service.inputs.problems import build_problem, method_options, plan_options
from service.outputs.responses import Body, json_safe, plan_body_of, to_json
from service.work.following import attach_tracking
from solvers.budget import Budget
from solvers.direct.planner import Progress
from solvers.model.vehicle import STATE_NAMES
from solvers.plan import Outcome, plan
from solvers.report import CurrentReport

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
    """Plan a validated request and answer (the response body): schema -> problem -> one
    call of the solvers (:func:`solvers.plan.plan`) -> response. Raises ProblemError for a
    request that cannot be planned (not looked for again with ``checked``: see
    :func:`service.inputs.problems.build_problem`).

    The plan's clock is ``budget``, else ``options.max_wall_time`` from ``received_at`` (epoch
    seconds when the request arrived, so the wait for a worker counts; default: now)."""
    if budget is None:
        budget = Budget(req.options.max_wall_time, since=received_at)
    problem = build_problem(req, check=not checked)
    outcome = plan(problem, method_options(req), budget, progress)
    return answer_of(req, outcome, budget)


def answer_of(req: PlanRequest, outcome: Outcome, budget: Budget) -> Body:
    """The response body of the solvers' outcome: the plan sampled, the indirect method's
    report and cross-check, the costates, tracking (simulated here, on what is left of the
    budget), the solver report (the plan's, with the indirect method's beside it, the current,
    the budget now, method ics's and the free time's) and the warnings in their order."""
    shown = req.at_horizon(outcome.horizon) if req.free_horizon else req
    if outcome.method != req.method:  # method ics answered by the indirect method
        shown = shown.model_copy(update={"method": outcome.method})
    body = plan_body_of(shown, outcome.plan)
    body["warnings"] = [*outcome.leading_warnings, *body["warnings"], *outcome.warnings]
    body["cross_check"] = outcome.cross_check
    if outcome.costates is not None:
        # sampled at the same options.samples uniform times as the trajectory
        solution = outcome.costates
        body["costates"] = {"t": np.asarray(solution.times, dtype=float).tolist()}
        body["costates"].update(
            zip(STATE_NAMES, np.asarray(solution.costates, dtype=float).tolist(), strict=True)
        )
    attach_tracking(body, shown, outcome.problem, outcome.tracked, budget)
    w = outcome.problem.water
    own = outcome.plan.report
    report = replace(
        own,
        indirect_check=outcome.indirect,
        current=None if w is None else CurrentReport(w.x, w.y, w.uniform, w.steady),
        budget=budget.report(),
        ics=outcome.ics if outcome.ics is not None else own.ics,
        free_time=outcome.free_time,
    )
    body["solver"] = json_safe(report.as_dict())
    body["warnings"].extend(outcome.later_warnings)
    body["warnings"].extend(speed_warnings(outcome.problem, body["trajectory"]))
    return body
