"""An uncertain track: a keep-out circle about a sampled track whose radius grows with the
uncertainty of the reported positions, r(t) = a + k sigma(t).

sigma(t) (m) is the position's standard deviation: ``sigma_k`` at the samples, linear between
them, ``sigma_0`` before the first and sigma_n + growth (t - t_n) after the last (a report's
error grows as it ages); k is the request's ``options.uncertainty_factor``. Everything is the
track's (:class:`solvers.obstacles.track.TrackedCircle`) but the radius:

* the NLP keeps |p_i - o(t_i)| >= r(t_i) + margin (+ the swept radius, with the largest r of
  the point and its neighbours there);
* :meth:`UncertainCircle.distances` is |p - o(t)| - k sigma(t), so everything that compares a
  distance with the clearance (screening, routes, the exports' leg checks) sees the widened
  keep-out;
* the certificate is :func:`solvers.certify.widening.check_widening_clearance`: a rigorous
  lower bound of d(t) - r(t) over [0, T] (r bounded above on every time box with outward
  rounding); the report's ``required`` is r at the closest approach;
* the indirect method has no barrier for a radius that changes in time (``barrier`` None).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, replace
from typing import Self

import numpy as np

from solvers.certify.clearance import ClearanceReport, MovingCentre
from solvers.certify.swept import swept_disks
from solvers.certify.widening import check_widening_clearance
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import ProblemError
from solvers.motion.intervals import add, div, mul, sub
from solvers.obstacles.base import End, FloatArray, KeepOut, Sketch
from solvers.obstacles.track import TrackedCircle


@dataclass(frozen=True)
class Widening:
    """k sigma(t): ``times`` (n,) strictly increasing (s), ``sigma`` (n,) >= 0 (m),
    ``growth`` >= 0 (m/s) beyond the last time, ``factor`` k >= 0."""

    times: tuple[float, ...]
    sigma: tuple[float, ...]
    growth: float
    factor: float

    def shifted(self, t: float) -> Widening:
        """The same k sigma on the local time tau = t' - t (its sample times moved by -t)."""
        if t == 0.0:
            return self
        return replace(self, times=tuple(float(ti - t) for ti in self.times))

    def at(self, t: FloatArray) -> FloatArray:
        """k sigma(t) (m) at times t (n,), in floating point."""
        ts, s = np.asarray(self.times), np.asarray(self.sigma)
        tt = np.asarray(t, dtype=float)
        inside = np.interp(tt, ts, s)
        after = s[-1] + self.growth * np.maximum(tt - ts[-1], 0.0)
        return np.asarray(self.factor * np.where(tt > ts[-1], after, inside), dtype=float)

    def upper(self, lo: FloatArray, hi: FloatArray) -> FloatArray:
        """Rigorous upper bounds (n,) of k sigma over the boxes [lo_i, hi_i] (s): sigma is
        linear on every piece, so its largest value is at an end of the box or at a sample in
        it; each end's value is bounded with outward rounding."""
        return self._extreme(lo, hi, upper=True)

    def lower(self, lo: FloatArray, hi: FloatArray) -> FloatArray:
        """Rigorous lower bounds (n,) of k sigma over the boxes (as :meth:`upper`)."""
        return self._extreme(lo, hi, upper=False)

    def _extreme(self, lo: FloatArray, hi: FloatArray, upper: bool) -> FloatArray:
        ts, s = np.asarray(self.times), np.asarray(self.sigma)
        a, b = self._sigma_bounds(lo), self._sigma_bounds(hi)
        side = 1 if upper else 0
        pick = np.maximum if upper else np.minimum
        ends = pick(a[side], b[side])
        padded = np.append(s, -np.inf if upper else np.inf)
        i0 = np.searchsorted(ts, lo, side="left")
        i1 = np.searchsorted(ts, hi, side="right")
        # the samples in each box: the extreme of s[i0:i1] (none when the range is empty)
        idx = np.column_stack([i0, i1]).ravel()
        within = (np.maximum if upper else np.minimum).reduceat(padded, idx)[::2]
        within = np.where(i1 > i0, within, -np.inf if upper else np.inf)
        sigma = pick(ends, within)
        k = np.full(lo.size, self.factor)
        return np.asarray(mul(k, k, sigma, sigma)[side], dtype=float)

    def slope_bounds(self, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rigorous bounds of k dsigma/dt over the boxes (one-sided slopes at the samples):
        the slopes of the pieces each box meets (0 before the first sample, ``growth`` after
        the last)."""
        ts, s = np.asarray(self.times), np.asarray(self.sigma)
        if ts.size >= 2:
            ds = sub(s[1:], s[1:], s[:-1], s[:-1])
            dt = sub(ts[1:], ts[1:], ts[:-1], ts[:-1])
            q = div(ds[0], ds[1], dt[0], dt[1])
            inner_lo, inner_hi = q[0], q[1]
        else:
            inner_lo = inner_hi = np.zeros(0)
        ext_lo = np.concatenate([[0.0], inner_lo, [self.growth], [np.inf]])
        ext_hi = np.concatenate([[0.0], inner_hi, [self.growth], [-np.inf]])
        j0 = np.searchsorted(ts, lo, side="right")  # piece index + 1 of lo (0: before)
        j1 = np.searchsorted(ts, hi, side="left")  # of hi
        j1 = np.maximum(j1, j0)
        idx = np.column_stack([j0, j1 + 1]).ravel()
        slo = np.minimum.reduceat(ext_lo, idx)[::2]
        shi = np.maximum.reduceat(ext_hi, idx)[::2]
        k = np.full(lo.size, self.factor)
        out = mul(k, k, slo, shi)
        return np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=float)

    def _sigma_bounds(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rigorous bounds of sigma at the times t (n,)."""
        ts, s = np.asarray(self.times), np.asarray(self.sigma)
        n = ts.size
        lo_out, hi_out = np.full(t.size, s[0]), np.full(t.size, s[0])
        if n >= 2:
            j = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, n - 2)
            t0, t1, s0, s1 = ts[j], ts[j + 1], s[j], s[j + 1]
            num = sub(t, t, t0, t0)
            den = sub(t1, t1, t0, t0)
            frac = div(num[0], num[1], den[0], den[1])
            f_lo, f_hi = np.clip(frac[0], 0.0, 1.0), np.clip(frac[1], 0.0, 1.0)
            ds = sub(s1, s1, s0, s0)
            step = mul(ds[0], ds[1], f_lo, f_hi)
            val = add(s0, s0, step[0], step[1])
            lo_out, hi_out = np.asarray(val[0]), np.asarray(val[1])
        last = t > ts[-1]
        if np.any(last):
            g = np.full(t.size, self.growth)
            end = np.full(t.size, ts[-1])
            age = sub(t, t, end, end)
            rise = mul(g, g, np.maximum(age[0], 0.0), age[1])
            grown = add(np.full(t.size, s[-1]), np.full(t.size, s[-1]), rise[0], rise[1])
            lo_out = np.where(last, grown[0], lo_out)
            hi_out = np.where(last, grown[1], hi_out)
        before = t < ts[0]
        lo_out = np.where(before, s[0], lo_out)
        hi_out = np.where(before, s[0], hi_out)
        return np.asarray(lo_out, dtype=float), np.asarray(hi_out, dtype=float)


