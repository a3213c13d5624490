"""Obstacles as sampled tracks: the interpolant, its rigorous enclosure, and planning with it.

Oracles: straight-line motion (the interpolant must reproduce it), exact rational evaluation of
the piecewise cubic (the enclosure must contain it everywhere), and the same problem with the
motion given as a law (the plan must not change).
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers.certify.clearance import check_clearance
from solvers.certify.swept import swept_disks
from solvers.direct.planner import plan_collocation
from solvers.direct.search.options import PlanOptions
from solvers.indirect.method import indirect_plan
from solvers.model.problem import ProblemError, check_problem
from solvers.motion import (
    MotionLawError,
    TrackCoordinate,
    check_law,
    compile_law,
    track_coordinates,
)
from solvers.motion.enclosure import enclose
from solvers.obstacles import MovingCircle, moving_circle
from tests.problems import case1


def exact(track: TrackCoordinate, t: Fraction) -> tuple[Fraction, Fraction]:
    """The interpolant and its derivative at a rational time, in exact arithmetic (the real
    function the enclosure must contain): the Hermite form of the module docstring."""
    ts = [Fraction(float(v)) for v in track.times]
    vs = [Fraction(float(v)) for v in track.values]
    ms = [Fraction(float(v)) for v in track.slopes]
    if t < ts[0] or t > ts[-1]:
        e = 0 if t < ts[0] else -1
        return vs[e] + ms[e] * (t - ts[e]), ms[e]
    k = max(i for i in range(len(ts) - 1) if ts[i] <= t) if t < ts[-1] else len(ts) - 2
    h = ts[k + 1] - ts[k]
    s = (t - ts[k]) / h
    h00, h10, h01, h11 = (
        2 * s**3 - 3 * s**2 + 1,
        s**3 - 2 * s**2 + s,
        -2 * s**3 + 3 * s**2,
        s**3 - s**2,
    )
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    p = vs[k] * h00 + h * ms[k] * h10 + vs[k + 1] * h01 + h * ms[k + 1] * h11
    dp = (vs[k] * d00 + h * ms[k] * d10 + vs[k + 1] * d01 + h * ms[k + 1] * d11) / h
    return p, dp


def test_exact_on_straight_lines_with_uneven_samples() -> None:
    rng = np.random.default_rng(7)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.1, 30.0, 25)), [30.5]])
    tx, ty = track_coordinates(t, 3.0 - 0.37 * t, 11.0 + 2.1 * t, "constant_velocity")
    tt = np.linspace(-5.0, 36.0, 4001)
    assert np.max(np.abs(tx.evaluate(tt) - (3.0 - 0.37 * tt))) < 1e-12
    assert np.max(np.abs(ty.evaluate(tt) - (11.0 + 2.1 * tt))) < 1e-12
    assert np.max(np.abs(tx.evaluate(tt, 1) + 0.37)) < 1e-12
    assert np.max(np.abs(ty.evaluate(tt, 2))) < 1e-9
    # two samples: the line through them
    lx, _ = track_coordinates([0.0, 4.0], [1.0, 9.0], [0.0, 0.0])
    assert lx.evaluate(np.array([1.0, 3.0])) == pytest.approx([3.0, 7.0], abs=1e-14)


def test_interpolates_the_samples_and_is_c1() -> None:
    t = np.array([0.0, 1.0, 2.5, 3.0, 5.0, 8.0])
    x = np.array([0.0, 2.0, 1.0, -1.0, 4.0, 3.0])
    tx, _ = track_coordinates(t, x, x)
    assert tx.evaluate(t) == pytest.approx(x, abs=1e-14)
    for tk in t[1:-1]:
        left, right = tk - 1e-9, tk + 1e-9
        assert tx.evaluate(left, 1) == pytest.approx(tx.evaluate(right, 1), abs=1e-6)
    # undefined beyond the samples without extrapolation
    assert np.isnan(tx.evaluate(np.array([-0.1, 8.1]))).all()
    e = enclose(tx, np.array([-1.0, 7.0]), np.array([1.0, 9.0]))
    assert e.undefined.all() and np.isinf(e.lo).all()


@st.composite
def tracks(draw: st.DrawFn) -> tuple[TrackCoordinate, list[tuple[float, float]]]:
    n = draw(st.integers(2, 12))
    steps = draw(st.lists(st.floats(0.05, 5.0), min_size=n - 1, max_size=n - 1))
    t0 = draw(st.floats(-3.0, 3.0))
    t = np.concatenate([[t0], t0 + np.cumsum(steps)])
    x = draw(st.lists(st.floats(-50.0, 50.0), min_size=n, max_size=n))
    extrapolate = draw(st.booleans())
    coord, _ = track_coordinates(t, x, x, "constant_velocity" if extrapolate else None)
    a, b = float(t[0]) - (2.0 if extrapolate else 0.0), float(t[-1]) + (2.0 if extrapolate else 0.0)
    boxes = []
    for _ in range(draw(st.integers(1, 6))):
        u = draw(st.floats(a, b))
        w = draw(st.sampled_from([0.0, 1e-9, 1e-4, 0.3, 3.0, b - a]))
        boxes.append((u, min(u + w, b)))
    return coord, boxes


@settings(max_examples=60, deadline=None)
@given(tracks())
def test_enclosure_contains_the_interpolant_and_its_slope(
    case: tuple[TrackCoordinate, list[tuple[float, float]]],
) -> None:
    coord, boxes = case
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    e = enclose(coord, lo, hi, derivative=True)
    assert e.dlo is not None and e.dhi is not None
    assert not e.undefined.any() and not e.jump.any()
    for i, (a, b) in enumerate(boxes):
        # exact values at the ends, at the samples inside and at dense rational points
        points = {Fraction(a), Fraction(b)} | {
            Fraction(a) + (Fraction(b) - Fraction(a)) * Fraction(j, 24) for j in range(25)
        }
        points |= {Fraction(float(tk)) for tk in coord.times if a <= tk <= b}
        for p in points:
            v, dv = exact(coord, p)
            assert Fraction(e.lo[i]) <= v <= Fraction(e.hi[i]), (a, b, float(p))
            assert Fraction(e.dlo[i]) <= dv <= Fraction(e.dhi[i]), (a, b, float(p))
        # dense float samples, against the float evaluator (to its rounding)
        tt = np.linspace(a, b, 200)
        vals, slopes = coord.evaluate(tt), coord.evaluate(tt, 1)
        scale = 1e-12 * (1 + np.abs(vals).max() + np.abs(slopes).max())
        assert np.all(vals >= e.lo[i] - scale) and np.all(vals <= e.hi[i] + scale)
        assert np.all(slopes >= e.dlo[i] - scale) and np.all(slopes <= e.dhi[i] + scale)


def test_enclosure_is_tight_on_small_boxes() -> None:
    t = np.linspace(0.0, 20.0, 41)
    tx, _ = track_coordinates(t, 5.0 * np.cos(0.3 * t), t)
    centre = np.linspace(0.0, 20.0, 97)
    for width in (1e-2, 1e-4):
        lo, hi = np.maximum(centre - width / 2, 0.0), np.minimum(centre + width / 2, 20.0)
        e = enclose(tx, lo, hi, derivative=True)
        assert e.dlo is not None and e.dhi is not None
        # value width about |p'| w (|p'| <= 1.5 m/s), slope width about |p''| w
        assert np.all(e.hi - e.lo <= 4.0 * width + 1e-12)
        assert np.all(e.dhi - e.dlo <= 10.0 * width + 1e-12)


def test_track_motion_laws_checks() -> None:
    t = np.array([1.0, 2.0, 9.0])
    tx, _ = track_coordinates(t, t, t)
    with pytest.raises(MotionLawError, match=r"covers \[1, 9\] s, not the horizon \[0, 10\] s"):
        check_law(tx, 10.0)
    ex, _ = track_coordinates(t, t, t, "constant_velocity")
    check_law(ex, 10.0)
    problem = replace(case1(), obstacles=(moving_circle("ob1", tx, tx, 1.0),))
    with pytest.raises(ProblemError) as info:
        check_problem(problem)
    assert info.value.loc == ("obstacles", 0, "track")
    for bad, match in (
        (([0.0], [1.0], [1.0]), "at least 2 samples"),
        (([0.0, 0.0], [1.0, 2.0], [1.0, 2.0]), "strictly increasing"),
        (([0.0, 1.0], [1.0], [1.0, 2.0]), "2 times but 1 x values"),
        (([0.0, np.inf], [1.0, 2.0], [1.0, 2.0]), "finite"),
        (([0.0, 1.0], [1.0, np.nan], [1.0, 2.0]), "finite"),
    ):
        with pytest.raises(MotionLawError, match=match):
            track_coordinates(*bad)


def _as_track(ob: MovingCircle, times: np.ndarray) -> MovingCircle:
    x, y = ob.position(times)
    return moving_circle(ob.name, *track_coordinates(times, x, y), ob.clearance)


def test_swept_disks_see_the_track_as_the_law() -> None:
    ob = moving_circle("fast", compile_law("20*t"), compile_law("3 - 15*t"), 1.0)
    tr = _as_track(ob, np.linspace(0.0, 10.0, 7))
    times = np.linspace(0.0, 10.0, 31)
    (c1, r1), (c2, r2) = swept_disks(ob, times, 10.0), swept_disks(tr, times, 10.0)
    assert np.all(r1 > 0)
    np.testing.assert_allclose(c2, c1, atol=1e-9)
    np.testing.assert_allclose(r2, r1, rtol=1e-9)


def test_a_track_sampled_from_a_linear_law_gives_that_laws_plan() -> None:
    law = case1()
    (ob,) = law.obstacles
    track = replace(law, obstacles=(_as_track(ob, np.linspace(0.0, 10.0, 9)),))
    check_problem(track)
    options = PlanOptions(reuse_solutions=False)
    a, b = plan_collocation(law, options), plan_collocation(track, options)
    assert a.status == b.status == "optimal"
    assert b.energy.objective == pytest.approx(a.energy.objective, rel=1e-9, abs=0)
    (ra,), (rb,) = a.clearance, b.clearance
    assert ra.satisfied and rb.satisfied and ra.proven and rb.proven
    assert rb.lower_bound == pytest.approx(ra.lower_bound, abs=1e-9)
    # the rigorous bound of the law's plan against the track is the law's
    again = check_clearance(a.trajectory.states, track.obstacles[0])
    assert again.satisfied and again.lower_bound == pytest.approx(ra.lower_bound, abs=1e-9)


def test_a_track_that_passes_too_close_is_refuted() -> None:
    """A plan around the straight obstacle is not clear of a track that swerves into it: the
    bound follows the interpolant, not the straight line through its ends."""
    law = case1()
    plan = plan_collocation(law, PlanOptions(reuse_solutions=False))
    t = np.linspace(0.0, 10.0, 11)
    x, y = law.obstacles[0].position(t)
    at = plan.clearance[0].at_time
    p = plan.trajectory.states(np.array([at]))[:2, 0]
    o = law.obstacles[0].position(np.array([at]))[:, 0]
    # pull the samples near the closest approach 1.5 m towards the vehicle
    pull = 1.5 * ((p - o) / np.hypot(*(p - o)))[:, None] * np.exp(-((t - at) ** 2))
    swerve = moving_circle("ob1", *track_coordinates(t, x + pull[0], y + pull[1]), 4.0)
    report = check_clearance(plan.trajectory.states, swerve)
    assert not report.satisfied and report.min_distance < 3.9


def test_the_indirect_method_sees_the_track_as_the_law() -> None:
    law = case1()
    track = replace(law, obstacles=(_as_track(law.obstacles[0], np.linspace(0.0, 10.0, 6)),))
    options = PlanOptions(reuse_solutions=False)
    start = plan_collocation(law, options)
    a, _ = indirect_plan(law, start, options)
    b, _ = indirect_plan(track, start, options)
    assert a.status == b.status
    assert b.energy.objective == pytest.approx(a.energy.objective, rel=1e-9, abs=0)
    assert a.clearance[0].satisfied == b.clearance[0].satisfied


def test_an_end_velocity_is_the_slope_there_and_the_line_beyond() -> None:
    """A track clamped at its last sample (an AIS contact's course and speed): the slope there
    is exactly the given velocity, the extrapolation its line, a line at that velocity is still
    reproduced, and the rigorous enclosure holds the interpolant (exact rational evaluation)."""
    t = np.array([-30.0, -18.0, -10.0, 0.0])
    x, y = np.array([0.0, 5.0, 7.0, 12.0]), np.array([3.0, 1.0, -2.0, -4.0])
    cx, cy = track_coordinates(t, x, y, "constant_velocity", end_velocity=(0.7, -1.3))
    assert (cx.slopes[-1], cy.slopes[-1]) == (0.7, -1.3)
    later = np.array([0.0, 5.0, 40.0])
    assert cx.evaluate(later) == pytest.approx(12.0 + 0.7 * later, abs=1e-12)
    assert cy.evaluate(later) == pytest.approx(-4.0 - 1.3 * later, abs=1e-12)
    assert cx.source != track_coordinates(t, x, y, "constant_velocity")[0].source
    lx, _ = track_coordinates(t, 2.0 + 0.5 * t, y, "constant_velocity", end_velocity=(0.5, 0.0))
    tt = np.linspace(-40.0, 30.0, 141)
    assert lx.evaluate(tt) == pytest.approx(2.0 + 0.5 * tt, abs=1e-12)
    e = enclose(cx, np.array([-30.0, -12.0, -1.0]), np.array([-12.0, 0.0, 20.0]), True)
    for i, (a, b) in enumerate([(-30.0, -12.0), (-12.0, 0.0), (-1.0, 20.0)]):
        for j in range(25):
            p = Fraction(a) + (Fraction(b) - Fraction(a)) * Fraction(j, 24)
            if p <= 0:
                v, dv = exact(cx, p)
                assert Fraction(e.lo[i]) <= v <= Fraction(e.hi[i])
                assert Fraction(e.dlo[i]) <= dv <= Fraction(e.dhi[i])
