"""The moving zone's certificate against an independent oracle.

The oracle moves the polygon with shapely's own affinity (rotate about the origin by the
course from the laws' text differentiated by hand, then translate) and measures shapely's
distance on dense samples: the certificate's lower bound must never exceed it, and must come
within a small gap of it when the search finishes; a path that enters the zone is never
certified.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Polygon, box

from solvers.interpolant import PiecewisePolynomial
from solvers.motion import compile_law
from solvers.obstacles.moving_zone import MovingZone

T = 10.0


def _path(x0: float, y0: float, vx: float, vy: float, wiggle: float = 0.0) -> PiecewisePolynomial:
    """A piecewise cubic path (6 rows, x and y set) on 20 pieces."""
    breaks = np.linspace(0.0, T, 21)
    h = np.diff(breaks)
    coeffs = np.zeros((20, 6, 4))
    for k, (t0, hk) in enumerate(zip(breaks[:-1], h, strict=True)):
        # x(t) = x0 + vx t ; y(t) = y0 + vy t + wiggle sin-like cubic per piece
        coeffs[k, 0] = [x0 + vx * t0, vx * hk, 0, 0]
        coeffs[k, 1] = [y0 + vy * t0, vy * hk + wiggle, -3 * wiggle, 2 * wiggle]
    return PiecewisePolynomial(breaks, coeffs)


Motion = Callable[[np.ndarray], np.ndarray]


def _oracle(geometry: Polygon, vessel: Motion, course: Motion, path: PiecewisePolynomial) -> float:
    """The smallest distance on 8001 samples, the polygon moved by shapely's affinity."""
    t = np.linspace(0.0, T, 8001)
    p = np.asarray(path(t))[:2]
    o, theta = vessel(t), course(t)
    d = np.empty(t.size)
    for i in range(t.size):
        moved = affinity.translate(
            affinity.rotate(geometry, float(theta[i]), origin=(0, 0), use_radians=True),
            float(o[0, i]), float(o[1, i]),
        )  # fmt: skip
        d[i] = shapely.distance(moved, shapely.Point(p[0, i], p[1, i]))
    return float(np.min(d))


BOW = box(0.0, -2.0, 12.0, 2.0)  # ahead of the bow
BEAM = Polygon([(-3, -1), (3, -1), (4, -8), (-2, -9)])  # off the port beam (y < 0), slanted

STRAIGHT = ("10", "12 - 1.5*t")
TURNING = ("10 + 15*cos(0.2*t)", "15*sin(0.2*t)")  # a circle of radius 15 about (10, 0)


def _straight(t: np.ndarray) -> np.ndarray:
    return np.vstack([np.full(t.size, 10.0), 12 - 1.5 * t])


def _turning(t: np.ndarray) -> np.ndarray:
    return np.vstack([10 + 15 * np.cos(0.2 * t), 15 * np.sin(0.2 * t)])


def _heading_south(t: np.ndarray) -> np.ndarray:
    return np.full(t.size, -math.pi / 2)


def _tangent(t: np.ndarray) -> np.ndarray:
    return 0.2 * t + math.pi / 2


CASES = [  # (laws, oracle position, oracle course, polygon, path (x0, y0, vx, vy, wiggle))
    (STRAIGHT, _straight, _heading_south, BOW, (0, -1, 2.0, 0.0, 0.0)),
    (STRAIGHT, _straight, _heading_south, BEAM, (0, 2, 2.0, 0.0, 0.5)),
    (STRAIGHT, _straight, _heading_south, BOW, (0, -16, 2.0, 0.0, 0.3)),
    (TURNING, _turning, _tangent, BOW, (0, -3, 2.0, 0.2, 1.0)),
    (TURNING, _turning, _tangent, BEAM, (-2, 0, 2.5, 0.0, -1.0)),
    (TURNING, _turning, _tangent, BEAM, (-20, -25, 3.0, 0.0, 0.0)),
]


@pytest.mark.parametrize("case", range(len(CASES)))
def test_the_bound_is_below_the_oracle_and_close_to_it(case: int) -> None:
    (x, y), vessel, course, geometry, (x0, y0, vx, vy, wig) = CASES[case]
    zone = MovingZone("k", compile_law(x), compile_law(y), geometry, 0.5)
    path = _path(x0, y0, vx, vy, wig)
    report = zone.certify(path, 60.0)
    truth = _oracle(geometry, vessel, course, path)
    assert report.lower_bound <= truth + 1e-9
    assert report.min_distance >= report.lower_bound - 1e-12
    if truth > 0.6:  # clear: proven, and the bound reaches the threshold
        assert report.satisfied and report.proven
    if truth < 0.5 - 1e-3:  # in or too near: never certified
        assert not report.satisfied
        assert report.min_distance == pytest.approx(truth, abs=2e-3)


def test_a_path_through_the_zone_is_caught_and_a_clear_one_proven() -> None:
    zone = MovingZone("k", compile_law("10"), compile_law("12 - 1.5*t"), BOW, 0.5)
    through = zone.certify(_path(0, 0, 2.0, 0.0), 30.0)  # the bow's strip sweeps over it
    assert not through.satisfied and through.min_distance == 0.0
    # far below the vessel's reach at every time: y = -30
    clear = zone.certify(_path(0, -30, 2.0, 0.0), 30.0)
    assert clear.satisfied and clear.proven


