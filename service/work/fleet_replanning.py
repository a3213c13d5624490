"""What a worker runs for a fleet's replanning session (``WS /replan`` with a fleet), and the
bodies it sends.

:func:`fleet_start_task` plans the fleet as POST /plan does and returns its response body with
the session's warm plans (:func:`solvers.fleet.replan.warm_fleet`); it then builds the NLPs of
the steps. :func:`fleet_step_task` plans one update's windows
(:func:`solvers.fleet.replan.fleet_step`). :func:`fleet_window_body` is the fleet part of an
update's answer: every vehicle's plan part (:func:`service.work.replanning.window_body`, mission
times), every pair's proof (mission times), the closest pair and the total energy.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, replace

from service.inputs.fleet import FleetJob
from service.outputs.responses import Body, json_safe
from service.work.fleet import fleet_body_of, plan_fleet_job
from service.work.replanning import SETTLE_SECONDS, STEP_FIGURES, prepare, window_body
from solvers.budget import Budget
from solvers.direct.planner import PlanOptions
from solvers.fleet import Fleet, FleetOutcome, PairReport
from solvers.fleet.replan import (
    FleetKept,
    FleetStep,
    FleetWarm,
    fleet_step,
    settled_fleet,
    warm_fleet,
)
from solvers.model.problem import Problem
from solvers.obstacles import other_vehicle

__all__ = [
    "FleetStepAnswer",
    "FleetStepTask",
    "fleet_kept_body",
    "fleet_prepare_task",
    "fleet_start_task",
    "fleet_step_task",
    "step_problems",
]


@dataclass(frozen=True)
class FleetStepTask:
    """One update of a fleet for a worker: the vehicles' windows (``fleet.problems``, the
    shared obstacles only; local time 0 = mission time ``t``), the previous warm plans (None:
    each vehicle from the guesses), the planning order, the planner's options, the worker's
    budget (``seconds`` from ``since``, epoch s), the answer's samples per vehicle, each
    vehicle's shared obstacles' mission identities, and the session's keep margin (m)."""

    fleet: Fleet
    t: float
    warm: FleetWarm | None
    order: tuple[int, ...]
    options: PlanOptions
    seconds: float
    since: float
    samples: int
    identities: tuple[tuple[Hashable, ...], ...] = ()
    keep_margin: float = 0.0


@dataclass(frozen=True)
class FleetStepAnswer:
    """A worker's answer to a fleet step: ``optimal`` when every vehicle's plan is verified
    and every pair proven; the body (None when no vehicle could be planned), the new warm
    plans when ``optimal``."""

    status: str
    message: str
    body: Body | None
    warm: FleetWarm | None


def step_problems(outcome: FleetOutcome, fleet: Fleet) -> list[Problem]:
    """Each vehicle's problem as its steps plan it (the shared obstacles, then the start plans
    of the vehicles before it in the planning order, from mission time 0)."""
    out: list[Problem] = list(fleet.problems)
    before: list[int] = []
    for k in outcome.order:
        others = tuple(
            other_vehicle(
                fleet.names[i],
                outcome.outcomes[i].plan.trajectory.states,
                fleet.required(i, k),
            )
            for i in before
        )
        problem = fleet.problems[k]
        out[k] = replace(problem, obstacles=(*problem.obstacles, *others))
        before.append(k)
    return out


def fleet_start_task(
    job: FleetJob, received: float, steps: PlanOptions, keep_margin: float = 0.0
) -> tuple[Body, FleetWarm | None, list[Problem]]:
    """A fleet session's first plan, as POST /plan plans ``job`` (its budget from ``received``,
    epoch s): the fleet's response body, the session's warm plans (None unless all of it is
    proven) and each vehicle's problem as the steps plan it (:func:`step_problems`), whose NLPs
    are built here for ``steps``."""
    budget = Budget(job.max_wall_time, since=received)
    outcome = plan_fleet_job(job, budget)
    body = fleet_body_of(job, outcome, budget)
    problems = step_problems(outcome, job.fleet)
    fleet_prepare_task(problems, steps)
    warm = warm_fleet(outcome, keep_margin)
    if warm is not None and keep_margin > 0:  # on the request's mesh: the whole horizon
        mesh = replace(steps, nodes=max(steps.nodes, job.jobs[0].method.plan.nodes))
        warm = settled_fleet(job.fleet, warm, mesh, keep_margin, SETTLE_SECONDS)
    return body, warm, problems


