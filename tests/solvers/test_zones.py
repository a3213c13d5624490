"""Static zones and the operating region: the certificate against shapely, the NLP against a
closed form, the routes around islands and through channels, the frame against pyproj."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from solvers.certify.polygon import box_edge_bounds, check_polygon_clearance, polygon_edges
from solvers.direct.planner import PlanOptions, homotopy_class, plan_collocation
from solvers.interpolant import PiecewisePolynomial
from solvers.model.frame import Frame
from solvers.model.problem import Problem, ProblemError, check_problem
from solvers.obstacles.zone import Region, Zone, convex_pieces
from tests.problems import double_integrator

# ---------------------------------------------------------------------- geometry strategies


@st.composite
def polygons(draw: st.DrawFn) -> Polygon:
    """A valid polygon, convex or not: a star-shaped ring of 3 to 12 vertices about a centre,
    sometimes with a hole."""
    n = draw(st.integers(3, 12))
    cx, cy = draw(st.floats(-20, 20)), draw(st.floats(-20, 20))
    radii = draw(st.lists(st.floats(1.0, 8.0), min_size=n, max_size=n))
    angles = np.sort(draw(st.lists(st.floats(0, 2 * math.pi), min_size=n, max_size=n,
                                   unique=True)))  # fmt: skip
    ring = [
        (cx + r * math.cos(a), cy + r * math.sin(a)) for r, a in zip(radii, angles, strict=True)
    ]
    poly = Polygon(ring)
    if not poly.is_valid or poly.area < 0.5:
        poly = shapely.convex_hull(poly).buffer(0.5)
    if draw(st.booleans()):
        hole = Point(cx, cy).buffer(0.5, quad_segs=2)
        if poly.contains(hole.buffer(0.1)):
            poly = Polygon(poly.exterior.coords, [hole.exterior.coords])
    assert poly.is_valid
    return poly


@st.composite
def paths(draw: st.DrawFn) -> PiecewisePolynomial:
    """A C0 cubic path (x, y) over [0, 4] s in 4 pieces through random points."""
    pts = np.array(draw(st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30)),
                                 min_size=5, max_size=5)))  # fmt: skip
    bend = np.array(draw(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
                                  min_size=4, max_size=4)))  # fmt: skip
    coeffs = np.zeros((4, 6, 4))
    for k in range(4):
        d = pts[k + 1] - pts[k]
        coeffs[k, :2, 0] = pts[k]
        coeffs[k, :2, 1] = d + bend[k]
        coeffs[k, :2, 2] = -bend[k]
    return PiecewisePolynomial(np.arange(5.0), coeffs)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(polygons(), st.floats(-40, 40), st.floats(-40, 40), st.floats(0, 6), st.floats(0, 6))
def test_box_bound_never_exceeds_shapely_distance(
    poly: Polygon, x: float, y: float, w: float, h: float
) -> None:
    xs, ys = (np.array([x]), np.array([x + w])), (np.array([y]), np.array([y + h]))
    lb = np.min(box_edge_bounds(xs, ys, polygon_edges(poly)))
    assert lb <= box(x, y, x + w, y + h).exterior.distance(poly.boundary) + 1e-12


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(polygons(), paths(), st.floats(0.1, 3.0))
def test_certified_bound_never_exceeds_the_dense_distance(
    poly: Polygon, path: PiecewisePolynomial, clearance: float
) -> None:
    rep = check_polygon_clearance(path, poly, "z", clearance)
    t = np.linspace(0.0, 4.0, 20001)
    p = path(t)
    dense = shapely.distance(poly, shapely.points(p[0], p[1]))
    assert rep.lower_bound <= float(np.min(dense)) + 1e-9
    assert rep.min_distance >= float(np.min(dense)) - 1e-9 or not rep.satisfied
    if rep.satisfied:
        assert float(np.min(dense)) >= clearance * (1 - 1e-6)


@settings(max_examples=60, deadline=None)
@given(polygons())
def test_convex_pieces_cover_the_polygon_exactly(poly: Polygon) -> None:
    pieces = convex_pieces(poly)
    union = shapely.union_all(pieces)
    # the vertices snapped to 1e-9 of the extent: the pieces cover the zone to 1e-7 of its area
    assert union.symmetric_difference(poly).area <= 1e-7 * poly.area
    for piece in pieces:
        assert abs(piece.convex_hull.area - piece.area) <= 1e-9 * piece.area


# ---------------------------------------------------------------------- planning


def _free(goal: tuple[float, float] = (20.0, 0.0)) -> Problem:
    """A double integrator from rest to rest over 10 s (the straight line is optimal)."""
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(*goal, 0, 0, 0, 0),
        horizon=10.0,
        vehicle=double_integrator(),
    )


def test_a_half_plane_zone_away_from_the_line_changes_nothing_and_closer_bends_the_plan() -> None:
    free = plan_collocation(_free(), PlanOptions())
    assert free.status == "optimal"
    wall = box(-50, 1.5, 70, 40)  # its edge 1.5 m off the straight line y = 0
    far = plan_collocation(replace(_free(), obstacles=(Zone("wall", wall, 1.0),)), PlanOptions())
    assert far.status == "optimal"
    assert far.energy.objective == pytest.approx(free.energy.objective, rel=1e-7)
    # a wall over the middle whose edge the line passes 0.6 m off: the plan bends away to
    # exactly the clearance
    near = replace(_free(), obstacles=(Zone("wall", box(5, 0.6, 15, 40), 1.0),))
    check_problem(near)
    bent = plan_collocation(near, PlanOptions())
    assert bent.status == "optimal"
    (rep,) = bent.clearance
    assert rep.satisfied and rep.min_distance == pytest.approx(1.0, abs=2e-3)
    assert rep.lower_bound <= rep.min_distance


def test_both_ways_round_an_island_are_found_and_the_cheaper_chosen() -> None:
    island = Point(10.0, 0.6).buffer(3.0, quad_segs=4)  # a little north of the line
    problem = replace(_free(), obstacles=(Zone("island", island, 1.0),))
    res = plan_collocation(problem, PlanOptions())
    assert res.status == "optimal"
    classes = {}
    for a in res.solver["starts"]:
        if a.get("homotopy_class") is not None and a.get("objective") is not None:
            cls = tuple(a["homotopy_class"])
            classes[cls] = min(classes.get(cls, math.inf), a["objective"])
    assert len(classes) >= 2, res.solver["starts"]
    # south of the island (the line passes south of its centre) is cheaper
    t = np.linspace(0, 10, 201)
    assert np.all(res.trajectory.states(t)[1] <= 0.6)
    (rep,) = res.clearance
    assert rep.satisfied


def test_a_narrow_channel_the_straight_line_misses_is_found() -> None:
    # two blocks across the line, a 4 m channel between them well north of it
    west = box(8.0, -30.0, 12.0, 5.0)
    east = box(8.0, 9.0, 12.0, 40.0)
    problem = replace(_free(), horizon=14.0, obstacles=(Zone("blocks", west.union(east), 1.0),))
    check_problem(problem)
    res = plan_collocation(problem, PlanOptions())
    assert res.status == "optimal", res.message
    p = res.trajectory.states(np.linspace(0, 14, 2001))[:2]
    inside = (p[0] > 8) & (p[0] < 12)
    assert np.all((p[1][inside] > 5) & (p[1][inside] < 9))  # through the channel
    # the routes of the visibility graph were among the starts and reached the channel's class
    chosen = list(homotopy_class(problem, res.trajectory.states))
    routed = [a for a in res.solver["starts"] if a["guess"].startswith("route")]
    assert routed and any(a.get("homotopy_class") == chosen for a in routed), res.solver["starts"]


def test_the_region_keeps_the_plan_inside() -> None:
    region = Region("region", box(-5, -3, 25, 0.8), 0.5)  # its north edge 0.3 m over the line
    problem = replace(_free((20.0, 0.0)), obstacles=(region,))
    res = plan_collocation(problem, PlanOptions())
    assert res.status == "optimal"
    y = res.trajectory.states(np.linspace(0, 10, 4001))[1]
    assert np.max(y) <= 0.8 - 0.5 + 1e-6
    with pytest.raises(ProblemError) as err:
        check_problem(replace(problem, goal=(30.0, 0.0, 0, 0, 0, 0)))
    assert err.value.loc == ("goal",) and "outside the region" in err.value.message


def test_a_start_inside_a_zone_is_refused() -> None:
    problem = replace(_free(), obstacles=(Zone("pier", box(-1, -1, 1, 1), 0.5),))
    with pytest.raises(ProblemError) as err:
        check_problem(problem)
    assert err.value.loc == ("start",) and "pier" in err.value.message


# ---------------------------------------------------------------------- the frame


def test_the_frame_round_trips_to_a_millimetre_over_its_region() -> None:
    frame = Frame(59.9, 10.7)
    x0, y0 = frame.to_local([59.9], [10.7])
    assert abs(x0[0]) < 1e-9 and abs(y0[0]) < 1e-9
    north, _ = frame.to_local([59.901], [10.7])
    assert north[0] == pytest.approx(111.0, abs=1.0)  # 1e-3 deg of latitude ~ 111 m north
    r = np.linspace(-50_000, 50_000, 41)
    x, y = np.meshgrid(r, r)
    lat, lon = frame.to_geo(x.ravel(), y.ravel())
    xb, yb = frame.to_local(lat, lon)
    assert np.max(np.hypot(xb - x.ravel(), yb - y.ravel())) < 1e-3


def test_the_heading_on_the_chart_adds_the_convergence() -> None:
    from pyproj import Geod

    frame = Frame(60.0, 10.0)
    lat, lon = frame.to_geo([0.0], [40_000.0])  # 40 km east
    # a step due north (true) seen in the plane: its grid heading plus gamma is 0 deg
    lon2, lat2, _ = Geod(ellps="WGS84").fwd(lon[0], lat[0], 0.0, 10.0)
    x1, y1 = frame.to_local(lat, lon)
    x2, y2 = frame.to_local([lat2], [lon2])
    psi = math.atan2(float(y2[0] - y1[0]), float(x2[0] - x1[0]))
    heading = frame.true_heading([psi], lat, lon)[0]
    assert min(heading, 360 - heading) < 1e-4
