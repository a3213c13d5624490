"""Enclosures of motion laws: rigorous interval bounds over boxes of time.

:func:`enclose` evaluates a law (or its first time derivative) over many time intervals
``[t_lo, t_hi]`` at once, running the law's CasADi instruction list (the same one the numpy
evaluator runs) in inf-sup interval arithmetic with outward rounding. The result contains the
value of the law, as a function of real t, at every t of each interval: a proof, not an estimate.

Rounding
--------
* ``+ -``: IEEE 754 rounds them correctly, so one ulp outward is enough; a zero sum is exact
  and stays 0 (so ``sqrt(t - 5)`` at ``t = 5`` is defined).
* ``* /``, ``sqrt``: IEEE 754 rounds them correctly, so one ulp outward (``np.nextafter``) is
  enough; a product or quotient with an exact zero operand is exact.
* ``exp log sin cos tan atan2`` and non-integer powers: libm's results are within a few ulps
  (glibc documents at most 1-2 ulps for these in double precision; the tests check numpy's
  against 50-digit mpmath values); each bound is moved outward by ``LIBM_ULPS`` ulps relative
  plus, for the trigonometric functions, ``1e-17 (1 + |x|)`` absolute for the range reduction.

Besides the bounds, every box carries two flags:

``undefined``
    the law may be undefined or infinite somewhere in the box (sqrt or log of a possibly
    negative number, division by an interval containing 0, a pole of tan, atan2 at (0, 0),
    overflow); the bounds are then [-inf, inf].
``jump``
    the law may jump in the box (atan2 across its branch cut, the negative x axis); the bounds
    hold, but the law need not be continuous there, so a mean-value form must not be used.

Comparisons, ``sign`` and ``if_else_zero`` (which CasADi's derivatives of ``abs``, ``min`` and
``max`` use) have their natural interval extensions: a comparison that the boxes cannot decide
is [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solvers.motion.law import MotionLaw
from solvers.motion.numeric import instructions

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Outward widening of libm results, in ulps (relative).
LIBM_ULPS = 8
_REL = LIBM_ULPS * 2.0**-52
_TRIG_ABS = 1e-17
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_INF = math.inf
# boxes per block of the evaluator (bounds its work memory: 2 * slots * 8 * _BLOCK bytes)
_BLOCK = 16384


@dataclass(frozen=True)
class Enclosure:
    """Bounds of a law over boxes of time.

    Attributes
    ----------
    lo, hi : shape (n,), lo <= f(t) <= hi for every real t in box i (where not ``undefined``).
    undefined : shape (n,), the law may be undefined or infinite in box i (bounds +-inf then).
    jump : shape (n,), the law may be discontinuous in box i.
    dlo, dhi : shape (n,) or None, bounds of df/dt over box i (when asked for; +-inf where
        the derivative may be unbounded).
    """

    lo: FloatArray
    hi: FloatArray
    undefined: BoolArray
    jump: BoolArray
    dlo: FloatArray | None = None
    dhi: FloatArray | None = None


# --------------------------------------------------------------------------- rounding helpers


def _down(x: FloatArray) -> FloatArray:
    return np.nextafter(x, -_INF)


def _up(x: FloatArray) -> FloatArray:
    return np.nextafter(x, _INF)


def _sum_bounds(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds of the exact a + b: the rounded sum one ulp outward, except a
    zero sum, which is exact (with gradual underflow a + b rounds to 0 only if a = -b), so
    ``t - 5`` at ``t = 5`` stays exactly 0 for sqrt and log."""
    s = a + b
    exact = s == 0
    return np.where(exact, s, _down(s)), np.where(exact, s, _up(s))


