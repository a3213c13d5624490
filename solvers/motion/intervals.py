"""Inf-sup interval arithmetic on numpy arrays, with outward rounding.

Every operation takes the bounds of its operands (arrays of one shape, one interval per
element) and returns ``(lo, hi, undefined, jump)``: bounds that contain the exact real result
for every choice of operands within theirs, and two optional flags (``undefined``: the
operation may be undefined or infinite there, its bounds are then [-inf, inf]; ``jump``: the
result may be discontinuous there). :mod:`solvers.motion.enclosure` runs a law's instruction
list with them; :mod:`solvers.certify.clearance` bounds the plan's polynomials with them.

Rounding
--------
* ``+ -``: IEEE 754 rounds them correctly, so one ulp outward is enough; a zero sum is exact
  and stays 0 (so ``sqrt(t - 5)`` at ``t = 5`` is defined).
* ``* /``, ``sqrt``: correctly rounded as well, one ulp outward (``np.nextafter``); a product or
  quotient with an exact zero operand is exact, one that underflowed to zero is not.
* ``exp log sin cos tan atan2`` and non-integer powers: libm's results are within a few ulps
  (glibc documents at most 1-2 ulps for these in double precision; the tests check numpy's
  against 50-digit mpmath values); each bound is moved outward by ``LIBM_ULPS`` ulps relative
  plus, for the trigonometric functions, ``1e-17 (1 + |x|)`` absolute for the range reduction.

Comparisons, ``sign`` and ``if_else_zero`` have their natural extensions: a comparison the
boxes cannot decide is [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Outward widening of libm results, in ulps (relative).
LIBM_ULPS = 8
_REL = LIBM_ULPS * 2.0**-52
_TRIG_ABS = 1e-17
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_INF = math.inf


# --------------------------------------------------------------------------- rounding helpers


def down(x: FloatArray) -> FloatArray:
    return np.nextafter(x, -_INF)


def up(x: FloatArray) -> FloatArray:
    return np.nextafter(x, _INF)


def sum_bounds(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds of the exact a + b: the rounded sum one ulp outward, except a
    zero sum, which is exact (with gradual underflow a + b rounds to 0 only if a = -b), so
    ``t - 5`` at ``t = 5`` stays exactly 0 for sqrt and log."""
    s = a + b
    exact = s == 0
    return np.where(exact, s, down(s)), np.where(exact, s, up(s))


