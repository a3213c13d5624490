"""A rigorous lower bound of the distance between a planned path and a polygon that moves
rigidly with a vessel: translated along the vessel's motion, turned to its course.

The polygon P is given in the vessel's own frame (x ahead along its course, y to starboard as
in Fossen's body frame, m). At time t the vessel is at o(t) with course theta(t) =
atan2(o_y'(t), o_x'(t)), and the polygon is o(t) + R(theta(t)) P. Distances are invariant
under rotation, so

    dist(p(t), o(t) + R(theta) P) = dist(q(t), P),   q(t) = R(theta(t))^T (p(t) - o(t)):

the path seen from the vessel. On every time box the bound encloses q in a rectangle and
takes the static polygon's rectangle bound (:func:`solvers.certify.polygon.distance_bounds`).
The enclosure of q:

* a reference direction u_c (the unit vector, in floating point, of the midpoint of the
  enclosure V of the vessel's velocity over the box) splits q = R_c^T w + (R^T - R_c^T) w,
  w = p - o, R_c = [[u_cx, -u_cy], [u_cy, u_cx]];
* R_c^T w is enclosed by interval arithmetic, as the narrower of the natural form and the
  mean-value form about the box's midpoint, R_c^T (w(c) + w'([t]) ([t] - c)) (tight to second
  order across a run parallel to an edge of the vessel's frame);
* |(R^T - R_c^T) w| <= |u(t) - u_c| |w| (R - R_c is a scaled rotation of norm |u - u_c|),
  and for every v in V, u = v / |v|: |u - u_c| <= 2 |v - s u_c| / |v| + ||u_c|^2 - 1| with
  s = |v_c| (|a/|a| - b/|b|| <= 2 |a - b| / |a| for any nonzero a, b), all rounded outward;
  where V may contain 0 (the vessel may be at rest: its course is anything) or the laws may
  jump, |u - u_c| <= 1 + |u_c|, every course at once. A straight course makes V a point and
  this term a few ulps.

So dist(q(t), P) >= the bound for every t in the box, rounding included. The search is the
proof engine's (:func:`solvers.certify.bounds.branch_and_bound`), with the polygon's rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from solvers.certify.bounds import branch_and_bound
from solvers.certify.clearance import ClearanceReport
from solvers.certify.paths import Boxes, PathData, path_bounds
from solvers.certify.polygon import distance_bounds, polygon_edges, polygon_report, polygon_rule
from solvers.interpolant import PiecewisePolynomial
from solvers.motion import Motion
from solvers.motion.enclosure import Enclosure, enclose
from solvers.motion.intervals import add, down, magnitudes, mul, sq, sub, up

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Pair = tuple[FloatArray, FloatArray]
#: the path seen from the vessel at times (n,): q (2, n) (m).
LocalPath = Callable[[FloatArray], FloatArray]


def _scaled(u: FloatArray, a: Pair) -> Pair:
    """u * [a] for exact floats u (n,), rounded outward."""
    return mul(u, u, a[0], a[1])[:2]


def _rotate_back(ux: FloatArray, uy: FloatArray, wx: Pair, wy: Pair) -> tuple[Pair, Pair]:
    """R_c^T w for exact floats (ux, uy): (ux wx + uy wy, -uy wx + ux wy), rounded outward."""
    gx = add(*_scaled(ux, wx), *_scaled(uy, wy))[:2]
    gy = sub(*_scaled(ux, wy), *_scaled(uy, wx))[:2]
    return gx, gy


def _hypot_up(a: Pair, b: Pair) -> FloatArray:
    """An upper bound of max |(x, y)| over the rectangle [a] x [b]."""
    return up(up(np.hypot(magnitudes(*a)[1], magnitudes(*b)[1])))


def _chords(
    vx: Pair, vy: Pair, ux: FloatArray, uy: FloatArray, s: FloatArray, good: BoolArray
) -> FloatArray:
    """Upper bounds (n,) of |v / |v| - u_c| over v in [vx] x [vy] (see the module); every
    course's (1 + |u_c|) where not ``good`` (no reference velocity s u_c)."""
    norm2 = add(*sq(ux, ux)[:2], *sq(uy, uy)[:2])[:2]
    off_unit = np.maximum(up(norm2[1] - 1.0), up(1.0 - norm2[0]))  # >= ||u_c|^2 - 1|
    ex = sub(vx[0], vx[1], *_scaled(s, (ux, ux)))[:2]
    ey = sub(vy[0], vy[1], *_scaled(s, (uy, uy)))[:2]
    spread = _hypot_up(ex, ey)
    smallest = np.maximum(down(down(np.hypot(magnitudes(*vx)[0], magnitudes(*vy)[0]))), 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        chord = up(up(up(2.0 * spread) / smallest) + off_unit)
    every = up(1.0 + up(np.sqrt(up(norm2[1]))))  # any course: |u| + |u_c|
    chord = np.where(good & (smallest > 0) & np.isfinite(chord), np.minimum(chord, every), every)
    return np.asarray(chord, dtype=float)


def _part(e: Enclosure, keep: slice) -> tuple[Pair, Pair, BoolArray]:
    """An enclosure's value and slope bounds and where it is smooth, on ``keep``."""
    assert e.dlo is not None and e.dhi is not None
    smooth = ~(e.jump[keep] | e.undefined[keep])
    return (e.lo[keep], e.hi[keep]), (e.dlo[keep], e.dhi[keep]), smooth


def _directions(
    vx: Pair, vy: Pair, smooth: BoolArray, rest: float
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """Per box: the reference direction u_c (floats), s = |v_c| and where both are defined
    (the laws smooth, v_c finite and not zero); the course ``rest`` elsewhere."""
    with np.errstate(invalid="ignore", over="ignore"):
        cx, cy = 0.5 * (vx[0] + vx[1]), 0.5 * (vy[0] + vy[1])
        s = np.hypot(cx, cy)
    good = np.isfinite(s) & (s > 0) & smooth
    safe = np.where(good, s, 1.0)
    ux = np.where(good, cx / safe, math.cos(rest))
    uy = np.where(good, cy / safe, math.sin(rest))
    return ux, uy, np.where(good, s, 0.0), good


def local_boxes(
    data: PathData, x: Motion, y: Motion, rest: float, boxes: Boxes
) -> tuple[Pair, Pair]:
    """Rectangles [qx] x [qy] (each bound shape (n,)) that contain q(t) = R(theta(t))^T (p(t)
    - o(t)) for every t in each box (``rest``: the course, rad, where the vessel is at rest;
    any course is covered there)."""
    m = boxes.lo.size
    mid = 0.5 * (boxes.lo + boxes.hi)
    both = Boxes(np.concatenate([boxes.lo, mid]), np.concatenate([boxes.hi, mid]),
                 np.concatenate([boxes.piece, boxes.piece]))  # fmt: skip
    (px, py), (dpx, dpy) = path_bounds(data, both)
    fx = enclose(x, both.lo, both.hi, derivative=True)
    fy = enclose(y, both.lo, both.hi, derivative=True)
    box, at = slice(0, m), slice(m, 2 * m)
    (ox, vx, smooth_x), (oy, vy, smooth_y) = _part(fx, box), _part(fy, box)
    (ox_c, _, _), (oy_c, _, _) = _part(fx, at), _part(fy, at)
    smooth = smooth_x & smooth_y
    ux, uy, s, good = _directions(vx, vy, smooth, rest)
    wx = sub(px[0][box], px[1][box], *ox)[:2]
    wy = sub(py[0][box], py[1][box], *oy)[:2]
    natural = _rotate_back(ux, uy, wx, wy)
    # mean-value form about the midpoint: R_c^T (w(c) + w'([t]) ([t] - c))
    w_mid = (sub(px[0][at], px[1][at], *ox_c)[:2], sub(py[0][at], py[1][at], *oy_c)[:2])
    g_mid = _rotate_back(ux, uy, *w_mid)
    dwx = sub(dpx[0][box], dpx[1][box], *vx)[:2]
    dwy = sub(dpy[0][box], dpy[1][box], *vy)[:2]
    slope = _rotate_back(ux, uy, dwx, dwy)
    offset = (sub(boxes.lo, boxes.lo, mid, mid)[0], sub(boxes.hi, boxes.hi, mid, mid)[1])
    with np.errstate(invalid="ignore", over="ignore"):
        radius = up(_chords(vx, vy, ux, uy, s, good) * _hypot_up(wx, wy))
    radius = np.where(np.isfinite(radius), radius, np.inf)
    out = []
    for k in range(2):
        lo, hi = natural[k]
        mv = add(*g_mid[k], *mul(*slope[k], *offset)[:2])[:2]
        ok = smooth & np.isfinite(mv[0]) & np.isfinite(mv[1])
        lo, hi = np.where(ok, np.maximum(lo, mv[0]), lo), np.where(ok, np.minimum(hi, mv[1]), hi)
        out.append(add(lo, hi, -radius, radius)[:2])
    return out[0], out[1]


def check_moving_polygon_clearance(
    states: PiecewisePolynomial,
    local: LocalPath,
    x: Motion,
    y: Motion,
    rest: float,
    geometry: BaseGeometry,
    name: str,
    clearance: float,
    time_limit: float = math.inf,
) -> ClearanceReport:
    """Rigorous continuous-time minimum distance between the planned path and a polygon that
    moves with a vessel.

    Parameters
    ----------
    states : the plan's state interpolant (rows 0 and 1 are x and y, m).
    local : the path seen from the vessel (what the values found are measured on).
    x, y : the vessel's motion (m); ``rest`` its course (rad) where its velocity is zero.
    geometry : the polygon in the vessel's frame (valid shapely Polygon or MultiPolygon, m).
    name, clearance : the keep-out and the distance (m) its check requires.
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
        qx, qy = local_boxes(data, x, y, rest, boxes)
        lb = distance_bounds(geometry, edges, qx, qy)
        mid = 0.5 * (boxes.lo + boxes.hi)
        q = local(mid)
        d_mid = np.asarray(shapely.distance(geometry, shapely.points(q[0], q[1])), dtype=float)
        return lb, np.where(np.isfinite(d_mid), d_mid, np.inf), mid

    search = branch_and_bound(bound, path.breaks, polygon_rule(clearance, edges), time_limit)
    return polygon_report(search, name, clearance)
