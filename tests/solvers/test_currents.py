"""Planning in a water current against independent oracles (tests/currents.py).

1. The closed form. A vehicle with equal surge and sway mass m, linear damping d only (no
   Coriolis, no quadratic damping) in a uniform steady current c: with psi = r = 0 each axis is
   ``m x'' + d (x' - c) = F``, a linear minimum-energy problem solved by its controllability
   Gramian. psi = 0, r = 0, Z = 0 is a stationary point of the full 3-DOF problem only when the
   relative velocity nu_r = nu - V_c stays parallel to the (constant) position costate: the
   yaw rate's costate equation then holds with lambda_r = 0. That is so when the problem is
   one-dimensional along some direction e in the frame moving with the water's cross
   component: displacement, start and goal velocities and current along e (following,
   opposing, holding station), plus, across e, a start and goal velocity equal to the
   current's cross component and the displacement it drifts in T (crossing and oblique
   currents, "drifting"). A crossing current with start and goal at rest over ground is NOT
   such a case (at t = 0 nu_r = -V_c is across the travel): the optimum there turns the
   vehicle (this model's body-frame velocity turns with it at no cost, C = 0), so the psi = 0
   closed form is only an upper bound, and the planner must beat it.
2. A position- and time-dependent current on NEROV: the returned controls re-simulated with
   the oracle's own relative-velocity model (scipy DOP853) reproduce the returned states;
   re-simulated in still water they do not.

Tolerances are measured (the figures are in the constants' comments): Hermite-Simpson on 100
intervals of 0.2 s, the indirect method's RK4 on 480 steps.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from functools import cache

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.freetime import T_TOLERANCE, FreeTime, choose_horizon
from solvers.indirect.method import indirect_plan
from solvers.model.current import compile_current
from solvers.model.problem import Problem
from solvers.model.vehicle import VehicleParams
from tests.currents import (
    Field,
    FloatArray,
    min_energy_axis,
    min_energy_plane,
    relative_velocity_rhs,
    still_water,
)

MASS, DAMPING, YAW_MASS, YAW_DAMPING = 150.0, 60.0, 40.0, 60.0
VEHICLE = VehicleParams(
    mass=(MASS, MASS, YAW_MASS),
    coriolis=(0.0, 0.0, 0.0),
    linear_damping=(DAMPING, DAMPING, YAW_DAMPING),
    quadratic_damping=(0.0, 0.0, 0.0),
)
T = 20.0
OPTIONS = PlanOptions(nodes=100, samples=201)
REST = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

# Errors measured against the closed form (all cases here, 100 intervals, and six random
# drifting cases), tolerances set about five to ten times above them:
# * objective, relative: Hermite-Simpson <= 8.0e-11, Radau <= 2.0e-10, indirect <= 2.1e-10;
# * controls at the samples, of the peak |F*|: Hermite-Simpson <= 1.0e-3 (largest at t = T,
#   alternating in sign between mesh points and midpoints: the scheme's controls are second
#   order, its objective fourth), Radau <= 1.4e-5, indirect <= 4.7e-10;
# * psi, r <= 6e-13, Z <= 4.1e-11 N m.
OBJECTIVE_RTOL = 1e-9
INDIRECT_RTOL = 1e-9
CONTROL_RTOL = {"hermite-simpson": 5e-3, "radau": 1e-4}
INDIRECT_CONTROL_RTOL = 5e-9
YAW_ATOL, YAW_MOMENT_ATOL = 1e-9, 1e-7

#: The same vehicle with a yaw 10 times heavier and 33 times more damped. With the issue's
#: vehicle psi = 0 is stationary in every drifting case but not always a minimum: this model has
#: no rigid-body Coriolis (C = 0), so turning turns the body-frame velocity with the body at the
#: cost of the yaw alone, and where the travel must reverse that is cheaper (measured: the
#: drifting case theta 0.074, along 0.45, across -0.356, 38.2 m, ending at -0.188 m/s is 1.04 %
#: below the psi = 0 closed form, turning up to 1.6 rad). A stiff yaw makes turning dear, so
#: the property test's random cases keep psi = 0.
STIFF_YAW = VehicleParams(
    mass=(MASS, MASS, 400.0),
    coriolis=(0.0, 0.0, 0.0),
    linear_damping=(DAMPING, DAMPING, 2000.0),
    quadratic_damping=(0.0, 0.0, 0.0),
)


@dataclass(frozen=True)
class Case:
    """A closed-form case: the current (m/s), start and goal states [x, y, psi, u, v, r]."""

    name: str
    current: tuple[float, float]
    start: tuple[float, ...]
    goal: tuple[float, ...]

    def problem(self, vehicle: VehicleParams = VEHICLE) -> Problem:
        return Problem(
            start=self.start,
            goal=self.goal,
            horizon=T,
            vehicle=vehicle,
            current=compile_current(*self.current),
        )

    def closed_form(self) -> float:
        ox, oy = min_energy_plane(MASS, DAMPING, self.current, self.start, self.goal, T)
        return ox.cost + oy.cost


def drifting(theta: float, along: float, across: float, length: float, v_goal: float) -> Case:
    """The current ``along`` e + ``across`` e_perp (e at angle theta): travel ``length`` m along
    e, ending at ``v_goal`` m/s along e, drifting with the cross component all the way."""
    e = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-e[1], e[0]])
    current = along * e + across * n
    drift = across * n
    goal = length * e + across * T * n
    end = drift + v_goal * e
    return Case(
        f"drifting {math.degrees(theta):.0f} deg",
        (float(current[0]), float(current[1])),
        (0.0, 0.0, 0.0, float(drift[0]), float(drift[1]), 0.0),
        (float(goal[0]), float(goal[1]), 0.0, float(end[0]), float(end[1]), 0.0),
    )


GOAL = (40.0, 0.0, 0.0, 0.0, 0.0, 0.0)
DIAGONAL = (30.0, 30.0, 0.0, 0.0, 0.0, 0.0)
CASES = {
    "still": Case("still", (0.0, 0.0), REST, GOAL),
    "following": Case("following", (0.4, 0.0), REST, GOAL),
    "opposing": Case("opposing", (-0.4, 0.0), REST, GOAL),
    "following diagonal": Case("following diagonal", (0.3, 0.3), REST, DIAGONAL),
    "opposing diagonal": Case("opposing diagonal", (-0.25, -0.25), REST, DIAGONAL),
    # at rest over ground in the current at the end: the goal holds station
    "holding station": Case("holding station", (0.5, 0.0), REST, REST),
    "crossing, drifting": Case(
        "crossing, drifting", (0.0, 0.4), (0, 0, 0, 0, 0.4, 0), (40, 0.4 * T, 0, 0, 0.4, 0)
    ),
    "oblique, drifting": drifting(math.radians(30), 0.3, 0.25, 30.0, 0.5),
}


@cache
def planned(name: str, scheme: str = "hermite-simpson") -> tuple[PlanResult, PlanResult]:
    """The collocation plan of a case and the indirect method's from it."""
    problem = CASES[name].problem()
    options = replace(OPTIONS, scheme=scheme)  # type: ignore[arg-type]
    colloc = plan_collocation(problem, options)
    assert colloc.status == "optimal", colloc.message
    indirect, solution = indirect_plan(problem, colloc, options)
    assert solution.converged and indirect.status == "optimal", indirect.message
    return colloc, indirect