def widen_libm(
    lo: FloatArray, hi: FloatArray, absolute: FloatArray | float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Move libm results outward by LIBM_ULPS ulps (relative) plus ``absolute``."""
    lo = down(lo - (np.abs(lo) * _REL + absolute))
    hi = up(hi + (np.abs(hi) * _REL + absolute))
    return lo, hi


# --------------------------------------------------------------------------- interval operations
# Each takes the operands' bounds (arrays of one shape) and returns (lo, hi, undefined, jump);
# the caller turns NaN bounds into [-inf, inf].

Result = tuple[FloatArray, FloatArray, BoolArray | None, BoolArray | None]


def add(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    # sum_bounds' lower bound of alo + blo and upper bound of ahi + bhi (only those computed)
    lo = alo + blo
    hi = ahi + bhi
    return np.where(lo == 0, lo, down(lo)), np.where(hi == 0, hi, up(hi)), None, None


def sub(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    return add(alo, ahi, -bhi, -blo)


def products(
    alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """min and max of the four endpoint products (0 * inf counts as 0), unrounded."""
    p = np.stack([alo * blo, alo * bhi, ahi * blo, ahi * bhi])
    p = np.where(np.isnan(p), 0.0, p)
    return p.min(axis=0), p.max(axis=0)


def underflowed(result: FloatArray, *factors: FloatArray) -> BoolArray:
    """Where a product or quotient of nonzero ``factors`` (the numerator for a quotient)
    rounded to zero: that zero is not exact (gradual underflow), so it must be rounded
    outward like any other result."""
    nonzero = np.ones(np.shape(result), dtype=bool)
    for f in factors:
        nonzero &= f != 0
    return (result == 0) & nonzero


def round_out(
    lo: FloatArray, hi: FloatArray, inexact_zero: BoolArray
) -> tuple[FloatArray, FloatArray]:
    """One ulp outward, except a zero that is exact (not ``inexact_zero``)."""
    lo = np.where((lo == 0) & ~inexact_zero, lo, down(lo))
    hi = np.where((hi == 0) & ~inexact_zero, hi, up(hi))
    return lo, hi


def mul(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    lo, hi = products(alo, ahi, blo, bhi)
    # a zero product with an exact zero factor is exact; one that underflowed is not
    under = (
        underflowed(alo * blo, alo, blo)
        | underflowed(alo * bhi, alo, bhi)
        | underflowed(ahi * blo, ahi, blo)
        | underflowed(ahi * bhi, ahi, bhi)
    )
    lo, hi = round_out(lo, hi, under)
    return lo, hi, None, None


def div(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    pole = (blo <= 0) & (bhi >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.stack([alo / blo, alo / bhi, ahi / blo, ahi / bhi])
    bad = np.isnan(q).any(axis=0)
    lo, hi = q.min(axis=0), q.max(axis=0)
    under = underflowed(q[0], alo) | underflowed(q[1], alo)
    under |= underflowed(q[2], ahi) | underflowed(q[3], ahi)
    lo, hi = round_out(lo, hi, under)
    lo = np.where(pole | bad, -_INF, lo)
    hi = np.where(pole | bad, _INF, hi)
    return lo, hi, pole, None


def inv(alo: FloatArray, ahi: FloatArray) -> Result:
    one = np.ones_like(alo)
    return div(one, one, alo, ahi)


def neg(alo: FloatArray, ahi: FloatArray) -> Result:
    return -ahi, -alo, None, None


def twice(alo: FloatArray, ahi: FloatArray) -> Result:
    return 2.0 * alo, 2.0 * ahi, None, None  # exact (or an overflow to inf, still a bound)


def magnitudes(alo: FloatArray, ahi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Smallest and largest |x| over [alo, ahi]."""
    straddles = (alo < 0) & (ahi > 0)
    mig = np.where(straddles, 0.0, np.minimum(np.abs(alo), np.abs(ahi)))
    return mig, np.maximum(np.abs(alo), np.abs(ahi))


def fabs(alo: FloatArray, ahi: FloatArray) -> Result:
    mig, mag = magnitudes(alo, ahi)
    return mig, mag, None, None


def sq(alo: FloatArray, ahi: FloatArray) -> Result:
    mig, mag = magnitudes(alo, ahi)
    lo = mig * mig
    return np.where(lo == 0, 0.0, down(lo)), up(mag * mag), None, None


def sqrt(alo: FloatArray, ahi: FloatArray) -> Result:
    bad = alo < 0
    lo = np.where(alo <= 0, 0.0, down(np.sqrt(np.maximum(alo, 0.0))))
    hi = up(np.sqrt(np.maximum(ahi, 0.0)))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi), bad, None


def exp(alo: FloatArray, ahi: FloatArray) -> Result:
    lo, hi = widen_libm(np.exp(alo), np.exp(ahi))
    return np.maximum(lo, 0.0), hi, None, None


def log(alo: FloatArray, ahi: FloatArray) -> Result:
    bad = alo <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        lo, hi = widen_libm(np.log(np.where(bad, 1.0, alo)), np.log(np.maximum(ahi, 1e-300)))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi), bad, None


def contains_point(alo: FloatArray, ahi: FloatArray, phase: float, period: float) -> BoolArray:
    """Whether [alo, ahi] may contain phase + k * period for an integer k (conservatively:
    points within a rounding slack of the box count)."""
    slack = 1e-14 * (1.0 + np.abs(alo) + np.abs(ahi))
    k = np.floor((ahi - phase) / period)
    hit = np.zeros(alo.shape, dtype=bool)
    for dk in (-1.0, 0.0, 1.0):
        c = phase + (k + dk) * period
        hit |= (c >= alo - slack) & (c <= ahi + slack)
    return hit


def sin_like(
    alo: FloatArray, ahi: FloatArray, fn: Callable[[FloatArray], FloatArray], peak: float
) -> Result:
    """sin or cos: ``peak`` is where fn has its maximum 1 (period 2 pi, minimum pi later)."""
    wide = ~np.isfinite(alo) | ~np.isfinite(ahi) | (ahi - alo >= _TWO_PI)
    a = np.where(wide, 0.0, alo)
    b = np.where(wide, 0.0, ahi)
    fa, fb = fn(a), fn(b)
    slack_a = _TRIG_ABS * (1.0 + np.abs(a))
    slack_b = _TRIG_ABS * (1.0 + np.abs(b))
    lo_a, hi_a = widen_libm(fa, fa, slack_a)
    lo_b, hi_b = widen_libm(fb, fb, slack_b)
    lo, hi = np.minimum(lo_a, lo_b), np.maximum(hi_a, hi_b)
    hi = np.where(contains_point(a, b, peak, _TWO_PI), 1.0, hi)
    lo = np.where(contains_point(a, b, peak + math.pi, _TWO_PI), -1.0, lo)
    lo = np.where(wide, -1.0, np.maximum(lo, -1.0))
    hi = np.where(wide, 1.0, np.minimum(hi, 1.0))
    return lo, hi, None, None


