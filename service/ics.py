"""Learned costate models (ICS) in the service: training a model (what POST /ics/models runs)
and a model's answer to POST /plan with method ics (what a worker runs). The models' files
and the cache of loaded ones are :mod:`service.ics_store`'s."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schemas.ics import SEGMENTS, IcsModelRequest
from schemas.plan import PlanRequest
from service.config import get_settings
from service.ics_store import (
    INTERRUPTED,
    IcsStore,
    check_ics_request,
    check_model_owner,
    ics_dir,
    load_ready,
)
from service.problems import build_problem
from service.responses import Body, json_safe, plan_body_of
from service.tracking import attach_tracking
from solvers.budget import Budget
from solvers.direct.planner import PlanOptions
from solvers.ics.data import Executor, TrainSettings, train
from solvers.ics.scenario import GoalRegion
from solvers.ics.use import ics_plan
from solvers.model.problem import Problem, ProblemError


def scenario_problem(req: IcsModelRequest) -> Problem:
    """The scenario as a Problem (its goal the region's centre); ProblemError if unplannable,
    with the location in the /ics/models request."""
    cx, cy = GoalRegion(req.goal_region.x, req.goal_region.y).centre
    plan_req = PlanRequest.model_validate(
        {
            **req.scenario.model_dump(mode="json"),
            "goal": {"x": cx, "y": cy},
            "method": "indirect",
        }
    )
    try:
        return build_problem(plan_req)
    except ProblemError as exc:
        if exc.loc and exc.loc[0] == "goal":
            raise ProblemError(
                ("goal_region",), f"the region's centre is unplannable: {exc.message}"
            ) from exc
        raise ProblemError(("scenario", *exc.loc), exc.message) from exc


def train_job(
    payload: dict[str, Any],
    data_dir: str,
    model_id: str,
    executor: Executor | None = None,
    batch: int = 1,
) -> dict[str, Any]:
    """Train and save a model; returns its report. With ``executor`` (a map) the BVP solves
    of the training data go through it, ``batch`` at a time (the service passes one that
    spreads them over the worker pool); without, they run here one by one."""
    req = IcsModelRequest.model_validate(payload)
    problem = scenario_problem(req)
    region = GoalRegion(req.goal_region.x, req.goal_region.y)
    settings = TrainSettings(
        samples=req.samples,
        mode=req.mode,
        hidden=tuple(req.hidden),
        knots=req.knots,
        segments=SEGMENTS,
        batch=max(1, batch),
    )
    model = train(problem, region, settings, executor, model_id=model_id)
    model.meta["generation"] = {
        "executor": "worker pool" if executor is not None else "in process",
        "batch": settings.batch,
    }
    model.save(ics_dir(data_dir) / model_id)
    return dict(model.meta)


@dataclass
class IcsAnswer:
    """A model's answer to a plan request: the response ``body``, or None when the model
    cannot answer (``reason`` says why; ``info`` is the ``solver.ics`` block for the
    fallback's answer)."""

    body: Body | None
    reason: str | None = None
    info: dict[str, Any] = field(default_factory=dict)


def ics_answer(
    req: PlanRequest, problem: Problem, options: PlanOptions, budget: Budget | None = None
) -> IcsAnswer:
    """POST /plan with method ics, in a worker: the model's plan (``approximate``, or
    ``optimal`` when polished), or no body when the model cannot answer (goal outside its
    domain, another scenario) or the polish fails; within ``budget`` (default:
    max_wall_time from now). The caller then plans by the indirect method."""
    budget = budget if budget is not None else Budget(options.max_wall_time)
    if req.options.ics_model is None:
        raise ProblemError(("options", "ics_model"), "method 'ics' needs options.ics_model")
    model = load_ready(get_settings().data_dir, req.options.ics_model)
    plan, fwd, reason = ics_plan(model, problem, options, req.options.polish, budget)
    if plan is not None and req.options.polish and plan.status != "optimal":
        reason = f"the polished solve is {plan.status} ({plan.message})"
        plan = None
    if plan is None:
        info: dict[str, Any] = {"model": req.options.ics_model, "used": False, "reason": reason}
        if fwd is not None and np.isfinite(fwd.terminal_error):
            info["terminal_error"] = fwd.terminal_error
        return IcsAnswer(None, reason, info)
    body = plan_body_of(req, plan)
    body["solver"]["ics"]["used"] = True
    body["solver"]["ics"]["polish"] = req.options.polish
    attach_tracking(body, req, problem, plan, budget)
    body["solver"]["budget"] = budget.report()
    body["solver"] = json_safe(body["solver"])
    return IcsAnswer(body)


__all__ = [
    "INTERRUPTED",
    "IcsAnswer",
    "IcsStore",
    "check_ics_request",
    "check_model_owner",
    "ics_answer",
    "load_ready",
    "scenario_problem",
    "train_job",
]
