"""Rigorous enclosures of a planned path over boxes of time, for every certificate.

A certificate bounds a function of the plan's own interpolant (a polynomial on every mesh
interval) over time boxes (:class:`Boxes`, each inside one mesh interval). This module encloses
the path there: its pieces laid out once (:class:`PathData`), the box's local coordinate
s = (t - t_k) / h_k (:func:`local_coordinates`), each component and its time derivative by
interval Horner evaluation (:func:`path_bounds`, :func:`horner`), all with outward rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solvers.interpolant import PiecewisePolynomial
from solvers.motion.intervals import add, down, round_out, underflowed, up

FloatArray = NDArray[np.float64]
#: an interval per entry: (lower bounds, upper bounds).
Pair = tuple[FloatArray, FloatArray]


@dataclass
class Boxes:
    """Boxes of time [lo_i, hi_i] (s), each inside the mesh interval ``piece_i``."""

    lo: FloatArray
    hi: FloatArray
    piece: NDArray[np.intp]

    @classmethod
    def of(cls, breaks: FloatArray) -> Boxes:
        """One box per mesh interval of ``breaks`` (N + 1,)."""
        return cls(breaks[:-1].copy(), breaks[1:].copy(), np.arange(breaks.size - 1))

    def live(self, keep: NDArray[np.bool_]) -> Boxes:
        """The boxes where ``keep``."""
        return Boxes(self.lo[keep], self.hi[keep], self.piece[keep])

    def split(self, parts: int) -> Boxes:
        """Each box cut in ``parts`` equal boxes (its ends kept exactly)."""
        frac = np.arange(parts + 1) / parts
        edges = self.lo[:, None] + (self.hi - self.lo)[:, None] * frac[None, :]
        edges[:, -1] = self.hi
        return Boxes(edges[:, :-1].ravel(), edges[:, 1:].ravel(), np.repeat(self.piece, parts))


def times_nonnegative(lo: FloatArray, hi: FloatArray, s: Pair) -> Pair:
    """[lo, hi] * [s_lo, s_hi] for 0 <= s_lo <= s_hi (finite), rounded outward: the interval
    product's four endpoint products reduce to two a side (x s is monotone in s for each x,
    and in x for each s >= 0); a zero product is exact."""
    a, b = lo * s[0], lo * s[1]
    c, d = hi * s[0], hi * s[1]
    p_lo, p_hi = np.minimum(a, b), np.maximum(c, d)
    under = underflowed(a, lo, s[0]) | underflowed(b, lo, s[1])
    under |= underflowed(c, hi, s[0]) | underflowed(d, hi, s[1])
    return round_out(p_lo, p_hi, under)


def horner(lo_c: FloatArray, hi_c: FloatArray, s: Pair) -> Pair:
    """Interval Horner: coefficient bounds shape (m, deg + 1), lowest power first; s bounds
    shape (m,), 0 <= s_lo <= s_hi (a box's local coordinates)."""
    lo, hi = lo_c[:, -1].copy(), hi_c[:, -1].copy()
    for j in range(lo_c.shape[1] - 2, -1, -1):
        lo, hi = times_nonnegative(lo, hi, s)
        lo, hi, _, _ = add(lo, hi, lo_c[:, j], hi_c[:, j])
    return lo, hi


@dataclass(frozen=True)
class PathData:
    """The plan's (x, y) pieces laid out once per check for the interval Horner of every round.

    Attributes
    ----------
    t0, h : shape (N,), each piece's start and length (s), as the interpolant defines s.
    rows : shape (dim, N, deg + 1), the coefficients, component-major.
    d_lo, d_hi : shape (dim, N, deg), bounds of the coefficients of d/ds (j c_j: exact for
        j <= 2, one ulp outward otherwise).
    """

    t0: FloatArray
    h: FloatArray
    rows: FloatArray
    d_lo: FloatArray
    d_hi: FloatArray

    @classmethod
    def of(cls, path: PiecewisePolynomial) -> PathData:
        rows = np.ascontiguousarray(path.coeffs.transpose(1, 0, 2))
        powers = np.arange(1, path.degree + 1, dtype=float)
        dc = rows[:, :, 1:] * powers
        d_lo = np.where(powers > 2, np.nextafter(dc, -np.inf), dc)
        d_hi = np.where(powers > 2, np.nextafter(dc, np.inf), dc)
        t0 = path.breaks[:-1]
        return cls(t0, path.breaks[1:] - t0, rows, d_lo, d_hi)


def local_coordinates(data: PathData, boxes: Boxes) -> tuple[Pair, FloatArray]:
    """Bounds of s = (t - t_k) / h_k over each box (0 <= s_lo: boxes lie in their piece, so
    t - t_k >= 0 and h_k > 0; outward rounding, an exact zero kept), and h_k."""
    t0, h = data.t0[boxes.piece], data.h[boxes.piece]
    lo, hi = boxes.lo - t0, boxes.hi - t0
    lo, hi = np.where(lo == 0, lo, down(lo)), np.where(hi == 0, hi, up(hi))
    s_lo, s_hi = lo / h, hi / h
    return round_out(s_lo, s_hi, underflowed(s_lo, lo) | underflowed(s_hi, hi)), h


def path_bounds(data: PathData, boxes: Boxes) -> tuple[list[Pair], list[Pair]]:
    """Bounds of each position component over the boxes, and of its time derivative (all
    components in one vectorised pass)."""
    k = boxes.piece
    (s_lo, s_hi), h = local_coordinates(data, boxes)
    dim, m = data.rows.shape[0], k.size
    s = (np.tile(s_lo, dim), np.tile(s_hi, dim))
    c = data.rows[:, k].reshape(dim * m, -1)
    lo, hi = horner(c, c, s)
    values = [(lo[i * m : (i + 1) * m], hi[i * m : (i + 1) * m]) for i in range(dim)]
    slopes: list[Pair] = []
    if data.d_lo.shape[2]:
        d_lo, d_hi = horner(
            data.d_lo[:, k].reshape(dim * m, -1), data.d_hi[:, k].reshape(dim * m, -1), s
        )
        hh = np.tile(h, dim)  # h > 0: dividing the bounds, rounded outward, bounds d/dt
        q_lo, q_hi = d_lo / hh, d_hi / hh
        d_lo, d_hi = round_out(q_lo, q_hi, underflowed(q_lo, d_lo) | underflowed(q_hi, d_hi))
        slopes = [(d_lo[i * m : (i + 1) * m], d_hi[i * m : (i + 1) * m]) for i in range(dim)]
    else:
        zero = np.zeros(m)
        slopes = [(zero, zero) for _ in range(dim)]
    return values, slopes
