"""Actuator limits on the control interpolant, proven piece by piece.

Each piece of a :class:`~solvers.interpolant.PiecewisePolynomial` is a polynomial
p(s) = sum_j a_j s^j on s in [0, 1]. In Bernstein form p(s) = sum_k b_k C(n, k) s^k (1 - s)^(n - k)
with b_k = sum_{j <= k} C(k, j) / C(n, j) a_j, and by the convex-hull property
min_k b_k <= p(s) <= max_k b_k; the end coefficients are the end values. Every operation is done
in interval arithmetic with outward rounding (one ulp down and up with ``np.nextafter`` after each
rounded operation, which encloses the exact result under IEEE round-to-nearest), so the bound
holds for the exact polynomial of the stored coefficients, rounding included.

Where the hull bound of a piece is above the limit, the piece is halved by de Casteljau's
algorithm (in the same interval arithmetic) and only the halves that may hold its peak are kept:
a branch and bound whose upper bound (the largest hull bound) and lower bound (the largest
value at a sub-piece's end, a value the polynomial takes) close quadratically in the width.

* :func:`peak_bounds`: an upper and a lower bound of max |p| per piece.
* :func:`check_limits`: every bounded input of a plan's controls against its limit.
* :func:`fit_within`: cubic Hermite pieces (the indirect method's controls, whose node values
  are within the limits) with their end slopes scaled down where the piece would overshoot.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np
from numpy.typing import NDArray

from solvers.interpolant import PiecewisePolynomial
from solvers.motion.intervals import down, up

FloatArray = NDArray[np.float64]

#: A limit holds when max |u| <= b (1 + LIMIT_RTOL) is proven.
LIMIT_RTOL = 1e-6
#: The branch and bound brackets an exceeding peak to within this fraction of the limit.
PEAK_RTOL = 1e-9
#: :func:`fit_within` proves its pieces within b (1 + FIT_RTOL) (a few ulps above b are the
#: rounding of a piece that touches the limit).
FIT_RTOL = 1e-12
_MAX_LEVELS = 60
_MAX_BOXES = 200_000
INPUT_NAMES = ("X", "Y", "Z")
INPUT_UNITS = ("N", "N", "N m")


@dataclass(frozen=True)
class LimitReport:
    """One bounded input against its limit over the whole interpolant.

    Attributes
    ----------
    name, unit : "X", "Y" or "Z" and "N" or "N m".
    limit : b, the bound on |u| (N or N m).
    excess : a proven upper bound of max_t |u(t)| - b (N or N m); 0 when max |u| <= b (1 +
        LIMIT_RTOL) is proven.
    at_time : where the largest |u| found is (s); the start of the horizon when within.
    satisfied : excess == 0.
    proven : ``satisfied`` or an exceeding value was found (False only when the branch and
        bound ran out of levels before it could decide).
    """

    name: str
    unit: str
    limit: float
    excess: float
    at_time: float
    satisfied: bool
    proven: bool


def _scale(lo: FloatArray, hi: FloatArray, num: int, den: int) -> tuple[FloatArray, FloatArray]:
    """[lo, hi] * num / den for positive integers, outward rounded."""
    if num != 1:
        lo, hi = down(lo * num), up(hi * num)
    if den != 1:
        lo, hi = down(lo / den), up(hi / den)
    return lo, hi


def bernstein(coeffs: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Enclosures of the Bernstein coefficients of monomial pieces on [0, 1].

    Parameters
    ----------
    coeffs : shape (M, n + 1), monomial coefficients in s, lowest power first.

    Returns
    -------
    lo, hi : shape (M, n + 1), lo <= b_k <= hi for the exact Bernstein coefficients b_k.
    """
    a = np.asarray(coeffs, dtype=float)
    n = a.shape[1] - 1
    lo = np.empty_like(a)
    hi = np.empty_like(a)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n + 1):
            s_lo, s_hi = a[:, 0].copy(), a[:, 0].copy()
            for j in range(1, k + 1):
                # C(k, j) / C(n, j), reduced to a fraction of integers
                num, den = comb(k, j), comb(n, j)
                t_lo, t_hi = _scale(a[:, j], a[:, j], num, den)
                s_lo, s_hi = down(s_lo + t_lo), up(s_hi + t_hi)
            lo[:, k], hi[:, k] = s_lo, s_hi
    return lo, hi


