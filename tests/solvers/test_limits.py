"""Actuator limits on the control interpolant: the proven bound against exact rational
arithmetic and dense scans, and plans whose limits must hold between the collocation points."""

from __future__ import annotations

import dataclasses
import time
from fractions import Fraction
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers.certify.limits import (
    FIT_RTOL,
    LIMIT_RTOL,
    bernstein,
    check_limits,
    fit_within,
    peak_bounds,
)
from solvers.direct.collocation import Scheme
from solvers.direct.planner import PlanOptions, PlanResult, assess, plan_collocation
from solvers.indirect import method as indirect
from solvers.indirect.method import indirect_plan
from solvers.interpolant import PiecewisePolynomial, hermite_pieces
from solvers.model.problem import Problem
from solvers.report import SolverReport
from tests.problems import case1, obstacle

# ------------------------------------------------------------------ exact oracle


def _exact(a: np.ndarray, s: Fraction) -> Fraction:
    """p(s) in exact rational arithmetic from float coefficients (lowest power first)."""
    value = Fraction(0)
    for c in a[::-1]:
        value = value * s + Fraction(float(c))
    return value


def _exact_peak(a: np.ndarray) -> Fraction:
    """max over [0, 1] of |p|, exactly up to the location of the critical points: the largest
    exact value of |p| at 0, 1 and at the critical points in [0, 1] (from the local maxima of a
    dense scan, polished by Newton in floats, then two rational Newton steps on
    p' = 0). Every candidate is a value p takes, so the true peak is at least this; with the
    Newton steps it is the peak to far below float resolution."""
    d = np.polynomial.polynomial.polyder(a)
    dd = np.polynomial.polynomial.polyder(d)
    grid = np.linspace(0.0, 1.0, 2001)
    v = np.abs(np.polynomial.polynomial.polyval(grid, a))
    inner = np.flatnonzero((v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:])) + 1
    starts = [float(grid[i]) for i in inner]
    # a maximum closer to an end than the scan's spacing has no inner scan maximum: start
    # from the critical points themselves too (real roots of p' in [0, 1])
    trimmed = np.polynomial.polynomial.polytrim(d)
    if trimmed.size > 1:
        with np.errstate(all="ignore"):
            try:
                roots = np.polynomial.polynomial.polyroots(trimmed)
            except np.linalg.LinAlgError:  # a leading coefficient far below the others
                roots = np.array([])
        starts += [
            float(r.real)
            for r in roots
            if np.isfinite(r) and abs(r.imag) < 1e-9 and -1e-9 <= r.real <= 1 + 1e-9
        ]
    points = [Fraction(0), Fraction(1)]
    for s0 in starts:
        s = min(max(s0, 0.0), 1.0)
        for _ in range(20):
            curv = float(np.polynomial.polynomial.polyval(s, dd))
            if curv == 0:
                break
            s = min(max(s - float(np.polynomial.polynomial.polyval(s, d)) / curv, 0.0), 1.0)
        x = Fraction(s)
        for _ in range(2):
            slope, curv_x = _exact(d, x), _exact(dd, x)
            if curv_x != 0:
                x = min(max(x - slope / curv_x, Fraction(0)), Fraction(1))
        points.append(x)
    return max(abs(_exact(a, s)) for s in points)


magnitudes = st.integers(min_value=-6, max_value=6)
unit = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)


@st.composite
def pieces(draw: Any) -> np.ndarray:
    """Quadratic and cubic pieces of varied size, including near-constant ones and ones whose
    Bernstein coefficients overestimate their peak (a hump between small end values)."""
    degree = draw(st.sampled_from([2, 3]))
    scale = 10.0 ** draw(magnitudes)
    kind = draw(st.sampled_from(["random", "hump", "flat"]))
    if kind == "random":
        a = np.array([draw(unit) for _ in range(degree + 1)])
    elif kind == "hump":  # 4 c s (1 - s) + small terms: hull 2 c, peak c
        c = draw(unit)
        a = np.array([draw(unit) * 1e-3, 4 * c, -4 * c] + [draw(unit) * 1e-3] * (degree - 2))
    else:  # a constant with tiny variation (rounding decides)
        a = np.array([1.0] + [draw(unit) * 1e-12 for _ in range(degree)])
    return scale * a


