"""The planning problem, independent of any transcription: vehicle, obstacles, cost, bounds.

Minimise OF = integral_0^T (X^2 + Y^2 + Z^2) dt (paper eq. 15) subject to the vehicle model
(:mod:`solvers.model.vehicle`), fixed start and goal states, moving circular keep-out constraints
(x - x_obs(t))^2 + (y - y_obs(t))^2 >= a^2 (eqs. 10, 11) and symmetric actuator limits
|X| <= b1, |Y| <= b2, |Z| <= b3 (eq. 22).

Nothing here imports a solver; :func:`check_problem` rejects what cannot be planned before any
solve starts, with a :class:`ProblemError` that names the field and the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from solvers.model.current import CurrentError, WaterCurrent, check_current, flowing
from solvers.model.vehicle import NEROV, STATE_NAMES, VehicleParams

if TYPE_CHECKING:
    from solvers.obstacles.base import Obstacle

FloatArray = NDArray[np.float64]


class ProblemError(ValueError):
    """Input that cannot be planned. ``loc`` is the path of the offending field."""

    def __init__(self, loc: tuple[str | int, ...], message: str) -> None:
        super().__init__(message)
        self.loc = loc
        self.message = message

    def __reduce__(self) -> tuple[type[ProblemError], tuple[tuple[str | int, ...], str]]:
        # raised in a worker process, it must cross back to the service intact
        return (type(self), (self.loc, self.message))


@dataclass(frozen=True)
class CourseKeeping:
    """A cost on leaving a straight course at constant speed while a vessel is near: a
    stand-on vehicle keeps its course and speed where it can (COLREGs rule 17).

    The objective gains ``weight * integral over windows of |p(t) - (origin + velocity t)|^2
    dt`` (p the vehicle's position); the energy the answer reports is the energy alone.

    Attributes
    ----------
    origin : (x, y) of the course at t = 0 (m).
    velocity : (vx, vy) along it (m/s).
    windows : the time intervals (t0, t1) where the cost applies (s, in [0, T]).
    weight : objective units (N^2 s) per m^2 s of deviation.
    """

    origin: tuple[float, float]
    velocity: tuple[float, float]
    windows: tuple[tuple[float, float], ...]
    weight: float

    def reference(self, times: FloatArray) -> FloatArray:
        """The course's positions (2, n) at ``times`` (n,) (s)."""
        t = np.asarray(times, dtype=float)
        return np.vstack(
            [self.origin[0] + self.velocity[0] * t, self.origin[1] + self.velocity[1] * t]
        )

    def active(self, times: FloatArray) -> FloatArray:
        """1.0 at the times (n,) inside a window, else 0.0."""
        t = np.asarray(times, dtype=float)
        on = np.zeros(t.shape, dtype=bool)
        for t0, t1 in self.windows:
            on |= (t >= t0) & (t <= t1)
        return on.astype(float)

    def shifted(self, t: float) -> CourseKeeping:
        """The same course on the local time tau = t' - t (a replanning window's)."""
        ox, oy = self.origin
        vx, vy = self.velocity
        windows = tuple((max(a - t, 0.0), b - t) for a, b in self.windows if b > t)
        return CourseKeeping((ox + vx * t, oy + vy * t), (vx, vy), windows, self.weight)


@dataclass(frozen=True)
class Problem:
    """A fixed-horizon minimum-energy planning problem.

    Attributes
    ----------
    start, goal : shape (6,) states [x, y, psi, u, v, r] at t = 0 and t = horizon.
    horizon : T > 0, s.
    obstacles : the keep-outs, of any kind (:class:`solvers.obstacles.base.Obstacle`).
    limits : (b1, b2, b3) bounds on |X|, |Y|, |Z|; None = unbounded.
    vehicle : the model's coefficients.
    current : the water's velocity field V_c(x, y, t); None = still water. Start and goal
        velocities are over ground (a goal at rest in a current holds station).
    course_keeping : a cost on leaving a straight course (a stand-on vehicle's), or None.
    """

    start: tuple[float, ...]
    goal: tuple[float, ...]
    horizon: float
    obstacles: tuple[Obstacle, ...] = ()
    limits: tuple[float | None, float | None, float | None] = (None, None, None)
    vehicle: VehicleParams = field(default=NEROV)
    current: WaterCurrent | None = None
    course_keeping: CourseKeeping | None = None

    @property
    def water(self) -> WaterCurrent | None:
        """The current if it is not still water (what the dynamics are built with)."""
        return flowing(self.current)

    @property
    def start_array(self) -> FloatArray:
        return np.asarray(self.start, dtype=float)

    @property
    def goal_array(self) -> FloatArray:
        return np.asarray(self.goal, dtype=float)

    def input_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds on tau, shape (3,) each, +-inf where unbounded."""
        ub = np.array([math.inf if b is None else float(b) for b in self.limits])
        return -ub, ub


def check_problem(problem: Problem) -> None:
    """Reject, before any solve, a problem that cannot be planned.

    Raises
    ------
    ProblemError
        horizon not finite and > 0; non-finite boundary states; duplicate obstacle names;
        what an obstacle's own check rejects (:meth:`solvers.obstacles.base.Obstacle.check`:
        e.g. a motion law not proven finite, bounded and continuous on [0, T], a start or goal
        inside its keep-out at t = 0 or t = T); a current that is
        not finite or too fast on the region the plan may use
        (:func:`solvers.model.current.check_current`).
    """
    T = problem.horizon
    if not (math.isfinite(T) and T > 0):
        raise ProblemError(("horizon",), f"expected a finite horizon > 0 s, got {T}")
    for key, state in (("start", problem.start), ("goal", problem.goal)):
        if len(state) != 6:
            raise ProblemError((key,), f"expected 6 state components, got {len(state)}")
        for name, value in zip(STATE_NAMES, state, strict=True):
            if not math.isfinite(value):
                raise ProblemError((key, name), f"expected a finite number, got {value}")
    for i, b in enumerate(problem.limits):
        if b is not None and not (math.isfinite(b) and b > 0):
            raise ProblemError(("limits", "XYZ"[i]), f"expected a finite bound > 0, got {b}")
    names = [ob.name for ob in problem.obstacles]
    ends = (("start", problem.start, 0.0), ("goal", problem.goal, T))
    for i, ob in enumerate(problem.obstacles):
        if names.count(ob.name) > 1:
            raise ProblemError(("obstacles", i, "name"), f"duplicate obstacle name {ob.name!r}")
        ob.check(i, T, ends)
    check_water(problem)


def check_water(
    problem: Problem, current: WaterCurrent | None = None, where: str = "current"
) -> None:
    """Reject a current (default: the problem's own) that is not finite or too fast on the
    region ``problem`` may use: its start, goal and obstacles over [0, T]
    (:func:`check_water_on`)."""
    points = [problem.start[:2], problem.goal[:2]]
    for ob in problem.obstacles:
        points.extend(ob.reach(problem.horizon).T)
    corners = np.array(points, dtype=float).T
    check_water_on(problem.water if current is None else current, corners, problem.horizon, where)


def check_water_on(
    current: WaterCurrent | None, corners: FloatArray, horizon: float, where: str
) -> None:
    """:func:`solvers.model.current.check_current` on the region of the points ``corners`` (2, k)
    over [0, horizon]; ProblemError at ``where`` (dotted) and the component."""
    water = flowing(current)
    if water is None:
        return
    try:
        check_current(water, corners, horizon)
    except CurrentError as exc:
        raise current_problem(exc, where) from exc


def current_problem(exc: CurrentError, where: str) -> ProblemError:
    """The ProblemError of a current's error, at ``where`` (dotted) and its component."""
    loc = tuple(where.split("."))
    return ProblemError(loc if exc.axis is None else (*loc, exc.axis), str(exc))
