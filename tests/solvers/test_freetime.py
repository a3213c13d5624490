"""A free arrival time against the double integrator's closed form.

Rest to rest over (Lx, Ly) with m x'' = X, m y'' = Y the minimum energy at a fixed T is
J(T) = 12 m^2 (Lx^2 + Ly^2) / T^3 (the control is linear in t), so J(T) + w T is least at
T* = (36 m^2 (Lx^2 + Ly^2) / w)^(1/4), and dJ/dT = -3 J / T = H(T), J'' = 12 J / T^2.

Tolerances: Hermite-Simpson is exact on this problem (cubic states, linear controls), so the
collocation J(T) equals the closed form to IPOPT's tolerance (asserted to 1e-6); the chosen T
is then as good as the outer search's tolerance, T_TOLERANCE * b, and the total cost within
(1/2) J''(T*) (2 tol)^2 of its minimum.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest

from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.freetime import T_TOLERANCE, FreeTime, choose_horizon, final_hamiltonian
from solvers.indirect.method import indirect_plan
from tests.problems import rest_to_rest

M, LX, LY = 100.0, 10.0, 5.0
W = 4500.0  # T* = 10 s exactly: 36 * 100^2 * 125 / 4500 = 10^4
OPTIONS = PlanOptions(nodes=20)


def energy(T: float) -> float:
    return 12 * M**2 * (LX**2 + LY**2) / T**3


def t_star(w: float) -> float:
    return float((36 * M**2 * (LX**2 + LY**2) / w) ** 0.25)


def test_closed_form_optimum() -> None:
    assert t_star(W) == pytest.approx(10.0, rel=1e-12)
    free = FreeTime(5.0, 40.0, W)
    problem = rest_to_rest(LX, LY, 40.0, M)
    chosen = choose_horizon(problem, OPTIONS, free, Budget(120))
    tol = T_TOLERANCE * free.upper
    assert chosen.complete and chosen.why == "interior"
    assert abs(chosen.horizon - 10.0) <= 2 * tol
    assert chosen.plan.status == "optimal"
    assert chosen.problem.horizon == chosen.horizon
    J = float(chosen.plan.energy.objective)
    assert pytest.approx(energy(chosen.horizon), rel=1e-6) == J
    best = energy(10.0) + W * 10.0
    total = J + W * chosen.horizon
    assert best * (1 - 1e-7) <= total <= best + 0.5 * (12 * energy(10.0) / 100) * (2 * tol) ** 2
    # every evaluation is a plan at its own horizon, with J(T) + w T of that plan
    for ev in chosen.evaluations:
        assert ev.plan.status == "optimal"
        assert ev.total_cost == pytest.approx(energy(ev.horizon) + W * ev.horizon, rel=1e-6)


@pytest.mark.parametrize(
    ("lower", "upper", "end", "why"),
    [(12.0, 20.0, 12.0, "lower end"), (3.0, 8.0, 8.0, "upper end")],
)
def test_range_without_the_optimum_answers_its_nearer_end(
    lower: float, upper: float, end: float, why: str
) -> None:
    free = FreeTime(lower, upper, W)
    chosen = choose_horizon(rest_to_rest(LX, LY, upper, M), OPTIONS, free, Budget(120))
    assert chosen.complete and chosen.why == why
    assert chosen.horizon == end
    assert float(chosen.plan.energy.objective) == pytest.approx(energy(end), rel=1e-6)


def test_no_price_on_time_takes_the_upper_end() -> None:
    free = FreeTime(5.0, 30.0, 0.0)
    chosen = choose_horizon(rest_to_rest(LX, LY, 30.0, M), OPTIONS, free, Budget(60))
    assert chosen.horizon == 30.0 and chosen.why == "upper end: time_weight 0"
    assert len(chosen.evaluations) == 1


def test_indirect_transversality() -> None:
    """H(T) of the indirect solution is dJ/dT = -36 m^2 L^2 / T^4 at any T, so at the chosen
    T it is -w to within J''(T*) |T - T*| (the search's error in T)."""
    free = FreeTime(5.0, 40.0, W)
    chosen = choose_horizon(rest_to_rest(LX, LY, 40.0, M), OPTIONS, free, Budget(120))
    _, solution = indirect_plan(chosen.problem, chosen.plan, OPTIONS)
    assert solution.converged
    T = chosen.horizon
    H = final_hamiltonian(chosen.problem, solution)
    assert pytest.approx(-3 * energy(T) / T, rel=1e-4) == H
    slack = (12 * energy(10.0) / 100) * abs(T - 10.0) * 1.1 + 1e-4 * W
    assert abs(H + W) <= slack
    assert abs(H + W) <= 1e-2 * W


def test_search_stops_within_its_budget() -> None:
    """A clock that advances 1 s per plan: with 3.5 s, the search plans about three times,
    is recorded as cut and returns the best verified T so far."""
    ticks = itertools.count()
    seconds = [0.0]

    def clock() -> float:
        next(ticks)
        return seconds[0]

    def slow_planner(problem, options, progress, budget):  # type: ignore[no-untyped-def]
        plan = plan_collocation(problem, options, progress, budget)
        seconds[0] += 1.0
        return plan

    budget = Budget(3.5, clock=clock)
    free = FreeTime(5.0, 40.0, W)
    problem = rest_to_rest(LX, LY, 40.0, M)
    chosen = choose_horizon(problem, OPTIONS, free, budget, planner=slow_planner)
    assert not chosen.complete
    assert 1 <= len(chosen.evaluations) <= 3
    assert [c["stage"] for c in budget.cuts] == ["free arrival time search"]
    best = min(chosen.evaluations, key=lambda e: e.total_cost)
    assert chosen.horizon == best.horizon


@pytest.mark.parametrize(
    ("lower", "upper", "weight"),
    [(0.0, 1.0, 1.0), (2.0, 1.0, 1.0), (1.0, math.inf, 1.0), (1.0, 2.0, -1.0)],
)
def test_free_time_checks(lower: float, upper: float, weight: float) -> None:
    with pytest.raises(ValueError, match="expected"):
        FreeTime(lower, upper, weight)


def test_fixed_range_is_one_plan() -> None:
    chosen = choose_horizon(
        rest_to_rest(LX, LY, 9.0, M), OPTIONS, FreeTime(9.0, 9.0, W), Budget(60)
    )
    assert chosen.horizon == 9.0 and chosen.why == "fixed" and len(chosen.evaluations) == 1
    assert replace(chosen.problem, horizon=9.0) == chosen.problem
