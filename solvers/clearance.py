"""A rigorous lower bound of the distance between a planned path and a moving obstacle.

The distance d(t) = |p(t) - o(t)| between the plan's own interpolant p (a polynomial on every
mesh interval) and an obstacle's centre o (its motion law) is bounded below on [0, T] by a
branch and bound over time:

* Every box [t_lo, t_hi] lies in one mesh interval. p is enclosed by interval Horner evaluation
  of its polynomial in s = (t - t_k) / h_k, and o by the law's interval enclosure
  (:mod:`solvers.motion.enclosure`), all with outward rounding.
* Two lower bounds of f = d^2 are taken and the larger kept: the natural one,
  mig(px - ox)^2 + mig(py - oy)^2, and the mean-value form f(c) + f'([t]) ([t] - c) about the
  box's midpoint c (quadratically tight on small boxes; skipped where the law may jump or its
  derivative is unbounded).
* The midpoint's distance is a value d actually takes; the smallest is ``min_distance``. A box
  whose bound is within a small gap of it (or above it) is settled; the others are split in
  four, until every box is settled or the work budget is spent.

``lower_bound`` is the smallest bound of all final boxes, so d(t) >= lower_bound for every t in
[0, T] whatever the budget; ``satisfied`` means lower_bound >= a (1 - CLEARANCE_RTOL): proven.
When the budget ran out first (``proven`` false), the bound is valid but may be loose, and the
report says so instead of certifying.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from solvers.interpolant import PiecewisePolynomial
from solvers.motion.enclosure import enclose
from solvers.motion.intervals import add, div, mul, sq, sub
from solvers.problem import Obstacle

FloatArray = NDArray[np.float64]
_Pair = tuple[FloatArray, FloatArray]

#: relative tolerance of the clearance test: satisfied means d >= a (1 - CLEARANCE_RTOL).
CLEARANCE_RTOL = 1e-6
#: settle a box once its bound is within this fraction of the clearance of the smallest
#: distance found (or within 1e-5 of the distance between that and the threshold, if larger).
GAP_RTOL = 1e-7
#: most live boxes in one round, and box evaluations in all, of one check: the work budget
#: (deterministic: the same plan gets the same verdict on any machine, under any load).
MAX_BOXES = 400_000
MAX_EVALUATIONS = 6_000_000
_SPLIT = 4


@dataclass(frozen=True)
class ClearanceReport:
    """Minimum distance to one obstacle over continuous time.

    Attributes
    ----------
    name, required : the obstacle and its clearance a (m).
    min_distance : the smallest distance found (m), a value d(t) takes at ``at_time``.
    at_time : when (s).
    lower_bound : d(t) >= lower_bound for every t in [0, T] (m), rounding included.
    satisfied : lower_bound >= a (1 - CLEARANCE_RTOL): the clearance is proven.
    samples : boxes evaluated.
    proven : the branch and bound finished within its budget (lower_bound is then within a
        small gap of min_distance); when false the bound is valid but may be loose.
    dips : merged time windows (s) of the final boxes whose bound is below the threshold:
        where the clearance is violated or could not be proven (empty when satisfied).
    """

    name: str
    required: float
    min_distance: float
    at_time: float
    lower_bound: float
    satisfied: bool
    samples: int
    proven: bool = True
    dips: tuple[tuple[float, float], ...] = ()

    @property
    def shortfall(self) -> float:
        """How far the distance reached falls short of the clearance (m, > 0 when it does)."""
        return self.required - self.min_distance

    def failure(self) -> str | None:
        """What is wrong, in true figures (None when the clearance is proven)."""
        if self.satisfied:
            return None
        if not math.isfinite(self.min_distance):
            return f"obstacle {self.name!r}: the path is not finite, no distance can be bounded"
        if self.min_distance < self.required * (1 - CLEARANCE_RTOL):
            return (
                f"obstacle {self.name!r}: the distance reaches {self.min_distance:.6g} m at "
                f"t = {self.at_time:.6g} s, {self.shortfall:.3g} m short of the clearance "
                f"{self.required:g} m"
            )
        where = ", ".join(f"{a:.6g}-{b:.6g} s" for a, b in self.dips[:3])
        budget = "" if self.proven else " within the verification budget"
        return (
            f"obstacle {self.name!r}: the clearance {self.required:g} m could not be "
            f"proven{budget}: the distance found is {self.min_distance:.6g} m (t = "
            f"{self.at_time:.6g} s) but the proven lower bound is {self.lower_bound:.6g} m"
            + (f" (unresolved near {where})" if where else "")
        )


@dataclass
class _Boxes:
    lo: FloatArray
    hi: FloatArray
    piece: NDArray[np.intp]

    def split(self, parts: int) -> _Boxes:
        frac = np.arange(parts + 1) / parts
        edges = self.lo[:, None] + (self.hi - self.lo)[:, None] * frac[None, :]
        edges[:, -1] = self.hi
        return _Boxes(edges[:, :-1].ravel(), edges[:, 1:].ravel(), np.repeat(self.piece, parts))


def _horner(lo_c: FloatArray, hi_c: FloatArray, s: _Pair) -> _Pair:
    """Interval Horner: coefficient bounds shape (m, deg + 1), lowest power first; s bounds
    shape (m,)."""
    lo, hi = lo_c[:, -1].copy(), hi_c[:, -1].copy()
    for j in range(lo_c.shape[1] - 2, -1, -1):
        lo, hi, _, _ = mul(lo, hi, *s)
        lo, hi, _, _ = add(lo, hi, lo_c[:, j], hi_c[:, j])
    return lo, hi


def _path_bounds(
    path: PiecewisePolynomial, boxes: _Boxes, derivative: bool
) -> tuple[list[_Pair], list[_Pair]]:
    """Bounds of each position component over the boxes, and of its time derivative (all
    components in one vectorised pass)."""
    k = boxes.piece
    t0 = path.breaks[k]
    h = path.breaks[k + 1] - t0
    s_lo, _, _, _ = div(*sub(boxes.lo, boxes.lo, t0, t0)[:2], h, h)
    _, s_hi, _, _ = div(*sub(boxes.hi, boxes.hi, t0, t0)[:2], h, h)
    dim, m = path.dim, k.size
    s = (np.tile(s_lo, dim), np.tile(s_hi, dim))
    c = path.coeffs[k].transpose(1, 0, 2).reshape(dim * m, -1)  # component-major rows
    lo, hi = _horner(c, c, s)
    values = [(lo[i * m : (i + 1) * m], hi[i * m : (i + 1) * m]) for i in range(dim)]
    slopes: list[_Pair] = []
    if derivative and path.degree >= 1:
        powers = np.arange(1, path.degree + 1, dtype=float)
        dc = c[:, 1:] * powers  # j c_j: exact for j = 1, 2; one ulp outward otherwise
        lo_c = np.where(powers > 2, np.nextafter(dc, -np.inf), dc)
        hi_c = np.where(powers > 2, np.nextafter(dc, np.inf), dc)
        hh = np.tile(h, dim)
        lo_d, hi_d, _, _ = div(*_horner(lo_c, hi_c, s), hh, hh)
        slopes = [(lo_d[i * m : (i + 1) * m], hi_d[i * m : (i + 1) * m]) for i in range(dim)]
    return values, slopes


def _distance_bounds(
    path: PiecewisePolynomial, ob: Obstacle, boxes: _Boxes
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per box: a rigorous lower bound of d, the distance at the midpoint, the midpoint."""
    mid = 0.5 * (boxes.lo + boxes.hi)
    # the box's bounds with slopes, and the midpoint's (a degenerate box)
    (px, py), (dpx, dpy) = _path_bounds(path, boxes, derivative=True)
    ex = enclose(ob.x, boxes.lo, boxes.hi, derivative=True)
    ey = enclose(ob.y, boxes.lo, boxes.hi, derivative=True)
    point = _Boxes(mid, mid, boxes.piece)
    (cx, cy), _ = _path_bounds(path, point, derivative=False)
    ecx = enclose(ob.x, mid, mid)
    ecy = enclose(ob.y, mid, mid)
    gx = sub(*px, ex.lo, ex.hi)[:2]
    gy = sub(*py, ey.lo, ey.hi)[:2]
    natural = add(*sq(*gx)[:2], *sq(*gy)[:2])[0]
    # mean-value form about the midpoint: f(c) + f'([t]) * ([t] - c), f' = 2 (g . g')
    gcx = sub(*cx, ecx.lo, ecx.hi)[:2]
    gcy = sub(*cy, ecy.lo, ecy.hi)[:2]
    fc = add(*sq(*gcx)[:2], *sq(*gcy)[:2])[:2]
    assert ex.dlo is not None and ex.dhi is not None and ey.dlo is not None and ey.dhi is not None
    dgx = sub(*dpx, ex.dlo, ex.dhi)[:2]
    dgy = sub(*dpy, ey.dlo, ey.dhi)[:2]
    slope = add(*mul(*gx, *dgx)[:2], *mul(*gy, *dgy)[:2])[:2]
    offset = (sub(boxes.lo, boxes.lo, mid, mid)[0], sub(boxes.hi, boxes.hi, mid, mid)[1])
    change = mul(*slope, *offset)[:2]
    centred = add(fc[0], fc[1], 2.0 * change[0], 2.0 * change[1])[0]
    smooth = ~(ex.jump | ey.jump | ex.undefined | ey.undefined)
    smooth &= np.isfinite(centred)
    f_lo = np.where(smooth, np.maximum(natural, centred), natural)
    f_lo = np.where(np.isnan(f_lo), -np.inf, f_lo)
    d_lo = np.where(f_lo > 0, np.nextafter(np.sqrt(np.maximum(f_lo, 0.0)), -np.inf), 0.0)
    d_lo = np.maximum(d_lo, 0.0)
    p_mid = path(mid)
    o_mid = ob.position(mid)
    d_mid = np.hypot(p_mid[0] - o_mid[0], p_mid[1] - o_mid[1])
    return d_lo, np.where(np.isfinite(d_mid), d_mid, np.inf), mid


