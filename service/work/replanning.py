"""What a worker runs for a live replanning session (``WS /replan``), and the bodies it sends.

:func:`start_task` plans a session's request as POST /plan does and returns the response body
with the session's warm plan (the collocation plan, when ``optimal``); :func:`step_task` plans
one update's window (:mod:`solvers.replan`): warm from the previous plan, or from the guesses
when there is none. Both run in a worker process; the API process keeps the last warm plan, so
any worker can take the next step (a worker that dies or is recycled loses nothing).
:func:`window_body` is the plan part of an update's answer, with mission times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from schemas.replan import DEFAULT_STEP_NODES
from service.inputs.plan_job import PlanJob
from service.outputs.responses import Body, json_safe, series
from service.work.planning import answer_of
from solvers.budget import Budget
from solvers.certify.energy import Energy
from solvers.certify.resimulation import ClearanceReport
from solvers.direct.backend import IpoptSettings, ipopt_solver
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import Problem
from solvers.model.vehicle import INPUT_NAMES, STATE_NAMES
from solvers.obstacles import Obstacle
from solvers.plan import plan
from solvers.replan import WarmPlan, iterate_of, warm_of, warm_step, window_problem

#: A problem's obstacles, as a session's steps plan among them.
Obstacles = tuple[Obstacle, ...]
#: The solver figures an update's answer carries (the full report of /plan is much larger).
STEP_FIGURES = (
    "warm_start",
    "iterations",
    "status_ipopt",
    "intervals",
    "mesh_refinements",
    "dynamics_max_position_gap",
    "control_limit_excess",
    "verify_time",
    "solve_time",
    "total_time",
    "clearance_margins",
)


@dataclass(frozen=True)
class StepTask:
    """One update for a worker: the window problem (local time 0 = mission time ``t``), the
    previous warm plan (None: plan from the guesses), the planner's options (``nodes`` the
    step's mesh), the worker's budget (``seconds`` from ``since``, epoch s), how many
    output samples the answer has and the mission identities of the window's obstacles
    (under which the plan's certificate is stored)."""

    window: Problem
    t: float
    warm: WarmPlan | None
    options: PlanOptions
    seconds: float
    since: float
    samples: int
    identities: tuple[Any, ...] = ()


@dataclass(frozen=True)
class StepAnswer:
    """A worker's answer to a step: the plan's status and message, the plan body
    (:func:`window_body`; None when no run could start), the new warm plan when ``optimal``,
    what the budget cut, and for a step whose proof failed the clearance margins (m, per
    obstacle) the next step should be solved with."""

    status: str
    message: str
    body: Body | None
    warm: WarmPlan | None
    cuts: list[dict[str, Any]]
    margins: list[float] | None = None


def step_options(o: PlanOptions, nodes: int | None = None) -> PlanOptions:
    """The planner's options of a session's steps from the start plan's ``o``: ``nodes``
    intervals (default: the start's, at most DEFAULT_STEP_NODES), the same scheme, one
    refinement round (a back-off on the same mesh), nothing remembered across requests."""
    return replace(
        o,
        nodes=nodes if nodes is not None else min(o.nodes, DEFAULT_STEP_NODES),
        max_refinements=min(o.max_refinements, 1),
        reuse_solutions=False,
    )


#: Seconds the start's plan with the keep margin may take, and its rounds (:func:`settled`).
SETTLE_SECONDS = 2.0
SETTLE_ROUNDS = 2


def start_task(
    job: PlanJob, received: float, steps: PlanOptions, keep_margin: float = 0.0
) -> tuple[Body, WarmPlan | None, Obstacles | None]:
    """A session's first plan, as POST /plan plans ``job`` (its request translated and proven
    plannable by the caller; its budget counted from ``received``, epoch s): the response body, the
    session's warm plan (its collocation plan, None unless ``optimal``, planned once more
    with ``keep_margin`` m where that is verified: :func:`settled`) and the obstacles as its
    NLP had them when a screening left zone pieces out (None otherwise): the steps plan
    among those (the certificate measures every piece). The NLP and IPOPT solvers of the
    steps (options ``steps``) are built here, so the first update finds them."""
    budget = Budget(job.answering.max_wall_time, since=received)
    problem = job.problem
    outcome = plan(problem, job.method, budget)
    body = answer_of(job, outcome, budget)
    planned = outcome.tracked.planned
    if planned is not None:
        problem = replace(problem, obstacles=planned)
    warm = warm_of(outcome.tracked, problem, 0.0)
    prepare(problem, steps)
    if warm is not None and keep_margin > 0:  # on the request's mesh: the whole horizon
        mesh = replace(steps, nodes=max(steps.nodes, job.method.plan.nodes))
        warm = settled(problem, warm, mesh, keep_margin)
    return body, warm, planned


def settled(problem: Problem, warm: WarmPlan, options: PlanOptions, keep_margin: float) -> WarmPlan:
    """The mission planned again from its start as a step (warm from ``warm``, on the mesh of
    ``options``: the request's, as the whole horizon needs, where the steps' shorter windows
    take fewer intervals) with every clearance margin at least ``keep_margin`` (m): a plan
    that can be kept from a measured state a little off it. ``warm`` itself when that plan
    is not verified in time (a second round starts from the first one's iterate)."""
    budget = Budget(SETTLE_SECONDS)
    start: WarmPlan | None = replace(warm, margins=np.maximum(warm.margins, keep_margin))
    window = window_problem(problem, 0.0, problem.start)
    for _ in range(SETTLE_ROUNDS):  # a second round from the first's iterate, on its mesh
        assert start is not None
        result = warm_step(window, start, 0.0, options, budget)
        if result is None:
            break
        again = warm_of(result, window, 0.0)
        if again is not None:
            return again
        start = iterate_of(result, window, 0.0)
        if start is None or budget.expired():
            break
        start = replace(start, margins=np.maximum(start.margins, keep_margin))
    return warm


def prepare(problem: Problem, options: PlanOptions) -> None:
    """Build (or find) the NLP and the IPOPT solvers of the steps' structure: the warm one
    every step from a previous plan uses, and the cold one of a step without multipliers."""
    key = StructureKey.of(problem, options.nodes, options.scheme)
    transcription(key)
    ipopt_solver(key, IpoptSettings(warm_start=True))
    ipopt_solver(key, IpoptSettings(warm_start=False))


def prepare_task(problem: Problem, options: PlanOptions) -> None:
    """:func:`prepare` in a worker for a session's problem (among the obstacles its start
    plan was made among): what a session sends to the workers other than the one that
    planned its start."""
    prepare(problem, options)


def step_task(task: StepTask) -> StepAnswer:
    """Plan one update's window in a worker (see :class:`StepTask`)."""
    budget = Budget(task.seconds, since=task.since)
    result: PlanResult | None
    if task.warm is None:
        result = plan_collocation(task.window, task.options, None, budget)
    else:
        result = warm_step(task.window, task.warm, task.t, task.options, budget)
    if result is None:
        why = "; ".join(str(c.get("why", c.get("stage", ""))) for c in budget.cuts)
        return StepAnswer("time_limit", f"no IPOPT run could start in time ({why})", None, None, [])
    solver = {k: result.solver[k] for k in STEP_FIGURES if k in result.solver}
    body = window_body(
        task.t,
        task.window,
        result.trajectory.states,
        result.trajectory.controls,
        result.energy,
        result.clearance,
        task.samples,
    )
    body["solver"] = json_safe(solver)
    body["warnings"] = list(result.warnings)
    warm = warm_of(result, task.window, task.t, task.identities or None)
    margins = result.solver.get("next_margins")
    return StepAnswer(result.status, result.message, body, warm, list(budget.cuts), margins)


def window_body(
    t: float,
    window: Problem,
    states: PiecewisePolynomial,
    controls: PiecewisePolynomial,
    figures: Energy | None,
    clearance: list[ClearanceReport],
    samples: int,
) -> Body:
    """The plan part of an update's answer: the trajectory and controls at ``samples``
    uniform times from ``t`` to the arrival time T (mission times, s), the energy figures
    of the window's plan, and the clearance reports with mission times (``at_time``)."""
    tau = np.linspace(0.0, window.horizon, samples)
    times = (tau + t).tolist()
    body: Body = {
        "trajectory": series(times, STATE_NAMES, states(tau)),
        "controls": series(times, INPUT_NAMES, controls(tau)),
        "energy": None,
        "clearance": [
            {
                "name": str(r.name),
                "required": float(r.required),
                "min_distance": _finite(r.min_distance),
                "at_time": _finite(r.at_time + t),
                "satisfied": bool(r.satisfied),
                "lower_bound": _finite(r.lower_bound),
                "proven": bool(r.proven),
            }
            for r in clearance
        ],
        "horizon": t + window.horizon,
    }
    if figures is not None:
        body["energy"] = {
            "objective": float(figures.objective),
            "paper_work": float(figures.paper_work),
            "mechanical_work": float(figures.mechanical_work),
            "positive_work": float(figures.positive_work),
        }
    return body


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
