"""The water current's field and the vehicle Function in it, against hand-written numpy."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers.direct.collocation import StructureKey
from solvers.model.current import UNIFORM, CurrentError, compile_current
from solvers.model.problem import ProblemError, check_problem
from solvers.model.vehicle import NEROV, dynamics, uniform_dynamics
from solvers.motion import MotionLawError, compile_law
from tests.problems import case1

M = np.array([205.0, 265.0, 80.0])


def _field(x: float, y: float, t: float) -> np.ndarray:
    """V_c of the field used below, written out by hand."""
    return np.array([0.3 + 0.02 * y + 0.05 * math.sin(0.4 * t), -0.01 * x * x / 10 + 0.1])


FIELD = ("0.3 + 0.02*y + 0.05*sin(0.4*t)", "-0.01*x*x/10 + 0.1")


def _rotation(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _nerov_relative(state: np.ndarray, tau: np.ndarray, t: float) -> np.ndarray:
    """x_dot of NEROV in the field by hand: the kinetics on nu_r, and d/dt[J^T V_c] along the
    motion by a central difference (independent of CasADi's derivatives)."""
    eta, nu = state[:3], state[3:]
    eta_dot = _rotation(eta[2]) @ nu

    def body_current(e: np.ndarray, tt: float) -> np.ndarray:
        return _rotation(e[2]).T @ np.append(_field(e[0], e[1], tt), 0.0)

    u, v, r = nu - body_current(eta, t)
    coriolis = np.array(
        [-185 * r * v - 80 * v * r, 185 * r * u + 30 * u * r, 80 * v * u - 30 * u * v]
    )
    damping = np.array([(70 + 100 * abs(u)) * u, (100 + 200 * abs(v)) * v, (50 + 100 * abs(r)) * r])
    h = 1e-6
    drift = (body_current(eta + h * eta_dot, t + h) - body_current(eta - h * eta_dot, t - h)) / (
        2 * h
    )
    return np.concatenate([eta_dot, (tau - coriolis - damping) / M + drift])


#: A state (6,), an input (3,) and a time (s) drawn at random.
POINTS = given(
    st.lists(st.floats(-3, 3), min_size=6, max_size=6),
    st.lists(st.floats(-500, 500), min_size=3, max_size=3),
    st.floats(0, 20),
)


@settings(max_examples=40, deadline=None)
@POINTS
def test_dynamics_in_a_field_match_the_relative_velocity_model(
    state: list[float], tau: list[float], t: float
) -> None:
    f = dynamics(NEROV, compile_current(*FIELD))
    got = np.asarray(f(state, tau, t)).ravel()
    want = _nerov_relative(np.array(state), np.array(tau), t)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-7)


def test_still_water_is_the_paper_model_and_ignores_t() -> None:
    x, tau = [1.0, 2.0, 0.3, 0.5, -0.2, 0.1], [100.0, -50.0, 20.0]
    still = np.asarray(dynamics(NEROV)(x, tau, 0.0)).ravel()
    np.testing.assert_array_equal(np.asarray(dynamics(NEROV)(x, tau, 7.0)).ravel(), still)
    zero = compile_current(0, 0)
    assert zero.still
    np.testing.assert_array_equal(np.asarray(dynamics(NEROV, zero)(x, tau, 3.0)).ravel(), still)


def test_a_uniform_current_at_rest_in_the_water_needs_no_force() -> None:
    # moving with the water (nu = J^T V_c, r = 0): no relative velocity, no force, no change
    c = compile_current(0.4, -0.3)
    psi = 0.7
    nu = _rotation(psi).T @ np.array([0.4, -0.3, 0.0])
    x_dot = np.asarray(dynamics(NEROV, c)([0, 0, psi, *nu], [0, 0, 0], 0.0)).ravel()
    np.testing.assert_allclose(x_dot[:2], [0.4, -0.3], atol=1e-15)
    np.testing.assert_allclose(x_dot[3:], 0.0, atol=1e-15)