def _widen_libm(
    lo: FloatArray, hi: FloatArray, absolute: FloatArray | float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Move libm results outward by LIBM_ULPS ulps (relative) plus ``absolute``."""
    lo = _down(lo - (np.abs(lo) * _REL + absolute))
    hi = _up(hi + (np.abs(hi) * _REL + absolute))
    return lo, hi


# --------------------------------------------------------------------------- interval operations
# Each takes the operands' bounds (arrays of one shape) and returns (lo, hi, undefined, jump);
# the caller turns NaN bounds into [-inf, inf].

_Result = tuple[FloatArray, FloatArray, BoolArray | None, BoolArray | None]


def _add(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    lo, _ = _sum_bounds(alo, blo)
    _, hi = _sum_bounds(ahi, bhi)
    return lo, hi, None, None


def _sub(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    return _add(alo, ahi, -bhi, -blo)


def _products(
    alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """min and max of the four endpoint products (0 * inf counts as 0), unrounded."""
    p = np.stack([alo * blo, alo * bhi, ahi * blo, ahi * bhi])
    p = np.where(np.isnan(p), 0.0, p)
    return p.min(axis=0), p.max(axis=0)


def _mul(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    lo, hi = _products(alo, ahi, blo, bhi)
    # a product with an exact zero factor is exact; otherwise one ulp outward
    exact_lo = lo == 0
    exact_hi = hi == 0
    return np.where(exact_lo, lo, _down(lo)), np.where(exact_hi, hi, _up(hi)), None, None


def _div(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    pole = (blo <= 0) & (bhi >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.stack([alo / blo, alo / bhi, ahi / blo, ahi / bhi])
    bad = np.isnan(q).any(axis=0)
    lo, hi = q.min(axis=0), q.max(axis=0)
    lo = np.where(lo == 0, lo, _down(lo))
    hi = np.where(hi == 0, hi, _up(hi))
    lo = np.where(pole | bad, -_INF, lo)
    hi = np.where(pole | bad, _INF, hi)
    return lo, hi, pole, None


def _inv(alo: FloatArray, ahi: FloatArray) -> _Result:
    one = np.ones_like(alo)
    return _div(one, one, alo, ahi)


def _neg(alo: FloatArray, ahi: FloatArray) -> _Result:
    return -ahi, -alo, None, None


def _twice(alo: FloatArray, ahi: FloatArray) -> _Result:
    return 2.0 * alo, 2.0 * ahi, None, None  # exact (or an overflow to inf, still a bound)


def _magnitudes(alo: FloatArray, ahi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Smallest and largest |x| over [alo, ahi]."""
    straddles = (alo < 0) & (ahi > 0)
    mig = np.where(straddles, 0.0, np.minimum(np.abs(alo), np.abs(ahi)))
    return mig, np.maximum(np.abs(alo), np.abs(ahi))


def _fabs(alo: FloatArray, ahi: FloatArray) -> _Result:
    mig, mag = _magnitudes(alo, ahi)
    return mig, mag, None, None


def _sq(alo: FloatArray, ahi: FloatArray) -> _Result:
    mig, mag = _magnitudes(alo, ahi)
    lo = mig * mig
    return np.where(lo == 0, 0.0, _down(lo)), _up(mag * mag), None, None


def _sqrt(alo: FloatArray, ahi: FloatArray) -> _Result:
    bad = alo < 0
    lo = np.where(alo <= 0, 0.0, _down(np.sqrt(np.maximum(alo, 0.0))))
    hi = _up(np.sqrt(np.maximum(ahi, 0.0)))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi), bad, None


def _exp(alo: FloatArray, ahi: FloatArray) -> _Result:
    lo, hi = _widen_libm(np.exp(alo), np.exp(ahi))
    return np.maximum(lo, 0.0), hi, None, None


def _log(alo: FloatArray, ahi: FloatArray) -> _Result:
    bad = alo <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        lo, hi = _widen_libm(np.log(np.where(bad, 1.0, alo)), np.log(np.maximum(ahi, 1e-300)))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi), bad, None


def _contains_point(alo: FloatArray, ahi: FloatArray, phase: float, period: float) -> BoolArray:
    """Whether [alo, ahi] may contain phase + k * period for an integer k (conservatively:
    points within a rounding slack of the box count)."""
    slack = 1e-14 * (1.0 + np.abs(alo) + np.abs(ahi))
    k = np.floor((ahi - phase) / period)
    hit = np.zeros(alo.shape, dtype=bool)
    for dk in (-1.0, 0.0, 1.0):
        c = phase + (k + dk) * period
        hit |= (c >= alo - slack) & (c <= ahi + slack)
    return hit


