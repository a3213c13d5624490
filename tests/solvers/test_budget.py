"""The plan's budget: the clock itself, IPOPT's deadline, stages that cannot start in time."""

from __future__ import annotations

import time

import numpy as np
import pytest

from solvers.budget import Budget
from solvers.direct import backend
from solvers.direct.backend import IpoptSettings, solve_nlp
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.indirect.method import IndirectOptions, indirect_plan
from tests.solvers.test_collocation import case1


def test_budget_clock() -> None:
    now = [100.0]
    budget = Budget(2.0, clock=lambda: now[0])
    assert budget.remaining() == 2.0 and not budget.expired() and budget.allows(1.5)
    now[0] += 1.5
    assert budget.remaining() == pytest.approx(0.5) and not budget.allows(0.6)
    assert not budget.ran_out
    budget.cut("a stage", why="test")
    assert budget.ran_out and budget.report().cut[0]["stage"] == "a stage"
    now[0] += 1.0
    assert budget.expired() and budget.remaining() == 0.0


def test_budget_counts_the_wait_before_it() -> None:
    assert Budget(5.0, since=time.time() - 2.0).remaining() == pytest.approx(3.0, abs=0.05)
    assert Budget(1.0, since=time.time() - 2.0).expired()


@pytest.mark.parametrize("seconds", [0.0, -1.0, float("nan"), float("inf")])
def test_budget_rejects_what_is_not_a_positive_finite_number(seconds: float) -> None:
    with pytest.raises(ValueError, match="max_wall_time"):
        Budget(seconds)


def test_ipopt_stops_at_the_deadline_and_one_solver_serves_every_budget() -> None:
    problem = case1()
    key = StructureKey.of(problem, 600, "hermite-simpson")
    tr = transcription(key)
    breaks = np.linspace(0.0, problem.horizon, 601)
    bounds = tr.bounds(problem)
    w0 = np.zeros(tr.n_w)
    p = tr.parameters(problem, breaks)
    backend.ipopt_solver(key, IpoptSettings())
    built = len(backend._solvers)
    for limit in (0.05, 0.2):
        out = solve_nlp(key, IpoptSettings(max_wall_time=limit), w0, p, bounds)
        assert out.return_status == "Maximum_WallTime_Exceeded"
        assert out.wall_time < limit + 0.3  # the deadline is checked at every iteration
    assert len(backend._solvers) == built  # no solver was built for another budget
    assert backend.build_estimate(key, IpoptSettings(max_wall_time=7.0)) == 0.0


def test_no_start_fits_a_tiny_budget_the_straight_line_is_shown() -> None:
    # building a 2000-interval NLP takes seconds: with 50 ms no IPOPT run may start
    t0 = time.perf_counter()
    res = plan_collocation(case1(), PlanOptions(nodes=2000, screening=False), budget=Budget(0.05))
    assert time.perf_counter() - t0 < 1.0
    assert res.status == "time_limit"
    assert "no plan could be produced" in res.message and "straight-line" in res.message
    assert res.solver["starts_tried"] == 0
    cut = res.solver["budget"]["cut"]
    assert cut and "building its NLP" in cut[0]["why"]


def test_out_of_time_before_the_full_mesh_the_screening_mesh_is_shown() -> None:
    # the 2000-interval NLP (some 6 s to build) does not fit in 4 s; its 400-interval
    # screening mesh (some 1.2 s) does
    opts = PlanOptions(nodes=2000, max_wall_time=4.0, reuse_solutions=False)
    t0 = time.perf_counter()
    res = plan_collocation(case1(), opts)
    assert time.perf_counter() - t0 < 1.5 * 4.0 + 0.5
    assert res.status == "time_limit"
    assert res.solver["intervals"] == 400
    assert all(a["intervals"] == 400 for a in res.solver["starts"])
    if "(verified)" in res.message:  # converged on the coarse mesh (as a rule, unloaded)
        assert "2000-interval mesh was solved" in res.message
        assert any("full mesh" in c["stage"] for c in res.solver["budget"]["cut"])
        assert all(r.satisfied for r in res.clearance)


def test_indirect_newton_stops_when_the_budget_is_spent() -> None:
    problem = case1()
    colloc = plan_collocation(problem, PlanOptions(nodes=100))
    t0 = time.perf_counter()
    plan, res = indirect_plan(problem, colloc, PlanOptions(), IndirectOptions(), budget=Budget(0.1))
    elapsed = time.perf_counter() - t0
    assert plan.status == "time_limit" and not res.converged
    assert any(c["stage"].startswith("indirect") for c in plan.solver["budget"]["cut"])
    assert elapsed < 1.5  # one Newton iteration of case 1 is some 40 ms
    full, _ = indirect_plan(problem, colloc, PlanOptions(), IndirectOptions())
    assert full.status == "optimal"


@pytest.mark.parametrize("intervals", [20, 100])
def test_a_spent_deadline_stops_ipopt_at_its_first_check(intervals: int) -> None:
    # the deadline is checked from iteration 0 on: a run with no time left does no iteration
    problem = case1()
    key = StructureKey.of(problem, intervals, "hermite-simpson")
    tr = transcription(key)
    breaks = np.linspace(0.0, problem.horizon, intervals + 1)
    w0 = np.zeros(tr.n_w)
    out = solve_nlp(
        key,
        IpoptSettings(max_wall_time=0.0),
        w0,
        tr.parameters(problem, breaks),
        tr.bounds(problem),
    )
    assert out.return_status == "Maximum_WallTime_Exceeded"
    assert out.iterations == 0