def control_error(case: Case, plan: PlanResult) -> tuple[float, float]:
    """Largest |X - F*_x|, |Y - F*_y| at the output samples (N), and the peak |F*| (N)."""
    t = np.linspace(0.0, T, OPTIONS.samples)
    ox, oy = min_energy_plane(MASS, DAMPING, case.current, case.start, case.goal, T)
    best = np.vstack([ox.control(t), oy.control(t)])
    tau = plan.trajectory.controls(t)
    return float(np.max(np.abs(tau[:2] - best))), float(np.max(np.abs(best)))


def assert_no_yaw(plan: PlanResult) -> None:
    t = np.linspace(0.0, T, OPTIONS.samples)
    x, tau = plan.trajectory.states(t), plan.trajectory.controls(t)
    assert np.max(np.abs(x[2])) < YAW_ATOL and np.max(np.abs(x[5])) < YAW_ATOL
    assert np.max(np.abs(tau[2])) < YAW_MOMENT_ATOL


def test_oracle_against_the_double_integrator_and_its_own_simulation() -> None:
    """No damping: J = 12 m^2 L^2 / T^3 rest to rest, whatever the current (it does not act);
    with damping, F* integrated by DOP853 lands on the goal and its integral of F^2 is J."""
    for c in (0.0, 0.7):
        axis = min_energy_axis(100.0, 0.0, c, (0.0, 0.0), (10.0, 0.0), 10.0)
        assert axis.cost == pytest.approx(12 * 100.0**2 * 10.0**2 / 10.0**3, rel=1e-12)
    axis = min_energy_axis(MASS, DAMPING, -0.4, (1.0, 0.2), (40.0, 0.3), T)

    def rhs(t: float, z: FloatArray) -> list[float]:
        return [z[1], (axis.control(np.array([t]))[0] - DAMPING * (z[1] + 0.4)) / MASS]

    sol = solve_ivp(rhs, (0.0, T), [1.0, 0.2], method="DOP853", rtol=1e-11, atol=1e-11)
    assert sol.y[:, -1] == pytest.approx([40.0, 0.3], abs=1e-7)
    t = np.linspace(0.0, T, 4001)
    f2 = axis.control(t) ** 2
    quad = float(np.sum((f2[1:] + f2[:-1]) / 2) * (t[1] - t[0]))
    assert quad == pytest.approx(axis.cost, rel=1e-6)


