"""Uncertain tracks: a keep-out clearance + k sigma(t). Closed forms: sigma = 0 is today's
track; a static contact with constant sigma plans exactly as a circle of clearance + k sigma;
with growth the certified keep-out at the closest approach is clearance + k sigma(t*)
(an independent dense scan), and a plan made without the widening is refuted by it. The
rigorous bounds of k sigma and of its slope over boxes are checked in exact rational
arithmetic."""

from __future__ import annotations

import itertools
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers.direct.planner import plan_collocation
from solvers.direct.search.options import PlanOptions
from solvers.model.problem import check_problem
from solvers.motion import compile_law, track_coordinates
from solvers.obstacles import (
    MovingCircle,
    TrackedCircle,
    UncertainCircle,
    Widening,
    moving_circle,
)
from tests.problems import case1

OPTIONS = PlanOptions(reuse_solutions=False)


def _track_of_case1(widening: Widening | None) -> MovingCircle:
    law = case1().obstacles[0]
    t = np.linspace(0.0, 10.0, 9)
    x, y = law.position(t)
    return moving_circle("ob1", *track_coordinates(t, x, y), law.clearance, widening)


def test_sigma_zero_is_the_track_of_today() -> None:
    ob = _track_of_case1(Widening((0.0, 10.0), (0.0, 0.0), 0.0, 2.0))
    assert type(ob) is TrackedCircle
    zero_k = _track_of_case1(Widening((0.0, 10.0), (0.5, 0.5), 0.1, 0.0))
    assert type(zero_k) is TrackedCircle


def test_a_static_contact_with_constant_sigma_is_a_circle_of_clearance_plus_k_sigma() -> None:
    base = case1()
    a, s, k = 2.5, 0.4, 2.0
    t = np.array([0.0, 10.0])
    still = track_coordinates(t, [5.0, 5.0], [5.5, 5.5])
    uncertain = moving_circle("c", *still, a, Widening((0.0, 10.0), (s, s), 0.0, k))
    assert isinstance(uncertain, UncertainCircle)
    circle = MovingCircle("c", compile_law(5.0), compile_law(5.5), a + k * s)
    p1 = replace(base, obstacles=(uncertain,))
    p2 = replace(base, obstacles=(circle,))
    check_problem(p1)
    r1, r2 = plan_collocation(p1, OPTIONS), plan_collocation(p2, OPTIONS)
    assert r1.status == r2.status == "optimal"
    assert r1.energy.objective == pytest.approx(r2.energy.objective, rel=1e-7)
    (c1,), (c2,) = r1.clearance, r2.clearance
    assert c1.required == pytest.approx(a + k * s, abs=1e-12)
    assert c1.satisfied and c1.proven
    assert c1.lower_bound == pytest.approx(c2.lower_bound, abs=1e-6)
    assert c1.min_distance == pytest.approx(c2.min_distance, abs=1e-6)


def test_with_growth_the_certified_keep_out_at_the_closest_approach() -> None:
    widening = Widening((0.0, 4.0), (0.1, 0.3), 0.08, 2.0)
    ob = _track_of_case1(widening)
    assert isinstance(ob, UncertainCircle)
    problem = replace(case1(), obstacles=(ob,))
    result = plan_collocation(problem, OPTIONS)
    assert result.status == "optimal"
    (report,) = result.clearance
    assert report.satisfied and report.proven
    # an independent scan of d(t) - r(t), r from the closed form
    t = np.linspace(0.0, 10.0, 200_001)
    p = result.trajectory.states(t)[:2]
    o = case1().obstacles[0].position(t)
    sigma = np.where(t <= 4.0, 0.1 + 0.05 * t, 0.3 + 0.08 * (t - 4.0))
    r = 4.0 + 2.0 * sigma
    margin = np.hypot(*(p - o)) - r
    k = int(np.argmin(margin))
    assert margin[k] >= -1e-6 * 4.0
    assert report.at_time == pytest.approx(t[k], abs=2e-3)
    assert report.required == pytest.approx(r[k], abs=1e-3)
    assert report.lower_bound <= report.min_distance + 1e-12
    assert report.min_distance - report.required == pytest.approx(margin[k], abs=1e-6)
    # the plan made without the widening is refuted by it
    plain = plan_collocation(replace(problem, obstacles=(_track_of_case1(None),)), OPTIONS)
    refuted = ob.certify(plain.trajectory.states, 30.0)
    assert not refuted.satisfied and refuted.dips


@settings(max_examples=60, deadline=None)
@given(
    sigma=st.lists(st.floats(0, 5), min_size=2, max_size=6),
    growth=st.floats(0, 1),
    k=st.floats(0, 4),
    boxes=st.lists(st.tuples(st.floats(-5, 30), st.floats(0, 8)), min_size=1, max_size=8),
)
def test_the_widening_bound_holds_in_exact_arithmetic(
    sigma: list[float], growth: float, k: float, boxes: list[tuple[float, float]]
) -> None:
    times = tuple(float(3 * i + 0.7 * (i % 2)) for i in range(len(sigma)))
    w = Widening(times, tuple(sigma), growth, k)
    lo = np.array([b[0] for b in boxes])
    hi = lo + np.array([b[1] for b in boxes])
    upper, lower = w.upper(lo, hi), w.lower(lo, hi)
    slope_lo, slope_hi = w.slope_bounds(lo, hi)
    ts = [Fraction(v) for v in times]
    ss = [Fraction(v) for v in sigma]

    def exact(t: Fraction) -> Fraction:
        if t <= ts[0]:
            return ss[0]
        if t >= ts[-1]:
            return ss[-1] + Fraction(growth) * (t - ts[-1])
        j = max(i for i in range(len(ts) - 1) if ts[i] <= t)
        return ss[j] + (ss[j + 1] - ss[j]) * (t - ts[j]) / (ts[j + 1] - ts[j])

    for i in range(lo.size):
        a, b = Fraction(float(lo[i])), Fraction(float(hi[i]))
        points = [a + (b - a) * Fraction(j, 16) for j in range(17)]
        points += [tk for tk in ts if a <= tk <= b]
        for p in points:
            value = Fraction(k) * exact(p)
            assert Fraction(float(lower[i])) <= value <= Fraction(float(upper[i])), (i, float(p))
        ordered = sorted(set(points))
        for p, q in itertools.pairwise(ordered):
            slope = Fraction(k) * (exact(q) - exact(p)) / (q - p)
            assert Fraction(float(slope_lo[i])) <= slope <= Fraction(float(slope_hi[i]))