def sin(alo: FloatArray, ahi: FloatArray) -> Result:
    return sin_like(alo, ahi, np.sin, _HALF_PI)


def cos(alo: FloatArray, ahi: FloatArray) -> Result:
    return sin_like(alo, ahi, np.cos, 0.0)


def tan(alo: FloatArray, ahi: FloatArray) -> Result:
    wide = ~np.isfinite(alo) | ~np.isfinite(ahi) | (ahi - alo >= math.pi)
    a = np.where(wide, 0.0, alo)
    b = np.where(wide, 0.0, ahi)
    pole = wide | contains_point(a, b, _HALF_PI, math.pi)
    ta, tb = np.tan(a), np.tan(b)
    lo, _ = widen_libm(ta, ta, _TRIG_ABS * (1.0 + np.abs(a)))
    _, hi = widen_libm(tb, tb, _TRIG_ABS * (1.0 + np.abs(b)))
    return np.where(pole, -_INF, lo), np.where(pole, _INF, hi), pole, None


def atan2(ylo: FloatArray, yhi: FloatArray, xlo: FloatArray, xhi: FloatArray) -> Result:
    """atan2(y, x) over the box [ylo, yhi] x [xlo, xhi]."""
    y0 = (ylo <= 0) & (yhi >= 0)
    x0 = (xlo <= 0) & (xhi >= 0)
    origin = y0 & x0
    cut = y0 & (xlo < 0)  # the branch cut (x < 0, y = 0) may be in the box: jump to -pi..pi
    with np.errstate(invalid="ignore"):
        corners = np.stack(
            [np.arctan2(ylo, xlo), np.arctan2(ylo, xhi), np.arctan2(yhi, xlo), np.arctan2(yhi, xhi)]
        )
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    # the edges crossing the axes inside the box: y = 0 with x > 0 (angle 0), x = 0 (+-pi/2)
    lo = np.where(y0, np.minimum(lo, 0.0), lo)
    hi = np.where(y0, np.maximum(hi, 0.0), hi)
    hi = np.where(x0 & (yhi > 0), np.maximum(hi, _HALF_PI), hi)
    lo = np.where(x0 & (ylo < 0), np.minimum(lo, -_HALF_PI), lo)
    lo, hi = widen_libm(lo, hi)
    pi_up = float(np.nextafter(math.pi, _INF))
    lo = np.where(cut | origin, -pi_up, np.maximum(lo, -pi_up))
    hi = np.where(cut | origin, pi_up, np.minimum(hi, pi_up))
    return lo, hi, origin, cut | origin


def is_integer(x: FloatArray) -> BoolArray:
    return np.isfinite(x) & (np.floor(x) == x)


def power(alo: FloatArray, ahi: FloatArray, plo: FloatArray, phi: FloatArray) -> Result:
    """x ** p for a constant exponent p (the grammar's exponents are constants). An exponent
    known only within [plo, phi] (p - 1 in a derivative, rounded outward) gives the hull of
    both ends: for every x > 0, x ** q is monotone in q."""
    varying = plo != phi
    if np.any(varying):
        lo1, hi1, bad1, _ = power(alo, ahi, plo, plo)
        lo2, hi2, bad2, _ = power(alo, ahi, phi, phi)
        bad = (bad1 | bad2) if bad1 is not None and bad2 is not None else None
        bad = bad if bad is None else bad | (varying & (alo < 0))
        lo, hi = np.minimum(lo1, lo2), np.maximum(hi1, hi2)
        if bad is not None:
            lo, hi = np.where(bad, -_INF, lo), np.where(bad, _INF, hi)
        return lo, hi, bad, None
    p = plo
    integer = is_integer(p)
    with np.errstate(all="ignore"):
        # the monotone pieces: x >= 0 for any exponent; x < 0 only for integer exponents
        mig, mag = magnitudes(alo, ahi)
        neg_base = alo < 0
        bad = neg_base & ~integer
        zero_in = (alo <= 0) & (ahi >= 0)
        bad |= zero_in & (p < 0)
        even = integer & (np.fmod(p, 2.0) == 0)
        odd = integer & ~even
        # |x| ** p over the magnitudes, then the sign pattern
        m_lo = np.where(p >= 0, mig**p, mag**p)
        m_hi = np.where(p >= 0, mag**p, mig**p)
        m_lo, m_hi = widen_libm(m_lo, m_hi)
        m_lo = np.maximum(m_lo, 0.0)
        lo_odd = np.where(alo < 0, -(np.abs(alo) ** p), alo**p)
        hi_odd = np.where(ahi < 0, -(np.abs(ahi) ** p), ahi**p)
        lo_odd, hi_odd = widen_libm(
            np.minimum(lo_odd, hi_odd), np.maximum(lo_odd, hi_odd)
        )  # odd powers are monotone (increasing for p > 0; p < 0 excludes 0 above)
        lo = np.where(odd & (p > 0), lo_odd, m_lo)
        hi = np.where(odd & (p > 0), hi_odd, m_hi)
        odd_neg = odd & (p < 0)
        lo = np.where(odd_neg, np.minimum(lo_odd, hi_odd), lo)
        hi = np.where(odd_neg, np.maximum(lo_odd, hi_odd), hi)
        # even or non-integer powers of a positive base, zero exponent
        lo = np.where(p == 0, 1.0, lo)
        hi = np.where(p == 0, 1.0, hi)
    lo = np.where(bad, -_INF, lo)
    hi = np.where(bad, _INF, hi)
    return lo, hi, bad, None