def test_velocity_broadcasts_and_pickles() -> None:
    c = compile_current(*FIELD)
    assert not c.uniform and not c.steady
    v = c.velocity([1.0, 2.0, 3.0], 4.0, [0.0, 1.0, 2.0])
    want = np.array([_field(x, 4.0, t) for x, t in ((1, 0), (2, 1), (3, 2))]).T
    np.testing.assert_allclose(v, want, rtol=1e-14)
    back = pickle.loads(pickle.dumps(c))
    assert back == c and hash(back) == hash(c)
    np.testing.assert_array_equal(back.velocity(1.0, 2.0, 3.0), c.velocity(1.0, 2.0, 3.0))
    assert compile_current(0.25, 0).uniform and compile_current(0.25, 0).steady


@pytest.mark.parametrize(
    ("x", "y", "axis", "words"),
    [
        ("z + 1", 0, "x", "name 'z'"),
        (0, "__import__('os')", "y", "not allowed"),
        ("x**t", 0, "x", "exponent"),
        (True, 0, "x", "got bool"),
        (0, "1e300", "y", "|c|"),
    ],
)
def test_bad_components_name_their_axis(x: object, y: object, axis: str, words: str) -> None:
    with pytest.raises(CurrentError) as err:
        compile_current(x, y)  # type: ignore[arg-type]
    assert err.value.axis == axis
    assert words in str(err.value)


def test_position_is_allowed_only_in_currents() -> None:
    with pytest.raises(MotionLawError, match="name 'x'"):
        compile_law("x + t")
    with pytest.raises(MotionLawError, match="name 'y'"):
        compile_law("2*y")
    compile_current("x + t", "2*y")


@pytest.mark.parametrize(
    ("field", "axis"),
    [(("1/x", 0), "x"), (("sqrt(x - 1000)", 0), "x"), ((0, "30*cos(t)"), "y")],
)
def test_unusable_fields_are_refused_before_planning(field: tuple[str, str], axis: str) -> None:
    problem = replace(case1(), current=compile_current(*field))
    with pytest.raises(ProblemError) as err:
        check_problem(problem)
    assert err.value.loc == ("current", axis)
    assert "m/s at x =" in err.value.message


def test_a_usable_field_passes_the_check() -> None:
    check_problem(replace(case1(), current=compile_current(*FIELD)))


@settings(max_examples=30, deadline=None)
@POINTS
def test_the_uniform_form_is_the_field_form_with_its_numbers_as_inputs(
    state: list[float], tau: list[float], t: float
) -> None:
    c = compile_current("0.3*sin(0.5*t) - 0.1", "0.2 + 0.01*t*t")
    numbers = c.uniform_inputs([t])[:, 0]
    want = [0.3 * math.sin(0.5 * t) - 0.1, 0.2 + 0.01 * t * t, 0.15 * math.cos(0.5 * t), 0.02 * t]
    np.testing.assert_allclose(numbers, want, rtol=1e-14, atol=1e-15)
    by_field = np.asarray(dynamics(NEROV, c)(state, tau, t)).ravel()
    by_numbers = np.asarray(uniform_dynamics(NEROV)(state, tau, numbers)).ravel()
    np.testing.assert_allclose(by_numbers, by_field, rtol=1e-13, atol=1e-13)


def test_one_structure_serves_every_uniform_current() -> None:
    base = case1()
    keys = {
        StructureKey.of(replace(base, current=compile_current(*c)), 40, "hermite-simpson")
        for c in ((0.2, 0.2), (0.3, -0.1), ("0.1*sin(t)", 0))
    }
    assert len(keys) == 1 and next(iter(keys)).current == UNIFORM
    field = replace(base, current=compile_current(*FIELD))
    assert StructureKey.of(field, 40, "hermite-simpson").current == field.water
    assert StructureKey.of(base, 40, "hermite-simpson").current is None