@settings(max_examples=300, deadline=None)
@given(pieces())
def test_peak_bound_is_above_every_value_and_tight(a: np.ndarray) -> None:
    scale = float(np.max(np.abs(a)))
    upper, lower, s_low = peak_bounds(a[None, :], 0.0, 1e-9 * scale)
    peak = _exact_peak(a)
    # rigorous: the bound is at or above the exact peak, rounding included
    assert Fraction(float(upper[0])) >= peak
    # the lower bound is a value the piece takes, at s_low
    assert abs(_exact(a, Fraction(float(s_low[0])))) >= Fraction(float(lower[0]))
    assert Fraction(float(lower[0])) <= peak
    # tight
    assert float(upper[0]) - float(peak) <= 2e-9 * scale + 1e-300
    # and above a dense float scan
    dense = np.abs(np.polynomial.polynomial.polyval(np.linspace(0, 1, 2001), a))
    assert upper[0] >= np.max(dense)


@settings(max_examples=200, deadline=None)
@given(pieces())
def test_bernstein_enclosures_contain_the_exact_coefficients(a: np.ndarray) -> None:
    lo, hi = bernstein(a[None, :])
    n = a.size - 1
    from math import comb

    for k in range(n + 1):
        exact = sum(
            (Fraction(comb(k, j), comb(n, j)) * Fraction(float(a[j])) for j in range(k + 1)),
            Fraction(0),
        )
        assert Fraction(float(lo[0, k])) <= exact <= Fraction(float(hi[0, k]))


def test_a_hump_within_the_limit_is_proven_within() -> None:
    """4 b s (1 - s): Bernstein coefficients (0, 2 b, 0), peak exactly b at s = 1/2."""
    b = 700.0
    coeffs = np.zeros((2, 3, 3))
    coeffs[0, 0] = [0.0, 4 * b, -4 * b]
    coeffs[1, 0] = [0.0, 0.0, 0.0]
    pp = PiecewisePolynomial(np.array([0.0, 1.0, 2.0]), coeffs)
    (rep,) = check_limits(pp, np.array([b, np.inf, np.inf]))
    assert rep.satisfied and rep.excess == 0.0 and rep.proven


def test_an_excess_is_reported_with_its_size_and_time() -> None:
    """1.25 b peak at t = 2 + 0.5 * 4 = 4 s on the second of two pieces (Z, in N m)."""
    b = 50.0
    coeffs = np.zeros((2, 3, 3))
    coeffs[1, 2] = [0.0, 5 * b, -5 * b]  # 5 b s (1 - s): peak 1.25 b at s = 1/2
    pp = PiecewisePolynomial(np.array([0.0, 2.0, 6.0]), coeffs)
    reps = check_limits(pp, np.array([np.inf, 1.0, b]))
    assert [r.name for r in reps] == ["Y", "Z"]
    y, z = reps
    assert y.satisfied
    assert not z.satisfied and z.proven and z.unit == "N m"
    assert z.excess == pytest.approx(0.25 * b, rel=1e-8)
    assert z.at_time == pytest.approx(4.0, abs=1e-3)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=12),
    st.lists(st.floats(-50.0, 50.0), min_size=12, max_size=12),
)
def test_fit_within_keeps_end_values_and_stays_within(
    values: list[float], rates: list[float]
) -> None:
    """Cubic Hermite pieces through values in [-b, b] with arbitrary slopes: after fitting,
    a dense scan stays within b (1 + FIT_RTOL), the node values are kept, and pieces that were
    within are untouched."""
    b = 300.0
    y = b * np.array(values)[None, :]
    dy = b * np.array(rates[: y.shape[1]])[None, :]
    grid = np.linspace(0.0, 1.0, y.shape[1])
    h = np.diff(grid)
    pp = PiecewisePolynomial(grid, hermite_pieces(y, dy, h))
    fitted = fit_within(pp, np.array([b]))
    s = np.linspace(0.0, 1.0, 401)
    dense = np.polynomial.polynomial.polyval(s, fitted.coeffs[:, 0, :].T)
    assert np.max(np.abs(dense)) <= b * (1 + FIT_RTOL)
    np.testing.assert_allclose(fitted(grid)[0], y[0], rtol=1e-12, atol=1e-12 * b)
    before = peak_bounds(pp.coeffs[:, 0, :], b * (1 + FIT_RTOL), 1e-9 * b)[0]
    within = before <= b * (1 + FIT_RTOL)
    np.testing.assert_array_equal(fitted.coeffs[within, 0, :4], pp.coeffs[within, 0, :])