def fmin(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    return np.minimum(alo, blo), np.minimum(ahi, bhi), None, None


def fmax(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    return np.maximum(alo, blo), np.maximum(ahi, bhi), None, None


def truth(certain: BoolArray, impossible: BoolArray) -> tuple[FloatArray, FloatArray]:
    """A comparison's interval: [1, 1] if certainly true, [0, 0] if impossible, else [0, 1]."""
    lo = np.where(certain, 1.0, 0.0)
    hi = np.where(impossible, 0.0, 1.0)
    return lo, hi


def lt(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    lo, hi = truth(ahi < blo, alo >= bhi)
    return lo, hi, None, None


def le(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    lo, hi = truth(ahi <= blo, alo > bhi)
    return lo, hi, None, None


def eq(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    lo, hi = truth((alo == ahi) & (blo == bhi) & (alo == blo), (ahi < blo) | (bhi < alo))
    return lo, hi, None, None


def ne(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    lo, hi = truth((ahi < blo) | (bhi < alo), (alo == ahi) & (blo == bhi) & (alo == blo))
    return lo, hi, None, None


def nonzero(alo: FloatArray, ahi: FloatArray) -> tuple[BoolArray, BoolArray]:
    """Whether x is certainly nonzero, and certainly zero."""
    return (alo > 0) | (ahi < 0), (alo == 0) & (ahi == 0)


def not_(alo: FloatArray, ahi: FloatArray) -> Result:
    nz, z = nonzero(alo, ahi)
    lo, hi = truth(z, nz)
    return lo, hi, None, None


def and_(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    anz, az = nonzero(alo, ahi)
    bnz, bz = nonzero(blo, bhi)
    lo, hi = truth(anz & bnz, az | bz)
    return lo, hi, None, None


def or_(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> Result:
    anz, az = nonzero(alo, ahi)
    bnz, bz = nonzero(blo, bhi)
    lo, hi = truth(anz | bnz, az & bz)
    return lo, hi, None, None


def sign(alo: FloatArray, ahi: FloatArray) -> Result:
    return np.sign(alo), np.sign(ahi), None, None


def if_else_zero(clo: FloatArray, chi: FloatArray, xlo: FloatArray, xhi: FloatArray) -> Result:
    nz, z = nonzero(clo, chi)
    lo = np.where(nz, xlo, np.where(z, 0.0, np.minimum(xlo, 0.0)))
    hi = np.where(nz, xhi, np.where(z, 0.0, np.maximum(xhi, 0.0)))
    return lo, hi, None, None


UNARY: dict[int, Callable[[FloatArray, FloatArray], Result]] = {
    ca.OP_NEG: neg,
    ca.OP_TWICE: twice,
    ca.OP_SQ: sq,
    ca.OP_INV: inv,
    ca.OP_SQRT: sqrt,
    ca.OP_SIN: sin,
    ca.OP_COS: cos,
    ca.OP_TAN: tan,
    ca.OP_EXP: exp,
    ca.OP_LOG: log,
    ca.OP_FABS: fabs,
    ca.OP_SIGN: sign,
    ca.OP_NOT: not_,
}
BINARY: dict[int, Callable[[FloatArray, FloatArray, FloatArray, FloatArray], Result]] = {
    ca.OP_ADD: add,
    ca.OP_SUB: sub,
    ca.OP_MUL: mul,
    ca.OP_DIV: div,
    ca.OP_POW: power,
    ca.OP_CONSTPOW: power,
    ca.OP_ATAN2: atan2,
    ca.OP_FMIN: fmin,
    ca.OP_FMAX: fmax,
    ca.OP_LT: lt,
    ca.OP_LE: le,
    ca.OP_EQ: eq,
    ca.OP_NE: ne,
    ca.OP_AND: and_,
    ca.OP_OR: or_,
    ca.OP_IF_ELSE_ZERO: if_else_zero,
}