def _polish(
    path: PiecewisePolynomial, ob: Obstacle, best: float, at: float, width: float
) -> tuple[float, float]:
    """The smallest distance found, refined by a bounded scalar minimisation about it."""
    lo, hi = max(path.t0, at - width), min(path.tf, at + width)
    if not hi > lo:
        return best, at

    def distance(t: float) -> float:
        tt = np.array([t])
        p, o = path(tt), ob.position(tt)
        return float(np.hypot(p[0, 0] - o[0, 0], p[1, 0] - o[1, 0]))

    res = minimize_scalar(distance, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    if math.isfinite(float(res.fun)) and float(res.fun) < best:
        return float(res.fun), float(res.x)
    return best, at


def _merge(lo: FloatArray, hi: FloatArray) -> tuple[tuple[float, float], ...]:
    """The union of the intervals [lo_i, hi_i] as sorted, disjoint windows."""
    if lo.size == 0:
        return ()
    order = np.argsort(lo)
    out: list[list[float]] = []
    for a, b in zip(lo[order], hi[order], strict=True):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], float(b))
        else:
            out.append([float(a), float(b)])
    return tuple((a, b) for a, b in out)


def check_clearance(
    states: PiecewisePolynomial, ob: Obstacle, time_limit: float = math.inf
) -> ClearanceReport:
    """Rigorous continuous-time minimum distance between the planned path and one obstacle.

    Parameters
    ----------
    states : the plan's state interpolant (rows 0 and 1 are x and y, m).
    ob : the obstacle.
    time_limit : wall-time budget (s), besides the work budget; past either, the bound found
        so far is reported (valid, but ``proven`` false).
    """
    a = ob.clearance
    threshold = a * (1 - CLEARANCE_RTOL)
    path = states.component(slice(0, 2))
    nan = math.nan
    if not np.all(np.isfinite(path.coeffs)):
        return ClearanceReport(ob.name, a, nan, nan, nan, False, 0, False)
    deadline = time.perf_counter() + time_limit
    n = path.breaks.size - 1
    boxes = _Boxes(path.breaks[:-1].copy(), path.breaks[1:].copy(), np.arange(n))
    best, best_t, best_width = math.inf, nan, 0.0
    settled_lo: list[FloatArray] = []
    settled_hi: list[FloatArray] = []
    settled_lb: list[FloatArray] = []
    evaluations = 0
    proven = True
    while True:
        lb, d_mid, mid = _distance_bounds(path, ob, boxes)
        evaluations += lb.size
        i = int(np.argmin(d_mid))
        if d_mid[i] < best:
            best, best_t = float(d_mid[i]), float(mid[i])
            best_width = float(boxes.hi[i] - boxes.lo[i])
        gap = max(GAP_RTOL * a, 1e-5 * abs(best - threshold))
        tiny = (boxes.hi - boxes.lo) <= 4 * np.spacing(np.maximum(np.abs(boxes.hi), 1.0))
        done = (lb >= best - gap) | tiny
        settled_lo.append(boxes.lo[done])
        settled_hi.append(boxes.hi[done])
        settled_lb.append(lb[done])
        live = ~done
        if not np.any(live):
            break
        over = (
            np.count_nonzero(live) * _SPLIT > MAX_BOXES
            or evaluations > MAX_EVALUATIONS
            or time.perf_counter() > deadline
        )
        if over:
            proven = False
            settled_lo.append(boxes.lo[live])
            settled_hi.append(boxes.hi[live])
            settled_lb.append(lb[live])
            break
        boxes = _Boxes(boxes.lo[live], boxes.hi[live], boxes.piece[live]).split(_SPLIT)
    if math.isfinite(best):
        best, best_t = _polish(path, ob, best, best_t, best_width)
    all_lb = np.concatenate(settled_lb)
    lower = float(min(np.min(all_lb), best))
    low = all_lb < threshold
    dips = _merge(np.concatenate(settled_lo)[low], np.concatenate(settled_hi)[low])
    satisfied = bool(lower >= threshold)
    return ClearanceReport(
        name=ob.name,
        required=a,
        min_distance=best,
        at_time=best_t,
        lower_bound=max(0.0, lower),
        satisfied=satisfied,
        samples=evaluations,
        proven=proven or satisfied,
        dips=() if satisfied else dips,
    )
