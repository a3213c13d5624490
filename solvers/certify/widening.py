"""A rigorous lower bound of d(t) - r(t): the distance between the plan and a moving centre
less a keep-out radius that changes in time, r(t) = a + w(t) (an uncertain track's widening,
:class:`solvers.obstacles.uncertain.Widening`).

The branch and bound of :mod:`solvers.certify.clearance` over time boxes, on the margin
m(t) = d(t) - r(t) instead of d(t): per box, the larger of two rigorous lower bounds (the same
enclosures of the path and the centre as :mod:`.clearance`, and of w and its slope):
d_lo - r_hi, and g / (d + r) with g = d^2 - r^2 by its mean-value form (see
:func:`_margin_bounds`), rounded outward; the midpoint's margin (floating point) settles boxes
and finds the closest approach t*. So m(t) >= ``margin_bound`` for every t in
[0, T], rounding included.

The report speaks in distances at the closest approach: ``required`` = r(t*),
``min_distance`` = d(t*), ``lower_bound`` = r(t*) + margin_bound (<= d(t*): a proven bound
there, and the margin it proves holds at every t); ``satisfied`` means margin_bound >=
-CLEARANCE_RTOL a, so lower_bound >= required (1 - CLEARANCE_RTOL) as for a constant
circle (its test when w = 0).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from solvers.certify.bounds import Rule, box_margins, branch_and_bound
from solvers.certify.clearance import CLEARANCE_RTOL, ClearanceReport, FloatArray, MovingCentre
from solvers.certify.paths import Boxes, PathData, path_bounds
from solvers.interpolant import PiecewisePolynomial
from solvers.motion.enclosure import enclose
from solvers.motion.intervals import add, div, mul, sq, sqrt, sub


class WideningBound(Protocol):
    """w(t) (m): floating-point values, and rigorous bounds over time boxes of w and of its
    derivative (w is Lipschitz: piecewise linear)."""

    def at(self, t: FloatArray) -> FloatArray: ...

    def upper(self, lo: FloatArray, hi: FloatArray) -> FloatArray: ...

    def lower(self, lo: FloatArray, hi: FloatArray) -> FloatArray: ...

    def slope_bounds(self, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]: ...


def _margin_bounds(
    data: PathData, ob: MovingCentre, w: WideningBound, boxes: Boxes
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per box: a rigorous lower bound of m = d - r, the margin at the midpoint, the midpoint.

    Two bounds, the larger kept: the natural d_lo - r_hi (first-order loose where d and r
    change together), and from g = d^2 - r^2 (m = g / (d + r)) its mean-value form about the
    midpoint c, g(c) + g'([t]) ([t] - c) with g' = 2 (q - o) . (q - o)' - 2 r r', whose slope
    cancels at a tangency, so the bound is quadratically tight where the plan runs along a
    widening keep-out; divided by an enclosure of d + r.
    """
    a = ob.clearance
    m = boxes.lo.size
    mid = 0.5 * (boxes.lo + boxes.hi)
    both = Boxes(
        np.concatenate([boxes.lo, mid]),
        np.concatenate([boxes.hi, mid]),
        np.concatenate([boxes.piece, boxes.piece]),
    )
    (qx, qy), (dqx, dqy) = path_bounds(data, both)
    fx = enclose(ob.x, both.lo, both.hi, derivative=True)
    fy = enclose(ob.y, both.lo, both.hi, derivative=True)
    assert fx.dlo is not None and fx.dhi is not None and fy.dlo is not None and fy.dhi is not None
    box, at_mid = slice(0, m), slice(m, 2 * m)
    gx = sub(qx[0][box], qx[1][box], fx.lo[box], fx.hi[box])[:2]
    gy = sub(qy[0][box], qy[1][box], fy.lo[box], fy.hi[box])[:2]
    f_nat = add(*sq(*gx)[:2], *sq(*gy)[:2])[:2]
    gcx = sub(qx[0][at_mid], qx[1][at_mid], fx.lo[at_mid], fx.hi[at_mid])[:2]
    gcy = sub(qy[0][at_mid], qy[1][at_mid], fy.lo[at_mid], fy.hi[at_mid])[:2]
    fc = add(*sq(*gcx)[:2], *sq(*gcy)[:2])[:2]
    dgx = sub(dqx[0][box], dqx[1][box], fx.dlo[box], fx.dhi[box])[:2]
    dgy = sub(dqy[0][box], dqy[1][box], fy.dlo[box], fy.dhi[box])[:2]
    half_df = add(*mul(*gx, *dgx)[:2], *mul(*gy, *dgy)[:2])[:2]
    ones = np.full(m, a)
    r_box = add(ones, ones, w.lower(boxes.lo, boxes.hi), w.upper(boxes.lo, boxes.hi))[:2]
    r_mid = add(ones, ones, w.lower(mid, mid), w.upper(mid, mid))[:2]
    dr = w.slope_bounds(boxes.lo, boxes.hi)
    half_dg = sub(*half_df, *mul(*r_box, *dr)[:2])[:2]
    gc = sub(*fc, *sq(*r_mid)[:2])[:2]
    offset = (sub(boxes.lo, boxes.lo, mid, mid)[0], sub(boxes.hi, boxes.hi, mid, mid)[1])
    change = mul(*half_dg, *offset)[:2]
    g_mv = add(gc[0], gc[1], 2.0 * change[0], 2.0 * change[1])[0]
    g_nat = sub(*f_nat, *sq(*r_box)[:2])[0]
    smooth = ~(fx.jump[box] | fy.jump[box] | fx.undefined[box] | fy.undefined[box])
    smooth &= np.isfinite(g_mv)
    g_lo = np.where(smooth, np.maximum(g_nat, g_mv), g_nat)
    d = sqrt(*f_nat)[:2]
    den = add(d[0], d[1], *r_box)[:2]
    with np.errstate(invalid="ignore", over="ignore"):
        m_g = div(g_lo, g_lo, *den)[0]
    m_nat = sub(d[0], d[0], r_box[1], r_box[1])[0]
    lb = np.maximum(
        np.where(np.isnan(m_g), -np.inf, m_g), np.where(np.isnan(m_nat), -np.inf, m_nat)
    )
    with np.errstate(invalid="ignore", over="ignore"):
        d_mid = np.hypot(0.5 * (gcx[0] + gcx[1]), 0.5 * (gcy[0] + gcy[1]))
    m_mid = d_mid - (a + w.at(mid))
    return lb, np.where(np.isfinite(m_mid), m_mid, np.inf), mid