@pytest.mark.parametrize("c", [0.4, -0.4, 0.5, 0.13])
def test_oracle_against_the_shifted_force(c: float) -> None:
    """A second closed form: with G = F + d c = m x'' + d x' the feasible paths do not depend
    on c, and integral G dt = m dv + d dx, so integral F^2 = integral G^2 - 2 d c (m dv + d dx)
    + d^2 c^2 T is least on the still-water path: J(c) = J(0) - 2 d c (m dv + d dx) + d^2 c^2 T
    and F*_c = F*_0 - d c. Holding station (dx = dv = 0) costs (d c)^2 T exactly."""
    z0, zT = (1.0, 0.2), (40.0, -0.3)
    still = min_energy_axis(MASS, DAMPING, 0.0, z0, zT, T)
    moving = min_energy_axis(MASS, DAMPING, c, z0, zT, T)
    dx, dv = zT[0] - z0[0], zT[1] - z0[1]
    shift = -2 * DAMPING * c * (MASS * dv + DAMPING * dx) + (DAMPING * c) ** 2 * T
    assert moving.cost == pytest.approx(still.cost + shift, rel=1e-10)
    t = np.linspace(0.0, T, 11)
    assert moving.control(t) == pytest.approx(still.control(t) - DAMPING * c, abs=1e-8)
    hold = min_energy_axis(MASS, DAMPING, c, (3.0, 0.0), (3.0, 0.0), T)
    assert hold.cost == pytest.approx((DAMPING * c) ** 2 * T, rel=1e-10)


@pytest.mark.parametrize("name", list(CASES))
def test_closed_form(name: str) -> None:
    case = CASES[name]
    colloc, indirect = planned(name)
    best = case.closed_form()
    for plan, rtol, ctol in (
        (colloc, OBJECTIVE_RTOL, CONTROL_RTOL["hermite-simpson"]),
        (indirect, INDIRECT_RTOL, INDIRECT_CONTROL_RTOL),
    ):
        assert float(plan.energy.objective) == pytest.approx(best, rel=rtol)
        err, peak = control_error(case, plan)
        assert err <= ctol * peak, (err, peak)
        assert_no_yaw(plan)
    # over ground at the goal: at rest there means holding station in the current
    end = colloc.trajectory.states(np.array([T]))[:, 0]
    assert end == pytest.approx(np.array(case.goal), abs=1e-9)


def test_closed_form_radau() -> None:
    case = CASES["oblique, drifting"]
    colloc, indirect = planned("oblique, drifting", "radau")
    best = case.closed_form()
    assert float(colloc.energy.objective) == pytest.approx(best, rel=OBJECTIVE_RTOL)
    assert float(indirect.energy.objective) == pytest.approx(best, rel=INDIRECT_RTOL)
    err, peak = control_error(case, colloc)
    assert err <= CONTROL_RTOL["radau"] * peak, (err, peak)
    assert_no_yaw(colloc)