def _halve(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """De Casteljau at s = 1/2 on enclosures (M, n + 1): the left and right halves' enclosures."""
    n = lo.shape[1] - 1
    rows_lo, rows_hi = [lo], [hi]
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(n):
            p_lo, p_hi = rows_lo[-1], rows_hi[-1]
            rows_lo.append(down(down(p_lo[:, :-1] + p_lo[:, 1:]) / 2))
            rows_hi.append(up(up(p_hi[:, :-1] + p_hi[:, 1:]) / 2))
    left_lo = np.stack([r[:, 0] for r in rows_lo], axis=1)
    left_hi = np.stack([r[:, 0] for r in rows_hi], axis=1)
    right_lo = np.stack([r[:, -1] for r in reversed(rows_lo)], axis=1)
    right_hi = np.stack([r[:, -1] for r in reversed(rows_hi)], axis=1)
    return left_lo, left_hi, right_lo, right_hi


def _abs_upper(lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Upper bound of |p| from Bernstein enclosures (M, n + 1): shape (M,), NaN -> inf."""
    ub = np.max(np.maximum(np.abs(lo), np.abs(hi)), axis=1)
    return np.where(np.isnan(ub), np.inf, ub)


def _abs_lower(lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Lower bound of |value| for value enclosures lo <= v <= hi, elementwise (0 if NaN)."""
    low = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return np.where(np.isnan(low), 0.0, low)


def peak_bounds(
    coeffs: FloatArray, within: FloatArray | float, atol: FloatArray | float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bounds of max over s in [0, 1] of |p(s)| per piece, proven with rounding included.

    Parameters
    ----------
    coeffs : shape (M, n + 1), monomial coefficients in s of M pieces, lowest power first.
    within : scalar or shape (M,): a piece whose upper bound is at most this is not refined
        further (0: refine every piece until ``atol``).
    atol : scalar or shape (M,): refinement stops when upper - lower <= atol.

    Returns
    -------
    upper : shape (M,), max |p| <= upper (inf for non-finite coefficients).
    lower : shape (M,), |p(s_low)| >= lower at a point s_low (a value the piece takes).
    s_low : shape (M,), that point in [0, 1].
    """
    a = np.asarray(coeffs, dtype=float)
    m = a.shape[0]
    within_k = np.broadcast_to(np.asarray(within, dtype=float), (m,))
    atol_k = np.broadcast_to(np.asarray(atol, dtype=float), (m,))
    lo, hi = bernstein(a)
    piece = np.arange(m)
    left = np.zeros(m)
    width = 1.0
    lower = np.zeros(m)
    s_low = np.zeros(m)
    upper = np.full(m, np.inf)
    for level in range(_MAX_LEVELS + 1):
        ub = _abs_upper(lo, hi)
        # values the piece takes: at both ends of each box; keep the largest per piece
        vals = np.concatenate([_abs_lower(lo[:, 0], hi[:, 0]), _abs_lower(lo[:, -1], hi[:, -1])])
        pcs = np.concatenate([piece, piece])
        where = np.concatenate([left, left + width])
        order = np.lexsort((-vals, pcs))
        heads = order[np.r_[True, pcs[order][1:] != pcs[order][:-1]]]
        better = vals[heads] > lower[pcs[heads]]
        lower[pcs[heads[better]]] = vals[heads[better]]
        s_low[pcs[heads[better]]] = where[heads[better]]
        # a box can hold its piece's peak only if its bound is above the piece's lower bound
        box_max = np.full(m, -np.inf)
        np.maximum.at(box_max, piece, ub)
        live = np.unique(piece)
        upper[live] = np.minimum(upper[live], np.maximum(box_max[live], lower[live]))
        done = (upper <= within_k) | (upper - lower <= atol_k)
        keep = (ub > lower[piece]) & ~done[piece]
        if not np.any(keep) or level == _MAX_LEVELS or 2 * np.count_nonzero(keep) > _MAX_BOXES:
            break
        lo, hi, piece, left = lo[keep], hi[keep], piece[keep], left[keep]
        l_lo, l_hi, r_lo, r_hi = _halve(lo, hi)
        width /= 2
        lo, hi = np.concatenate([l_lo, r_lo]), np.concatenate([l_hi, r_hi])
        piece = np.concatenate([piece, piece])
        left = np.concatenate([left, left + width])
    return upper, lower, s_low


def check_limits(controls: PiecewisePolynomial, limits: FloatArray) -> list[LimitReport]:
    """Every bounded input of ``controls`` against its limit, over the whole interpolant.

    Parameters
    ----------
    controls : dim 3 (X, Y, Z), any degree.
    limits : shape (3,), b_i > 0, inf where unbounded.

    Returns
    -------
    One report per bounded input, in the order X, Y, Z.
    """
    breaks = controls.breaks
    h = np.diff(breaks)
    out: list[LimitReport] = []
    for i, b in enumerate(np.asarray(limits, dtype=float)):
        if not np.isfinite(b):
            continue
        upper, lower, s_low = peak_bounds(
            controls.coeffs[:, i, :], b * (1 + LIMIT_RTOL), PEAK_RTOL * b
        )
        worst = int(np.argmax(upper))
        satisfied = bool(upper[worst] <= b * (1 + LIMIT_RTOL))
        k = int(np.argmax(lower))
        at = float(breaks[k] + h[k] * s_low[k]) if not satisfied else float(breaks[0])
        out.append(
            LimitReport(
                name=INPUT_NAMES[i],
                unit=INPUT_UNITS[i],
                limit=float(b),
                excess=0.0 if satisfied else float(upper[worst] - b),
                at_time=at,
                satisfied=satisfied,
                proven=satisfied or bool(lower[k] > b * (1 + LIMIT_RTOL)),
            )
        )
    return out


def limit_problems(reports: list[LimitReport]) -> list[str]:
    """What the reports say against an ``optimal`` status, one sentence per failed input."""
    problems = []
    for r in reports:
        if r.satisfied:
            continue
        if not np.isfinite(r.excess):
            problems.append(f"control {r.name} is not finite (limit {r.limit:g} {r.unit})")
        elif r.proven:
            problems.append(
                f"control {r.name} exceeds its limit {r.limit:g} {r.unit} by up to "
                f"{r.excess:.4g} {r.unit} ({100 * r.excess / r.limit:.3g} %) "
                f"near t = {r.at_time:.4g} s"
            )
        else:
            problems.append(
                f"control {r.name} could not be proven within its limit {r.limit:g} {r.unit} "
                f"(bound {r.limit + r.excess:.6g} {r.unit} near t = {r.at_time:.4g} s)"
            )
    return problems


def relative_excess(reports: list[LimitReport]) -> float:
    """Largest excess as a fraction of its limit, 0 when every limit holds."""
    return max((r.excess / r.limit for r in reports), default=0.0)


def fit_within(controls: PiecewisePolynomial, limits: FloatArray) -> PiecewisePolynomial:
    """Pieces of degree <= 3 that may exceed a limit, pulled toward the zero-slope cubic through
    the same end values, H(s) = y0 + (y1 - y0)(3 s^2 - 2 s^3), which stays between them.

    For cubic Hermite pieces this scales both end slopes by one factor alpha in [0, 1]: the piece
    becomes H + alpha (p - H), with the largest alpha (bisection, 30 steps) for which
    :func:`peak_bounds` proves max |.| <= b (1 + FIT_RTOL). |H + alpha (p - H)| is convex in
    alpha, so the admissible alphas are an interval [0, alpha*]. The end values (and so
    continuity) are kept; a piece whose end values are themselves beyond the limit is left as it
    is (the check reports it).

    Parameters
    ----------
    controls : any dim, degree <= 3.
    limits : shape (dim,), b_i > 0, inf where unbounded.

    Returns
    -------
    The fitted piecewise polynomial, degree 3 (``controls`` itself when nothing exceeds).
    """
    if controls.degree > 3:
        raise ValueError(f"controls: expected pieces of degree <= 3, got {controls.degree}")
    c = np.zeros((*controls.coeffs.shape[:2], 4))
    c[:, :, : controls.degree + 1] = controls.coeffs
    changed = False
    for i, b in enumerate(np.asarray(limits, dtype=float)):
        if not np.isfinite(b):
            continue
        target = b * (1 + FIT_RTOL)
        upper, _, _ = peak_bounds(c[:, i, :], target, PEAK_RTOL * b)
        over = np.flatnonzero(upper > target)
        if over.size == 0:
            continue
        p = c[over, i, :]
        y0, y1 = p[:, 0], np.sum(p, axis=1)
        smooth = np.stack([y0, np.zeros_like(y0), 3 * (y1 - y0), -2 * (y1 - y0)], axis=1)
        ok = peak_bounds(smooth, target, PEAK_RTOL * b)[0] <= target
        a_lo, a_hi = np.zeros(over.size), np.ones(over.size)
        for _ in range(30):
            mid = (a_lo + a_hi) / 2
            fits = peak_bounds(smooth + mid[:, None] * (p - smooth), target, PEAK_RTOL * b)[0]
            a_lo, a_hi = np.where(fits <= target, mid, a_lo), np.where(fits <= target, a_hi, mid)
        fitted = smooth + a_lo[:, None] * (p - smooth)
        c[over[ok], i, :] = fitted[ok]
        changed = changed or bool(np.any(ok))
    return PiecewisePolynomial(controls.breaks, c) if changed else controls