def _sin_like(
    alo: FloatArray, ahi: FloatArray, fn: Callable[[FloatArray], FloatArray], peak: float
) -> _Result:
    """sin or cos: ``peak`` is where fn has its maximum 1 (period 2 pi, minimum pi later)."""
    wide = ~np.isfinite(alo) | ~np.isfinite(ahi) | (ahi - alo >= _TWO_PI)
    a = np.where(wide, 0.0, alo)
    b = np.where(wide, 0.0, ahi)
    fa, fb = fn(a), fn(b)
    slack_a = _TRIG_ABS * (1.0 + np.abs(a))
    slack_b = _TRIG_ABS * (1.0 + np.abs(b))
    lo_a, hi_a = _widen_libm(fa, fa, slack_a)
    lo_b, hi_b = _widen_libm(fb, fb, slack_b)
    lo, hi = np.minimum(lo_a, lo_b), np.maximum(hi_a, hi_b)
    hi = np.where(_contains_point(a, b, peak, _TWO_PI), 1.0, hi)
    lo = np.where(_contains_point(a, b, peak + math.pi, _TWO_PI), -1.0, lo)
    lo = np.where(wide, -1.0, np.maximum(lo, -1.0))
    hi = np.where(wide, 1.0, np.minimum(hi, 1.0))
    return lo, hi, None, None


def _sin(alo: FloatArray, ahi: FloatArray) -> _Result:
    return _sin_like(alo, ahi, np.sin, _HALF_PI)


def _cos(alo: FloatArray, ahi: FloatArray) -> _Result:
    return _sin_like(alo, ahi, np.cos, 0.0)


def _tan(alo: FloatArray, ahi: FloatArray) -> _Result:
    wide = ~np.isfinite(alo) | ~np.isfinite(ahi) | (ahi - alo >= math.pi)
    a = np.where(wide, 0.0, alo)
    b = np.where(wide, 0.0, ahi)
    pole = wide | _contains_point(a, b, _HALF_PI, math.pi)
    ta, tb = np.tan(a), np.tan(b)
    lo, _ = _widen_libm(ta, ta, _TRIG_ABS * (1.0 + np.abs(a)))
    _, hi = _widen_libm(tb, tb, _TRIG_ABS * (1.0 + np.abs(b)))
    return np.where(pole, -_INF, lo), np.where(pole, _INF, hi), pole, None


def _atan2(ylo: FloatArray, yhi: FloatArray, xlo: FloatArray, xhi: FloatArray) -> _Result:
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
    lo, hi = _widen_libm(lo, hi)
    pi_up = float(np.nextafter(math.pi, _INF))
    lo = np.where(cut | origin, -pi_up, np.maximum(lo, -pi_up))
    hi = np.where(cut | origin, pi_up, np.minimum(hi, pi_up))
    return lo, hi, origin, cut | origin


def _is_integer(x: FloatArray) -> BoolArray:
    return np.isfinite(x) & (np.floor(x) == x)


