"""The indirect (Pontryagin, multiple-shooting) solver against closed forms, scipy's solve_bvp
and collocation."""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import simpson, solve_bvp

from solvers.indirect import (
    N_STATES,
    UNBOUNDED,
    IndirectResult,
    _continuation,
    collocation_warm_start,
    costate_system,
    solve_indirect,
)
from solvers.planner import Guess, PlanOptions, PlanResult, plan_collocation
from solvers.problem import Problem
from tests.problems import case1, rest_to_rest

START = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
GOAL = (10.0, 10.0, 0.0, 0.0, 0.0, 0.0)


def nerov(limits: tuple[float | None, float | None, float | None]) -> Problem:
    return Problem(start=START, goal=GOAL, horizon=10.0, limits=limits)


@pytest.fixture(scope="module")
def free() -> tuple[Problem, IndirectResult, PlanResult]:
    problem = nerov((None, None, None))
    return problem, solve_indirect(problem), plan_collocation(problem, PlanOptions(nodes=100))


@pytest.fixture(scope="module")
def bounded() -> tuple[Problem, IndirectResult, PlanResult]:
    problem = nerov((150.0, None, None))
    return problem, solve_indirect(problem), plan_collocation(problem, PlanOptions(nodes=100))


def test_double_integrator_closed_form() -> None:
    """Rest to rest, m x'' = X: OF = 12 m^2 (Lx^2 + Ly^2) / T^3, X = m 6 L / T^2 (1 - 2 t / T)."""
    m, lx, ly, T = 100.0, 3.0, -4.0, 5.0
    res = solve_indirect(rest_to_rest(lx, ly, T, m))
    assert res.converged and res.warm_start == "collocation multipliers"
    assert res.objective == pytest.approx(12 * m**2 * (lx**2 + ly**2) / T**3, rel=1e-4)
    # RK4 quadrature is exact for the quadratic cost here; a lower-order rule is not
    assert res.objective == pytest.approx(12 * m**2 * (lx**2 + ly**2) / T**3, rel=1e-10)
    t = res.times
    for axis, length in ((0, lx), (1, ly)):
        exact = m * 6 * length / T**2 * (1 - 2 * t / T)
        assert np.max(np.abs(res.controls[axis] - exact)) <= 1e-4 * np.max(np.abs(exact))
        # position costates are constant, velocity costates linear in t
        assert np.ptp(res.costates[axis]) <= 1e-6 * np.max(np.abs(res.costates[axis]))
        slope = np.polyfit(t, res.costates[3 + axis], 1)
        fit = np.polyval(slope, t)
        assert np.max(np.abs(res.costates[3 + axis] - fit)) <= 1e-6 * np.max(np.abs(fit))
    assert np.max(np.abs(res.controls[2])) < 1e-6
    np.testing.assert_allclose(res.states[:, -1], [lx, ly, 0, 0, 0, 0], atol=1e-8)


def _solve_bvp(problem: Problem, scale: float = 1e5) -> Any:
    """scipy's collocation BVP solver on the same necessary conditions (F and its Jacobian
    from CasADi), in the variables [x; lam / scale]. Returns solve_bvp's result and a
    callable t -> z (12, n) in the original variables."""
    F, _ = costate_system(problem.vehicle)
    _, hi = problem.input_bounds()
    b = np.where(np.isfinite(hi), hi, UNBOUNDED)
    z_sym = ca.SX.sym("z", 2 * N_STATES)
    S = ca.DM(np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)]))
    rhs_s = F(z_sym * S, b) / S
    G = ca.Function("G", [z_sym], [rhs_s, ca.jacobian(rhs_s, z_sym)])
    unscale = np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])

    def rhs(t: np.ndarray, z: np.ndarray) -> np.ndarray:
        return np.asarray(G.map(z.shape[1])(z)[0])

    def jac(t: np.ndarray, z: np.ndarray) -> np.ndarray:
        n = z.shape[1]
        J = np.asarray(G.map(n)(z)[1])  # (12, 12 n), blocks side by side
        return J.reshape(2 * N_STATES, n, 2 * N_STATES).transpose(0, 2, 1)

    def bc(za: np.ndarray, zb: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [za[:N_STATES] - problem.start_array, zb[:N_STATES] - problem.goal_array]
        )

    # initial guess: the collocation states and their multiplier costates (independent of
    # the shooting solution)
    warm = collocation_warm_start(problem, 50)
    t = warm.breaks
    z0 = np.vstack([warm.state_at(t), warm.costate_at(t) / scale])
    sol = solve_bvp(rhs, bc, t, z0, fun_jac=jac, tol=1e-8, max_nodes=20000)

    def z_of(tt: np.ndarray) -> np.ndarray:
        return np.asarray(sol.sol(tt)) * unscale[:, None]

    return sol, z_of


