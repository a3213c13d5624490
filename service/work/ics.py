"""Learned costate models (ICS) in the service: training a model (what POST /ics/models runs)
and a model's answer to POST /plan with method ics (what a worker runs). The models' files
and the cache of loaded ones are :mod:`service.work.ics_store`'s."""

from __future__ import annotations

from typing import Any

from schemas.ics import SEGMENTS, IcsModelRequest
from schemas.plan import PlanRequest
from service.inputs.problems import build_problem
from service.work.ics_store import (
    INTERRUPTED,
    IcsStore,
    check_model_owner,
    ics_dir,
    load_ready,
)
from solvers.ics.data import Executor, TrainSettings, train
from solvers.ics.scenario import GoalRegion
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


__all__ = [
    "INTERRUPTED",
    "IcsStore",
    "check_model_owner",
    "load_ready",
    "scenario_problem",
    "train_job",
]