def test_following_current_saves_and_opposing_costs() -> None:
    """The saving of a following current and the extra cost of an opposing one against still
    water are the closed form's (2 d c d dx -+ (d c)^2 T: 103 680 and 126 720 here), to the
    objectives' tolerance."""
    still = float(planned("still")[0].energy.objective)
    exact_still = CASES["still"].closed_form()
    for name, sign in (("following", -1), ("opposing", 1)):
        plan = float(planned(name)[0].energy.objective)
        exact = CASES[name].closed_form()
        c = abs(CASES[name].current[0])
        change = sign * 2 * DAMPING * c * DAMPING * 40.0 + (DAMPING * c) ** 2 * T
        assert exact - exact_still == pytest.approx(change, rel=1e-9)
        slack = 2 * OBJECTIVE_RTOL * (exact + exact_still)
        assert abs((plan - still) - (exact - exact_still)) <= slack


def test_drifting_across_costs_what_still_water_costs() -> None:
    """Moving with a crossing current needs no sway force at all."""
    assert CASES["crossing, drifting"].closed_form() == pytest.approx(
        CASES["still"].closed_form(), rel=1e-12
    )
    colloc, _ = planned("crossing, drifting")
    t = np.linspace(0.0, T, OPTIONS.samples)
    assert np.max(np.abs(colloc.trajectory.controls(t)[1])) < 1e-6


def test_crossing_at_rest_turns_and_beats_the_psi_zero_bound() -> None:
    """Start and goal at rest over ground in a crossing current: psi = 0 is feasible but not
    stationary, so the optimum is below its closed form (measured 2.7 %: 384 696.0 against
    395 434.2; an independent Hermite-Simpson transcription of 200 intervals gives 384 695.8)
    and turns the vehicle (up to 0.79 rad); the indirect method agrees (6e-7)."""
    case = Case("crossing at rest", (0.0, 0.4), REST, GOAL)
    problem = case.problem()
    plan = plan_collocation(problem, OPTIONS)
    assert plan.status == "optimal", plan.message
    bound = case.closed_form()
    objective = float(plan.energy.objective)
    assert 0.965 * bound < objective < 0.98 * bound
    t = np.linspace(0.0, T, OPTIONS.samples)
    assert np.max(np.abs(plan.trajectory.states(t)[2])) > 0.5
    indirect, solution = indirect_plan(problem, plan, OPTIONS)
    assert solution.converged and indirect.status == "optimal", indirect.message
    assert float(indirect.energy.objective) == pytest.approx(objective, rel=1e-5)


#: The same vehicle with the rigid-body Coriolis of equal surge and sway masses (C(nu) nu =
#: m (-r v, r u, 0): ca = m). Its horizontal kinetics are then those of the earth frame,
#: m d/dt(p' - c) + d (p' - c) = J(psi) (X, Y), whatever psi, so turning only costs Z^2 and
#: psi = 0 is optimal for every current: the closed form holds across the current too.
RIGID_BODY = replace(VEHICLE, coriolis=(MASS, 0.0, 0.0))


@pytest.mark.parametrize("current", [(0.0, 0.4), (0.3, -0.25)])
def test_rigid_body_coriolis_makes_the_closed_form_hold_across_the_current(
    current: tuple[float, float],
) -> None:
    """Start and goal at rest over ground, a crossing and an oblique current: with the
    rigid-body Coriolis the plan keeps psi = 0 and costs the closed form (the vehicle of the
    issue, without it, turns and beats it: the test above)."""
    case = Case("across, rigid body", current, REST, GOAL)
    problem = case.problem(RIGID_BODY)
    plan = plan_collocation(problem, OPTIONS)
    assert plan.status == "optimal", plan.message
    best = case.closed_form()
    assert float(plan.energy.objective) == pytest.approx(best, rel=OBJECTIVE_RTOL)
    err, peak = control_error(case, plan)
    assert err <= CONTROL_RTOL["hermite-simpson"] * peak, (err, peak)
    # psi = 0 up to IPOPT's tolerance: here yaw is only the cost of Z, and the 3e-6 rad
    # measured cost ~1e-9 N^2 s (the vehicle stays within 6e-13, held by its
    # coupling; the objective above is the closed form's to 1e-9 all the same)
    t = np.linspace(0.0, T, OPTIONS.samples)
    assert np.max(np.abs(plan.trajectory.states(t)[2])) < 1e-4
    indirect, solution = indirect_plan(problem, plan, OPTIONS)
    assert solution.converged and indirect.status == "optimal", indirect.message
    assert float(indirect.energy.objective) == pytest.approx(best, rel=INDIRECT_RTOL)
    assert np.max(np.abs(indirect.trajectory.states(t)[2])) < 1e-4


