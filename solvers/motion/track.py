"""Sampled obstacle tracks: one coordinate of a centre given as samples, not as a formula.

A tracker or an AIS feed gives an obstacle's positions at times t_0 < ... < t_n. Each
coordinate is interpolated by a cubic Hermite spline whose node slopes are those of the
not-a-knot cubic spline through the samples (:class:`scipy.interpolate.CubicSpline`): on piece
k, with s = (t - t_k) / h_k and h_k = t_{k+1} - t_k (real numbers),

    p(t) = v_k H00(s) + h_k m_k H10(s) + v_{k+1} H01(s) + h_k m_{k+1} H11(s),

so p(t_k) = v_k and p'(t_k) = m_k exactly: the interpolant is C1 by construction (C2 up to
the rounding of the slopes), and exact on straight-line motion (the not-a-knot spline
reproduces every cubic, so lines; the node slopes of a line are its velocity to rounding).
Why this one: on a 5 m circle sampled 80 times it is within 7e-5 m of the motion, against 7e-4
(three-point Hermite slopes), 1.1e-3 (Akima) and 1.1e-2 m (PCHIP, which flattens every
coordinate's extremum to zero velocity); all four reproduce lines to 1e-14. Its cost: a
sample's error spreads (decaying about 4-fold per sample) instead of staying local.

Beyond the samples the coordinate is undefined (NaN), or, with ``extrapolate``, continued at
constant velocity from the end: p(t) = v_0 + m_0 (t - t_0) before t_0, v_n + m_n (t - t_n)
after t_n (C1 at the joins as well). A track may fix its end velocity m_n (an AIS contact's
reported course and speed): the spline is then clamped at t_n instead of not-a-knot.

:meth:`TrackCoordinate.enclose` bounds that function (as a function of real t) and its time
derivative over boxes of time with the outward-rounded interval arithmetic of
:mod:`solvers.motion.intervals`: every box is split at the samples it contains, each part
evaluated by interval Horner on its piece, and the parts' bounds joined.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from solvers.motion.enclosure import Enclosure
from solvers.motion.errors import MotionLawError
from solvers.motion.intervals import add, div, mul, sub

FloatArray = NDArray[np.float64]
_Pair = tuple[FloatArray, FloatArray]

#: The extrapolation a track may ask for beyond its samples.
CONSTANT_VELOCITY = "constant_velocity"


def _iv(result: tuple[FloatArray, FloatArray, object, object]) -> _Pair:
    return result[0], result[1]


def _const(value: float | FloatArray, n: int) -> _Pair:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    return v, v.copy()


@dataclass(frozen=True, eq=False)
class TrackCoordinate:
    """One coordinate of a sampled track (see the module docstring for the interpolant).

    Build it with :func:`track_coordinates`. Coordinates compare equal (and hash) by their
    ``source``, a digest of the samples and the extrapolation.

    Attributes
    ----------
    source : str, e.g. ``"track x 1a2b..."`` (what caches and scenario keys use).
    times, values : shape (n,), n >= 2, the samples (s, m); times strictly increasing.
    slopes : shape (n,), the node slopes m_k (m/s).
    extrapolate : continue at constant velocity beyond the samples (else NaN there).
    """

    source: str
    times: FloatArray = field(repr=False)
    values: FloatArray = field(repr=False)
    slopes: FloatArray = field(repr=False)
    extrapolate: bool
    is_constant: bool = False
    _cache: dict[str, object] = field(default_factory=dict, init=False, repr=False)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TrackCoordinate) and other.source == self.source

    def __hash__(self) -> int:
        return hash(self.source)

    def shifted(self, t: float) -> TrackCoordinate:
        """The coordinate on the local time tau = t' - t: its sample times moved by -t (the
        same values and node slopes, so the same interpolant)."""
        if t == 0.0 or self.is_constant:
            return self
        return replace(self, times=self.times - t, source=f"{self.source} from {t!r}")

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def _coefficients(self) -> FloatArray:
        """Float coefficients a_0..a_3 of each piece in s, shape (n - 1, 4)."""
        if "coeffs" not in self._cache:
            t, v, m = self.times, self.values, self.slopes
            h = np.diff(t)
            hm0, hm1, dv = h * m[:-1], h * m[1:], np.diff(v)
            a = np.stack([v[:-1], hm0, 3 * dv - 2 * hm0 - hm1, -2 * dv + hm0 + hm1], axis=1)
            self._cache["coeffs"] = a
        out: FloatArray = self._cache["coeffs"]  # type: ignore[assignment]
        return out

    def _interval_coefficients(self) -> tuple[list[_Pair], _Pair]:
        """Bounds of a_0..a_3 of each piece (from the exact real h_k, rounded outward), shape
        (n - 1,) each, and of h_k."""
        if "icoeffs" not in self._cache:
            t, v, m = self.times, self.values, self.slopes
            n = t.size - 1
            h = _iv(sub(t[1:], t[1:], t[:-1], t[:-1]))
            hm0 = _iv(mul(*h, m[:-1], m[:-1]))
            hm1 = _iv(mul(*h, m[1:], m[1:]))
            dv = _iv(sub(v[1:], v[1:], v[:-1], v[:-1]))
            three, two = _const(3.0, n), _const(2.0, n)
            a2 = _iv(sub(*_iv(sub(*_iv(mul(*three, *dv)), *_iv(mul(*two, *hm0)))), *hm1))
            a3 = _iv(add(*_iv(sub(*hm0, *_iv(mul(*two, *dv)))), *hm1))
            self._cache["icoeffs"] = ([(v[:-1], v[:-1]), hm0, a2, a3], h)
        out: tuple[list[_Pair], _Pair] = self._cache["icoeffs"]  # type: ignore[assignment]
        return out

    def evaluate(self, times: ArrayLike, order: int = 0) -> FloatArray:
        """The coordinate (order 0, m), its velocity (1, m/s) or acceleration (2, m/s^2) at
        ``times`` (any shape, kept); NaN outside the samples unless ``extrapolate``."""
        if isinstance(order, bool) or order not in (0, 1, 2):
            raise ValueError(f"order must be 0, 1 or 2, got {order!r}")
        t = np.asarray(times, dtype=np.float64)
        flat = t.reshape(-1)
        tk, a = self.times, self._coefficients()
        k = np.clip(np.searchsorted(tk, flat, side="right") - 1, 0, tk.size - 2)
        h = tk[k + 1] - tk[k]
        s = (flat - tk[k]) / h
        c = a[k]
        if order == 0:
            out = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * c[:, 3]))
        elif order == 1:
            out = (c[:, 1] + s * (2 * c[:, 2] + 3 * s * c[:, 3])) / h
        else:
            out = (2 * c[:, 2] + 6 * s * c[:, 3]) / (h * h)
        before, after = flat < tk[0], flat > tk[-1]
        if self.extrapolate:
            ends = ((before, 0), (after, -1))
            for where, e in ends:
                value = (self.values[e] + self.slopes[e] * (flat - tk[e]), self.slopes[e], 0.0)
                out = np.where(where, value[order], out)
        else:
            out = np.where(before | after | np.isnan(flat), np.nan, out)
        return np.asarray(out, dtype=np.float64).reshape(t.shape)

    def enclose(self, t_lo: ArrayLike, t_hi: ArrayLike, derivative: bool = False) -> Enclosure:
        """Rigorous bounds of the coordinate (and of its velocity) over boxes of time.

        Parameters
        ----------
        t_lo, t_hi : shape (n,), the boxes [t_lo[i], t_hi[i]] (s), t_lo <= t_hi.
        derivative : also bound dp/dt.

        Returns
        -------
        Enclosure of shape (n,) arrays; ``jump`` is never set (the function is C1),
        ``undefined`` where a box reaches beyond the samples without ``extrapolate``.
        """
        lo = np.asarray(t_lo, dtype=np.float64).reshape(-1)
        hi = np.asarray(t_hi, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape:
            raise ValueError(f"t_lo and t_hi: expected one shape, got {lo.shape} and {hi.shape}")
        n = lo.size
        out = [np.full(n, math.inf), np.full(n, -math.inf)]
        dout = [np.full(n, math.inf), np.full(n, -math.inf)]
        undefined = np.isnan(lo) | np.isnan(hi)
        parts = [self._inner(lo, hi, derivative), *self._outer(lo, hi, derivative)]
        for box, bounds, slope in parts:
            np.minimum.at(out[0], box, bounds[0])
            np.maximum.at(out[1], box, bounds[1])
            np.minimum.at(dout[0], box, slope[0])
            np.maximum.at(dout[1], box, slope[1])
        if not self.extrapolate:
            undefined |= (lo < self.times[0]) | (hi > self.times[-1])
        undefined |= ~np.isfinite(out[0]) | ~np.isfinite(out[1])
        vlo, vhi = np.where(undefined, -math.inf, out[0]), np.where(undefined, math.inf, out[1])
        jump = np.zeros(n, dtype=bool)
        if not derivative:
            return Enclosure(vlo, vhi, undefined, jump)
        dlo = np.where(undefined | np.isnan(dout[0]), -math.inf, dout[0])
        dhi = np.where(undefined | np.isnan(dout[1]), math.inf, dout[1])
        return Enclosure(vlo, vhi, undefined, jump, dlo, dhi)

    def _inner(
        self, lo: FloatArray, hi: FloatArray, derivative: bool
    ) -> tuple[NDArray[np.intp], _Pair, _Pair]:
        """The parts of the boxes within [t_0, t_n], one per (box, piece) pair: box index,
        value bounds and slope bounds (slopes [0, 0] when not asked for)."""
        tk = self.times
        last = tk.size - 2
        inside = (hi >= tk[0]) & (lo <= tk[-1])
        box = np.flatnonzero(inside)
        blo, bhi = np.maximum(lo[box], tk[0]), np.minimum(hi[box], tk[-1])
        k_lo = np.clip(np.searchsorted(tk, blo, side="right") - 1, 0, last)
        k_hi = np.maximum(np.clip(np.searchsorted(tk, bhi, side="left") - 1, 0, last), k_lo)
        counts = k_hi - k_lo + 1
        first = np.cumsum(counts) - counts
        box = np.repeat(box, counts)
        k = np.repeat(k_lo, counts) + (np.arange(int(counts.sum())) - np.repeat(first, counts))
        plo = np.maximum(np.repeat(blo, counts), tk[k])
        phi = np.minimum(np.repeat(bhi, counts), tk[k + 1])
        coeffs, (h_lo, h_hi) = self._interval_coefficients()
        h = (h_lo[k], h_hi[k])
        # s = (t - t_k) / h_k over the part, outward; the part lies in the piece: s in [0, 1]
        s_lo = _iv(div(*_iv(sub(plo, plo, tk[k], tk[k])), *h))[0]
        s_hi = _iv(div(*_iv(sub(phi, phi, tk[k], tk[k])), *h))[1]
        s = (np.clip(s_lo, 0.0, 1.0), np.clip(s_hi, 0.0, 1.0))
        c = [(a[0][k], a[1][k]) for a in coeffs]
        value = _horner(c, s)
        if not derivative:
            zero = np.zeros(k.size)
            return box, value, (zero, zero)
        m = k.size
        dc = [c[1], _iv(mul(*_const(2.0, m), *c[2])), _iv(mul(*_const(3.0, m), *c[3]))]
        slope = _iv(div(*_horner(dc, s), *h))
        return box, value, slope

    def _outer(
        self, lo: FloatArray, hi: FloatArray, derivative: bool
    ) -> list[tuple[NDArray[np.intp], _Pair, _Pair]]:
        """The parts of the boxes before t_0 and after t_n, on the constant-velocity lines
        (none without ``extrapolate``: those boxes are undefined)."""
        if not self.extrapolate:
            return []
        parts = []
        tk = self.times
        for e, box in ((0, np.flatnonzero(lo < tk[0])), (-1, np.flatnonzero(hi > tk[-1]))):
            if e == 0:
                plo, phi = lo[box], np.minimum(hi[box], tk[0])
            else:
                plo, phi = np.maximum(lo[box], tk[-1]), hi[box]
            m = box.size
            v, slope = _const(self.values[e], m), _const(self.slopes[e], m)
            dt = _iv(sub(plo, phi, *_const(tk[e], m)))
            parts.append((box, _iv(add(*v, *_iv(mul(*slope, *dt)))), slope))
        return parts

    def check(self, horizon: float) -> None:
        """Raise :class:`MotionLawError` unless the track is plannable on [0, horizon]: it
        covers the horizon (or extrapolates), and its interpolant's slopes are finite."""
        if not np.all(np.isfinite(self.slopes)) or not np.all(np.isfinite(self._coefficients())):
            raise MotionLawError("the track's interpolant is not finite (samples too large)")
        if not self.extrapolate and (self.start > 0.0 or self.end < horizon):
            raise MotionLawError(
                f"the track covers [{self.start:g}, {self.end:g}] s, not the horizon "
                f'[0, {horizon:g}] s; give "extrapolate": "{CONSTANT_VELOCITY}" to continue '
                "it at its end velocities"
            )

    def covers(self, horizon: float) -> bool:
        """Whether the samples span [0, horizon] (no extrapolation needed)."""
        return self.start <= 0.0 and self.end >= horizon


