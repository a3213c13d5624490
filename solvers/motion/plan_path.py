"""One coordinate of another vehicle's plan: its own piecewise polynomial, not resampled.

A fleet keeps its vehicles apart by treating each planned vehicle as a moving keep-out of the
others. Its centre is that vehicle's position interpolant exactly as the plan defines it
(:class:`solvers.interpolant.PiecewisePolynomial`: on piece k, with s = (t - t_k) / h_k and
h_k = t_{k+1} - t_k as a double, p(t) = sum_j c_kj s^j), held at its end position after the
plan's last time (a vehicle that has arrived stays at its goal) and at its start before the
first.

:meth:`PlanCoordinate.enclose` bounds that function, and its time derivative, over boxes of
time with the outward-rounded interval arithmetic of :mod:`solvers.motion.intervals`. A box
is cut at the breaks inside it and each part bounded by interval Horner on its piece (the
closed piece [t_k, t_{k+1}], so both one-sided values at a break are covered); the parts'
bounds are joined. A box that meets two pieces over a positive length is flagged ``jump``: the
pieces meet at a break only to rounding, so a mean-value form must not bridge them.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solvers.motion.enclosure import Enclosure
from solvers.motion.errors import MotionLawError
from solvers.motion.intervals import add, div, mul, sub

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
_Pair = tuple[FloatArray, FloatArray]


def _iv(result: tuple[FloatArray, FloatArray, object, object]) -> _Pair:
    return result[0], result[1]


@dataclass(frozen=True, eq=False)
class PlanCoordinate:
    """One coordinate of a plan's position (see the module docstring).

    Build both with :func:`plan_coordinates`. Coordinates compare equal (and hash) by their
    ``source``, a digest of the breaks and the coefficients.

    Attributes
    ----------
    source : str, e.g. ``"plan x 1a2b..."``.
    breaks : shape (N + 1,), the plan's mesh times (s), strictly increasing.
    coeffs : shape (N, deg + 1), monomial coefficients in s, lowest power first (m).
    """

    source: str
    breaks: FloatArray = field(repr=False)
    coeffs: FloatArray = field(repr=False)
    is_constant: bool = False

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PlanCoordinate) and other.source == self.source

    def __hash__(self) -> int:
        return hash(self.source)

    @property
    def start(self) -> float:
        return float(self.breaks[0])

    @property
    def end(self) -> float:
        return float(self.breaks[-1])

    def shifted(self, t: float) -> PlanCoordinate:
        """The coordinate on the local time tau = t' - t (the breaks moved by -t: the same
        pieces, so the same function of mission time)."""
        if t == 0.0:
            return self
        return replace(self, breaks=self.breaks - t, source=f"{self.source} from {t!r}")

    def evaluate(self, times: ArrayLike, order: int = 0) -> FloatArray:
        """The coordinate (m) or its time derivative of ``order`` (m/s^order) at ``times``
        (any shape, kept); held (derivatives zero) outside [t_0, t_N]."""
        t = np.asarray(times, dtype=np.float64)
        flat = t.reshape(-1)
        tk = self.breaks
        k = np.clip(np.searchsorted(tk, flat, side="right") - 1, 0, tk.size - 2)
        h = tk[k + 1] - tk[k]
        s = np.clip((flat - tk[k]) / h, 0.0, 1.0)
        c = self.coeffs[k]
        for _ in range(order):
            c = c[:, 1:] * np.arange(1, c.shape[1]) / h[:, None]
        out = np.zeros(flat.size)
        if c.shape[1]:
            out = c[:, -1].copy()
            for j in range(c.shape[1] - 2, -1, -1):
                out = out * s + c[:, j]
        if order:
            out = np.where((flat < tk[0]) | (flat > tk[-1]), 0.0, out)
        return np.asarray(out, dtype=np.float64).reshape(t.shape)

    def enclose(self, t_lo: ArrayLike, t_hi: ArrayLike, derivative: bool = False) -> Enclosure:
        """Rigorous bounds of the coordinate (and of its velocity) over boxes of time.

        Parameters
        ----------
        t_lo, t_hi : shape (n,), the boxes [t_lo[i], t_hi[i]] (s), t_lo <= t_hi.
        derivative : also bound dp/dt.

        Returns
        -------
        Enclosure of shape (n,) arrays; ``jump`` where a box meets two pieces over a
        positive length, ``undefined`` where a box is not finite.
        """
        lo = np.asarray(t_lo, dtype=np.float64).reshape(-1)
        hi = np.asarray(t_hi, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape:
            raise ValueError(f"t_lo and t_hi: expected one shape, got {lo.shape} and {hi.shape}")
        n = lo.size
        undefined = ~(np.isfinite(lo) & np.isfinite(hi))
        lo, hi = np.where(undefined, 0.0, lo), np.where(undefined, 0.0, hi)
        box, k, plo, phi = self._parts(lo, hi)
        value, slope = self._bound_parts(k, plo, phi, derivative)
        out = [np.full(n, math.inf), np.full(n, -math.inf)]
        dout = [np.full(n, math.inf), np.full(n, -math.inf)]
        np.minimum.at(out[0], box, value[0])
        np.maximum.at(out[1], box, value[1])
        np.minimum.at(dout[0], box, slope[0])
        np.maximum.at(dout[1], box, slope[1])
        long_parts = np.bincount(box[phi > plo], minlength=n)
        jump = long_parts > 1
        undefined |= ~np.isfinite(out[0]) | ~np.isfinite(out[1])
        vlo = np.where(undefined, -math.inf, out[0])
        vhi = np.where(undefined, math.inf, out[1])
        if not derivative:
            return Enclosure(vlo, vhi, undefined, jump)
        dlo = np.where(undefined | np.isnan(dout[0]), -math.inf, dout[0])
        dhi = np.where(undefined | np.isnan(dout[1]), math.inf, dout[1])
        return Enclosure(vlo, vhi, undefined, jump, dlo, dhi)

    def _parts(
        self, lo: FloatArray, hi: FloatArray
    ) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
        """Each box cut at the breaks: per part its box, its piece (-1 before t_0, N after
        t_N: the held ends) and its times (all shape (m,))."""
        tk = self.breaks
        last = tk.size - 2
        # pieces whose closed interval meets the box: from the last break <= lo (or the
        # first if lo < t_0) to the first break >= hi
        k_lo = np.searchsorted(tk, lo, side="right") - 1
        k_hi = np.searchsorted(tk, hi, side="left") - 1
        k_lo = np.clip(k_lo, -1, last + 1)
        k_hi = np.clip(np.maximum(k_hi, k_lo), -1, last + 1)
        counts = k_hi - k_lo + 1
        first = np.cumsum(counts) - counts
        box = np.repeat(np.arange(lo.size), counts)
        k = np.repeat(k_lo, counts) + (np.arange(int(counts.sum())) - np.repeat(first, counts))
        start = np.where(k < 0, -math.inf, tk[np.clip(k, 0, last + 1)])
        stop = np.where(k > last, math.inf, tk[np.clip(k + 1, 0, last + 1)])
        plo = np.maximum(lo[box], start)
        phi = np.minimum(hi[box], stop)
        return box, k, plo, phi

    def _bound_parts(
        self, k: IntArray, plo: FloatArray, phi: FloatArray, derivative: bool
    ) -> tuple[_Pair, _Pair]:
        """Value and slope bounds of each part: interval Horner on its piece in s over the
        part (s rounded outward and clipped to [0, 1]); a held end's part is the end value
        (s = 0 of the first piece, s = 1 of the last) with slope zero."""
        tk, last = self.breaks, self.breaks.size - 2
        held_lo, held_hi = k < 0, k > last
        piece = np.clip(k, 0, last)
        t0 = tk[piece]
        h = tk[piece + 1] - t0  # the interpolant's h_k, a double by definition
        finite = np.isfinite(plo) & np.isfinite(phi)
        plo, phi = np.where(finite, plo, t0), np.where(finite, phi, t0)
        a = _iv(sub(plo, phi, t0, t0))  # t - t_k over the part, outward (a zero kept)
        s_lo, s_hi = _iv(div(*a, h, h))
        s_lo, s_hi = np.clip(s_lo, 0.0, 1.0), np.clip(s_hi, 0.0, 1.0)
        s_lo = np.where(held_lo, 0.0, np.where(held_hi, 1.0, s_lo))
        s_hi = np.where(held_lo, 0.0, np.where(held_hi, 1.0, s_hi))
        c = self.coeffs[piece]
        value = _horner(c, c, (s_lo, s_hi))
        zero = np.zeros(k.size)
        if not derivative or c.shape[1] < 2:
            return value, (zero, zero.copy())
        powers = np.arange(1, c.shape[1], dtype=float)
        dc = c[:, 1:] * powers
        dc_lo = np.where(powers > 2, np.nextafter(dc, -math.inf), dc)
        dc_hi = np.where(powers > 2, np.nextafter(dc, math.inf), dc)
        d = _horner(dc_lo, dc_hi, (s_lo, s_hi))
        slope = _iv(div(*d, h, h))
        held = held_lo | held_hi
        return value, (np.where(held, 0.0, slope[0]), np.where(held, 0.0, slope[1]))

    def check(self, horizon: float) -> None:
        """Raise :class:`MotionLawError` unless the plan is finite (it is held beyond its
        ends, so it is defined on any horizon)."""
        if not (np.all(np.isfinite(self.coeffs)) and np.all(np.isfinite(self.breaks))):
            raise MotionLawError("the vehicle's plan is not finite")


def _horner(lo_c: FloatArray, hi_c: FloatArray, s: _Pair) -> _Pair:
    """Interval Horner: coefficient bounds shape (m, deg + 1), lowest power first; s bounds
    (m,) within [0, 1]."""
    lo, hi = lo_c[:, -1].copy(), hi_c[:, -1].copy()
    for j in range(lo_c.shape[1] - 2, -1, -1):
        lo, hi = _iv(mul(lo, hi, *s))
        lo, hi = _iv(add(lo, hi, lo_c[:, j], hi_c[:, j]))
    return lo, hi


def plan_coordinates(breaks: ArrayLike, coeffs: ArrayLike) -> tuple[PlanCoordinate, ...]:
    """The coordinates of a plan's position rows.

    Parameters
    ----------
    breaks : shape (N + 1,), strictly increasing finite times (s).
    coeffs : shape (N, dim, deg + 1), the interpolant's coefficients (a plan's states: rows
        0 and 1 are x and y, m); one coordinate per row.
    """
    tk = np.array(breaks, dtype=np.float64).reshape(-1)
    c = np.array(coeffs, dtype=np.float64)
    if c.ndim != 3 or c.shape[0] != tk.size - 1 or tk.size < 2:
        raise MotionLawError(f"a plan: expected coeffs (N, dim, deg + 1), got {c.shape}")
    if not np.all(np.diff(tk) > 0):
        raise MotionLawError("a plan's breaks must be strictly increasing")
    tk.setflags(write=False)
    out = []
    for row in range(c.shape[1]):
        rc = np.ascontiguousarray(c[:, row, :])
        rc.setflags(write=False)
        digest = hashlib.sha256(tk.tobytes() + rc.tobytes()).hexdigest()[:32]
        out.append(PlanCoordinate(f"plan {'xy'[row] if row < 2 else row} {digest}", tk, rc))
    return tuple(out)


__all__ = ["PlanCoordinate", "plan_coordinates"]