def test_free_arrival_time_in_a_current() -> None:
    """A free arrival time in a following current: T* and the least J(T) + w T from the closed
    form (minimised by scipy), the chosen T within the search's tolerance and the total cost
    within (1/2) J''(T*) (2 tol)^2 of the least (measured: T = 52.2878 s against 52.2879 s,
    total 7e-8 above)."""
    case = CASES["following"]
    weight, lower, upper = 2000.0, 10.0, 60.0

    def total(horizon: float) -> float:
        ox, oy = min_energy_plane(MASS, DAMPING, case.current, case.start, case.goal, horizon)
        return ox.cost + oy.cost + weight * horizon

    best = minimize_scalar(total, bounds=(lower, upper), method="bounded", options={"xatol": 1e-9})
    t_star, least = float(best.x), float(best.fun)
    h = 1e-2
    curvature = (total(t_star + h) - 2 * least + total(t_star - h)) / h**2
    problem = replace(case.problem(), horizon=upper)
    chosen = choose_horizon(problem, OPTIONS, FreeTime(lower, upper, weight), Budget(120))
    tol = T_TOLERANCE * upper
    assert chosen.complete and chosen.why == "interior"
    assert abs(chosen.horizon - t_star) <= 2 * tol
    cost = float(chosen.plan.energy.objective) + weight * chosen.horizon
    assert least * (1 - OBJECTIVE_RTOL) <= cost <= least + 0.5 * curvature * (2 * tol) ** 2


@settings(max_examples=4, deadline=None, phases=(Phase.explicit, Phase.reuse, Phase.generate))
@given(
    theta=st.floats(-math.pi, math.pi),
    along=st.floats(-0.5, 0.5),
    across=st.floats(-0.5, 0.5),
    length=st.floats(5.0, 40.0),
    v_goal=st.floats(-0.5, 0.5),
)
def test_closed_form_property(
    theta: float, along: float, across: float, length: float, v_goal: float
) -> None:
    """Random drifting cases on the stiff-yaw vehicle (no shrinking: a plan is ~0.3 s)."""
    case = drifting(theta, along, across, length, v_goal)
    plan = plan_collocation(case.problem(STIFF_YAW), OPTIONS)
    assert plan.status == "optimal", plan.message
    best = case.closed_form()
    assert float(plan.energy.objective) == pytest.approx(best, rel=OBJECTIVE_RTOL)
    err, peak = control_error(case, plan)
    assert err <= CONTROL_RTOL["hermite-simpson"] * peak + 1e-9
    assert_no_yaw(plan)


# ---------------------------------------------------------------- 2. re-simulation on NEROV

CURRENT_X, CURRENT_Y = "0.3 + 0.02*y", "-0.01*x + 0.1*sin(0.2*t)"
NEROV_T = 15.0
NEROV_GOAL = (15.0, 10.0, 0.0, 0.0, 0.0, 0.0)