# ------------------------------------------------------------------ plans


def circling() -> Problem:
    """Case 1's geometry with an obstacle circling the goal (issue 13): the unconstrained
    interpolants of both schemes overshoot |X| <= 700 by 25-40 % between the points."""
    return dataclasses.replace(
        case1(),
        obstacles=(obstacle("c", "10 + 2.5*cos(20*t + 0.3)", "10 + 2.5*sin(20*t + 0.3)", 1.0),),
    )


def _dense_excess(plan: PlanResult, limits: np.ndarray, per_interval: int = 200) -> float:
    """Independent scan: max |u| / b - 1 over per_interval points in every interval."""
    c = plan.trajectory.controls
    s = np.linspace(0.0, 1.0, per_interval)
    worst = -np.inf
    for i, b in enumerate(limits):
        if np.isfinite(b):
            values = np.polynomial.polynomial.polyval(s, c.coeffs[:, i, :].T)
            worst = max(worst, float(np.max(np.abs(values))) / b - 1.0)
    return worst


@pytest.mark.parametrize("scheme", ["hermite-simpson", "radau"])
def test_circling_obstacle_plan_holds_its_limits_between_points(scheme: Scheme) -> None:
    problem = circling()
    plan = plan_collocation(problem, PlanOptions(scheme=scheme))
    assert plan.status == "optimal", plan.message
    assert plan.solver["control_limit_excess"] == 0.0
    limits = problem.input_bounds()[1]
    assert _dense_excess(plan, limits) <= 0.0
    # the limit is active: the plan reaches it
    assert _dense_excess(plan, limits) >= -1e-6
    assert not any("limit" in w for w in plan.warnings)


def test_a_plan_beyond_its_limits_is_not_optimal() -> None:
    """A verified plan whose control is then bumped by 10 % of the limit inside one interval
    (the node values untouched): assess() must not call it optimal, and says where."""
    problem = case1()
    plan = plan_collocation(problem, PlanOptions(nodes=40))
    assert plan.status == "optimal"
    traj = plan.trajectory
    c = traj.controls.coeffs.copy()
    mids = traj.controls.breaks[:-1] + np.diff(traj.controls.breaks) / 2
    u_mid = traj.controls(mids)[0]
    k = int(np.argmax(np.abs(u_mid)))
    sign = np.sign(u_mid[k])
    bump = 4 * (770 - abs(u_mid[k]))  # + bump s (1 - s): 770 N at the interval's midpoint
    c[k, 0, 1:] += sign * np.array([bump, -bump])
    bumped = dataclasses.replace(traj, controls=PiecewisePolynomial(traj.controls.breaks, c))
    result = assess(
        problem,
        PlanOptions(nodes=40),
        "optimal",
        "",
        bumped,
        traj.states.breaks,
        SolverReport(),
        [],
        time.perf_counter(),
    )
    assert result.status == "not_converged"
    assert "control X exceeds its limit 700 N by up to" in result.message
    assert result.solver["control_limit_excess"] >= 0.1 * (1 - 1e-9)
    h = np.diff(traj.controls.breaks)[k]
    at = float(result.message.split("near t = ")[1].split(" s")[0])
    assert abs(at - mids[k]) <= h / 2