def test_nerov_matches_solve_bvp_and_collocation(
    free: tuple[Problem, IndirectResult, PlanResult],
) -> None:
    problem, res, plan = free
    assert res.converged, res
    assert res.residual_norm < 1e-6
    assert res.warm_start == "collocation multipliers"
    assert plan.status == "optimal", plan.message

    sol, z_of = _solve_bvp(problem)
    assert sol.success, sol.message
    _, control = costate_system(problem.vehicle)
    t = np.linspace(0.0, problem.horizon, 4001)
    z = z_of(t)
    tau = np.asarray(control.map(t.size)(z, np.full((3, t.size), UNBOUNDED)))
    bvp_objective = float(simpson(np.sum(tau**2, axis=0), x=t))

    assert abs(res.objective - bvp_objective) <= 1e-4 * bvp_objective
    # measured 2e-8 (RK4 with 320 steps vs solve_bvp at tol 1e-8)
    assert abs(res.objective - bvp_objective) <= 1e-6 * bvp_objective
    assert abs(res.objective - plan.energy.objective) <= 1e-4 * plan.energy.objective
    zs = z_of(res.times)
    assert np.max(np.abs(res.states[:2] - zs[:2])) < 1e-3
    assert np.max(np.abs(res.costates - zs[6:])) <= 1e-3 * np.max(np.abs(zs[6:]))
    pos_plan = plan.trajectory.states(res.times)[:2]
    assert np.max(np.abs(res.states[:2] - pos_plan)) < 1e-3
    np.testing.assert_allclose(res.states[:, 0], problem.start, atol=1e-12)
    np.testing.assert_allclose(res.states[:, -1], problem.goal, atol=1e-8)


def test_case1_x_limit_inactive_without_obstacle(
    free: tuple[Problem, IndirectResult, PlanResult],
) -> None:
    """The paper's 700 N limit does not bind on the obstacle-free NEROV case (peak ~387 N),
    so the bounded test below uses 150 N; with 700 N the answer is the free one."""
    _, res, plan = free
    peak = np.max(np.abs(plan.trajectory.controls(np.linspace(0, 10, 2001))[0]))
    assert 300 < peak < 700
    limited = solve_indirect(nerov((700.0, None, None)))
    assert limited.converged
    assert limited.objective == pytest.approx(res.objective, rel=1e-10)


def test_active_bound_matches_collocation(
    bounded: tuple[Problem, IndirectResult, PlanResult],
) -> None:
    problem, res, plan = bounded
    assert res.converged and res.residual_norm < 1e-6
    assert plan.status == "optimal", plan.message
    nodes = plan.trajectory.controls(np.linspace(0, 10, 101))  # the collocation points
    assert np.max(np.abs(nodes[0])) == pytest.approx(150.0, rel=1e-6)  # the bound is active
    assert abs(res.objective - plan.energy.objective) <= 1e-3 * plan.energy.objective
    assert np.max(np.abs(res.controls[0])) <= 150.0 * (1 + 1e-12)
    saturated = np.mean(np.abs(res.controls[0]) >= 150.0 * (1 - 1e-9))
    assert saturated > 0.05  # a real arc at the bound, not a touch
    np.testing.assert_allclose(res.states[:, -1], problem.goal, atol=1e-8)


@pytest.mark.parametrize("which", ["free", "bounded"])
def test_multiplier_warm_start(which: str, request: pytest.FixtureRequest) -> None:
    """Newton converges from the collocation multipliers in a few iterations (measured: 4 and
    5), and the mapping lam(t_k + h/2) = -lam_def_k is right in sign and scale."""
    problem, res, _ = request.getfixturevalue(which)
    assert res.warm_start == "collocation multipliers"
    assert res.iterations <= 8
    warm = collocation_warm_start(problem, 100)
    guess = warm.costate_at(np.array([0.0]))[:, 0]
    exact = res.costates[:, 0]
    assert np.linalg.norm(guess - exact) <= 0.05 * np.linalg.norm(exact)
    # the best scalar factor between the two is 1 (not 1/h = 10, not -1)
    factor = float(guess @ exact / (guess @ guess))
    assert factor == pytest.approx(1.0, abs=0.02)
    # and over the whole horizon, not only at t = 0
    mid = warm.costate_at(res.times)
    assert np.linalg.norm(mid - res.costates) <= 0.05 * np.linalg.norm(res.costates)


def test_continuation_fallback(bounded: tuple[Problem, IndirectResult, PlanResult]) -> None:
    """From a crude start (straight line, zero costates) the bound continuation still reaches
    the solution found from the multipliers."""
    problem, res, _ = bounded
    K, substeps, scale = 20, 16, 1e5
    t = np.linspace(0.0, problem.horizon, K + 1)[:-1]
    z = np.vstack([Guess("straight").states(problem, t), np.zeros((N_STATES, K))])
    w0 = np.concatenate([z[N_STATES:, 0], z[:, 1:].T.ravel()])
    attempt = _continuation(
        problem, K, substeps, w0, np.array([150.0, UNBOUNDED, UNBOUNDED]), scale
    )
    assert attempt.success
    np.testing.assert_allclose(attempt.w[:N_STATES] * scale, res.costates[:, 0], rtol=1e-6)


def test_rejects_obstacles() -> None:
    with pytest.raises(ValueError, match="obstacle"):
        solve_indirect(case1())


def test_repeat_solve_is_fast() -> None:
    """Functions are built once per structure: a second solve is mostly the IPOPT warm start."""
    problem = nerov((None, None, None))
    solve_indirect(problem)
    t0 = time.perf_counter()
    res = solve_indirect(problem)
    assert res.converged
    assert time.perf_counter() - t0 < 5.0