def _power(alo: FloatArray, ahi: FloatArray, plo: FloatArray, phi: FloatArray) -> _Result:
    """x ** p for a constant exponent p (the grammar's exponents are constants). An exponent
    known only within [plo, phi] (p - 1 in a derivative, rounded outward) gives the hull of
    both ends: for every x > 0, x ** q is monotone in q."""
    varying = plo != phi
    if np.any(varying):
        lo1, hi1, bad1, _ = _power(alo, ahi, plo, plo)
        lo2, hi2, bad2, _ = _power(alo, ahi, phi, phi)
        bad = (bad1 | bad2) if bad1 is not None and bad2 is not None else None
        bad = bad if bad is None else bad | (varying & (alo < 0))
        lo, hi = np.minimum(lo1, lo2), np.maximum(hi1, hi2)
        if bad is not None:
            lo, hi = np.where(bad, -_INF, lo), np.where(bad, _INF, hi)
        return lo, hi, bad, None
    p = plo
    integer = _is_integer(p)
    with np.errstate(all="ignore"):
        # the monotone pieces: x >= 0 for any exponent; x < 0 only for integer exponents
        mig, mag = _magnitudes(alo, ahi)
        neg_base = alo < 0
        bad = neg_base & ~integer
        zero_in = (alo <= 0) & (ahi >= 0)
        bad |= zero_in & (p < 0)
        even = integer & (np.fmod(p, 2.0) == 0)
        odd = integer & ~even
        # |x| ** p over the magnitudes, then the sign pattern
        m_lo = np.where(p >= 0, mig**p, mag**p)
        m_hi = np.where(p >= 0, mag**p, mig**p)
        m_lo, m_hi = _widen_libm(m_lo, m_hi)
        m_lo = np.maximum(m_lo, 0.0)
        lo_odd = np.where(alo < 0, -(np.abs(alo) ** p), alo**p)
        hi_odd = np.where(ahi < 0, -(np.abs(ahi) ** p), ahi**p)
        lo_odd, hi_odd = _widen_libm(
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


def _fmin(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    return np.minimum(alo, blo), np.minimum(ahi, bhi), None, None


def _fmax(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    return np.maximum(alo, blo), np.maximum(ahi, bhi), None, None


def _truth(certain: BoolArray, impossible: BoolArray) -> tuple[FloatArray, FloatArray]:
    """A comparison's interval: [1, 1] if certainly true, [0, 0] if impossible, else [0, 1]."""
    lo = np.where(certain, 1.0, 0.0)
    hi = np.where(impossible, 0.0, 1.0)
    return lo, hi


def _lt(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    lo, hi = _truth(ahi < blo, alo >= bhi)
    return lo, hi, None, None


def _le(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    lo, hi = _truth(ahi <= blo, alo > bhi)
    return lo, hi, None, None


def _eq(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    lo, hi = _truth((alo == ahi) & (blo == bhi) & (alo == blo), (ahi < blo) | (bhi < alo))
    return lo, hi, None, None


def _ne(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    lo, hi = _truth((ahi < blo) | (bhi < alo), (alo == ahi) & (blo == bhi) & (alo == blo))
    return lo, hi, None, None


def _nonzero(alo: FloatArray, ahi: FloatArray) -> tuple[BoolArray, BoolArray]:
    """Whether x is certainly nonzero, and certainly zero."""
    return (alo > 0) | (ahi < 0), (alo == 0) & (ahi == 0)


def _not(alo: FloatArray, ahi: FloatArray) -> _Result:
    nz, z = _nonzero(alo, ahi)
    lo, hi = _truth(z, nz)
    return lo, hi, None, None


def _and(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    anz, az = _nonzero(alo, ahi)
    bnz, bz = _nonzero(blo, bhi)
    lo, hi = _truth(anz & bnz, az | bz)
    return lo, hi, None, None


def _or(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> _Result:
    anz, az = _nonzero(alo, ahi)
    bnz, bz = _nonzero(blo, bhi)
    lo, hi = _truth(anz | bnz, az & bz)
    return lo, hi, None, None


def _sign(alo: FloatArray, ahi: FloatArray) -> _Result:
    return np.sign(alo), np.sign(ahi), None, None


def _if_else_zero(clo: FloatArray, chi: FloatArray, xlo: FloatArray, xhi: FloatArray) -> _Result:
    nz, z = _nonzero(clo, chi)
    lo = np.where(nz, xlo, np.where(z, 0.0, np.minimum(xlo, 0.0)))
    hi = np.where(nz, xhi, np.where(z, 0.0, np.maximum(xhi, 0.0)))
    return lo, hi, None, None


_UNARY: dict[int, Callable[[FloatArray, FloatArray], _Result]] = {
    ca.OP_NEG: _neg,
    ca.OP_TWICE: _twice,
    ca.OP_SQ: _sq,
    ca.OP_INV: _inv,
    ca.OP_SQRT: _sqrt,
    ca.OP_SIN: _sin,
    ca.OP_COS: _cos,
    ca.OP_TAN: _tan,
    ca.OP_EXP: _exp,
    ca.OP_LOG: _log,
    ca.OP_FABS: _fabs,
    ca.OP_SIGN: _sign,
    ca.OP_NOT: _not,
}
_BINARY: dict[int, Callable[[FloatArray, FloatArray, FloatArray, FloatArray], _Result]] = {
    ca.OP_ADD: _add,
    ca.OP_SUB: _sub,
    ca.OP_MUL: _mul,
    ca.OP_DIV: _div,
    ca.OP_POW: _power,
    ca.OP_CONSTPOW: _power,
    ca.OP_ATAN2: _atan2,
    ca.OP_FMIN: _fmin,
    ca.OP_FMAX: _fmax,
    ca.OP_LT: _lt,
    ca.OP_LE: _le,
    ca.OP_EQ: _eq,
    ca.OP_NE: _ne,
    ca.OP_AND: _and,
    ca.OP_OR: _or,
    ca.OP_IF_ELSE_ZERO: _if_else_zero,
}

# (opcode, output slot, first input slot, second input slot, constant)
_Step = tuple[int, int, int, int, float]


class UnsupportedLaw(ValueError):
    """The law's instruction list has an operation without an interval extension here."""


@dataclass(frozen=True)
class _Program:
    slots: int
    steps: tuple[_Step, ...]


def _program(f: ca.Function) -> _Program:
    """The instruction list of a scalar SX function t -> y, for the interval evaluator."""
    walked = instructions(f)
    if walked is None:
        raise UnsupportedLaw("the law's instruction list cannot be walked")
    size, found = walked
    steps: list[_Step] = []
    for ins in found:
        op = ins.op
        first = ins.inputs[0] if ins.inputs else 0
        second = ins.inputs[1] if len(ins.inputs) > 1 else first
        if op not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN, *_UNARY, *_BINARY):
            raise UnsupportedLaw(f"no interval extension of CasADi operation {op}")
        steps.append((op, ins.output, first, second, ins.constant))
    return _Program(max(1, size), tuple(steps))


def _law_program(law: MotionLaw) -> _Program:
    cache = law._cache
    if "enclosure" not in cache:
        cache["enclosure"] = _program(law.scalar_function(0))
    program: _Program = cache["enclosure"]
    return program


def enclose(
    law: MotionLaw, t_lo: ArrayLike, t_hi: ArrayLike, derivative: bool = False
) -> Enclosure:
    """Bounds of a law, and optionally of its time derivative, over boxes of time.

    The derivative is carried forward through the law's instruction list (interval forward
    mode), with the generalised gradient where the law has a kink (``abs``, ``min``, ``max``:
    the hull of both sides' slopes), so ``f(t) - f(c)`` lies in the derivative's bounds times
    ``t - c`` on every box where the law is continuous (``jump`` false).

    Parameters
    ----------
    law : the motion law.
    t_lo, t_hi : shape (n,), the boxes [t_lo[i], t_hi[i]] in s (t_lo <= t_hi; equal for a
        point, whose bounds then enclose the exact value at that double).
    derivative : also bound df/dt (``dlo``, ``dhi``; +-inf where it may be unbounded).

    Returns
    -------
    Enclosure with arrays of shape (n,).
    """
    lo_t = np.ascontiguousarray(np.asarray(t_lo, dtype=np.float64).reshape(-1))
    hi_t = np.ascontiguousarray(np.asarray(t_hi, dtype=np.float64).reshape(-1))
    if lo_t.shape != hi_t.shape:
        raise ValueError(f"t_lo and t_hi: expected one shape, got {lo_t.shape} and {hi_t.shape}")
    n = lo_t.size
    if law.is_constant:
        full = np.full(n, law._constant_value())
        no = np.zeros(n, dtype=bool)
        zero = np.zeros(n) if derivative else None
        return Enclosure(
            full, full.copy(), no, no.copy(), zero, None if zero is None else zero.copy()
        )
    program = _law_program(law)
    parts = [
        _run(program, lo_t[s : s + _BLOCK], hi_t[s : s + _BLOCK], derivative)
        for s in range(0, n, _BLOCK)
    ]
    if not parts:
        empty = np.empty(0)
        none = np.empty(0, dtype=bool)
        return Enclosure(
            empty, empty, none, none, empty if derivative else None, empty if derivative else None
        )
    cat = [np.concatenate([p[i] for p in parts]) for i in range(4)]
    if derivative:
        dlo = np.concatenate([p[4] for p in parts])
        dhi = np.concatenate([p[5] for p in parts])
        return Enclosure(cat[0], cat[1], cat[2], cat[3], dlo, dhi)
    return Enclosure(cat[0], cat[1], cat[2], cat[3])


# --------------------------------------------------------------------------- forward mode

_Pair = tuple[FloatArray, FloatArray]


def _iv(fn: Callable[..., _Result], *args: FloatArray) -> _Pair:
    lo, hi, _, _ = fn(*args)
    nan = np.isnan(lo) | np.isnan(hi)
    return np.where(nan, -_INF, lo), np.where(nan, _INF, hi)


def _hull(a: _Pair, b: _Pair) -> _Pair:
    return np.minimum(a[0], b[0]), np.maximum(a[1], b[1])


def _slope(op: int, a: _Pair, da: _Pair, b: _Pair, db: _Pair, r: _Pair) -> _Pair:
    """Bounds of the derivative of one operation's result r = op(a, b) from its operands'
    bounds (a, b) and their derivatives' bounds (da, db)."""
    zero = np.zeros_like(a[0])
    if op in (ca.OP_ADD,):
        return _iv(_add, *da, *db)
    if op == ca.OP_SUB:
        return _iv(_sub, *da, *db)
    if op == ca.OP_MUL:
        return _iv(_add, *_iv(_mul, *da, *b), *_iv(_mul, *a, *db))
    if op == ca.OP_DIV:  # (a' - r b') / b
        return _iv(_div, *_iv(_sub, *da, *_iv(_mul, *r, *db)), *b)
    if op == ca.OP_INV:  # -r^2 a'
        return _iv(_neg, *_iv(_mul, *_iv(_sq, *r), *da))
    if op == ca.OP_NEG:
        return _iv(_neg, *da)
    if op == ca.OP_TWICE:
        return _iv(_twice, *da)
    if op == ca.OP_SQ:
        return _iv(_twice, *_iv(_mul, *a, *da))
    if op == ca.OP_SQRT:  # a' / (2 r)
        return _iv(_div, *da, *_iv(_twice, *r))
    if op == ca.OP_SIN:
        return _iv(_mul, *_iv(_cos, *a), *da)
    if op == ca.OP_COS:
        return _iv(_neg, *_iv(_mul, *_iv(_sin, *a), *da))
    if op == ca.OP_TAN:  # (1 + r^2) a'
        one = np.ones_like(zero)
        return _iv(_mul, *_iv(_add, one, one, *_iv(_sq, *r)), *da)
    if op == ca.OP_EXP:
        return _iv(_mul, *r, *da)
    if op == ca.OP_LOG:
        return _iv(_div, *da, *a)
    if op == ca.OP_FABS:
        flipped = _iv(_neg, *da)
        both = _hull(da, flipped)
        lo = np.where(a[0] > 0, da[0], np.where(a[1] < 0, flipped[0], both[0]))
        hi = np.where(a[0] > 0, da[1], np.where(a[1] < 0, flipped[1], both[1]))
        return lo, hi
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        return _power_slope(a, da, b, db, r)
    if op == ca.OP_ATAN2:  # (x y' - y x') / (x^2 + y^2), a = y, b = x
        num = _iv(_sub, *_iv(_mul, *b, *da), *_iv(_mul, *a, *db))
        den = _iv(_add, *_iv(_sq, *a), *_iv(_sq, *b))
        return _iv(_div, *num, *den)
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        both = _hull(da, db)
        first = (a[1] < b[0]) if op == ca.OP_FMIN else (a[0] > b[1])
        second = (b[1] < a[0]) if op == ca.OP_FMIN else (b[0] > a[1])
        lo = np.where(first, da[0], np.where(second, db[0], both[0]))
        hi = np.where(first, da[1], np.where(second, db[1], both[1]))
        return lo, hi
    if op == ca.OP_IF_ELSE_ZERO:
        return _iv(_if_else_zero, *a, *db)
    # comparisons, sign, logical operations: piecewise constant
    return zero, zero.copy()


def _power_slope(a: _Pair, da: _Pair, b: _Pair, db: _Pair, r: _Pair) -> _Pair:
    """d(a^p) = p a^(p - 1) a' for the constant exponent p (db is 0)."""
    one = np.ones_like(a[0])
    pm1 = _iv(_sub, *b, one, one)
    return _iv(_mul, *_iv(_mul, *b, *_iv(_power, *a, *pm1)), *da)


def _run(
    program: _Program, t_lo: FloatArray, t_hi: FloatArray, derivative: bool
) -> tuple[FloatArray, ...]:
    """Run the interval program on one block of boxes, shape (m,): (lo, hi, undefined,
    jump) and, with ``derivative``, (dlo, dhi)."""
    m = t_lo.size
    wlo = np.zeros((program.slots, m))
    whi = np.zeros((program.slots, m))
    dlo = np.zeros((program.slots, m)) if derivative else wlo
    dhi = np.zeros((program.slots, m)) if derivative else whi
    undefined = np.zeros(m, dtype=bool)
    jump = np.zeros(m, dtype=bool)
    out = (np.full(m, -_INF), np.full(m, _INF), np.full(m, -_INF), np.full(m, _INF))
    with np.errstate(all="ignore"):
        for op, o, a, b, c in program.steps:
            if op == ca.OP_INPUT:
                wlo[o], whi[o] = t_lo, t_hi
                if derivative:
                    dlo[o], dhi[o] = 1.0, 1.0
                continue
            if op == ca.OP_OUTPUT:
                out = (wlo[a].copy(), whi[a].copy(), dlo[a].copy(), dhi[a].copy())
                continue
            if op == ca.OP_CONST:
                wlo[o], whi[o] = c, c
                if derivative:
                    dlo[o], dhi[o] = 0.0, 0.0
                continue
            if op == ca.OP_ASSIGN:
                wlo[o], whi[o] = wlo[a], whi[a]
                if derivative:
                    dlo[o], dhi[o] = dlo[a], dhi[a]
                continue
            if op in _UNARY:
                lo, hi, und, jmp = _UNARY[op](wlo[a], whi[a])
            else:
                lo, hi, und, jmp = _BINARY[op](wlo[a], whi[a], wlo[b], whi[b])
            nan = np.isnan(lo) | np.isnan(hi)
            if und is not None:
                undefined |= und
            if jmp is not None:
                jump |= jmp
            if op in _JUMPING:  # a comparison that the box cannot decide switches inside it
                jump |= lo != hi
            undefined |= nan
            lo, hi = np.where(nan, -_INF, lo), np.where(nan, _INF, hi)
            if derivative:
                bi = b if op in _BINARY else a
                d = _slope(
                    op,
                    (wlo[a], whi[a]),
                    (dlo[a], dhi[a]),
                    (wlo[bi], whi[bi]),
                    (dlo[bi], dhi[bi]),
                    (lo, hi),
                )
                dlo[o], dhi[o] = d
            wlo[o], whi[o] = lo, hi
    infinite = ~np.isfinite(out[0]) | ~np.isfinite(out[1])
    if not derivative:
        return out[0], out[1], undefined | infinite, jump
    return out[0], out[1], undefined | infinite, jump, out[2], out[3]


_JUMPING = frozenset(
    (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND, ca.OP_OR, ca.OP_SIGN)
)