def _horner(c: list[_Pair], s: _Pair) -> _Pair:
    """Interval Horner: coefficient bounds lowest power first, s bounds (all shape (m,))."""
    lo, hi = c[-1]
    for a in reversed(c[:-1]):
        lo, hi = _iv(mul(lo, hi, *s))
        lo, hi = _iv(add(lo, hi, *a))
    return lo, hi


def track_coordinates(
    t: ArrayLike,
    x: ArrayLike,
    y: ArrayLike,
    extrapolate: str | None = None,
    end_velocity: tuple[float, float] | None = None,
) -> tuple[TrackCoordinate, TrackCoordinate]:
    """The x and y coordinates of a sampled track.

    Parameters
    ----------
    t, x, y : shape (n,), n >= 2: sample times (s, strictly increasing, finite) and
        positions (m, finite).
    extrapolate : None, or ``"constant_velocity"``.
    end_velocity : (vx, vy) (m/s, finite), or None: the slopes at the last sample are these
        (the spline clamped there instead of not-a-knot), so a track extrapolated beyond its
        last sample continues at exactly this velocity (an AIS contact's reported course and
        speed). A track on a line at this velocity is still reproduced exactly.

    Raises
    ------
    MotionLawError
        Fewer than 2 samples, unequal lengths, times not finite or not strictly increasing,
        non-finite positions, an unknown extrapolation.
    """
    ts = np.asarray(t, dtype=np.float64).reshape(-1)
    if ts.size < 2:
        raise MotionLawError(f"a track needs at least 2 samples, got {ts.size}")
    if extrapolate not in (None, CONSTANT_VELOCITY):
        raise MotionLawError(f"extrapolate: expected {CONSTANT_VELOCITY!r}, got {extrapolate!r}")
    if not np.all(np.isfinite(ts)):
        raise MotionLawError("the track's times must be finite")
    if np.any(np.diff(ts) <= 0):
        i = int(np.argmax(np.diff(ts) <= 0))
        raise MotionLawError(
            f"the track's times must be strictly increasing: t[{i + 1}] = {ts[i + 1]:g} s "
            f"follows t[{i}] = {ts[i]:g} s"
        )
    if end_velocity is not None and not all(math.isfinite(v) for v in end_velocity):
        raise MotionLawError("the track's end velocity must be finite")
    out = []
    for k, (axis, values) in enumerate((("x", x), ("y", y))):
        vs = np.asarray(values, dtype=np.float64).reshape(-1)
        if vs.size != ts.size:
            raise MotionLawError(f"the track has {ts.size} times but {vs.size} {axis} values")
        if not np.all(np.isfinite(vs)):
            raise MotionLawError(f"the track's {axis} values must be finite")
        end: Any = "not-a-knot" if end_velocity is None else (1, float(end_velocity[k]))
        spline = CubicSpline(ts, vs, bc_type=("not-a-knot", end))
        slopes = np.asarray(spline(ts, 1), dtype=np.float64)
        if end_velocity is not None:
            slopes[-1] = float(end_velocity[k])  # exactly, not to the spline's rounding
        parts = [ts.tobytes(), vs.tobytes(), str(extrapolate).encode()]
        if end_velocity is not None:
            parts.append(np.asarray(end_velocity, dtype=np.float64).tobytes())
        digest = hashlib.sha256(b"".join(parts)).hexdigest()[:32]
        ts_, vs_ = ts.copy(), vs.copy()
        for arr in (ts_, vs_, slopes):
            arr.setflags(write=False)
        out.append(
            TrackCoordinate(f"track {axis} {digest}", ts_, vs_, slopes, extrapolate is not None)
        )
    return out[0], out[1]