def test_indirect_controls_are_fitted_within_their_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    """Case 1 with |X| <= 300: the indirect solution saturates, and a cubic Hermite between a
    saturated and a free sample overshoots by ~0.2 N. Unfitted that plan is not optimal; fitted
    it is, within its limit on a dense scan, with the same re-simulation gap."""
    problem = dataclasses.replace(case1(), limits=(300.0, None, None))
    opts = PlanOptions(nodes=100)
    col = plan_collocation(problem, opts)
    assert col.status == "optimal"
    limits = problem.input_bounds()[1]
    fitted, _ = indirect_plan(problem, col, opts)
    assert fitted.status == "optimal", fitted.message
    assert fitted.solver["control_limit_excess"] == 0.0
    assert _dense_excess(fitted, limits) <= FIT_RTOL
    monkeypatch.setattr(indirect, "fit_within", lambda controls, hi: controls)
    raw, _ = indirect_plan(problem, col, opts)
    assert raw.status == "not_converged"
    assert "control X exceeds its limit 300 N" in raw.message
    assert _dense_excess(raw, limits) > LIMIT_RTOL
    gap_fitted = fitted.solver["dynamics_max_position_gap"]
    assert gap_fitted == pytest.approx(raw.solver["dynamics_max_position_gap"], rel=0.05)


@pytest.mark.parametrize("scheme", ["hermite-simpson", "radau"])
def test_limit_rows_are_the_bernstein_coefficients_of_the_returned_controls(scheme: Scheme) -> None:
    """At a random NLP point the limit rows equal the Bernstein coefficients of the very
    control pieces trajectory() returns (Hermite-Simpson: the middle one; Radau: the first two),
    for the limited inputs only; without limits there are no rows."""
    import casadi as ca

    from solvers.direct.collocation import LIMIT_MARGIN, StructureKey, transcription

    problem = dataclasses.replace(case1(), limits=(700.0, None, 30.0))
    key = StructureKey.of(problem, 7, scheme)
    assert key.limited == (True, False, True)
    tr = transcription(key)
    rng = np.random.default_rng(1)
    w = rng.normal(size=tr.n_w) * 100
    breaks = np.sort(np.concatenate([[0.0, 10.0], rng.uniform(0.5, 9.5, size=6)]))
    p = tr.parameters(problem, breaks)
    g = np.asarray(ca.Function("g", [tr.w, tr.p], [tr.g])(w, p)).ravel()
    per = 1 if scheme == "hermite-simpson" else 2
    rows = g[g.size - 2 * per * 7 :].reshape(7, per, 2)  # (interval, coefficient, input)
    controls = tr.trajectory(w, breaks, problem).controls
    for col, i in enumerate((0, 2)):
        lo, _ = bernstein(controls.coeffs[:, i, :])
        expected = lo[:, 1:2] if scheme == "hermite-simpson" else lo[:, 0:2]
        np.testing.assert_allclose(rows[:, :, col], expected, rtol=1e-12, atol=1e-9)
    _, _, lbg, ubg = tr.bounds(problem)
    assert lbg.size == ubg.size == g.size
    inner = 1 - LIMIT_MARGIN
    tail = ubg[g.size - 2 * per * 7 :].reshape(7, per, 2)
    np.testing.assert_array_equal(tail, np.broadcast_to([700 * inner, 30 * inner], tail.shape))
    np.testing.assert_array_equal(lbg[g.size - 2 * per * 7 :], -ubg[g.size - 2 * per * 7 :])
    unlimited = dataclasses.replace(problem, limits=(None, None, None))
    free = transcription(StructureKey.of(unlimited, 7, scheme))
    assert free.n_g == g.size - 2 * per * 7
    with pytest.raises(ValueError, match="no limit rows for X, Z"):
        free.bounds(problem)
