"""The multi-start's initial paths and the homotopy class of a path.

An initial path (:class:`Guess`) is the straight line from start to goal (smoothstep in time)
or a polyline round static zones, pushed by smooth bumps past moving obstacles;
:func:`straight_line` is the straight line as a trajectory (what is shown when no solver
ran). The multi-start's guesses (:func:`initial_guesses`) are the straight line, the routes
round the zones (:mod:`.routes`) and a detour either side of each moving obstacle (a smooth
bump by the obstacle's own :meth:`~solvers.obstacles.base.Obstacle.detours`: for a circle,
towards a point 1.5 a + 0.5 m off its centre at the time the straight line passes closest),
then their combinations; the indirect method's cold start uses the straight line. A path's
homotopy class is the side it passes each obstacle on
(:meth:`~solvers.obstacles.base.Obstacle.winding`: for a circle, floor(W / 2 pi) of its
winding angle W).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solvers.direct.search.routes import routes
from solvers.interpolant import PiecewisePolynomial, Trajectory, hermite_pieces
from solvers.model.problem import Problem
from solvers.obstacles.base import Obstacle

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


def initial_guesses(problem: Problem, max_starts: int) -> list[Guess]:
    """The straight line, the routes around static zones (:mod:`.routes`), then a detour
    either side of each moving obstacle, then combinations."""
    straight = Guess("straight")
    guesses = [straight]
    guesses += [Guess(label, waypoints=line) for label, line in routes(problem, max_starts - 1)]
    T = problem.horizon
    t = np.linspace(0.0, T, 401)
    line = straight.path(problem, t)[:2]
    line_v = np.gradient(line, t, axis=1)
    every = [(ob, _named(ob.detours(t, line, line_v))) for ob in problem.obstacles]
    detouring = [(ob, d) for ob, d in _as_required(every, line, t) if d]  # zones: routes
    for ob, named in detouring:
        for side_name, offset in named:
            guesses.append(Guess(f"{ob.name}:{side_name}", (offset,)))
    if len(detouring) > 1:
        for combo in itertools.product(*[named for _, named in detouring]):
            label = ",".join(
                f"{ob.name}:{side}" for (ob, _), (side, _) in zip(detouring, combo, strict=True)
            )
            guesses.append(Guess(label, tuple(offset for _, offset in combo)))
    return guesses[: max(1, max_starts)]


Named = tuple[tuple[str, tuple[float, float, float]], ...]


def _named(detours: tuple[tuple[float, float, float], ...]) -> Named:
    """Left and right for a pair of detours; "side" for the one side a rule requires."""
    names = ("left", "right") if len(detours) == 2 else ("side",) * len(detours)
    return tuple(zip(names, detours, strict=True))


def _as_required(
    every: list[tuple[Obstacle, Named]], line: FloatArray, t: FloatArray
) -> list[tuple[Obstacle, Named]]:
    """The detours without those that push the line into the keep-out of an obstacle that
    requires a side (its one detour, "side": a rule of the road's keep-out), so that the
    multi-start takes that side as given rather than trying both."""
    required = [ob for ob, named in every if len(named) == 1 and named[0][0] == "side"]
    if not required:
        return every
    out = []
    for ob, named in every:
        kept = []
        for side, (t_peak, dx, dy) in named:
            k = int(np.argmin(np.abs(t - t_peak)))
            at = (line[:, k] + (dx, dy))[:, None]
            inside = any(
                float(r.distances(at, t[k : k + 1])[0]) < r.clearance
                for r in required
                if r is not ob
            )
            if not inside:
                kept.append((side, (t_peak, dx, dy)))
        out.append((ob, tuple(kept)))
    return out


def homotopy_class(problem: Problem, path: Callable[[FloatArray], FloatArray]) -> tuple[int, ...]:
    """Which side of every obstacle a path passes: per obstacle, floor(W / 2 pi) of the total
    winding angle W of p(t) - o(t) about the obstacle's moving centre. Paths with the same start
    and goal have windings that differ by whole turns, so passing an obstacle on the other side
    changes its entry by one. The labels stay put when the goal moves a little with the obstacle
    between start and goal (W near +-pi, the common case); they shift when the start and end
    directions seen from the obstacle nearly coincide (W near a whole turn). ``path`` maps times
    (n,) to (>= 2, n) positions."""
    t = np.linspace(0.0, problem.horizon, _WINDING_SAMPLES)
    p = np.asarray(path(t))[:2]
    return tuple(k for ob in problem.obstacles for k in ob.winding(t, p))


#: samples of the winding computation (the angle about an obstacle must change by less than
#: pi between samples; a path that clears the keep-out a by a, passing at relative speed V,
#: turns at most about V T / (a n) rad per sample).
_WINDING_SAMPLES = 4001
