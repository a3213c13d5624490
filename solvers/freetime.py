"""A free arrival time: the horizon T chosen in [a, b] to minimise J(T) + w T.

J(T) is the verified collocation objective integral tau'tau dt of a plan at the fixed horizon
T (the value function), w the request's ``time_weight``. The search is an outer 1-D
minimisation of J(T) + w T by Brent's method on [a, b] (scipy's bounded ``minimize_scalar``:
golden section with parabolic steps), each evaluation a full plan (multi-start, verification,
mesh refinement) at that T, all on the request's one budget. A T whose plan is not verified
counts as infinitely costly (a large finite penalty, so the parabolic steps stay finite). The
search never evaluates the ends of the interval, so when its best T lies within
:data:`END_PROXIMITY` tolerances of an end, that end is planned too and the better kept: a
range that excludes the unconstrained optimum answers its nearer end exactly.

At an interior optimum dJ/dT = -w; for the indirect method's solution at the chosen T this is
the transversality condition H(T) = -w, with H = tau'tau + lambda'f(x, tau) the Hamiltonian
(:func:`final_hamiltonian`; H(T) = dJ/dT for a fixed-endpoint problem).

Why an outer search and not T as an NLP variable: the collocation NLP is built once per
structure with T as a parameter, so each evaluation reuses the cached NLP and solver, every
plan is verified as it is (clearance proof and re-simulation at its own T), and a T where the
homotopy class changes only makes J(T) kinked, not the NLP harder.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize_scalar

from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.indirect.method import IndirectResult
from solvers.model.problem import Problem
from solvers.model.vehicle import dynamics
from solvers.report import EvaluationReport, FreeTimeReport
from solvers.result import PlanResult, Progress

#: Relative tolerance of the chosen T (of the range's upper end): the search stops when T* is
#: bracketed within about this fraction.
T_TOLERANCE = 1e-3
#: An end is planned too when the best T found is within this many tolerances of it.
END_PROXIMITY = 3.0
#: The cost of a T whose plan is not verified (finite, so Brent's parabolas stay finite).
PENALTY = 1e30
#: Most evaluations of one search (Brent needs about 10-15 on a smooth J(T)).
MAX_EVALUATIONS = 40

Planner = Callable[[Problem, PlanOptions, Progress | None, Budget], PlanResult]


@dataclass(frozen=True)
class FreeTime:
    """The arrival time's range [lower, upper] (s) and the price of a second, w >= 0."""

    lower: float
    upper: float
    time_weight: float

    def __post_init__(self) -> None:
        ok = math.isfinite(self.lower) and math.isfinite(self.upper)
        if not (ok and 0 < self.lower <= self.upper):
            raise ValueError(f"expected 0 < lower <= upper, got [{self.lower}, {self.upper}]")
        if not (math.isfinite(self.time_weight) and self.time_weight >= 0):
            raise ValueError(f"expected a finite time_weight >= 0, got {self.time_weight}")


@dataclass
class Evaluation:
    """One plan of the search: its horizon (s), status, objective J(T) and J(T) + w T."""

    horizon: float
    plan: PlanResult
    total_cost: float
    wall_time: float

    def report(self) -> EvaluationReport:
        return EvaluationReport(
            self.horizon,
            self.plan.status,
            float(self.plan.energy.objective),
            self.total_cost,
            self.wall_time,
        )


@dataclass
class FreeTimeResult:
    """The chosen horizon and its plan.

    Attributes
    ----------
    horizon : the chosen T (s).
    problem : the problem at that T.
    plan : its verified collocation plan (or the best there is when none was verified).
    why : "interior", "lower end", "upper end", "upper end: time_weight 0" or "fixed".
    complete : the search ran to its tolerance (not stopped for want of time).
    evaluations : every plan of the search, in the order solved.
    """

    horizon: float
    problem: Problem
    plan: PlanResult
    why: str
    complete: bool
    evaluations: list[Evaluation] = field(default_factory=list)

    def report(self, free: FreeTime) -> FreeTimeReport:
        """The search's figures for the response's ``solver.free_time``."""
        return FreeTimeReport(
            range=[free.lower, free.upper],
            time_weight=free.time_weight,
            horizon=self.horizon,
            why=self.why,
            complete=self.complete,
            search="Brent (bounded) on the verified collocation objective",
            tolerance=T_TOLERANCE * free.upper,
            evaluations=[e.report() for e in self.evaluations],
        )


