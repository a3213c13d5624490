"""The one entry of the solvers: :func:`plan` (problem, method, options) -> :class:`Outcome`.

Which solvers run for a request is decided here, and only here:

* ``collocation``: the multi-start collocation planner (:mod:`solvers.direct.planner`);
* ``indirect``: the collocation plan, then the indirect method from it (cold when that plan
  is not ``optimal`` or ``warm_start`` is ``none``); the answer is the indirect method's;
* ``both``: the same, the answer the collocation plan's with the indirect method as its
  cross-check;
* ``ics``: a learned costate model's answer (:mod:`solvers.ics.use`), or -- when the model
  cannot answer (a goal outside its domain, another scenario, a failed polish) -- the
  indirect method's, with a warning that says why;

each within the request's one :class:`~solvers.budget.Budget`: the indirect method is not
started when what is left cannot pay for its first Newton iteration (its build included). A
free arrival time (``free``) first chooses T (:func:`solvers.freetime.choose_horizon`) and then
answers at the chosen T as above. The service turns an :class:`Outcome` into a response
body; it never calls a solver itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.freetime import FreeTime, FreeTimeResult, choose_horizon, final_hamiltonian
from solvers.ics.model import IcsModel
from solvers.ics.use import ics_plan
from solvers.indirect.method import indirect_plan
from solvers.indirect.options import IndirectOptions, IndirectResult
from solvers.indirect.prepare import start_estimate
from solvers.model.problem import Problem
from solvers.obstacles.base import without_barrier
from solvers.report import (
    FreeTimeReport,
    IcsReport,
    IndirectBlock,
    IndirectReport,
    TransversalityReport,
    WarmStartReport,
)
from solvers.result import PlanResult, Progress

Method = Literal["collocation", "indirect", "both", "ics"]

#: |H(T) + w| above this fraction of w at an interior optimum of a free arrival time is a
#: warning (the transversality condition H(T) = -w).
TRANSVERSALITY_TOLERANCE = 0.05


@dataclass(frozen=True)
class IcsUse:
    """Method ics: the learned model (loaded by the caller), its name, and whether its
    answer is polished by the indirect method."""

    model: IcsModel
    name: str
    polish: bool


@dataclass(frozen=True)
class MethodOptions:
    """How a problem is planned.

    Attributes
    ----------
    method : which solvers run (see the module).
    plan : the collocation planner's options.
    indirect : the indirect method's options.
    warm_start : ``collocation`` (the indirect method starts from the collocation plan's
        multipliers) or ``none`` (a cold start).
    time_weight : the price of a second of mission (the objective's units per s).
    free : a free arrival time's range (None: the problem's horizon is fixed).
    ics : method ics's model.
    """

    method: Method
    plan: PlanOptions
    indirect: IndirectOptions
    warm_start: Literal["collocation", "none"] = "collocation"
    time_weight: float = 0.0
    free: FreeTime | None = None
    ics: IcsUse | None = None


@dataclass
class Outcome:
    """What the solvers answer to one request.

    Attributes
    ----------
    method : the method that made ``plan`` (``indirect`` when method ics fell back).
    plan : the plan the answer shows (its status, trajectory, controls, figures, report).
    problem : the problem ``plan`` solves (at the chosen T for a free arrival time).
    tracked : the plan a tracking simulation follows (the collocation plan, or ICS's own).
    indirect : for method both (and a method indirect that did not run), the indirect
        method's status, message and report (the response's ``solver.indirect``).
    cross_check : for method both, the two methods against each other.
    costates : the indirect solution whose costates the answer samples (finite only).
    leading_warnings : warnings before the request's own (method ics's fallback).
    warnings : warnings after the plan's own.
    ics : method ics's report when it fell back (the model, why it was not used).
    free_time : a free arrival time's search.
    later_warnings : warnings after tracking's (the free arrival time's).
    """

    method: Method
    plan: PlanResult
    problem: Problem
    tracked: PlanResult
    indirect: IndirectBlock | None = None
    cross_check: dict[str, Any] | None = None
    costates: IndirectResult | None = None
    leading_warnings: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    ics: IcsReport | None = None
    free_time: FreeTimeReport | None = None
    later_warnings: list[str] = field(default_factory=list)

    @property
    def horizon(self) -> float:
        """The arrival time T (s) of the answer."""
        return float(self.problem.horizon)


def plan(
    problem: Problem, options: MethodOptions, budget: Budget, progress: Progress | None = None
) -> Outcome:
    """Plan ``problem`` by ``options.method`` within ``budget`` (see the module)."""
    if options.method == "ics":
        return _ics_or_fallback(problem, options, budget, progress)
    if options.free is not None:
        return _free_time(problem, options, options.free, budget, progress)
    result = plan_collocation(problem, options.plan, progress, budget)
    return from_collocation(problem, options, result, budget, progress)


def from_collocation(
    problem: Problem,
    options: MethodOptions,
    result: PlanResult,
    budget: Budget,
    progress: Progress | None,
) -> Outcome:
    """The answer from a collocation plan: for methods indirect and both the indirect method
    from it (cross-checked for both)."""
    method = options.method
    if method == "collocation" or (method == "both" and result.status != "optimal"):
        out = Outcome(method, result, problem, result)
        if method == "both":
            out.warnings.append(f"no indirect cross-check: the collocation plan is {result.status}")
        return out
    unsupported = without_barrier(problem.obstacles)
    if unsupported:
        why = "it has no costate term for obstacles " + ", ".join(repr(n) for n in unsupported)
        return _no_costate_term(problem, method, result, unsupported, why)
    if problem.course_keeping is not None:
        why = "its objective is the energy alone, without the stand-on course's cost"
        return _no_costate_term(problem, method, result, [], why)
    start = start_estimate(problem, options.indirect)
    if not budget.allows(start):
        return _without_indirect(problem, method, result, budget, start)
    return _with_indirect(problem, options, result, budget, progress)


def _no_costate_term(
    problem: Problem, method: Method, result: PlanResult, names: list[str], reason: str
) -> Outcome:
    """Methods indirect and both where the indirect method has no term for a part of the
    problem (``reason``): obstacles of a kind without a costate term (``names``:
    :meth:`solvers.obstacles.base.Obstacle.barrier` is None) or a stand-on course's cost.
    The collocation plan, with the indirect method's report saying why it did not run (for
    indirect, a warning too: the plan shown is not the method's)."""
    why = f"the indirect method did not run: {reason}"
    block = IndirectBlock("not_run", why)
    out = Outcome(method, result, problem, result, indirect=block)
    if method == "both":  # the cross-check says what it could not check, and by what
        out.cross_check = {
            "collocation_objective": float(result.energy.objective),
            "indirect_objective": None,
            "relative_gap": None,
            "max_position_gap": None,
            "hamiltonian_at_T": None,
            "transversality_residual": None,
            "checked_by_collocation_only": names,
        }
    out.warnings.append(
        f"no indirect cross-check: {why}"
        if method == "both"
        else f"{why}; shown is the collocation plan ({result.status})"
    )
    return out


