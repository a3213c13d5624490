"""An initial path of a problem (:class:`Guess`): the straight line from start to goal, or a
polyline round static zones, pushed by smooth bumps past moving obstacles; and the straight
line as a trajectory (:func:`straight_line`, what is shown when no solver ran). The
multi-start (:mod:`solvers.direct.search.guesses`) and the indirect method's cold start use
them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solvers.interpolant import PiecewisePolynomial, hermite_pieces
from solvers.model.problem import Problem
from solvers.result import Trajectory

FloatArray = NDArray[np.float64]


def _smoothstep(s: FloatArray) -> FloatArray:
    return s * s * (3 - 2 * s)


def _bump(t: FloatArray, t_peak: float, horizon: float) -> FloatArray:
    """Smooth bump on [0, T], 0 at both ends (with zero slope), 1 at t_peak."""
    t_peak = min(max(t_peak, 0.05 * horizon), 0.95 * horizon)
    left = np.sin(0.5 * np.pi * np.clip(t / t_peak, 0, 1)) ** 2
    right = np.sin(0.5 * np.pi * np.clip((horizon - t) / (horizon - t_peak), 0, 1)) ** 2
    return np.where(t <= t_peak, left, right)


@dataclass(frozen=True)
class Guess:
    """An initial path: the earth-frame position p(t) = line(t) + sum of offset_j bump_j(t),
    where line is the straight line from start to goal, or the polyline through ``waypoints``
    (a route around static zones), at the smoothstep of t / T of its length."""

    label: str
    offsets: tuple[tuple[float, float, float], ...] = ()  # (t_peak, dx, dy)
    waypoints: tuple[tuple[float, float], ...] = ()  # (x, y), m, start to goal

    def path(self, problem: Problem, t: FloatArray) -> FloatArray:
        T = problem.horizon
        s = _smoothstep(np.clip(t / T, 0, 1))
        p = problem.start_array[:3, None] + (problem.goal_array - problem.start_array)[:3, None] * s
        if len(self.waypoints) > 2:
            p[:2] = _along(np.asarray(self.waypoints, dtype=float), s)
        for t_peak, dx, dy in self.offsets:
            b = _bump(t, t_peak, T)
            p[0] += dx * b
            p[1] += dy * b
        return p

    def states(self, problem: Problem, t: FloatArray) -> FloatArray:
        """States (6, n): the path, and body-frame velocities by differencing it."""
        eps = 1e-4 * problem.horizon
        p = self.path(problem, t)
        dp = (self.path(problem, t + eps) - self.path(problem, t - eps)) / (2 * eps)
        c, sn = np.cos(p[2]), np.sin(p[2])
        u = c * dp[0] + sn * dp[1]
        v = -sn * dp[0] + c * dp[1]
        return np.vstack([p, u, v, dp[2]])


def _along(points: FloatArray, s: FloatArray) -> FloatArray:
    """Positions (2, n) at the fractions s (n,) of the length of the polyline points (k, 2)."""
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    at = s * cum[-1]
    return np.vstack([np.interp(at, cum, points[:, 0]), np.interp(at, cum, points[:, 1])])


def straight_line(problem: Problem) -> Trajectory:
    """The straight-line guess as a (cubic Hermite) trajectory with zero controls, on 100
    pieces: what is shown when no solver ran (not a solution)."""
    grid = np.linspace(0.0, problem.horizon, 101)
    guess = Guess("straight")
    x = guess.states(problem, grid)
    eps = 1e-4 * problem.horizon
    dx = (guess.states(problem, grid + eps) - guess.states(problem, grid - eps)) / (2 * eps)
    h = np.diff(grid)
    zero = np.zeros((3, grid.size))
    return Trajectory(
        PiecewisePolynomial(grid, hermite_pieces(x, dx, h)),
        PiecewisePolynomial(grid, hermite_pieces(zero, zero, h)),
        0.0,
    )
