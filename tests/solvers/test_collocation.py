"""Collocation against closed-form answers, and the paper's case 1 end to end."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.certify.resimulation import check_clearance
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.model.problem import Problem
from tests.problems import case1, obstacle, rest_to_rest

SCHEMES = ["hermite-simpson", "radau"]


@pytest.mark.parametrize("scheme", SCHEMES)
def test_double_integrator_closed_form(scheme: str) -> None:
    """min integral tau^2 of a rest-to-rest double integrator is 12 m^2 (Lx^2 + Ly^2) / T^3."""
    m, lx, ly, T = 100.0, 3.0, -4.0, 5.0
    res = plan_collocation(rest_to_rest(lx, ly, T, m), PlanOptions(nodes=20, scheme=scheme))
    assert res.status == "optimal", res.message
    exact = 12 * m**2 * (lx**2 + ly**2) / T**3
    assert res.energy.objective == pytest.approx(exact, rel=1e-3)
    assert res.solver["nlp_objective"] == pytest.approx(exact, rel=1e-3)
    # rest to rest without damping: the inputs do no net work; what is put in is the peak
    # kinetic energy m v_max^2 / 2 with v_max = 1.5 L / T.
    assert abs(res.energy.mechanical_work) < 1e-6 * exact
    peak = 0.5 * m * (1.5**2) * (lx**2 + ly**2) / T**2
    assert res.energy.positive_work == pytest.approx(peak, rel=1e-3)
    # psi stays 0, so the paper's eq. (31) equals the mechanical work here
    assert res.energy.paper_work == pytest.approx(res.energy.mechanical_work, abs=1e-6 * exact)


@pytest.fixture(scope="module")
def case1_plan():  # type: ignore[no-untyped-def]
    return plan_collocation(case1(), PlanOptions(nodes=100))


def test_case1_optimal_and_verified(case1_plan) -> None:  # type: ignore[no-untyped-def]
    res = case1_plan
    assert res.status == "optimal", res.message
    (rep,) = res.clearance
    assert rep.satisfied and rep.min_distance >= 4.0 * (1 - 1e-6)
    # an independent brute-force scan of the interpolant: 200 001 samples
    t = np.linspace(0, 10, 200_001)
    p = res.trajectory.states(t)
    dist = np.hypot(p[0] - 2.1 * t, p[1] - (11 - 2.1 * t))
    assert dist.min() >= 4.0 * (1 - 1e-6)
    assert rep.min_distance <= dist.min() + 1e-9
    assert res.resimulation.max_position_gap < 0.01
    assert res.solver["boundary_error"] < 1e-6
    # the X limit of 700 N holds
    u = res.trajectory.controls(t)
    assert np.max(np.abs(u[0])) <= 700 * (1 + 1e-6)
    assert res.solver["starts_converged"] >= 2


def test_case1_stable_under_mesh_doubling(case1_plan) -> None:  # type: ignore[no-untyped-def]
    fine = plan_collocation(case1(), PlanOptions(nodes=200))
    assert fine.status == "optimal", fine.message
    assert fine.energy.objective == pytest.approx(case1_plan.energy.objective, rel=5e-3)


def test_case1_schemes_agree(case1_plan) -> None:  # type: ignore[no-untyped-def]
    radau = plan_collocation(case1(), PlanOptions(nodes=60, scheme="radau"))
    assert radau.status == "optimal", radau.message
    assert radau.energy.objective == pytest.approx(case1_plan.energy.objective, rel=5e-3)
    t = np.linspace(0, 10, 101)
    gap = radau.trajectory.states(t)[:2] - case1_plan.trajectory.states(t)[:2]
    assert np.max(np.hypot(*gap)) < 0.05


def _fast_crossing() -> Problem:
    # The obstacle sweeps across the straight path at 40 m/s: with 20 intervals it moves 20 m
    # between nodes, so constraints at nodes and midpoints alone cannot see it.
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 0, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(obstacle("sweeper", "5", "-200 + 40*t", 1.0),),
    )


def test_fast_obstacle_is_caught_by_the_verifier() -> None:
    res = plan_collocation(_fast_crossing(), PlanOptions(nodes=20, max_refinements=0))
    (rep,) = res.clearance
    assert not rep.satisfied
    assert res.status != "optimal"
    assert "sweeper" in res.message and "short of the clearance" in res.message
    # the verifier's minimum agrees with a brute-force scan of the same interpolant
    t = np.linspace(0, 10, 2_000_001)
    p = res.trajectory.states(t)
    brute = np.hypot(p[0] - 5.0, p[1] - (-200 + 40 * t)).min()
    assert rep.min_distance == pytest.approx(brute, abs=1e-4)
    assert rep.min_distance < 1.0


def test_fast_obstacle_resolved_by_refinement() -> None:
    res = plan_collocation(_fast_crossing(), PlanOptions(nodes=20, max_refinements=8))
    assert res.status == "optimal", res.message
    assert res.solver["mesh_refinements"] >= 1
    t = np.linspace(0, 10, 2_000_001)
    p = res.trajectory.states(t)
    brute = np.hypot(p[0] - 5.0, p[1] - (-200 + 40 * t)).min()
    assert brute >= 1.0 * (1 - 1e-6)
    assert res.resimulation.max_position_gap < 0.01


def test_clearance_check_static_closed_form() -> None:
    """A straight path past a static obstacle: the minimum distance is known exactly."""
    res = plan_collocation(rest_to_rest(10.0, 0.0, 10.0), PlanOptions(nodes=10))
    ob = obstacle("rock", 4.0, 3.0, 1.0)
    rep = check_clearance(res.trajectory.states, ob)
    # the path is y = 0, so the closest point is (4, 0) at distance 3
    assert rep.min_distance == pytest.approx(3.0, abs=1e-9)
    assert rep.satisfied and rep.lower_bound <= 3.0 + 1e-12
    x_at = res.trajectory.states(rep.at_time)[0]
    assert x_at == pytest.approx(4.0, abs=1e-6)
