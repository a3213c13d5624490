"""The Slotine-Li tracking controller: closed forms, and closed-loop tracking of case 1."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.following import TrackingResult, controller, track
from solvers.model.current import WaterCurrent, compile_current
from solvers.model.vehicle import NEROV, VehicleParams, dynamics
from tests.problems import case1, double_integrator

HORIZON = 10.0


@pytest.fixture(scope="module")
def plan() -> PlanResult:
    res = plan_collocation(case1(), PlanOptions(nodes=100))
    assert res.status == "optimal", res.message
    return res


def run(plan: PlanResult, **kwargs: Any) -> TrackingResult:
    return track(plan.trajectory.states, case1().start, **kwargs)


@pytest.fixture(scope="module")
def smooth(plan: PlanResult) -> TrackingResult:
    return run(plan, planned_energy=plan.energy.objective)


def position_error(plan: PlanResult, res: TrackingResult) -> np.ndarray:
    ref = plan.trajectory.states(res.t)
    return np.asarray(np.hypot(res.states[0] - ref[0], res.states[1] - ref[1]))


# ------------------------------------------------------------------------- the control law
def rot(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_dot(psi: float, r: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return r * np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def test_double_integrator_without_error_is_pure_feedforward() -> None:
    vehicle = double_integrator(100.0)
    eta_d = np.array([1.5, -2.0, 0.0])
    eta_d_dot = np.array([0.7, -0.3, 0.0])  # psi = 0 and r = 0, so J = I and J_dot = 0
    eta_d_ddot = np.array([0.4, 1.2, -0.8])
    x = np.concatenate([eta_d, eta_d_dot])
    tau = np.asarray(
        controller(vehicle)(x, eta_d, eta_d_dot, eta_d_ddot, [8.5] * 3, [1.0] * 3, 0)
    ).ravel()
    np.testing.assert_allclose(tau, np.diag(vehicle.mass) @ eta_d_ddot, rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_double_integrator_with_error_matches_hand_formula(seed: int) -> None:
    rng = np.random.default_rng(seed)
    vehicle = double_integrator(100.0)
    M = np.diag(vehicle.mass)
    eta, nu = rng.normal(size=3), rng.normal(size=3)
    eta_d, eta_d_dot, eta_d_ddot = rng.normal(size=(3, 3))
    lam = rng.uniform(0.5, 10.0, size=3)
    kd = rng.uniform(0.5, 5.0, size=3)
    psi, r = eta[2], nu[2]
    J, J_dot = rot(psi), rot_dot(psi, r)
    e = eta - eta_d
    e_dot = J @ nu - eta_d_dot
    s = e_dot + lam * e
    nu_r = J.T @ (eta_d_dot - lam * e)
    nu_r_dot = J.T @ (eta_d_ddot - lam * e_dot - J_dot @ nu_r)
    want = M @ nu_r_dot - J.T @ (kd * s)  # no C, no D
    got = controller(vehicle)(np.concatenate([eta, nu]), eta_d, eta_d_dot, eta_d_ddot, lam, kd, 0)
    np.testing.assert_allclose(np.asarray(got).ravel(), want, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("seed", range(5))
def test_nerov_without_error_inverts_the_dynamics(seed: int) -> None:
    """On the reference (eta = eta_d, J nu = eta_d_dot), tau produces exactly nu_d_dot."""
    rng = np.random.default_rng(100 + seed)
    eta, nu, nu_dot = rng.normal(size=(3, 3))
    J, J_dot = rot(eta[2]), rot_dot(eta[2], nu[2])
    eta_dot, eta_ddot = J @ nu, J @ nu_dot + J_dot @ nu
    x = np.concatenate([eta, nu])
    tau = controller(NEROV)(x, eta, eta_dot, eta_ddot, [8.5] * 3, [1.0] * 3, 0)
    x_dot = np.asarray(dynamics(NEROV)(x, tau, 0)).ravel()
    np.testing.assert_allclose(x_dot[3:], nu_dot, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- closed-loop tracking
def test_perfect_model_reproduces_the_plan(plan: PlanResult, smooth: TrackingResult) -> None:
    assert smooth.reference == "smooth"
    assert smooth.rms_position_error < 0.01  # measured 0.4 mm
    assert smooth.max_position_error < 0.01
    assert smooth.max_heading_error < 0.01
    assert smooth.energy_spent == pytest.approx(plan.energy.objective, rel=0.02)
    assert smooth.planned_energy == plan.energy.objective
    assert smooth.saturation_fraction == 0.0
    np.testing.assert_allclose(
        smooth.rms_position_error, np.sqrt(np.mean(position_error(plan, smooth) ** 2))
    )


def test_time_grid_and_zero_order_hold(smooth: TrackingResult) -> None:
    t = smooth.t
    assert t[0] == 0.0 and t[-1] == HORIZON
    h = np.diff(t)
    np.testing.assert_allclose(h[:-1], 0.014, rtol=1e-9)
    assert 0 < h[-1] <= 0.014
    assert t.size == 716  # ceil(10 / 0.014) = 715 steps
    assert smooth.states.shape == (6, t.size) and smooth.controls.shape == (3, t.size)
    np.testing.assert_allclose(smooth.states[:, 0], case1().start)
    # exact ZOH energy: the held inputs over each step
    assert smooth.energy_spent == pytest.approx(float(np.sum(smooth.controls[:, :-1] ** 2 * h)))
    # one RK4 step of the plant under the held input reproduces the next state
    f = dynamics(NEROV)
    x, tau, dt = smooth.states[:, 10], smooth.controls[:, 10], h[10]
    k1 = np.asarray(f(x, tau, 0)).ravel()
    k2 = np.asarray(f(x + dt / 2 * k1, tau, 0)).ravel()
    k3 = np.asarray(f(x + dt / 2 * k2, tau, 0)).ravel()
    k4 = np.asarray(f(x + dt * k3, tau, 0)).ravel()
    np.testing.assert_allclose(
        smooth.states[:, 11], x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-12, atol=1e-12
    )


def test_planned_energy_defaults_to_the_feedforward_of_the_plan(plan: PlanResult) -> None:
    res = run(plan)
    assert res.planned_energy == pytest.approx(plan.energy.objective, rel=1e-3)


def test_initial_offset_decays(plan: PlanResult) -> None:
    res = run(plan, initial_offset=(0.5, 0.0, 0.0))
    err = position_error(plan, res)
    assert err[0] == pytest.approx(0.5)
    assert res.max_position_error == pytest.approx(0.5)
    assert np.max(err[res.t >= HORIZON - 1.0]) < 0.02 * 0.5  # measured 2 mm
    assert res.final_position_error < 0.02
    # it decays monotonically (the slow mode is s = eta_tilde_dot + Lambda eta_tilde, time
    # constant about m11 / (d1 + Kd) = 3 s) and is small after 3 s (measured 1.5 cm)
    assert np.all(np.diff(err[res.t <= 8.0]) <= 1e-4)
    assert np.max(err[res.t >= 3.0]) < 0.03


def test_more_damping_in_the_plant_stays_bounded(plan: PlanResult) -> None:
    heavy = replace(
        NEROV,
        linear_damping=tuple(1.3 * d for d in NEROV.linear_damping),  # type: ignore[arg-type]
        quadratic_damping=tuple(1.3 * q for q in NEROV.quadratic_damping),  # type: ignore[arg-type]
    )
    res = run(plan, plant=heavy)
    assert res.max_position_error < 0.08  # measured 5.4 cm
    assert res.final_position_error < 0.06  # measured 3.8 cm
    assert res.max_position_error > 0.01  # the plant really differs from the model
    assert res.energy_spent > 1.2 * plan.energy.objective  # more drag costs more input


def test_ramps_make_the_inputs_jump(plan: PlanResult, smooth: TrackingResult) -> None:
    ramps = run(plan, reference="ramps")
    assert ramps.reference == "ramps"
    assert smooth.max_input_jump < 20.0  # measured 8.8 N
    assert ramps.max_input_jump > 10 * smooth.max_input_jump  # measured 1154 N
    # the jumps sit at the joins of the 14 ramps: jumps[i] = max |tau_{i+1} - tau_i|; at
    # every join the jump into the first sample after it is > 5x those either side (measured
    # about 10x), and the four largest jumps are all at joins
    jumps = np.max(np.abs(np.diff(ramps.controls, axis=1)), axis=0)
    joins = np.linspace(0.0, HORIZON, 15)[1:-1]
    at_join = np.searchsorted(ramps.t, joins - 1e-12) - 1
    assert np.all(jumps[at_join] > 5 * np.maximum(jumps[at_join - 1], jumps[at_join + 1]))
    assert set(np.argsort(jumps)[-4:]) <= set(at_join.tolist())
    # still tracking, but worse than the smooth reference
    assert smooth.rms_position_error < ramps.rms_position_error < 0.1


def test_a_current_only_the_plant_meets_is_compensated(plan: PlanResult) -> None:
    """A still-water controller on a still-water plan, the plant in a 0.2 m/s current."""
    res = run(plan, plant_current=compile_current(0.2, 0.0))
    # the start state is over ground (the vehicle at rest, drifting in the current)
    np.testing.assert_allclose(res.states[:, 0], case1().start, atol=1e-12)
    assert res.max_position_error < 0.05  # measured 3.1 cm
    assert res.final_position_error < 0.05  # measured 2.9 cm
    assert res.rms_position_error > 0.005  # the current really acts on the plant
    # at the end the vehicle is held at rest over ground against the current
    assert np.max(np.abs(res.states[3:5, -1])) < 0.05
    # the controller told of the current compensates it in its feed-forward
    known = run(plan, current=compile_current(0.2, 0.0))
    assert known.max_position_error < 0.1 * res.max_position_error  # measured 1.9 mm


def test_still_water_given_as_a_zero_current_is_still_water(
    plan: PlanResult, smooth: TrackingResult
) -> None:
    zero = compile_current(0, 0.0)
    res = run(plan, current=zero, plant_current=zero, planned_energy=plan.energy.objective)
    np.testing.assert_array_equal(res.states, smooth.states)


# ----------------------------------------------------------------------------- in a current
#: A field depending on x, y and t (m/s), about 0.3 m/s on case 1's square.
FIELD = ("0.25 + 0.01*y", "0.1*sin(0.5*t) - 0.005*x")
OPPOSITE = ("-(0.25 + 0.01*y)", "-(0.1*sin(0.5*t) - 0.005*x)")


@pytest.fixture(scope="module")
def water() -> WaterCurrent:
    return compile_current(*FIELD)


@pytest.fixture(scope="module")
def current_plan(water: WaterCurrent) -> PlanResult:
    res = plan_collocation(replace(case1(), current=water), PlanOptions(nodes=100))
    assert res.status == "optimal", res.message
    return res


def nerov_c_d(nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C(nu) and D(nu) of NEROV written out (eqs. 6, 7) in numpy."""
    u, v, r = nu
    C = np.array([[0, -185 * r, -80 * v], [185 * r, 0, 30 * u], [80 * v, -30 * u, 0]])
    D = np.diag([70 + 100 * abs(u), 100 + 200 * abs(v), 50 + 100 * abs(r)])
    return C, D


