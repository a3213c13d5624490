"""POST /plan with a free arrival time: choose T in the request's range, answer there.

The search is :func:`solvers.freetime.choose_horizon` (Brent on the verified collocation
objective + time_weight T); the answer is that of a request fixed at the chosen T (the same
indirect cross-check, tracking and budget report), with ``horizon`` the chosen T,
``energy.total_cost``, ``solver.free_time`` (the search) and, when the indirect method
converged, the transversality check H(T) = -time_weight in ``cross_check``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from schemas.plan import PlanRequest
from service.problems import indirect_options
from service.responses import Body, json_safe
from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, PlanResult, Progress
from solvers.freetime import FreeTime, FreeTimeResult, choose_horizon
from solvers.indirect.prepare import start_estimate
from solvers.model.problem import Problem

#: |H(T) + w| above this fraction of max(w, |J'|-scale) at an interior optimum is a warning.
TRANSVERSALITY_TOLERANCE = 0.05

Answer = Callable[[PlanRequest, Problem, PlanOptions, PlanResult, Budget, Progress | None], Body]


def free_time_body(
    req: PlanRequest,
    problem: Problem,
    options: PlanOptions,
    budget: Budget,
    progress: Progress | None,
    answer: Answer,
) -> Body:
    """Choose the arrival time of ``req`` (its horizon a range) and answer at it with
    ``answer`` (:func:`service.planning.answer_with`)."""
    lower, upper = req.horizon_bounds
    free = FreeTime(lower, upper, req.time_weight)
    with_indirect = req.method in ("both", "indirect")
    reserve = start_estimate(problem, indirect_options(req)) if with_indirect else 0.0
    chosen = choose_horizon(problem, options, free, budget, progress, reserve)
    plan = chosen.plan
    if not chosen.complete and plan.status == "optimal":
        plan = replace(
            plan,
            status="time_limit",
            message=f"the arrival-time search stopped for want of time after "
            f"{len(chosen.evaluations)} plans: T = {chosen.horizon:.6g} s is the best found "
            f"(its plan verified), not shown to be the best in [{lower:g}, {upper:g}] s",
        )
    body = answer(req.at_horizon(chosen.horizon), chosen.problem, options, plan, budget,
                  progress)  # fmt: skip
    body["solver"]["free_time"] = json_safe(chosen.report(free))
    _transversality(body, chosen, free)
    body["warnings"].extend(_warnings(chosen, free))
    return body


def _transversality(body: Body, chosen: FreeTimeResult, free: FreeTime) -> None:
    """The indirect method's H(T) against -time_weight (in cross_check and the search's
    report); a warning where an interior optimum misses it."""
    solver = body["solver"]
    indirect = solver.get("indirect", solver)
    hamiltonian = indirect.get("hamiltonian_at_T") if isinstance(indirect, dict) else None
    if hamiltonian is None:
        return
    residual = float(hamiltonian) + free.time_weight
    interior = chosen.why == "interior"
    check = {
        "hamiltonian_at_T": float(hamiltonian),
        "target": -free.time_weight,
        "residual": residual,
        "applies": interior,
    }
    solver["free_time"]["transversality"] = check
    if interior and abs(residual) > TRANSVERSALITY_TOLERANCE * max(free.time_weight, 1e-12):
        body["warnings"].append(
            f"transversality: the indirect method's H(T) = {hamiltonian:.6g} at the chosen "
            f"T = {chosen.horizon:.6g} s, not -time_weight = {-free.time_weight:.6g} "
            f"(residual {residual:.3g}): the chosen T may not be a stationary point"
        )


def _warnings(chosen: FreeTimeResult, free: FreeTime) -> list[str]:
    """What a person should know about the choice of T."""
    if chosen.why == "upper end: time_weight 0":
        return [
            f"time_weight 0: the arrival time is the range's upper end ({free.upper:g} s), "
            "not searched: with no price on time a longer mission needs no more energy (it "
            "falls with T, e.g. as 1/T^3 rest to rest; not proven among moving obstacles)"
        ]
    if chosen.why in ("lower end", "upper end") and chosen.complete:
        side = "below" if chosen.why == "lower end" else "above"
        return [
            f"the chosen arrival time is the range's {chosen.why} ({chosen.horizon:g} s): the "
            f"best T without the range lies {side} it"
        ]
    return []
