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
* Boxes and midpoints are enclosed together, in one vectorised pass per round over all live
  boxes (the path by :mod:`solvers.certify.paths`). The midpoint's distance (the centre of
  its few-ulps enclosure) is a value d takes, to rounding; the smallest, polished, is
  ``min_distance``. The search itself (settling, splitting, the work budget) is the proof
  engine's, :func:`solvers.certify.bounds.branch_and_bound`: this module is its bound.

``lower_bound`` is the smallest bound of all final boxes, so d(t) >= lower_bound for every t in
[0, T] whatever the budget; ``satisfied`` means lower_bound >= a (1 - CLEARANCE_RTOL): proven.
When the budget ran out first (``proven`` false), the bound is valid but may be loose, and the
report says so instead of certifying.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from solvers.certify.bounds import BoxMargins, Rule, box_margins, branch_and_bound
from solvers.certify.paths import Boxes, PathData, path_bounds
from solvers.interpolant import PiecewisePolynomial
from solvers.motion import Motion
from solvers.motion.enclosure import enclose
from solvers.motion.intervals import add, mul, sq, sub

FloatArray = NDArray[np.float64]

#: relative tolerance of the clearance test: satisfied means d >= a (1 - CLEARANCE_RTOL).
CLEARANCE_RTOL = 1e-6


class MovingCentre(Protocol):
    """A keep-out circle of radius ``clearance`` (m) about a moving centre (x(t), y(t)) (m):
    what this bound, the swept keep-outs and the indirect method's barrier work on."""

    @property
    def name(self) -> str: ...

    @property
    def clearance(self) -> float: ...

    @property
    def x(self) -> Motion: ...

    @property
    def y(self) -> Motion: ...

    def position(self, t: FloatArray, order: int = 0) -> FloatArray:
        """Centre (or its derivative of the given order) at times t (n,): shape (2, n)."""
        ...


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
    boxes : the final boxes of the proof, (lo (k,), hi (k,) s, margin (k,) m): on each, the
        distance less the required distance is at least its margin, rounding included (what
        a remainder of the plan re-uses: :class:`solvers.replan.StoredProof`); None when no
        search ran.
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
    boxes: BoxMargins | None = field(default=None, compare=False, repr=False)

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


def _distance_bounds(
    data: PathData, ob: MovingCentre, boxes: Boxes
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per box: a rigorous lower bound of d, the distance at the midpoint, the midpoint.

    The boxes and their midpoints (degenerate boxes) are enclosed in one pass: the path's
    pieces by interval Horner and each coordinate law by one :func:`enclose` call. The
    midpoint's distance is the centre of its (a few ulps wide) enclosure: a value d takes at
    the midpoint to rounding, only used to settle boxes and report ``min_distance``.
    """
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
    natural = add(*sq(*gx)[:2], *sq(*gy)[:2])[0]
    # mean-value form about the midpoint: f(c) + f'([t]) * ([t] - c), f' = 2 (g . g')
    gcx = sub(qx[0][at_mid], qx[1][at_mid], fx.lo[at_mid], fx.hi[at_mid])[:2]
    gcy = sub(qy[0][at_mid], qy[1][at_mid], fy.lo[at_mid], fy.hi[at_mid])[:2]
    fc = add(*sq(*gcx)[:2], *sq(*gcy)[:2])[:2]
    dgx = sub(dqx[0][box], dqx[1][box], fx.dlo[box], fx.dhi[box])[:2]
    dgy = sub(dqy[0][box], dqy[1][box], fy.dlo[box], fy.dhi[box])[:2]
    slope = add(*mul(*gx, *dgx)[:2], *mul(*gy, *dgy)[:2])[:2]
    offset = (sub(boxes.lo, boxes.lo, mid, mid)[0], sub(boxes.hi, boxes.hi, mid, mid)[1])
    change = mul(*slope, *offset)[:2]
    centred = add(fc[0], fc[1], 2.0 * change[0], 2.0 * change[1])[0]
    smooth = ~(fx.jump[box] | fy.jump[box] | fx.undefined[box] | fy.undefined[box])
    smooth &= np.isfinite(centred)
    f_lo = np.where(smooth, np.maximum(natural, centred), natural)
    f_lo = np.where(np.isnan(f_lo), -np.inf, f_lo)
    d_lo = np.where(f_lo > 0, np.nextafter(np.sqrt(np.maximum(f_lo, 0.0)), -np.inf), 0.0)
    d_lo = np.maximum(d_lo, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        d_mid = np.hypot(0.5 * (gcx[0] + gcx[1]), 0.5 * (gcy[0] + gcy[1]))
    return d_lo, np.where(np.isfinite(d_mid), d_mid, np.inf), mid


def _polish(
    path: PiecewisePolynomial, ob: MovingCentre, best: float, at: float, width: float
) -> tuple[float, float]:
    """The smallest distance found, refined about it: the window [at - width, at + width]
    sampled at _POLISH_POINTS times, narrowed about the smallest sample, up to _POLISH_ROUNDS
    times (one vectorised evaluation each), until it is _POLISH_WIDTH wide."""
    lo, hi = max(path.t0, at - width), min(path.tf, at + width)
    if not hi > lo:
        return best, at
    with np.errstate(invalid="ignore", over="ignore"):
        for _ in range(_POLISH_ROUNDS):
            t = np.linspace(lo, hi, _POLISH_POINTS)
            p, o = path(t), ob.position(t)
            d = np.hypot(p[0] - o[0], p[1] - o[1])
            d = np.where(np.isfinite(d), d, np.inf)
            i = int(np.argmin(d))
            if float(d[i]) < best:
                best, at = float(d[i]), float(t[i])
            lo, hi = float(t[max(i - 1, 0)]), float(t[min(i + 1, t.size - 1)])
            if not hi - lo > _POLISH_WIDTH * max(1.0, abs(at)):
                break
    return best, at


#: the polish's samples per round and most rounds (the window shrinks 64-fold a round), and
#: the window (relative to max(1, |t|)) at which it stops.
_POLISH_POINTS = 129
_POLISH_ROUNDS = 8
_POLISH_WIDTH = 1e-10


def check_clearance(
    states: PiecewisePolynomial, ob: MovingCentre, time_limit: float = math.inf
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
    data = PathData.of(path)
    rule = Rule(threshold, a)
    search = branch_and_bound(
        lambda boxes: _distance_bounds(data, ob, boxes), path.breaks, rule, time_limit
    )
    best, best_t = search.best, search.at
    if math.isfinite(best):
        best, best_t = _polish(path, ob, best, best_t, search.width)
    lower = search.lower(best)
    satisfied = bool(lower >= threshold)
    proven = search.proven
    evaluations = search.evaluations
    dips = search.dips(threshold)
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
        boxes=box_margins(search, a),
    )