@pytest.mark.parametrize("seed", range(5))
def test_controller_in_a_current_without_error_inverts_the_dynamics(
    seed: int, water: WaterCurrent
) -> None:
    """On the reference, tau makes the plant in the same current produce exactly nu_d_dot."""
    rng = np.random.default_rng(200 + seed)
    eta, nu, nu_dot = rng.normal(size=(3, 3)) * [[5.0], [0.5], [0.5]]
    t = rng.uniform(0, 10)
    J, J_dot = rot(eta[2]), rot_dot(eta[2], nu[2])
    eta_dot, eta_ddot = J @ nu, J @ nu_dot + J_dot @ nu
    x = np.concatenate([eta, nu])
    tau = controller(NEROV, water)(x, eta, eta_dot, eta_ddot, [8.5] * 3, [1.0] * 3, t)
    x_dot = np.asarray(dynamics(NEROV, water)(x, tau, t)).ravel()
    np.testing.assert_allclose(x_dot[3:], nu_dot, rtol=1e-10, atol=1e-10)
    # and the current's terms matter: the still-water law does not
    still = controller(NEROV)(x, eta, eta_dot, eta_ddot, [8.5] * 3, [1.0] * 3, t)
    assert np.max(np.abs(np.asarray(dynamics(NEROV, water)(x, still, t))[3:, 0] - nu_dot)) > 0.01


