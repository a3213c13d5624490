"""What a worker runs for POST /plan: a plan job -> plan -> response body.

:func:`plan_body` plans a job (:class:`service.inputs.plan_job.PlanJob`, the request translated
once) and returns the response body (plain JSON data, the fields of
:class:`schemas.response.PlanResponse`); :func:`run_plan` is the same from a request body (a
job's stored payload, the plot worker, the warm-up: validated and translated here);
:func:`answer_plan` is what POST /plan sends to a worker: the job the route made when it
admitted the request, the answer serialised to JSON bytes in the worker.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from schemas.plan import PlanRequest
from service.forecasts.use import speed_warnings
from service.inputs.plan_job import PlanJob, plan_job
from service.outputs.colregs import colregs_answer
from service.outputs.responses import Body, json_safe, plan_body_of, to_json
from service.work.following import attach_tracking
from solvers.budget import Budget
from solvers.direct.planner import Progress
from solvers.model.vehicle import STATE_NAMES
from solvers.plan import Outcome, plan
from solvers.report import CurrentReport

__all__ = ["answer_of", "answer_plan", "plan_body", "run_plan"]


def run_plan(
    payload: dict[str, Any],
    progress: Progress | None = None,
    received_at: float | None = None,
    budget: Budget | None = None,
) -> dict[str, Any]:
    """Validate and translate a /plan request body, plan and answer (the response body);
    raises ProblemError for bad input. The clock as in :func:`plan_body`."""
    job = plan_job(PlanRequest.model_validate(payload))
    return plan_body(job, progress, received_at, budget)


def answer_plan(
    job: PlanJob, progress: Progress | None = None, received_at: float | None = None
) -> bytes:
    """POST /plan in a worker: the answer to a job the route admitted, as JSON bytes."""
    return to_json(plan_body(job, progress, received_at))


def plan_body(
    job: PlanJob,
    progress: Progress | None = None,
    received_at: float | None = None,
    budget: Budget | None = None,
) -> Body:
    """Plan a job and answer (the response body): one call of the solvers
    (:func:`solvers.plan.plan`) -> response.

    The plan's clock is ``budget``, else the job's ``max_wall_time`` from ``received_at``
    (epoch seconds when the request arrived, so the wait for a worker counts; default: now)."""
    if budget is None:
        budget = Budget(job.answering.max_wall_time, since=received_at)
    outcome = plan(job.problem, job.method, budget, progress)
    return answer_of(job, outcome, budget)


def answer_of(job: PlanJob, outcome: Outcome, budget: Budget) -> Body:
    """The response body of the solvers' outcome: the plan sampled (on [0, T] at the chosen T
    of a free arrival time), the indirect method's report and cross-check, the costates,
    tracking (simulated here, on what is left of the budget), the solver report (the plan's,
    with the indirect method's beside it, the current, the budget now, method ics's and the
    free time's) and the warnings in their order."""
    body = plan_body_of(job.answering, outcome.method, outcome.horizon, outcome.plan)
    body["warnings"] = [*outcome.leading_warnings, *body["warnings"], *outcome.warnings]
    body["cross_check"] = outcome.cross_check
    if job.rules is not None:  # options.colregs
        body["colregs"] = colregs_answer(job.rules, outcome.horizon, outcome.plan)
    if outcome.costates is not None:
        # sampled at the same options.samples uniform times as the trajectory
        solution = outcome.costates
        body["costates"] = {"t": np.asarray(solution.times, dtype=float).tolist()}
        body["costates"].update(
            zip(STATE_NAMES, np.asarray(solution.costates, dtype=float).tolist(), strict=True)
        )
    attach_tracking(body, job.following, outcome.problem, outcome.tracked, budget)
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