@dataclass(frozen=True)
class UncertainCircle(TrackedCircle):
    """A track's keep-out circle of radius ``clearance`` + k sigma(t) (see the module)."""

    widening: Widening = Widening((0.0,), (0.0,), 0.0, 0.0)

    kind = "uncertain_track"

    def radius(self, t: FloatArray) -> FloatArray:
        """r(t) = a + k sigma(t) (m) at times t (n,)."""
        return np.asarray(self.clearance + self.widening.at(np.asarray(t, dtype=float)))

    def check_ends(self, ends: Sequence[End]) -> None:
        """No end inside the widened keep-out r(t) at its time."""
        super().check_ends(ends)
        for key, state, t in ends:
            centre = self.position(np.array([t]))[:, 0]
            dist = math.hypot(state[0] - centre[0], state[1] - centre[1])
            r = float(self.radius(np.array([t]))[0])
            if dist < r:
                raise ProblemError(
                    (key,),
                    f"the {key} ({state[0]:g}, {state[1]:g}) is inside the widened keep-out of "
                    f"obstacle {self.name!r} at t = {t:g} s: distance {dist:.6g} m < "
                    f"{r:.6g} m (clearance {self.clearance:g} m + k sigma)",
                )

    def window(self, t: float) -> Self:
        """The track and its widening shifted to the local time tau = t' - t."""
        return replace(super().window(t), widening=self.widening.shifted(t))

    def identity(self) -> Hashable:
        return (*super().identity(), self.widening)  # type: ignore[misc]

    def distances(self, pos: FloatArray, times: FloatArray) -> FloatArray:
        """|p - o(t)| - k sigma(t): compared with the clearance, the widened keep-out."""
        return np.asarray(super().distances(pos, times) - self.widening.at(times), dtype=float)

    def keep_out(
        self, times: FloatArray, horizon: float, margin: float = 0.0, swept: bool = False
    ) -> KeepOut:
        extra = self.widening.at(times)
        if swept:
            centres, rho = swept_disks(self, times, horizon)
            extra = np.maximum(extra, np.maximum(np.roll(extra, 1), np.roll(extra, -1)))
        else:
            centres, rho = self.position(times), np.zeros(times.size)
        radius = self.clearance + margin + extra + rho
        return KeepOut(centres.T.ravel(), radius**2, np.full(times.size, np.inf))

    def barrier(self) -> MovingCentre | None:
        return None

    def certify(self, states: PiecewisePolynomial, time_limit: float) -> ClearanceReport:
        return check_widening_clearance(states, self, self.widening, time_limit=time_limit)

    def widened(self, by: float) -> Self:
        return replace(self, clearance=self.clearance + by)

    def sketch(self, times: FloatArray) -> Sketch:
        base = super().sketch(times)
        return replace(base, radii=self.radius(times))
