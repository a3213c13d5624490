"""A gridded current (:mod:`solvers.model.gridded`) is the field it was sampled from.

* The spline reproduces polynomials of degree <= 3 exactly, so a uniform grid plans what the
  same current given as numbers plans (another structure: the numbers are NLP parameters
  there, the spline is compiled in here) and a linear shear what its formula plans, by both
  methods.
* Its derivative splines are the derivatives of its value spline (finite differences).
* A field that varies in time and space (not a polynomial): the collocation plan, proven by
  the service's own re-simulation, re-simulated again by the tests' independent model
  (:func:`tests.currents.relative_velocity_rhs`) with the field's derivatives taken by finite
  differences of its values, stays as close as a formula current's plan does.
"""

from __future__ import annotations

import pickle
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.indirect.method import IndirectOptions, solve_indirect
from solvers.model.current import CurrentError, compile_current
from solvers.model.gridded import Grid, GriddedCurrent, gridded_current
from solvers.model.problem import Problem
from tests.problems import case1
from tests.solvers.test_currents import (
    NEROV_GOAL,
    NEROV_T,
    REST,
    resimulation_gap,
)

OPTIONS = PlanOptions(nodes=100, samples=201)
#: the two forms of one field plan the same energy to this (measured ~1e-15)
SAME_ENERGY_RTOL = 1e-6

XS = np.linspace(-20.0, 30.0, 26)
YS = np.linspace(-20.0, 30.0, 26)


def grid_of(vx: object, vy: object, ts: np.ndarray | None = None) -> GriddedCurrent:
    """The grid of a field given as callables of (X, Y, T) meshes (m, m, s)."""
    ts = np.zeros(1) if ts is None else ts
    X, Y, T = np.meshgrid(XS, YS, ts, indexing="ij")
    return gridded_current(Grid(XS, YS, ts, vx(X, Y, T), vy(X, Y, T)))  # type: ignore[operator]


def solved(problem: Problem) -> PlanResult:
    plan = plan_collocation(problem, OPTIONS)
    assert plan.status == "optimal", plan.message
    return plan


def test_uniform_grid_plans_what_its_numbers_plan() -> None:
    base = case1()
    numbers = solved(replace(base, current=compile_current(0.2, -0.1)))
    grid = grid_of(lambda X, Y, T: 0 * X + 0.2, lambda X, Y, T: 0 * X - 0.1)
    assert not grid.uniform  # compiled in, not the numbers' structure
    gridded = solved(replace(base, current=grid))
    a, b = numbers.trajectory.objective, gridded.trajectory.objective
    assert abs(a - b) <= SAME_ENERGY_RTOL * abs(a), (a, b)


def test_shear_grid_plans_what_its_formula_plans_by_both_methods() -> None:
    base = case1()
    ts = np.linspace(-2.0, 12.0, 8)  # a time axis too (cubic in t), the field steady on it
    formula = replace(base, current=compile_current("0.1 + 0.01*y", "-0.05 + 0.005*x"))
    grid = replace(
        base, current=grid_of(lambda X, Y, T: 0.1 + 0.01 * Y, lambda X, Y, T: -0.05 + 0.005 * X, ts)
    )
    plans = [solved(p) for p in (formula, grid)]
    a, b = (p.trajectory.objective for p in plans)
    assert abs(a - b) <= SAME_ENERGY_RTOL * abs(a), (a, b)
    problems = (formula, grid)
    ind = [solve_indirect(p, q, IndirectOptions()) for p, q in zip(problems, plans, strict=True)]
    assert all(r.converged for r in ind)
    assert abs(ind[0].objective - ind[1].objective) <= SAME_ENERGY_RTOL * ind[0].objective