def fleet_prepare_task(problems: Sequence[Problem], steps: PlanOptions) -> None:
    """Build (or find) the steps' NLPs and IPOPT solvers of every vehicle's step problem."""
    for problem in problems:
        prepare(problem, steps)


def fleet_step_task(task: FleetStepTask) -> FleetStepAnswer:
    """Plan one fleet update in a worker (see :class:`FleetStepTask`)."""
    budget = Budget(task.seconds, since=task.since)
    step = fleet_step(
        task.fleet, task.warm, task.order, task.t, task.options, budget,
        task.identities, task.keep_margin,
    )  # fmt: skip
    body = _step_body(task, step)
    if step.proven:
        names = task.fleet.names
        closest = min(step.pairs, key=lambda p: p.min_distance)
        message = (
            f"every vehicle's plan verified and every pair proven apart in continuous time: "
            f"the closest, {closest.a!r} and {closest.b!r}, {closest.min_distance:.6g} m at "
            f"t = {closest.at_time + task.t:.6g} s ({len(names)} vehicles)"
        )
        return FleetStepAnswer("optimal", message, body, step.warm)
    status = next(
        (r.status for r in step.results if r is not None and r.status != "optimal"),
        "not_converged" if all(r is not None for r in step.results) else "time_limit",
    )
    return FleetStepAnswer(status, step.failure or "not proven", body, None)


def _step_body(task: FleetStepTask, step: FleetStep) -> Body | None:
    """The fleet part of a step's answer (vehicles not planned have an empty plan)."""
    if all(r is None for r in step.results):
        return None
    parts: list[Body | None] = []
    for result, window in zip(step.results, step.windows, strict=True):
        if result is None:
            parts.append(None)
            continue
        part = window_body(
            task.t, window, result.trajectory.states, result.trajectory.controls,
            result.energy, result.clearance, task.samples,
        )  # fmt: skip
        part["status"], part["message"] = result.status, result.message
        figures = {k: result.solver[k] for k in STEP_FIGURES if k in result.solver}
        part["solver"] = json_safe(figures)
        part["warnings"] = list(result.warnings)
        parts.append(part)
    energies = [p["energy"]["objective"] for p in parts if p is not None and p["energy"]]
    return fleet_window_body(task.fleet.names, parts, step.pairs, task.t, sum(energies))


def fleet_window_body(
    names: Sequence[str],
    parts: Sequence[Body | None],
    pairs: Sequence[PairReport],
    t: float,
    total_energy: float | None,
) -> Body:
    """``vehicles`` (name and plan part each; a vehicle not planned has ``plan`` null),
    ``pairs`` and ``closest`` (times on mission time: the windows' local times + ``t``) and
    ``total_energy`` (N^2 s, the windows' sum)."""
    out_pairs = [{**p.as_dict(), "at_time": p.at_time + t} for p in pairs]
    nearest = min(range(len(pairs)), key=lambda i: pairs[i].min_distance, default=None)
    closest = None if nearest is None else out_pairs[nearest]
    return json_safe(
        {
            "vehicles": [{"name": n, "plan": p} for n, p in zip(names, parts, strict=True)],
            "pairs": out_pairs,
            "closest": closest,
            "total_energy": total_energy,
        }
    )


def fleet_kept_body(fleet: Fleet, kept: FleetKept, t: float, samples: int) -> Body:
    """The fleet part of a ``kept`` answer: each vehicle's remainder with its proof."""
    parts: list[Body | None] = []
    total = 0.0
    for window, k in zip(fleet.problems, kept.vehicles, strict=True):
        assert k.states is not None and k.controls is not None
        part = window_body(t, window, k.states, k.controls, k.energy, k.clearance, samples)
        part["status"], part["message"] = "kept", "the previous plan's remainder"
        part["solver"] = {"kept_offset": k.offset, "kept_reused_proofs": k.reused}
        part["warnings"] = []
        parts.append(part)
        total += k.energy.objective if k.energy is not None else 0.0
    return fleet_window_body(fleet.names, parts, kept.pairs, t, total)