@pytest.mark.parametrize("seed", range(5))
def test_error_dynamics_in_a_current_are_the_still_water_ones(
    seed: int, water: WaterCurrent
) -> None:
    """M (nu - nu_r)_dot + [C + D](nu - nu_c) (nu - nu_r) = -J^T K_d s, as in still water."""
    rng = np.random.default_rng(300 + seed)
    eta, nu = rng.normal(size=3) * 5.0, rng.normal(size=3) * 0.5
    eta_d, eta_d_dot, eta_d_ddot = rng.normal(size=(3, 3))
    lam, kd = rng.uniform(0.5, 10.0, size=3), rng.uniform(0.5, 5.0, size=3)
    t = rng.uniform(0, 10)
    J, J_dot = rot(eta[2]), rot_dot(eta[2], nu[2])
    e = eta - eta_d
    e_dot = J @ nu - eta_d_dot
    s = e_dot + lam * e
    nu_r = J.T @ (eta_d_dot - lam * e)
    nu_r_dot = J.T @ (eta_d_ddot - lam * e_dot - J_dot @ nu_r)
    nu_c = J.T @ np.append(water.velocity(eta[0], eta[1], t)[:, 0], 0.0)
    x = np.concatenate([eta, nu])
    tau = controller(NEROV, water)(x, eta_d, eta_d_dot, eta_d_ddot, lam, kd, t)
    nu_dot = np.asarray(dynamics(NEROV, water)(x, tau, t)).ravel()[3:]
    C, D = nerov_c_d(nu - nu_c)
    lhs = np.diag(NEROV.mass) @ (nu_dot - nu_r_dot) + (C + D) @ (nu - nu_r)
    np.testing.assert_allclose(lhs, -J.T @ (kd * s), rtol=1e-9, atol=1e-8)