class _OutOfTime(Exception):
    """The next evaluation would not fit in what is left of the budget."""


class _Search:
    """The value function J(T) + w T, each evaluation a plan, memoised by T."""

    def __init__(
        self,
        problem: Problem,
        options: PlanOptions,
        free: FreeTime,
        budget: Budget,
        progress: Progress | None,
        reserve: float,
        planner: Planner,
    ) -> None:
        self.problem, self.options, self.free = problem, options, free
        self.budget, self.progress, self.reserve = budget, progress, reserve
        self.planner = planner
        self.done: dict[float, Evaluation] = {}
        self.order: list[Evaluation] = []

    def cost(self, horizon: float) -> float:
        """J(T) + w T of a verified plan at T, else PENALTY."""
        T = float(horizon)
        if T in self.done:
            return self.done[T].total_cost
        if self.order:
            mean = sum(e.wall_time for e in self.order) / len(self.order)
            if not self.budget.allows(1.5 * mean + self.reserve) or len(self.order) >= (
                MAX_EVALUATIONS
            ):
                raise _OutOfTime
        t0 = self.budget.elapsed()
        plan = self.planner(replace(self.problem, horizon=T), self.options, self.progress,
                            self.budget)  # fmt: skip
        total = float(plan.energy.objective) + self.free.time_weight * T
        if plan.status != "optimal":
            total = PENALTY * (1.0 + T)
        ev = Evaluation(T, plan, total, self.budget.elapsed() - t0)
        self.done[T] = ev
        self.order.append(ev)
        if plan.status == "time_limit":
            raise _OutOfTime
        return total

    def best(self) -> Evaluation:
        """The verified evaluation of least total cost (the least penalised when none is)."""
        return min(self.order, key=lambda e: (e.plan.status != "optimal", e.total_cost))


def choose_horizon(
    problem: Problem,
    options: PlanOptions,
    free: FreeTime,
    budget: Budget,
    progress: Progress | None = None,
    reserve: float = 0.0,
    planner: Planner = plan_collocation,
) -> FreeTimeResult:
    """Choose T in [free.lower, free.upper] minimising J(T) + w T (see the module docstring).

    ``reserve`` (s) is kept free of the budget for what follows the search (the indirect
    method's cross-check): no evaluation starts unless about 1.5 x the mean evaluation time
    plus ``reserve`` is left. A search stopped for want of time is ``complete = False`` and
    recorded as a budget cut; its best verified T is returned."""
    search = _Search(problem, options, free, budget, progress, reserve, planner)
    a, b = free.lower, free.upper
    if a == b or free.time_weight == 0.0:
        why = "fixed" if a == b else "upper end: time_weight 0"
        search.cost(b)
        return _result(search, why, complete=True)
    tol = T_TOLERANCE * b
    complete = True
    try:
        minimize_scalar(search.cost, bounds=(a, b), method="bounded", options={"xatol": tol})
        best = search.best().horizon
        for end in (a, b):
            if abs(best - end) <= END_PROXIMITY * tol:
                search.cost(end)
    except _OutOfTime:
        complete = False
        budget.cut("free arrival time search", evaluations=len(search.order))
    best = search.best().horizon
    why = "lower end" if best == a else "upper end" if best == b else "interior"
    return _result(search, why, complete)


def _result(search: _Search, why: str, complete: bool) -> FreeTimeResult:
    best = search.best()
    return FreeTimeResult(
        horizon=best.horizon,
        problem=replace(search.problem, horizon=best.horizon),
        plan=best.plan,
        why=why,
        complete=complete,
        evaluations=list(search.order),
    )


def final_hamiltonian(problem: Problem, solution: IndirectResult) -> float:
    """H(T) = tau'tau + lambda'f(x, tau) at t = T of an indirect solution (the obstacle
    barrier left out: its weight is the continuation's last, tiny one). For a fixed-endpoint
    problem H(T) = dJ/dT, so a free arrival time's interior optimum has H(T) = -w."""
    x = np.asarray(solution.states, dtype=float)[:, -1]
    lam = np.asarray(solution.costates, dtype=float)[:, -1]
    tau = np.asarray(solution.controls, dtype=float)[:, -1]
    f_T = dynamics(problem.vehicle, problem.water)(x, tau, problem.horizon)
    f = np.asarray(f_T, dtype=float).ravel()
    return float(tau @ tau + lam @ f)