def wavy(X: np.ndarray, Y: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A field that varies in space and time, not a polynomial."""
    return (
        0.25 + 0.1 * np.sin(Y / 6.0) * np.cos(0.2 * T),
        -0.1 * np.cos(X / 8.0) + 0.08 * np.sin(0.15 * T),
    )


@cache
def wavy_grid() -> GriddedCurrent:
    ts = np.linspace(-3.0, 18.0, 15)
    return grid_of(lambda X, Y, T: wavy(X, Y, T)[0], lambda X, Y, T: wavy(X, Y, T)[1], ts)


def test_derivative_splines_are_the_derivatives() -> None:
    g = wavy_grid()
    rng = np.random.default_rng(3)
    pts = rng.uniform([-10, -10, 0], [20, 20, 15], size=(20, 3))
    h = 1e-5
    import casadi as ca

    x, y, t = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("t")
    rates = ca.Function("r", [x, y, t], list(g.symbolic_rates(x, y, t)))
    for px, py, pt in pts:
        _, jac, dt = (np.asarray(a, dtype=float) for a in rates(px, py, pt))
        fd = [
            (g.velocity(px + dx, py + dy, pt + dz) - g.velocity(px - dx, py - dy, pt - dz))[:, 0]
            / (2 * h)
            for dx, dy, dz in ((h, 0, 0), (0, h, 0), (0, 0, h))
        ]
        np.testing.assert_allclose(jac, np.column_stack(fd[:2]), atol=1e-7)
        np.testing.assert_allclose(dt[:, 0], fd[2], atol=1e-7)


def fd_field(current: GriddedCurrent):  # type: ignore[no-untyped-def]
    """The tests' Field of a gridded current: its values, derivatives by central differences."""
    h = 1e-5

    def field(x: float, y: float, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = current.velocity(x, y, t)[:, 0]
        d = [
            (current.velocity(x + a, y + b, t + c) - current.velocity(x - a, y - b, t - c))[:, 0]
            / (2 * h)
            for a, b, c in ((h, 0, 0), (0, h, 0), (0, 0, h))
        ]
        return v, np.column_stack(d[:2]), d[2]

    return field


def test_time_varying_grid_plan_resimulated_independently() -> None:
    problem = Problem(start=REST, goal=NEROV_GOAL, horizon=NEROV_T, current=wavy_grid())
    plan = solved(problem)
    gap = resimulation_gap(plan, fd_field(wavy_grid()))
    assert gap < 1e-3, gap


@pytest.mark.parametrize("times", [2, 3])
def test_two_or_three_times_plan_linearly_between_them(times: int) -> None:
    """A forecast of two or three times (filled in linearly to a cubic in t: the NLP's
    Hessian differentiates dV/dt once more) plans, is re-simulated in its own field, and with
    two times is exactly the linear interpolation in time (a field linear in t, the closed
    form)."""
    ts = np.linspace(0.0, NEROV_T, times)
    current = grid_of(
        lambda X, Y, T: 0.1 + 0.02 * T + 0 * X, lambda X, Y, T: -0.05 + 0 * X + 0 * T, ts
    )
    plan = solved(Problem(start=REST, goal=NEROV_GOAL, horizon=NEROV_T, current=current))
    assert resimulation_gap(plan, fd_field(current)) < 1e-3
    t = np.linspace(0.0, NEROV_T, 37)
    v = current.velocity(np.full(t.size, 3.0), np.full(t.size, 4.0), t)
    assert np.allclose(v[0], 0.1 + 0.02 * t, atol=1e-12) and np.allclose(v[1], -0.05, atol=1e-12)


def test_beyond_its_grid_the_field_is_its_edges() -> None:
    """A B-spline is zero beyond its knots; the field there is its nearest edge's instead
    (continuous), its derivative across that edge zero, in the numbers and in the symbols
    the dynamics use alike."""
    import casadi as ca

    current = grid_of(lambda X, Y, T: 0.01 * Y + 0 * X, lambda X, Y, T: 0.02 * X + 0 * Y)
    v = current.velocity(np.array([35.0, 10.0, -25.0]), np.array([40.0, 10.0, 0.0]), 0.0)
    assert np.allclose(v, [[0.3, 0.1, 0.0], [0.6, 0.2, -0.4]], atol=1e-12)  # edges y=30, x=-20
    x, y, t = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("t")
    value, jac, _ = current.symbolic_rates(x, y, t)
    f = ca.Function("f", [x, y, t], [value, jac])
    for (px, py), want in (
        ((10.0, 10.0), [[0, 0.01], [0.02, 0]]),
        ((35.0, 40.0), [[0, 0], [0, 0]]),
    ):
        val, J = (np.asarray(a) for a in f(px, py, 0.0))
        assert np.allclose(val.ravel(), current.velocity(px, py, 0.0).ravel(), atol=1e-12)
        assert np.allclose(J, want, atol=1e-9), (px, py, J)


def test_a_grid_crosses_to_a_worker_as_its_samples() -> None:
    g = wavy_grid()
    back = pickle.loads(pickle.dumps(g))
    assert back == g and hash(back) == hash(g)
    np.testing.assert_array_equal(back.velocity(1.0, 2.0, 3.0), g.velocity(1.0, 2.0, 3.0))


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ({"x": np.array([0.0, 1.0, 1.0, 2.0, 3.0])}, "axis x must be strictly increasing"),
        ({"y": np.array([0.0, 1.0, 2.0])}, "axis y needs at least 4 points"),
        ({"vx": np.full((4, 4, 1), np.nan)}, "vx is not finite"),
        ({"vy": np.zeros((4, 5, 1))}, "vy has shape"),
    ],
)
def test_a_bad_grid_is_named(change: dict[str, np.ndarray], says: str) -> None:
    parts = {
        "x": np.arange(4.0), "y": np.arange(4.0), "t": np.zeros(1),
        "vx": np.zeros((4, 4, 1)), "vy": np.zeros((4, 4, 1)),
    }  # fmt: skip
    parts.update(change)
    if "x" in change:
        parts["vx"] = parts["vy"] = np.zeros((5, 4, 1))
    with pytest.raises(CurrentError, match=says):
        gridded_current(Grid(**parts))


def test_a_field_faster_than_the_vehicle_holds_station_against_is_a_warning() -> None:
    from solvers.model.gridded import hold_station_speed, too_fast_warning

    assert hold_station_speed((70.0, 100.0), 10.0) == pytest.approx(0.121699, rel=1e-5)
    assert hold_station_speed((70.0, 100.0), None) == float("inf")
    grid = grid_of(lambda X, Y, T: 0 * X + 0.2 * (X > 10), lambda X, Y, T: 0 * X)
    path = np.array([[0.0, 5.0, 20.0], [0.0, 0.0, 3.0], [0.0, 1.0, 2.0]])
    said = too_fast_warning(grid, (70.0, 100.0), 10.0, path)
    assert said is not None and "at x = 20 m, y = 3 m, t = 2 s" in said, said
    assert too_fast_warning(grid, (70.0, 100.0), 700.0, path) is None


def test_a_replanning_window_sees_the_forecast_at_its_own_time() -> None:
    from solvers.replan import window_problem

    problem = Problem(start=REST, goal=NEROV_GOAL, horizon=NEROV_T, current=wavy_grid())
    window = window_problem(problem, 4.0, (1.0, 1.0, 0.0, 0.5, 0.0, 0.0))
    assert window.water is not None
    np.testing.assert_allclose(
        window.water.velocity([3.0, 7.0], [2.0, -1.0], [0.0, 5.0]),
        wavy_grid().velocity([3.0, 7.0], [2.0, -1.0], [4.0, 9.0]),
        atol=1e-12,
    )
