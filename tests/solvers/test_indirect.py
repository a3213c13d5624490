"""The indirect (Pontryagin, multiple-shooting) solver against closed forms, scipy's solve_bvp
and collocation."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import simpson, solve_bvp

from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.indirect.method import (
    N_STATES,
    UNBOUNDED,
    GridShooting,
    IndirectOptions,
    IndirectResult,
    barrier_weight,
    costates_from_plan,
    indirect_plan,
    solve_indirect,
)
from solvers.indirect.system import costate_system, rk4_stepper
from solvers.model.problem import Problem
from tests.problems import case1, rest_to_rest

START = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
GOAL = (10.0, 10.0, 0.0, 0.0, 0.0, 0.0)


def nerov(limits: tuple[float | None, float | None, float | None]) -> Problem:
    return Problem(start=START, goal=GOAL, horizon=10.0, limits=limits)


def _both(problem: Problem, **plan_kw: Any) -> tuple[Problem, IndirectResult, PlanResult]:
    plan = plan_collocation(problem, PlanOptions(nodes=100, **plan_kw))
    return problem, solve_indirect(problem, plan), plan


@pytest.fixture(scope="module")
def free() -> tuple[Problem, IndirectResult, PlanResult]:
    return _both(nerov((None, None, None)))


@pytest.fixture(scope="module")
def bounded() -> tuple[Problem, IndirectResult, PlanResult]:
    return _both(nerov((150.0, None, None)))


def test_double_integrator_closed_form() -> None:
    """Rest to rest, m x'' = X: OF = 12 m^2 (Lx^2 + Ly^2) / T^3, X = m 6 L / T^2 (1 - 2 t / T)."""
    m, lx, ly, T = 100.0, 3.0, -4.0, 5.0
    problem = rest_to_rest(lx, ly, T, m)
    res = solve_indirect(problem, plan_collocation(problem, PlanOptions(nodes=20)))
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
    F, _, _ = costate_system(problem.vehicle)
    _, hi = problem.input_bounds()
    b = np.where(np.isfinite(hi), hi, UNBOUNDED)
    z_sym = ca.SX.sym("z", 2 * N_STATES)
    S = ca.DM(np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)]))
    rhs_s = F(z_sym * S, 0.0, b, ca.DM([0.0, 1.0]), ca.DM.zeros(0, 1)) / S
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
    plan = plan_collocation(problem, PlanOptions(nodes=50))
    lam_t, lam = costates_from_plan(plan)
    t = plan.trajectory.states.breaks
    lam_nodes = np.vstack([np.interp(t, lam_t, lam[i]) for i in range(N_STATES)])
    z0 = np.vstack([plan.trajectory.states(t), lam_nodes / scale])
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
    _, control, _ = costate_system(problem.vehicle)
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
    problem = nerov((700.0, None, None))
    limited = solve_indirect(problem, plan_collocation(problem, PlanOptions(nodes=100)))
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


@pytest.mark.parametrize("scheme", ["hermite-simpson", "radau"])
@pytest.mark.parametrize("which", ["free", "bounded"])
def test_multiplier_warm_start(which: str, scheme: str, request: pytest.FixtureRequest) -> None:
    """The collocation multipliers read as costates (Hermite-Simpson: -lam_def at the
    midpoints; Radau: -lam / w_j at the Radau points) agree with the converged BVP costates
    in sign and scale, and Newton converges from them in a few iterations."""
    problem, res, _ = request.getfixturevalue(which)
    assert res.warm_start == "collocation multipliers"
    assert res.iterations <= 8
    plan = plan_collocation(
        problem, PlanOptions(nodes=100 if scheme != "radau" else 40, scheme=scheme)
    )
    lam_t, lam = costates_from_plan(plan)
    inner = (lam_t > 0.5) & (lam_t < problem.horizon - 0.5)
    exact = np.vstack(
        [np.interp(lam_t[inner], res.times, res.costates[i]) for i in range(N_STATES)]
    )
    guess = lam[:, inner]
    assert np.linalg.norm(guess - exact) <= 0.05 * np.linalg.norm(exact)
    # the best scalar factor between the two is 1 (not 1/h, not -1)
    factor = float(np.sum(guess * exact) / np.sum(guess * guess))
    assert factor == pytest.approx(1.0, abs=0.02)


def test_cold_start_reaches_the_warm_solution(
    bounded: tuple[Problem, IndirectResult, PlanResult],
) -> None:
    """From the straight line and zero costates (then the bound continuation when needed) the
    same solution is found as from the multipliers."""
    problem, res, _ = bounded
    cold = solve_indirect(problem, None)
    assert cold.converged
    assert cold.warm_start.startswith("cold")
    assert cold.objective == pytest.approx(res.objective, rel=1e-8)
    np.testing.assert_allclose(cold.costates[:, 0], res.costates[:, 0], rtol=1e-5)


@pytest.fixture(scope="module")
def case1_both() -> tuple[Problem, PlanResult, PlanResult, IndirectResult]:
    problem = case1()
    colloc = plan_collocation(problem, PlanOptions(nodes=100))
    plan, res = indirect_plan(problem, colloc, PlanOptions(nodes=100))
    return problem, colloc, plan, res


def test_case1_indirect_matches_collocation_and_is_verified(
    case1_both: tuple[Problem, PlanResult, PlanResult, IndirectResult],
) -> None:
    """The obstacle is active (4 m): the barrier continuation reaches the collocation optimum,
    and the indirect plan passes the same verification (continuous-time clearance,
    independent re-simulation)."""
    problem, colloc, plan, res = case1_both
    assert colloc.status == "optimal" and res.converged
    gap = abs(res.objective - colloc.energy.objective) / colloc.energy.objective
    assert gap <= 5e-3
    assert gap <= 1e-4  # measured ~1e-6
    assert plan.status == "optimal", plan.message
    (rep,) = plan.clearance
    assert rep.satisfied and rep.min_distance >= 4.0 * (1 - 1e-6)
    # the constraint is active: the indirect path touches the keep-out, as collocation's does
    assert rep.min_distance <= 4.0 * (1 + 1e-3)
    assert plan.resimulation.max_position_gap < 0.01
    t = np.linspace(0, problem.horizon, 1001)
    gap_path = np.hypot(*(plan.trajectory.states(t)[:2] - colloc.trajectory.states(t)[:2]))
    assert np.max(gap_path) < 0.01
    # from the collocation multipliers eps_final at once, with the plan's clearance margins
    # (its back-off of 0.8 mm): the barrier's cut is shallower, so there is no back-off round
    (margin,) = colloc.solver["clearance_margins"].values()
    assert 0 < margin <= 1e-2 * 4.0
    assert res.clearance_margins.tolist() == [margin]
    assert [h["eps"] for h in res.history] == [IndirectOptions().eps_final]
    assert all(h["converged"] for h in res.history)


def test_case1_without_the_plans_margins_is_the_symbolic_formulations_plan(
    case1_both: tuple[Problem, PlanResult, PlanResult, IndirectResult],
) -> None:
    """From no margins, eps_final at once, then the clearance back-off: the plan of the
    symbolic-law formulation (laws compiled into the residual, CasADi's rootfinder, the full
    continuation), which gave 1190452.5382961184 and a distance of 4.000127215509322."""
    problem, colloc, _, _ = case1_both
    res = solve_indirect(problem, colloc, IndirectOptions(plan_margins=False))
    assert res.converged
    assert [h["eps"] for h in res.history] == [IndirectOptions().eps_final] * 2
    assert res.objective == pytest.approx(1190452.5382961184, rel=1e-8)
    plan, _ = indirect_plan(
        problem, colloc, PlanOptions(nodes=100), IndirectOptions(plan_margins=False)
    )
    (rep,) = plan.clearance
    assert rep.min_distance == pytest.approx(4.000127215509322, rel=1e-7)


def test_case1_full_continuation_reaches_the_same_plan(
    case1_both: tuple[Problem, PlanResult, PlanResult, IndirectResult],
) -> None:
    """Without the direct jump the continuation eps_start -> eps_final runs all its stages
    and ends at the same solution."""
    problem, colloc, _, res = case1_both
    full = solve_indirect(problem, colloc, IndirectOptions(direct=False))
    stages = [h["eps"] for h in full.history]
    assert stages[0] > stages[-1]  # a real continuation
    assert all(h["converged"] for h in full.history) and full.converged
    assert full.iterations > res.iterations
    assert full.objective == pytest.approx(res.objective, rel=1e-9)
    np.testing.assert_allclose(full.states, res.states, rtol=0, atol=1e-6)


def test_numeric_centres_match_the_compiled_laws() -> None:
    """The shooting functions take the obstacle centres as numbers at the RK4 stage times;
    integrating with them gives what the laws compiled into the vector field give (the
    symbolic form, rk4_stepper), at the shooting grid and at arbitrary times."""
    problem = case1()
    opts = IndirectOptions()
    sh = GridShooting(problem, opts)
    laws = tuple((ob.x.source, ob.y.source) for ob in problem.obstacles)
    step = rk4_stepper(problem.vehicle, laws, opts.substeps)
    rng = np.random.default_rng(3)
    starts = np.vstack([rng.normal(0, 3, (N_STATES, sh.K)), rng.normal(0, 3e3, (N_STATES, sh.K))])
    weight = barrier_weight(1e-4, 1.2e6, problem.horizon)
    times = np.concatenate([sh.seg_t[1:] - 1e-12, rng.uniform(0, problem.horizon, 30)])
    got = sh.integrate(starts[:, :], sh.b, weight, times)
    k = np.minimum((times / (problem.horizon / sh.K)).astype(int), sh.K - 1)
    n = times.size
    want, _, _ = step.map(n)(
        starts[:, k],
        sh.seg_t[k][None, :],
        (times - sh.seg_t[k])[None, :],
        np.repeat(sh.b[:, None], n, axis=1),
        np.repeat(weight[:, None], n, axis=1),
        np.repeat(sh.a2[:, None], n, axis=1),
    )
    want = np.asarray(want)
    assert np.max(np.abs(got - want) / (1 + np.abs(want))) < 1e-10
    # the barrier is active on some of these segments (else the test proves nothing)
    _, barrier = sh.costs(starts, sh.b, weight)
    assert barrier > 0


def test_case1_cold_start_converges() -> None:
    """Without the collocation warm start (straight line, zero costates) the barrier
    continuation still reaches the same plan, with more Newton iterations."""
    problem = case1()
    colloc = plan_collocation(problem, PlanOptions(nodes=100))
    warm = solve_indirect(problem, colloc)
    cold = solve_indirect(problem, None)
    assert cold.converged
    assert cold.objective == pytest.approx(warm.objective, rel=1e-3)


def test_options_are_checked() -> None:
    with pytest.raises(ValueError, match="segments"):
        IndirectOptions(segments=1)
    with pytest.raises(ValueError, match="eps"):
        IndirectOptions(eps_start=1e-6, eps_final=1e-3)