def _without_indirect(
    problem: Problem, method: Method, result: PlanResult, budget: Budget, needed: float
) -> Outcome:
    """Methods indirect and both when what is left of the budget is not enough for the
    indirect method's first Newton iteration (``needed`` s, with its build): the collocation
    plan (for indirect: ``time_limit``, it is not the method's answer)."""
    left = budget.remaining()
    budget.cut("indirect method", needed=round(needed, 3))
    why = (
        f"the indirect method did not start: of max_wall_time ({budget.seconds:g} s), "
        f"{left:.2g} s were left, its first Newton iteration needs about {needed:.2g} s"
    )
    block = IndirectBlock("time_limit", why)
    if method == "both":
        out = Outcome(method, result, problem, result, indirect=block)
        out.warnings.append(f"no indirect cross-check: {why}")
        return out
    message = (
        f"{why} by its collocation warm start; shown is that collocation plan "
        f"({result.status}: {result.message})"
    )
    shown = replace(result, status="time_limit", message=message)
    return Outcome(method, shown, problem, result, indirect=block)


def _with_indirect(
    problem: Problem,
    options: MethodOptions,
    result: PlanResult,
    budget: Budget,
    progress: Progress | None,
) -> Outcome:
    """Methods indirect and both: the indirect solve from the collocation plan, and for both
    the cross-check of the two."""
    # a collocation plan that failed is no warm start: start the indirect method cold
    use_warm = options.warm_start == "collocation" and result.status == "optimal"
    warm = result if use_warm else None
    indirect, solution = indirect_plan(
        problem, warm, options.plan, options.indirect, progress=progress, budget=budget
    )
    report = _indirect_of(indirect)
    if indirect.status == "optimal":
        # H(T) = dJ/dT: the transversality check of a free arrival time
        report.hamiltonian_at_T = final_hamiltonian(problem, solution)
    costates = solution if np.all(np.isfinite(solution.costates)) else None
    if options.method == "indirect":
        report.collocation_warm_start = WarmStartReport(
            result.status, result.energy.objective, warm is not None
        )
        return Outcome("indirect", indirect, problem, result, costates=costates)
    block = IndirectBlock(indirect.status, indirect.message, indirect.report)
    out = Outcome("both", result, problem, result, indirect=block, costates=costates)
    if indirect.status == "optimal":
        out.cross_check = cross_check(
            problem, result, indirect, options.plan.samples, options.time_weight
        )
    else:
        out.warnings.append(f"the indirect cross-check is {indirect.status}: {indirect.message}")
    return out


def cross_check(
    problem: Problem,
    collocation: PlanResult,
    indirect: PlanResult,
    samples: int,
    time_weight: float,
) -> dict[str, float | None]:
    """The two methods against each other: objectives, relative gap, largest position gap
    (on max(samples, 1001) uniform times over [0, T]); the indirect H(T) (= dJ/dT) and
    H(T) + time_weight (0 at a free arrival time's interior optimum)."""
    t = np.linspace(0.0, problem.horizon, max(samples, 1001))
    a = collocation.trajectory.states(t)[:2]
    b = indirect.trajectory.states(t)[:2]
    jc, ji = float(collocation.energy.objective), float(indirect.energy.objective)
    return {
        "collocation_objective": jc,
        "indirect_objective": ji,
        "relative_gap": abs(ji - jc) / max(abs(jc), 1e-300),
        "max_position_gap": float(np.max(np.hypot(*(a - b)))),
        **transversality(_indirect_of(indirect).hamiltonian_at_T, time_weight),
    }


