"""Initial guesses of the multi-start and the homotopy class of a path.

The guesses are the straight line from start to goal (smoothstep in time) and a detour either
side of each obstacle (a smooth bump by the obstacle's own :meth:`~solvers.obstacles.base.
Obstacle.detours`: for a circle, towards a point 1.5 a + 0.5 m off its centre at the time the
straight line passes closest), then their combinations. A path's homotopy class is the side it
passes each obstacle on (:meth:`~solvers.obstacles.base.Obstacle.winding`: for a circle,
floor(W / 2 pi) of its winding angle W).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from solvers.direct.guess import Guess
from solvers.direct.search.routes import routes
from solvers.model.problem import Problem

FloatArray = NDArray[np.float64]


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
    every = [(ob, ob.detours(t, line, line_v)) for ob in problem.obstacles]
    detouring = [ob for ob, d in every if d]  # a zone has none: the routes go around it
    sides = [d for _, d in every if d]
    for j, ob in enumerate(detouring):
        for side_name, offset in zip(("left", "right"), sides[j], strict=True):
            guesses.append(Guess(f"{ob.name}:{side_name}", (offset,)))
    if len(detouring) > 1:
        for combo in itertools.product(*[range(2) for _ in detouring]):
            label = ",".join(
                f"{ob.name}:{'left' if c == 0 else 'right'}"
                for ob, c in zip(detouring, combo, strict=True)
            )
            offsets = tuple(sides[j][c] for j, c in enumerate(combo))
            guesses.append(Guess(label, offsets))
    return guesses[: max(1, max_starts)]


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
