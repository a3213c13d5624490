"""A rigorous lower bound of the distance between a planned path and a static polygon.

The distance d(t) = dist(p(t), Z) between the plan's own interpolant p and a polygon Z (holes
allowed; a MultiPolygon's parts are its edges and rings together) is bounded below on [0, T]
by a branch and bound over time, as :mod:`solvers.certify.clearance` does for moving circles:

* On every box of time the path is enclosed in an axis-aligned rectangle B by interval Horner
  evaluation of its pieces (outward rounding; the same enclosure as the circles').
* For every edge e = PQ of Z, dist(B, e) is bounded below by the larger of (a) the gap between
  B and e's bounding rectangle and (b) the distance from B to e's line when B projects onto
  the inside of e, or to the nearer end point P or Q when all of B projects beyond it; (b) is
  |(x - P) x (Q - P)| / |Q - P| in interval arithmetic with outward rounding.
* When the smallest edge bound is > 0, B does not meet Z's boundary, so it lies wholly inside
  or wholly outside Z: its centre decides (GEOS's point-in-polygon, robust predicates; the
  centre is farther than that bound from every edge). Inside, the bound is 0.
* Boxes whose bound is at or above the threshold, or within a small gap of the smallest
  distance found (shapely's distance at the boxes' midpoints), are settled; the rest are split
  until every box is settled or the work budget is spent.

``lower_bound`` is the smallest bound of all final boxes: d(t) >= lower_bound for every t in
[0, T], rounding included, whatever the budget.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from solvers.certify.bounds import Rule, Search, box_margins, branch_and_bound
from solvers.certify.clearance import CLEARANCE_RTOL, ClearanceReport
from solvers.certify.paths import Boxes, PathData, horner, local_coordinates, path_bounds
from solvers.interpolant import PiecewisePolynomial
from solvers.motion.intervals import add, down, magnitudes, mul, sq, sub, up

FloatArray = NDArray[np.float64]
Pair = tuple[FloatArray, FloatArray]

#: the polygon's search (:class:`solvers.certify.bounds.Rule`): a tighter gap (1e-8 of the
#: clearance: a plan along a wall at exactly its clearance is proven), a budget in box-edge
#: evaluations (a box costs one per edge), four boxes per mesh interval to start with, a
#: fixed four-fold split, and a box settled once its bound reaches the clearance.
POLYGON_GAP_RTOL = 1e-8
POLYGON_MAX_BOXES = 200_000
POLYGON_MAX_EVALUATIONS = 40_000_000
POLYGON_START_SPLIT = 4


def polygon_edges(geometry: BaseGeometry) -> FloatArray:
    """Every edge of every ring of a Polygon or MultiPolygon: shape (E, 4), rows (Px, Py,
    Qx, Qy) (m)."""
    rows = []
    for ring in _rings(geometry):
        xy = np.asarray(ring.coords, dtype=float)
        rows.append(np.hstack([xy[:-1], xy[1:]]))
    return np.vstack(rows) if rows else np.zeros((0, 4))


def _rings(geometry: BaseGeometry) -> list[BaseGeometry]:
    parts = getattr(geometry, "geoms", [geometry])
    out = []
    for poly in parts:
        out.append(poly.exterior)
        out.extend(poly.interiors)
    return out


def _gap(lo: FloatArray, hi: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """A lower bound of the distance between the intervals [lo, hi] and [a, b] (0 if they
    meet), rounded down."""
    left = np.where(a > hi, down(a - hi), 0.0)
    right = np.where(lo > b, down(lo - b), 0.0)
    return np.maximum(np.maximum(left, right), 0.0)


def _hypot_down(a: FloatArray, b: FloatArray) -> FloatArray:
    """A lower bound of sqrt(a^2 + b^2) for a, b >= 0."""
    return np.maximum(down(down(np.hypot(a, b))), 0.0)


def box_edge_bounds(
    x: tuple[FloatArray, FloatArray], y: tuple[FloatArray, FloatArray], edges: FloatArray
) -> FloatArray:
    """Rigorous lower bounds of dist(B_i, e_j), shape (N, E), for the boxes B_i = x[i] x y[i]
    (bounds shape (N,) each) and the edges (E, 4)."""
    x0, x1 = x[0][:, None], x[1][:, None]
    y0, y1 = y[0][:, None], y[1][:, None]
    px, py, qx, qy = (edges[:, k][None, :] for k in range(4))
    # (a) the gap to the edge's bounding rectangle
    gx = _gap(x0, x1, np.minimum(px, qx), np.maximum(px, qx))
    gy = _gap(y0, y1, np.minimum(py, qy), np.maximum(py, qy))
    bound = _hypot_down(gx, gy)
    # (b) the line, or the end point all of the box projects beyond
    vx_lo, vx_hi = down(qx - px), up(qx - px)
    vy_lo, vy_hi = down(qy - py), up(qy - py)
    wx = sub(x0, x1, px, px)[:2]
    wy = sub(y0, y1, py, py)[:2]
    cross = sub(*mul(*wx, vy_lo, vy_hi)[:2], *mul(*wy, vx_lo, vx_hi)[:2])[:2]
    mig, _ = magnitudes(*cross)
    norm_hi = up(up(np.hypot(np.maximum(-vx_lo, vx_hi), np.maximum(-vy_lo, vy_hi))))
    with np.errstate(divide="ignore", invalid="ignore"):
        line = np.where(norm_hi > 0, down(mig / norm_hi), 0.0)
    dot = add(*mul(*wx, vx_lo, vx_hi)[:2], *mul(*wy, vy_lo, vy_hi)[:2])[:2]  # w . v
    v2_hi = up(up(np.maximum(vx_lo**2, vx_hi**2)) + up(np.maximum(vy_lo**2, vy_hi**2)))
    before = dot[1] < 0  # every point of the box projects before P: P is its nearest
    beyond = dot[0] > v2_hi  # every point projects beyond Q
    to_p = _hypot_down(_gap(x0, x1, px, px), _gap(y0, y1, py, py))
    to_q = _hypot_down(_gap(x0, x1, qx, qx), _gap(y0, y1, qy, qy))
    ends = np.where(before, to_p, np.where(beyond, to_q, line))
    out = np.maximum(bound, np.maximum(ends, 0.0))
    return np.where(np.isfinite(out), out, 0.0)


def _enclose_poly(c_lo: FloatArray, c_hi: FloatArray, s: tuple[FloatArray, FloatArray]) -> Pair:
    """Bounds of polynomials (coefficient bounds (m, deg + 1), lowest power first) over the
    local times s (m,) each (0 <= s_lo): the natural interval Horner form intersected with the
    mean-value form about the midpoint, f(c) + f'([s]) ([s] - c), which is tight where f is
    flat (a path running along an edge, or round a corner at a constant distance)."""
    natural = horner(c_lo, c_hi, s)
    if c_lo.shape[1] < 2:
        return natural
    mid = 0.5 * (s[0] + s[1])
    at_mid = horner(c_lo, c_hi, (mid, mid))
    k = np.arange(1, c_lo.shape[1], dtype=float)[None, :]
    d_lo, d_hi = mul(c_lo[:, 1:], c_hi[:, 1:], k, k)[:2]
    slope = horner(d_lo, d_hi, s)
    offset = (np.minimum(down(s[0] - mid), 0.0), np.maximum(up(s[1] - mid), 0.0))
    change = mul(*slope, *offset)[:2]
    lo, hi = add(*at_mid, *change)[:2]
    return np.maximum(natural[0], lo), np.minimum(natural[1], hi)


def _shifted(rows: FloatArray, shift: FloatArray) -> Pair:
    """Coefficient bounds of p(s) - shift: rows (m, deg + 1), shift (m,) (exact floats)."""
    lo, hi = rows.copy(), rows.copy()
    lo[:, 0], hi[:, 0] = sub(rows[:, 0], rows[:, 0], shift, shift)[:2]
    return lo, hi


def _linear(a: Pair, b: Pair, u: Pair, v: Pair) -> Pair:
    """Coefficient bounds of a(s) u + b(s) v: a, b coefficient bounds (m, deg + 1), u, v
    bounds (m,)."""
    au = mul(a[0], a[1], u[0][:, None], u[1][:, None])[:2]
    bv = mul(b[0], b[1], v[0][:, None], v[1][:, None])[:2]
    return add(*au, *bv)[:2]


def _square_sum(a: Pair, b: Pair) -> Pair:
    """Coefficient bounds of a(s)^2 + b(s)^2 (degree doubled)."""
    m, n = a[0].shape
    lo, hi = np.zeros((m, 2 * n - 1)), np.zeros((m, 2 * n - 1))
    for q in (a, b):
        for i in range(n):
            for j in range(n):
                if i == j:
                    t = sq(q[0][:, i], q[1][:, i])[:2]
                elif i < j:
                    t = mul(q[0][:, i], q[1][:, i], q[0][:, j], q[1][:, j])[:2]
                    t = (2.0 * t[0], 2.0 * t[1])  # exact doubling
                else:
                    continue
                lo[:, i + j], hi[:, i + j] = add(lo[:, i + j], hi[:, i + j], *t)[:2]
    return lo, hi


def polynomial_edge_bounds(data: PathData, boxes: Boxes, edges: FloatArray) -> FloatArray:
    """Rigorous lower bounds (N, E) of dist(p(t), e_j) over each box of time, from the path's
    own polynomials: |(p - P) x v| / |v| (the line) where the box may project onto the edge,
    |p - P| or |p - Q| where all of it projects beyond an end; each polynomial bounded by
    :func:`_enclose_poly`."""
    n_b, n_e = boxes.lo.size, edges.shape[0]
    s, _ = local_coordinates(data, boxes)
    rep = np.repeat(np.arange(n_b), n_e)  # box of each (box, edge) pair
    col = np.tile(np.arange(n_e), n_b)  # edge of each pair
    sp = (s[0][rep], s[1][rep])
    cx, cy = data.rows[0][boxes.piece][rep], data.rows[1][boxes.piece][rep]
    px, py, qx, qy = (edges[col, k] for k in range(4))
    vx = (down(qx - px), up(qx - px))
    vy = (down(qy - py), up(qy - py))
    wx, wy = _shifted(cx, px), _shifted(cy, py)
    cross = _enclose_poly(*_linear(wx, wy, vy, (-vx[1], -vx[0])), sp)
    dot = _enclose_poly(*_linear(wx, wy, vx, vy), sp)
    mig = magnitudes(*cross)[0]
    norm_hi = up(up(np.hypot(np.maximum(-vx[0], vx[1]), np.maximum(-vy[0], vy[1]))))
    with np.errstate(divide="ignore", invalid="ignore"):
        line = np.where(norm_hi > 0, down(mig / norm_hi), 0.0)
    v2_hi = up(up(np.maximum(vx[0] ** 2, vx[1] ** 2)) + up(np.maximum(vy[0] ** 2, vy[1] ** 2)))
    before, beyond = dot[1] < 0, dot[0] > v2_hi
    out = line.copy()
    for mask, (ex, ey) in ((before, (px, py)), (beyond, (qx, qy))):
        if np.any(mask):
            a, b = _shifted(cx[mask], ex[mask]), _shifted(cy[mask], ey[mask])
            f_lo = _enclose_poly(*_square_sum(a, b), (sp[0][mask], sp[1][mask]))[0]
            out[mask] = np.where(f_lo > 0, down(np.sqrt(np.maximum(f_lo, 0.0))), 0.0)
    out = np.where(np.isfinite(out), np.maximum(out, 0.0), 0.0)
    return out.reshape(n_b, n_e)


def distance_bounds(
    geometry: BaseGeometry,
    edges: FloatArray,
    x: tuple[FloatArray, FloatArray],
    y: tuple[FloatArray, FloatArray],
    polynomial: FloatArray | None = None,
) -> FloatArray:
    """Rigorous lower bounds (N,) of dist(B_i, Z) for boxes B_i = x[i] x y[i]: per edge the
    larger of the box's bound and ``polynomial``'s (N, E) where given, the edges' smallest,
    0 where the box may meet the polygon."""
    if not edges.shape[0]:
        return np.full(x[0].shape, np.inf)
    per_edge = box_edge_bounds(x, y, edges)
    if polynomial is not None:
        per_edge = np.maximum(per_edge, polynomial)
    lb = np.min(per_edge, axis=1)
    cx, cy = 0.5 * (x[0] + x[1]), 0.5 * (y[0] + y[1])
    clear = lb > 0
    inside = np.zeros(lb.shape, dtype=bool)
    if np.any(clear):
        inside[clear] = shapely.contains_xy(geometry, cx[clear], cy[clear])
    return np.where(clear & ~inside, lb, 0.0)


def check_polygon_clearance(
    states: PiecewisePolynomial,
    geometry: BaseGeometry,
    name: str,
    clearance: float,
    time_limit: float = math.inf,
) -> ClearanceReport:
    """Rigorous continuous-time minimum distance between the planned path and a polygon.

    Parameters
    ----------
    states : the plan's state interpolant (rows 0 and 1 are x and y, m).
    geometry : a valid shapely Polygon or MultiPolygon (m).
    name, clearance : the zone and the distance (m) its check requires.
    time_limit : wall-time budget (s), besides the work budget.
    """
    path = states.component(slice(0, 2))
    nan = math.nan
    if not np.all(np.isfinite(path.coeffs)):
        return ClearanceReport(name, clearance, nan, nan, nan, False, 0, False)
    shapely.prepare(geometry)
    edges = polygon_edges(geometry)
    data = PathData.of(path)

    def bound(boxes: Boxes) -> tuple[FloatArray, FloatArray, FloatArray]:
        (qx, qy), _ = path_bounds(data, boxes)
        lb = distance_bounds(geometry, edges, qx, qy, polynomial_edge_bounds(data, boxes, edges))
        mid = 0.5 * (boxes.lo + boxes.hi)
        pm = path(mid)
        d_mid = shapely.distance(geometry, shapely.points(pm[0], pm[1]))
        return lb, np.where(np.isfinite(d_mid), d_mid, np.inf), mid

    search = branch_and_bound(bound, path.breaks, polygon_rule(clearance, edges), time_limit)
    return polygon_report(search, name, clearance)


def polygon_rule(clearance: float, edges: FloatArray) -> Rule:
    """The proof engine's rule for a polygon's keep-out of ``clearance`` (m) with ``edges``
    (a zone's, or one that moves with a vessel)."""
    return Rule(
        clearance * (1 - CLEARANCE_RTOL), max(clearance, 1e-3), cost=max(1, edges.shape[0]),
        adaptive_split=False, start_split=POLYGON_START_SPLIT, settle_at_threshold=True,
        gap_rtol=POLYGON_GAP_RTOL, max_boxes=POLYGON_MAX_BOXES,
        max_evaluations=POLYGON_MAX_EVALUATIONS,
    )  # fmt: skip


def polygon_report(search: Search, name: str, clearance: float) -> ClearanceReport:
    """The report of a polygon's finished search: the least distance found, the proven
    lower bound, whether the clearance holds (to CLEARANCE_RTOL) and the proven boxes."""
    threshold = clearance * (1 - CLEARANCE_RTOL)
    lower = search.lower(search.best)
    satisfied = bool(lower >= threshold)
    return ClearanceReport(
        name=name,
        required=clearance,
        min_distance=search.best,
        at_time=search.at,
        lower_bound=max(0.0, lower),
        satisfied=satisfied,
        samples=search.evaluations,
        proven=search.proven or satisfied,
        dips=() if satisfied else search.dips(threshold),
        boxes=box_margins(search, clearance),
    )