def _indirect_of(plan: PlanResult) -> IndirectReport:
    """The indirect method's report of its plan (every plan of the method has one)."""
    assert plan.report.indirect is not None
    return plan.report.indirect


def transversality(hamiltonian: float | None, time_weight: float) -> dict[str, float | None]:
    """H(T) and the transversality residual H(T) + time_weight (both None without a
    converged indirect solve): the one place the residual is computed."""
    if hamiltonian is None:
        return {"hamiltonian_at_T": None, "transversality_residual": None}
    return {
        "hamiltonian_at_T": float(hamiltonian),
        "transversality_residual": float(hamiltonian) + time_weight,
    }


# ---------------------------------------------------------------------------- method ics
def _ics_or_fallback(
    problem: Problem, options: MethodOptions, budget: Budget, progress: Progress | None
) -> Outcome:
    """Method ics: the model's answer, or the indirect method's with a warning when the
    model cannot answer (goal outside its domain, another scenario) or the polish fails."""
    ics = options.ics
    if ics is None:
        raise ValueError("method ics needs a model (MethodOptions.ics)")
    found, fwd, reason = ics_plan(ics.model, problem, options.plan, ics.polish, budget)
    if found is not None and ics.polish and found.status != "optimal":
        reason = f"the polished solve is {found.status} ({found.message})"
        found = None
    if found is not None:
        assert found.report.ics is not None  # every plan of ics_plan has it
        found.report.ics.used = True
        found.report.ics.polish = ics.polish
        return Outcome("ics", found, problem, found)
    info = IcsReport(model=ics.name, used=False, reason=reason)
    if fwd is not None and np.isfinite(fwd.terminal_error):
        info.terminal_error = fwd.terminal_error
    fallback = replace(options, method="indirect", ics=None)
    out = plan(problem, fallback, budget, progress)
    out.leading_warnings.insert(
        0,
        f"ICS model {ics.name} not used: {reason}; planned by the indirect method "
        "(collocation warm start) instead",
    )
    out.ics = info
    return out


# ---------------------------------------------------------------------------- free time
def _free_time(
    problem: Problem,
    options: MethodOptions,
    free: FreeTime,
    budget: Budget,
    progress: Progress | None,
) -> Outcome:
    """A free arrival time: T chosen in the range (the indirect method's start reserved
    for methods indirect and both), then the answer at T as for a fixed horizon."""
    with_indirect = options.method in ("both", "indirect")
    reserve = start_estimate(problem, options.indirect) if with_indirect else 0.0
    chosen = choose_horizon(problem, options.plan, free, budget, progress, reserve)
    result = chosen.plan
    if not chosen.complete and result.status == "optimal":
        result = replace(
            result,
            status="time_limit",
            message=f"the arrival-time search stopped for want of time after "
            f"{len(chosen.evaluations)} plans: T = {chosen.horizon:.6g} s is the best found "
            f"(its plan verified), not shown to be the best in [{free.lower:g}, "
            f"{free.upper:g}] s",
        )
    out = from_collocation(chosen.problem, options, result, budget, progress)
    report = chosen.report(free)
    hamiltonian = _hamiltonian(out)
    if hamiltonian is not None:
        check, warning = _transversality_check(hamiltonian, chosen, free)
        report.transversality = check
        out.later_warnings.extend(warning)
    out.free_time = report
    out.later_warnings.extend(_free_time_warnings(chosen, free))
    return out


def _hamiltonian(out: Outcome) -> float | None:
    """The converged indirect method's H(T) in an outcome (None without one)."""
    report = out.indirect.report if out.indirect is not None else out.plan.report
    value = report.indirect.hamiltonian_at_T if report and report.indirect else None
    return None if value is None else float(value)


def _transversality_check(
    hamiltonian: float, chosen: FreeTimeResult, free: FreeTime
) -> tuple[TransversalityReport, list[str]]:
    """The indirect method's H(T) against -time_weight (the search's report entry), and a
    warning where an interior optimum misses it."""
    residual = transversality(hamiltonian, free.time_weight)["transversality_residual"]
    assert residual is not None
    interior = chosen.why == "interior"
    check = TransversalityReport(hamiltonian, -free.time_weight, residual, interior)
    if interior and abs(residual) > TRANSVERSALITY_TOLERANCE * max(free.time_weight, 1e-12):
        return check, [
            f"transversality: the indirect method's H(T) = {hamiltonian:.6g} at the chosen "
            f"T = {chosen.horizon:.6g} s, not -time_weight = {-free.time_weight:.6g} "
            f"(residual {residual:.3g}): the chosen T may not be a stationary point"
        ]
    return check, []


def _free_time_warnings(chosen: FreeTimeResult, free: FreeTime) -> list[str]:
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