def _polish(
    path: PiecewisePolynomial, ob: MovingCentre, w: WideningBound, at: float, width: float
) -> tuple[float, float]:
    """The smallest margin about ``at``, sampled densely in [at - width, at + width]."""
    lo, hi = max(path.t0, at - width), min(path.tf, at + width)
    best, best_t = math.inf, at
    if not hi > lo:
        return best, best_t
    for _ in range(8):
        t = np.linspace(lo, hi, 129)
        p, o = path(t), ob.position(t)
        m = np.hypot(p[0] - o[0], p[1] - o[1]) - w.at(t)
        m = np.where(np.isfinite(m), m, np.inf)
        i = int(np.argmin(m))
        if float(m[i]) < best:
            best, best_t = float(m[i]), float(t[i])
        lo, hi = float(t[max(i - 1, 0)]), float(t[min(i + 1, t.size - 1)])
        if not hi - lo > 1e-10 * max(1.0, abs(best_t)):
            break
    return best, best_t


def check_widening_clearance(
    states: PiecewisePolynomial, ob: MovingCentre, w: WideningBound, time_limit: float = math.inf
) -> ClearanceReport:
    """Rigorous continuous-time bound of d(t) - (a + w(t)) for the plan's path (rows 0, 1 of
    ``states``) and the obstacle ``ob`` (radius a = ``ob.clearance``); see the module."""
    a = ob.clearance
    path = states.component(slice(0, 2))
    nan = math.nan
    if not np.all(np.isfinite(path.coeffs)):
        return ClearanceReport(ob.name, a, nan, nan, nan, False, 0, False)
    scale = a + float(np.max(w.upper(np.array([path.t0]), np.array([path.tf]))))
    threshold = -CLEARANCE_RTOL * a  # so lower_bound >= required (1 - CLEARANCE_RTOL)
    data = PathData.of(path)
    search = branch_and_bound(
        lambda boxes: _margin_bounds(data, ob, w, boxes), path.breaks, Rule(threshold, scale),
        time_limit,
    )  # fmt: skip
    best, best_t = search.best, search.at
    if math.isfinite(best):
        polished, at = _polish(path, ob, w, best_t, search.width)
        if polished < best:
            best, best_t = polished, at
    margin = search.lower(best)
    dips = search.dips(threshold)
    evaluations, proven = search.evaluations, search.proven
    required = a + float(w.at(np.array([best_t]))[0]) if math.isfinite(best_t) else a
    satisfied = bool(margin >= threshold)
    return ClearanceReport(
        name=ob.name,
        required=required,
        min_distance=best + required,
        at_time=best_t,
        lower_bound=max(0.0, required + margin),
        satisfied=satisfied,
        samples=evaluations,
        proven=proven or satisfied,
        dips=() if satisfied else dips,
        boxes=box_margins(search, 0.0),  # its bounds are margins d - r already
    )