def test_distances_match_the_oracle_frame() -> None:
    zone = MovingZone("k", compile_law("10 + 15*cos(0.2*t)"), compile_law("15*sin(0.2*t)"),
                      BEAM, 0.5)  # fmt: skip
    t = np.linspace(0, T, 23)
    pos = np.vstack([np.linspace(-5, 25, t.size), np.linspace(-10, 10, t.size)])
    got = zone.distances(pos, t)
    for i in range(t.size):
        moved = affinity.translate(
            affinity.rotate(BEAM, 0.2 * t[i] + math.pi / 2, origin=(0, 0), use_radians=True),
            10 + 15 * math.cos(0.2 * t[i]), 15 * math.sin(0.2 * t[i]),
        )  # fmt: skip
        assert got[i] == pytest.approx(moved.distance(shapely.Point(*pos[:, i])), abs=1e-9)


@pytest.mark.parametrize(("geometry", "y0"), [(BOW, 9.0), (BEAM, 9.0), (BEAM, 11.0)])
def test_the_bound_resolves_a_turning_vessel_to_the_oracles_minimum(
    geometry: Polygon, y0: float
) -> None:
    """A clearance just below the sampled minimum is proven, one just above is refused: the
    bound, rotation term included, closes on the true minimum."""
    path = _path(0, y0, 2.5, 0.3, 0.8)
    truth = _oracle(geometry, _turning, _tangent, path)
    assert 0.05 < truth < 5.0
    x, y = (compile_law(s) for s in TURNING)
    below = MovingZone("k", x, y, geometry, truth * (1 - 1e-3)).certify(path, 60.0)
    assert below.satisfied and below.proven, below
    above = MovingZone("k", x, y, geometry, truth * (1 + 1e-3)).certify(path, 60.0)
    assert not above.satisfied
    assert above.lower_bound <= truth + 1e-9
    assert above.min_distance == pytest.approx(truth, rel=1e-3)


def test_the_nlp_rows_with_their_start_directions_keep_the_distance() -> None:
    """With the start directions (from each piece's nearest point), a piece's separation rows
    at a point are at least the point's distance from the moving zone (the rows' layout, the
    vertices' motion and the directions' turn all agree with the oracle's frame)."""
    import casadi as ca

    geometry = Polygon([(-3, -1), (3, -1), (4, -8), (0, -5), (-2, -9)])  # not convex
    zone = MovingZone("k", compile_law("10 + 15*cos(0.2*t)"), compile_law("15*sin(0.2*t)"),
                      geometry, 0.5)  # fmt: skip
    t = np.linspace(0, T, 31)
    pos = np.vstack([np.linspace(-5, 25, t.size), np.linspace(-10, 10, t.size)])
    pos_sx = ca.SX.sym("p", 2, t.size)
    rows = zone.shape.rows(pos_sx)
    keep = zone.keep_out(t, T)
    start = zone.keep_out_start(t, pos)
    f = ca.Function("g", [pos_sx, rows.parameters, rows.variables], [rows.rows])
    g = np.asarray(f(pos, keep.parameters, start)).ravel()
    n, sizes = t.size, zone.shape.sizes
    dist = zone.distances(pos, t)
    first = 0
    for size in sizes:
        for _ in range(size):
            assert np.all(g[first * n : (first + 1) * n] >= dist - 1e-9)
            first += 1
        assert np.allclose(g[first * n : (first + 1) * n], 1.0)  # |d|^2 of a unit direction
        first += 1
    assert first * n == g.size


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(0.0, 0.4), st.floats(-2, 2),
    st.floats(1.0, 6.0), st.floats(0.5, 4.0), st.floats(-1.0, 1.0),
)  # fmt: skip
def test_the_bound_never_exceeds_the_oracle_on_random_scenes(
    vx: float, vy: float, turn: float, y0: float, length: float, width: float, wig: float
) -> None:
    """A vessel from (10, 5) with velocity (vx, vy) turning at ``turn`` rad/s (its law a
    circle arc, or a line), a box ahead-and-starboard of it, a wiggling path: the proven
    bound is at most the smallest distance on dense samples (8001, shapely's affinity)."""
    speed = math.hypot(vx, vy)
    assume(speed > 0.2)
    c0 = math.atan2(vy, vx)
    if turn > 1e-3:
        r = speed / turn
        law = (f"10 + {r!r}*(sin({turn!r}*t + {c0!r}) - sin({c0!r}))",
               f"5 - {r!r}*(cos({turn!r}*t + {c0!r}) - cos({c0!r}))")  # fmt: skip

        def vessel(t: np.ndarray) -> np.ndarray:
            return np.vstack([10 + r * (np.sin(turn * t + c0) - math.sin(c0)),
                              5 - r * (np.cos(turn * t + c0) - math.cos(c0))])  # fmt: skip

        def course(t: np.ndarray) -> np.ndarray:
            return turn * t + c0
    else:
        law = (f"10 + {vx!r}*t", f"5 + {vy!r}*t")

        def vessel(t: np.ndarray) -> np.ndarray:
            return np.vstack([10 + vx * t, 5 + vy * t])

        def course(t: np.ndarray) -> np.ndarray:
            return np.full(t.size, c0)

    geometry = box(-1.0, 0.0, length, width)
    zone = MovingZone("k", compile_law(law[0]), compile_law(law[1]), geometry, 0.5)
    path = _path(0.0, y0, 2.0, 0.5, wig)
    report = zone.certify(path, 30.0)
    truth = _oracle(geometry, vessel, course, path)
    assert report.lower_bound <= truth + 1e-9
    if report.satisfied:
        assert truth >= 0.5 * (1 - 1e-6) - 1e-9
