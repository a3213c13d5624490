"""A moving circle: a keep-out disk of radius ``clearance`` about a centre that moves by a
motion law in t (the paper's obstacles, eqs. 10, 11).

Its NLP rows are |p_i - o(t_i)|^2 >= (a + margin + rho_i)^2 at the constraint points, its
centres at the points the parameters it owns (rho_i > 0 only on swept points:
:mod:`solvers.certify.swept`); the indirect method's barrier is the same circle; the
certificate is the branch and bound of :mod:`solvers.certify.clearance`.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, replace
from typing import Self

import casadi as ca
import numpy as np
from shapely.geometry.base import BaseGeometry

from solvers.certify.clearance import ClearanceReport, MovingCentre, check_clearance
from solvers.certify.swept import swept_disks
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import ProblemError
from solvers.motion import Motion, MotionLawError, check_law
from solvers.obstacles.base import Detour, End, FloatArray, KeepOut, KeepOutRows, Sketch


@dataclass(frozen=True)
class CircleShape:
    """The NLP rows of one moving circle: one per constraint point.

    ``rows(pos)``: pos (2, n) symbolic positions; parameters O (2, n), the centres, as
    vec(O) = (x_0, y_0, x_1, y_1, ...); rows |pos_i - O_i|^2, shape (n, 1)."""

    pointwise: bool = True

    def rows(self, pos: ca.SX) -> KeepOutRows:
        centres = ca.SX.sym("O", 2, pos.shape[1])
        return KeepOutRows(ca.vec(centres), ca.sum1((pos - centres) ** 2).T, ca.SX(0, 1))


CIRCLE_SHAPE = CircleShape()


@dataclass(frozen=True)
class MovingCircle:
    """A circular keep-out whose centre (x(t), y(t)) moves (m, t in s): the base of every
    moving kind. As it is, the kind ``circle``: two motion laws.

    ``x`` and ``y`` are :data:`solvers.motion.Motion`; :class:`solvers.obstacles.track.
    TrackedCircle` is the same circle about a sampled track's interpolant."""

    name: str
    x: Motion
    y: Motion
    clearance: float

    kind = "circle"
    shape = CIRCLE_SHAPE

    def position(self, t: FloatArray, order: int = 0) -> FloatArray:
        """Centre (or its time derivative of the given order) at times t: shape (2, n)."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        return np.vstack([self.x.evaluate(tt, order), self.y.evaluate(tt, order)])

    # ------------------------------------------------------------------ admission
    def _law_field(self, axis: str) -> tuple[str, ...]:
        return (axis,)

    def check(self, index: int, horizon: float, ends: Sequence[End]) -> None:
        """The clearance finite and > 0, both laws proven finite, bounded and continuous on
        [0, horizon] (:func:`solvers.motion.check_law`), and no end inside the keep-out."""
        if not (math.isfinite(self.clearance) and self.clearance > 0):
            raise ProblemError(
                ("obstacles", index, "clearance"),
                f"expected a finite clearance > 0 m, got {self.clearance}",
            )
        for axis, law in (("x", self.x), ("y", self.y)):
            try:
                check_law(law, horizon)
            except MotionLawError as exc:
                raise ProblemError(("obstacles", index, *self._law_field(axis)), str(exc)) from exc
        self.check_ends(ends)

    def check_ends(self, ends: Sequence[End]) -> None:
        """No end inside the keep-out at its time."""
        for key, state, t in ends:
            centre = self.position(np.array([t]))[:, 0]
            dist = math.hypot(state[0] - centre[0], state[1] - centre[1])
            if dist < self.clearance:
                raise ProblemError(
                    (key,),
                    f"the {key} ({state[0]:g}, {state[1]:g}) is inside the keep-out of obstacle "
                    f"{self.name!r} at t = {t:g} s: distance {dist:.6g} m < clearance "
                    f"{self.clearance:g} m (centre at ({centre[0]:.6g}, {centre[1]:.6g}))",
                )

    def screened(self, paths: Sequence[FloatArray]) -> Self:
        """A moving circle has one row per point: it is itself near any path."""
        return self

    def window(self, t: float) -> Self:
        """Both motions shifted to the local time tau = t' - t (:meth:`MotionLaw.shifted`,
        :meth:`TrackCoordinate.shifted`)."""
        return replace(self, x=self.x.shifted(t), y=self.y.shifted(t))

    def widened(self, by: float) -> Self:
        return replace(self, clearance=self.clearance + by)

    def identity(self) -> Hashable:
        return (self.x.source, self.y.source, self.clearance)

    def reach(self, horizon: float) -> FloatArray:
        """The centre at 0 and at the horizon, shape (2, 2)."""
        return self.position(np.array([0.0, horizon]))

    # ------------------------------------------------------------------ planning
    def distances(self, pos: FloatArray, times: FloatArray) -> FloatArray:
        return np.asarray(np.hypot(*(pos - self.position(times))), dtype=float)

    def keep_out(
        self, times: FloatArray, horizon: float, margin: float = 0.0, swept: bool = False
    ) -> KeepOut:
        """Centres at ``times`` (n,) as vec((2, n)), lower bounds (a + margin + rho_i)^2."""
        if swept:
            centres, rho = swept_disks(self, times, horizon)
        else:
            centres, rho = self.position(times), np.zeros(times.size)
        radius = np.full(times.size, self.clearance + margin) + rho
        return KeepOut(centres.T.ravel(), radius**2, np.full(times.size, np.inf))

    def keep_out_start(self, times: FloatArray, pos: FloatArray) -> FloatArray:
        return np.zeros(0)

    def barrier(self) -> MovingCentre | None:
        return self

    def certify(self, states: PiecewisePolynomial, time_limit: float) -> ClearanceReport:
        return check_clearance(states, self, time_limit=time_limit)

    def detours(self, t: FloatArray, line: FloatArray, line_v: FloatArray) -> tuple[Detour, ...]:
        """A smooth push towards a point 1.5 a + 0.5 m off the centre, either side of the
        line's velocity relative to the obstacle, at the time the line passes closest."""
        o = self.position(t)
        k = int(np.argmin(np.hypot(*(line - o))))
        rel = line_v[:, k] - self.position(t[k : k + 1], 1)[:, 0]
        if np.hypot(*rel) < 1e-9:
            rel = line[:, -1] - line[:, 0]
        if np.hypot(*rel) < 1e-9:
            rel = np.array([1.0, 0.0])
        normal = np.array([-rel[1], rel[0]]) / np.hypot(*rel)
        reach = 1.5 * self.clearance + 0.5
        out = []
        for side in (1.0, -1.0):
            target = o[:, k] + side * reach * normal
            dx, dy = target - line[:, k]
            out.append((float(t[k]), float(dx), float(dy)))
        return tuple(out)

    def winding(self, t: FloatArray, p: FloatArray) -> tuple[int, ...]:
        """floor(W / 2 pi) of the winding angle W of p(t) - o(t) about the moving centre."""
        rel = p - self.position(t)
        angle = np.unwrap(np.arctan2(rel[1], rel[0]))
        return (math.floor(float(angle[-1] - angle[0]) / (2 * math.pi)),)

    def outline(self) -> BaseGeometry | None:
        return None

    def anchors(self) -> FloatArray:
        return np.zeros((2, 0))

    def sketch(self, times: FloatArray) -> Sketch:
        return Sketch(self.kind, self.name, self.clearance, self.position(times), np.zeros((3, 0)))

    def leg_distance(self, a: FloatArray, b: FloatArray) -> tuple[float, FloatArray] | None:
        return None  # it moves: the leg's samples in time measure it