def test_a_plan_made_in_a_current_is_tracked_as_closely_as_in_still_water(
    current_plan: PlanResult, smooth: TrackingResult, water: WaterCurrent
) -> None:
    res = track(current_plan.trajectory.states, case1().start, current=water)
    np.testing.assert_allclose(res.states[:, 0], case1().start, atol=1e-12)
    # still water: 0.41 mm rms, 1.9 mm max; in the current: 0.40 mm, 1.7 mm (measured)
    assert res.rms_position_error < 2 * smooth.rms_position_error
    assert res.max_position_error < 2 * smooth.max_position_error
    assert res.max_heading_error < 0.01
    assert res.energy_spent == pytest.approx(current_plan.energy.objective, rel=0.02)
    # the feed-forward along the plan is its inverse dynamics in the current
    assert res.planned_energy == pytest.approx(current_plan.energy.objective, rel=1e-3)
    # the current really matters: a controller not told of it tracks 5x worse or more
    unaware = track(current_plan.trajectory.states, case1().start, plant_current=water)
    assert unaware.max_position_error > 5 * res.max_position_error


def test_a_current_mismatch_shows_as_tracking_error(
    current_plan: PlanResult, water: WaterCurrent
) -> None:
    states, start = current_plan.trajectory.states, case1().start
    same = track(states, start, current=water)
    opposite = track(states, start, current=water, plant_current=compile_current(*OPPOSITE))
    assert opposite.max_position_error > 20 * same.max_position_error  # 11 cm against 1.7 mm
    assert opposite.rms_position_error > 20 * same.rms_position_error
    assert opposite.energy_spent > 1.5 * same.energy_spent  # fighting the unexpected water
    still = track(states, start, current=water, plant_current=compile_current(0, 0))
    assert same.max_position_error < 0.1 * still.max_position_error < opposite.max_position_error


def test_the_step_in_a_current_is_one_rk4_step_of_the_plant(
    current_plan: PlanResult, water: WaterCurrent
) -> None:
    """The plant is dynamics(plant, current) with the states over ground, read at t, t + h/2
    and t + h (the field depends on x, y and t)."""
    res = track(current_plan.trajectory.states, case1().start, current=water)
    f = dynamics(NEROV, water)
    for k in (10, 400, res.t.size - 2):
        x, tau = res.states[:, k], res.controls[:, k]
        t, dt = res.t[k], res.t[k + 1] - res.t[k]
        k1 = np.asarray(f(x, tau, t)).ravel()
        k2 = np.asarray(f(x + dt / 2 * k1, tau, t + dt / 2)).ravel()
        k3 = np.asarray(f(x + dt / 2 * k2, tau, t + dt / 2)).ravel()
        k4 = np.asarray(f(x + dt * k3, tau, t + dt)).ravel()
        np.testing.assert_allclose(
            res.states[:, k + 1],
            x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
            rtol=1e-12,
            atol=1e-12,
        )
        # the held input is the controller in the current at the step start
        ref = current_plan.trajectory.states.component(slice(0, 3))
        want = controller(NEROV, water)(x, ref(t), ref(t, 1), ref(t, 2), [8.5] * 3, [1.0] * 3, t)
        np.testing.assert_allclose(tau, np.asarray(want).ravel(), rtol=1e-12, atol=1e-9)


def test_saturation(plan: PlanResult) -> None:
    res = run(plan, limits=(50.0, None, None))
    assert res.saturation_fraction > 0
    assert np.max(np.abs(res.controls[0])) <= 50.0
    assert np.max(np.abs(res.controls[1])) > 50.0  # the other inputs are not limited


def test_plant_defaults_to_the_model(plan: PlanResult, smooth: TrackingResult) -> None:
    res = run(plan, plant=NEROV, planned_energy=plan.energy.objective)
    np.testing.assert_array_equal(res.states, smooth.states)
    other: VehicleParams = double_integrator(150.0)
    res2 = run(plan, model=other)  # a wrong model is still a stabilising controller
    assert res2.max_position_error < 0.5


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.01}, "dt"),
        ({"dt": 10.5}, "dt"),
        ({"bandwidth": 0.0}, "bandwidth"),
        ({"bandwidth": (1.0, -1.0, 1.0)}, "bandwidth"),
        ({"kd": (1.0, 0.0, 1.0)}, "kd"),
        ({"kd": (1.0, 1.0)}, "kd"),
        ({"segments": 0}, "segments"),
        ({"reference": "steps"}, "reference"),
        ({"limits": (0.0, None, None)}, "limits"),
        ({"current": (0.2, 0.0)}, "current"),
        ({"plant_current": "0.2"}, "plant_current"),
    ],
)
def test_invalid_arguments(plan: PlanResult, kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        run(plan, **kwargs)