def sheared_field(x: float, y: float, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """V = (0.3 + 0.02 y, -0.01 x + 0.1 sin(0.2 t)), its Jacobian in (x, y), its t-rate."""
    vel = np.array([0.3 + 0.02 * y, -0.01 * x + 0.1 * math.sin(0.2 * t)])
    jac = np.array([[0.0, 0.02], [-0.01, 0.0]])
    return vel, jac, np.array([0.0, 0.02 * math.cos(0.2 * t)])


def resimulation_gap(plan: PlanResult, field: Field) -> float:
    """Largest position gap (m) at the mesh times between the plan's states and its controls
    (its own interpolant) integrated from the start by the oracle's model in ``field``, one
    mesh interval at a time (the controls' pieces meet with a kink)."""
    controls, states = plan.trajectory.controls, plan.trajectory.states
    rhs = relative_velocity_rhs(field, lambda t: controls(np.array([t]))[:, 0])
    breaks = controls.breaks
    x = states(breaks[:1])[:, 0]
    gap = 0.0
    for t0, t1 in itertools.pairwise(breaks):
        sol = solve_ivp(rhs, (t0, t1), x, method="DOP853", rtol=1e-10, atol=1e-10)
        assert sol.success, sol.message
        x = sol.y[:, -1]
        gap = max(gap, float(np.hypot(*(x[:2] - states(np.array([t1]))[:2, 0]))))
    return gap


@cache
def nerov_plan(current: bool) -> PlanResult:
    problem = Problem(
        start=REST,
        goal=NEROV_GOAL,
        horizon=NEROV_T,
        current=compile_current(CURRENT_X, CURRENT_Y) if current else None,
    )
    plan = plan_collocation(problem, OPTIONS)
    assert plan.status == "optimal", plan.message
    return plan


# The gap of a still-water plan re-simulated in still water (the collocation's own error,
# measured 3.84e-5 m, as the service's CVODES) bounds what the current plan may show (measured
# 4.74e-5 m; the service's own 4.81e-5 m); a still-water re-simulation of the current plan is
# 5.4 m off.
RESIM_FLOOR_FACTOR = 5.0


def test_position_dependent_current_resimulated() -> None:
    floor = resimulation_gap(nerov_plan(False), still_water)
    gap = resimulation_gap(nerov_plan(True), sheared_field)
    assert gap <= RESIM_FLOOR_FACTOR * max(floor, 1e-6), (gap, floor)
    assert gap < 1e-3
    wrong = resimulation_gap(nerov_plan(True), still_water)
    assert wrong > 0.5, wrong


def test_indirect_plan_in_the_field_resimulated() -> None:
    """The indirect method's solution (its costates from the same Function, in the field)
    re-simulated by the oracle: measured 2.9e-6 m. Its RK4 is fourth order in a current too
    (2.3e-9 m per segment at 12 substeps, 1.4e-10 at 24, without quadratic damping), but the
    |u_r| of NEROV's damping has a kink where the relative surge crosses zero (at 14.74 s
    here: the vehicle stops over ground in a following current), which still water (2.5e-7 m)
    does not have; hence a bound of its own, ten times the measured gap."""
    problem = Problem(
        start=REST,
        goal=NEROV_GOAL,
        horizon=NEROV_T,
        current=compile_current(CURRENT_X, CURRENT_Y),
    )
    indirect, solution = indirect_plan(problem, nerov_plan(True), OPTIONS)
    assert solution.converged and indirect.status == "optimal", indirect.message
    assert resimulation_gap(indirect, sheared_field) < 3e-5
    assert resimulation_gap(indirect, still_water) > 0.5
    colloc = float(nerov_plan(True).energy.objective)
    assert float(indirect.energy.objective) == pytest.approx(colloc, rel=1e-5)


def without_transport(x: float, y: float, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The sheared field with the travel through it left out of d/dt[R^T V_c]."""
    vel, _, dvdt = sheared_field(x, y, t)
    return vel, np.zeros((2, 2)), dvdt


def test_resimulation_sees_the_travel_through_the_field() -> None:
    """The oracle is sensitive to the field's gradient term: without it the current plan's
    controls miss the returned states by ~0.7 m (and ~1.1 m without the t-rate)."""
    assert resimulation_gap(nerov_plan(True), without_transport) > 0.1


def test_the_current_changes_the_plan() -> None:
    t = np.linspace(0.0, NEROV_T, 201)
    a = nerov_plan(True).trajectory.controls(t)
    b = nerov_plan(False).trajectory.controls(t)
    assert np.max(np.abs(a - b)) > 10.0


def test_compile_current() -> None:
    c = compile_current(CURRENT_X, CURRENT_Y)
    assert not c.uniform and not c.steady and c.x == CURRENT_X and c.y == CURRENT_Y
    v = c.velocity(np.array([1.0, 2.0]), np.array([3.0, -1.0]), np.array([0.0, 5.0]))
    assert v.shape == (2, 2)
    for k, (x, y, t) in enumerate([(1.0, 3.0, 0.0), (2.0, -1.0, 5.0)]):
        assert v[:, k] == pytest.approx(sheared_field(x, y, t)[0], abs=1e-15)
    u = compile_current(0.4, -0.1)
    assert u.uniform and u.steady
    assert u.velocity(0.0, 0.0, 0.0).ravel() == pytest.approx([0.4, -0.1])
