"""Enclosures of motion laws: rigorous interval bounds over boxes of time.

:func:`enclose` evaluates a law (and optionally its first time derivative) over many time
intervals ``[t_lo, t_hi]`` at once, running the law's CasADi instruction list (the walk of
:func:`solvers.motion.numeric.instructions`) in the interval arithmetic of
:mod:`solvers.motion.intervals`, outward rounding included. The result contains the value of
the law, as a function of real t, at every t of each interval: a proof, not an estimate.

Besides the bounds, every box carries two flags:

``undefined``
    the law may be undefined or infinite somewhere in the box (sqrt or log of a possibly
    negative number, division by an interval containing 0, a pole of tan, atan2 at (0, 0),
    overflow); the bounds are then [-inf, inf].
``jump``
    the law may jump in the box (atan2 across its branch cut, the negative x axis); the bounds
    hold, but the law need not be continuous there, so a mean-value form must not be used.

The derivative is carried forward through the same instructions (interval forward mode), with
the hull of both sides' slopes at a kink (``abs``, ``min``, ``max``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solvers.motion.intervals import (
    BINARY,
    UNARY,
    Result,
    add,
    cos,
    div,
    if_else_zero,
    mul,
    neg,
    power,
    sin,
    sq,
    sub,
    twice,
)
from solvers.motion.law import MotionLaw
from solvers.motion.numeric import instructions

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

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


class EnclosedMotion(Protocol):
    """A coordinate motion that is not a formula (a sampled track,
    :class:`solvers.motion.track.TrackCoordinate`): it encloses itself."""

    def enclose(self, t_lo: ArrayLike, t_hi: ArrayLike, derivative: bool = False) -> Enclosure: ...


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
        if op not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN, *UNARY, *BINARY):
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
    law: MotionLaw | EnclosedMotion, t_lo: ArrayLike, t_hi: ArrayLike, derivative: bool = False
) -> Enclosure:
    """Bounds of a law, and optionally of its time derivative, over boxes of time.

    The derivative is carried forward through the law's instruction list (interval forward
    mode), with the generalised gradient where the law has a kink (``abs``, ``min``, ``max``:
    the hull of both sides' slopes), so ``f(t) - f(c)`` lies in the derivative's bounds times
    ``t - c`` on every box where the law is continuous (``jump`` false).

    Parameters
    ----------
    law : the motion law (or a sampled track's coordinate, which encloses itself).
    t_lo, t_hi : shape (n,), the boxes [t_lo[i], t_hi[i]] in s (t_lo <= t_hi; equal for a
        point, whose bounds then enclose the exact value at that double).
    derivative : also bound df/dt (``dlo``, ``dhi``; +-inf where it may be unbounded).

    Returns
    -------
    Enclosure with arrays of shape (n,).
    """
    if not isinstance(law, MotionLaw):
        return law.enclose(t_lo, t_hi, derivative)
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


def _iv(fn: Callable[..., Result], *args: FloatArray) -> _Pair:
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
        return _iv(add, *da, *db)
    if op == ca.OP_SUB:
        return _iv(sub, *da, *db)
    if op == ca.OP_MUL:
        return _iv(add, *_iv(mul, *da, *b), *_iv(mul, *a, *db))
    if op == ca.OP_DIV:  # (a' - r b') / b
        return _iv(div, *_iv(sub, *da, *_iv(mul, *r, *db)), *b)
    if op == ca.OP_INV:  # -r^2 a'
        return _iv(neg, *_iv(mul, *_iv(sq, *r), *da))
    if op == ca.OP_NEG:
        return _iv(neg, *da)
    if op == ca.OP_TWICE:
        return _iv(twice, *da)
    if op == ca.OP_SQ:
        return _iv(twice, *_iv(mul, *a, *da))
    if op == ca.OP_SQRT:  # a' / (2 r)
        return _iv(div, *da, *_iv(twice, *r))
    if op == ca.OP_SIN:
        return _iv(mul, *_iv(cos, *a), *da)
    if op == ca.OP_COS:
        return _iv(neg, *_iv(mul, *_iv(sin, *a), *da))
    if op == ca.OP_TAN:  # (1 + r^2) a'
        one = np.ones_like(zero)
        return _iv(mul, *_iv(add, one, one, *_iv(sq, *r)), *da)
    if op == ca.OP_EXP:
        return _iv(mul, *r, *da)
    if op == ca.OP_LOG:
        return _iv(div, *da, *a)
    if op == ca.OP_FABS:
        flipped = _iv(neg, *da)
        both = _hull(da, flipped)
        lo = np.where(a[0] > 0, da[0], np.where(a[1] < 0, flipped[0], both[0]))
        hi = np.where(a[0] > 0, da[1], np.where(a[1] < 0, flipped[1], both[1]))
        return lo, hi
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        return _power_slope(a, da, b, db, r)
    if op == ca.OP_ATAN2:  # (x y' - y x') / (x^2 + y^2), a = y, b = x
        num = _iv(sub, *_iv(mul, *b, *da), *_iv(mul, *a, *db))
        den = _iv(add, *_iv(sq, *a), *_iv(sq, *b))
        return _iv(div, *num, *den)
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        both = _hull(da, db)
        first = (a[1] < b[0]) if op == ca.OP_FMIN else (a[0] > b[1])
        second = (b[1] < a[0]) if op == ca.OP_FMIN else (b[0] > a[1])
        lo = np.where(first, da[0], np.where(second, db[0], both[0]))
        hi = np.where(first, da[1], np.where(second, db[1], both[1]))
        return lo, hi
    if op == ca.OP_IF_ELSE_ZERO:
        return _iv(if_else_zero, *a, *db)
    # comparisons, sign, logical operations: piecewise constant
    return zero, zero.copy()


def _power_slope(a: _Pair, da: _Pair, b: _Pair, db: _Pair, r: _Pair) -> _Pair:
    """d(a^p) = p a^(p - 1) a' for the constant exponent p (db is 0)."""
    one = np.ones_like(a[0])
    pm1 = _iv(sub, *b, one, one)
    return _iv(mul, *_iv(mul, *b, *_iv(power, *a, *pm1)), *da)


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
            if op in UNARY:
                lo, hi, und, jmp = UNARY[op](wlo[a], whi[a])
            else:
                lo, hi, und, jmp = BINARY[op](wlo[a], whi[a], wlo[b], whi[b])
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
                bi = b if op in BINARY else a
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
