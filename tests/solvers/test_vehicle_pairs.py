"""Another vehicle as an obstacle: the pairwise certificate against closed forms and dense scans.

Two straight constant-speed paths have a closed-form least distance; curved paths on
different meshes are scanned densely (both interpolants evaluated independently of the
enclosures); the plan coordinate's enclosure is checked to contain every sampled value.
"""

from __future__ import annotations

import numpy as np
import pytest

from solvers.certify.clearance import check_clearance
from solvers.interpolant import PiecewisePolynomial
from solvers.motion import plan_coordinates
from solvers.obstacles import other_vehicle

RNG = np.random.default_rng(35)


def line(
    breaks: np.ndarray, p0: tuple[float, float], v: tuple[float, float]
) -> PiecewisePolynomial:
    """A straight constant-velocity path p0 + v t as cubic pieces on ``breaks`` (6 rows)."""
    h = np.diff(breaks)
    c = np.zeros((h.size, 6, 4))
    for i in range(2):
        c[:, i, 0] = p0[i] + v[i] * breaks[:-1]
        c[:, i, 1] = v[i] * h
    return PiecewisePolynomial(breaks, c)


def wiggly(breaks: np.ndarray, seed: int) -> PiecewisePolynomial:
    """A random C0 piecewise cubic path on ``breaks`` (6 rows)."""
    rng = np.random.default_rng(seed)
    n = breaks.size - 1
    c = rng.normal(0, 1.5, (n, 6, 4))
    for i in range(2):
        for k in range(1, n):  # continuity at the breaks
            c[k, i, 0] = c[k - 1, i].sum()
    return PiecewisePolynomial(breaks, c)


def closest(p0: np.ndarray, v: np.ndarray, q0: np.ndarray, w: np.ndarray, T: float) -> float:
    """Least distance of p0 + v t and q0 + w t over [0, T] (closed form)."""
    d0, dv = p0 - q0, v - w
    t = 0.0 if not dv @ dv else float(np.clip(-(d0 @ dv) / (dv @ dv), 0, T))
    return float(np.hypot(*(d0 + dv * t)))


@pytest.mark.parametrize("seed", range(6))
def test_two_straight_paths_closed_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T = 10.0
    p0, v, q0, w = (rng.uniform(-10, 10, 2) for _ in range(4))
    a = line(np.sort(np.r_[0, rng.uniform(0, T, 5), T]), tuple(p0), tuple(v))
    b = line(np.linspace(0, T, 9), tuple(q0), tuple(w))
    want = closest(p0, v, q0, w, T)
    report = check_clearance(b, other_vehicle("a", a, 0.5 * want))
    assert report.proven and report.satisfied
    assert report.lower_bound <= want + 1e-12
    assert report.min_distance == pytest.approx(want, abs=1e-9)
    # within the engine's gap: 1e-5 of the distance between the best and the threshold
    assert want - report.lower_bound <= 1.1e-5 * (want - report.required) + 1e-7 * want
    # a separation above the least distance is refused, at its time
    tight = check_clearance(b, other_vehicle("a", a, want + 0.01))
    assert not tight.satisfied and tight.failure() is not None


def test_head_on_closed_form_swap() -> None:
    """Two vehicles swapping places on one line meet: distance 0 at the middle time."""
    T = 10.0
    a = line(np.linspace(0, T, 11), (0.0, 0.0), (2.0, 0.0))
    b = line(np.linspace(0, T, 11), (20.0, 0.0), (-2.0, 0.0))
    report = check_clearance(b, other_vehicle("a", a, 2.0))
    assert not report.satisfied
    assert report.min_distance == pytest.approx(0.0, abs=1e-9)
    assert report.at_time == pytest.approx(5.0, abs=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_curved_paths_on_different_meshes_dense_scan(seed: int) -> None:
    T = 12.0
    a = wiggly(np.sort(np.r_[0, RNG.uniform(0, T, 6), T]), seed)
    b = wiggly(np.linspace(0, 10.0, 8), seed + 100)  # shorter: a's own mesh runs on past it
    t = np.linspace(0, T, 400_001)
    scan = float(np.min(np.hypot(*(a(t)[:2] - b(np.minimum(t, 10.0))[:2]))))
    report = check_clearance(a, other_vehicle("b", b, 0.1))
    assert report.proven
    assert report.lower_bound <= scan + 1e-12  # a bound, never above a value taken
    assert scan - report.lower_bound < 1e-5 * max(1.0, scan)
    assert report.min_distance >= report.lower_bound


def test_plan_coordinate_encloses_its_values() -> None:
    T = 10.0
    path = wiggly(np.sort(np.r_[0, RNG.uniform(0, T, 9), T]), 7)
    x, _ = plan_coordinates(path.breaks, path.coeffs[:, :2])
    lo = np.sort(RNG.uniform(-2, T + 2, (2, 3000)), axis=0)
    e = x.enclose(lo[0], lo[1], derivative=True)
    assert e.dlo is not None and e.dhi is not None
    for frac in np.linspace(0, 1, 11):
        t = lo[0] + frac * (lo[1] - lo[0])
        inside = np.clip(t, 0, T)
        value = path(inside)[0]
        ulps = 1e-12 * (1 + np.abs(value))  # the float evaluation's own rounding
        assert np.all(e.lo <= value + ulps) and np.all(value - ulps <= e.hi)
        slope = np.where((t < 0) | (t > T), 0.0, path(inside, 1)[0])
        assert np.all(e.dlo <= slope + 1e-12) and np.all(slope - 1e-12 <= e.dhi)
    assert np.allclose(x.evaluate(np.array([-1.0, 0.0, T, T + 3])), path(np.array([0, 0, T, T]))[0])
