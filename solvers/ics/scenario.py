"""The scenario of a learned costate model (a problem without its goal) and its domain."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solvers.certify.clearance import MovingCentre
from solvers.model.problem import Problem, ProblemError
from solvers.motion import Motion
from solvers.obstacles.base import barriers, without_barrier

FloatArray = NDArray[np.float64]

#: Goals this close (m) outside the region still count as inside (rounding of posted numbers).
DOMAIN_TOLERANCE = 1e-9


@dataclass(frozen=True)
class GoalRegion:
    """Goal positions x in [x_lo, x_hi], y in [y_lo, y_hi]; heading and velocities zero."""

    x: tuple[float, float]
    y: tuple[float, float]

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("x", self.x), ("y", self.y)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"goal_region.{name}: expected finite lo <= hi, got {lo}, {hi}")

    @property
    def centre(self) -> tuple[float, float]:
        return (0.5 * (self.x[0] + self.x[1]), 0.5 * (self.y[0] + self.y[1]))

    @property
    def lo(self) -> FloatArray:
        return np.array([self.x[0], self.y[0]])

    @property
    def span(self) -> FloatArray:
        return np.array([self.x[1] - self.x[0], self.y[1] - self.y[0]])

    def contains(self, goal: tuple[float, ...] | FloatArray) -> bool:
        g = np.asarray(goal, dtype=float)
        tol = DOMAIN_TOLERANCE
        return bool(
            self.x[0] - tol <= g[0] <= self.x[1] + tol
            and self.y[0] - tol <= g[1] <= self.y[1] + tol
        )

    def as_dict(self) -> dict[str, list[float]]:
        return {"x": list(self.x), "y": list(self.y)}


def goal_state(x: float, y: float) -> tuple[float, ...]:
    """A goal of the model's kind: the position, heading and velocities zero."""
    return (float(x), float(y), 0.0, 0.0, 0.0, 0.0)


def with_goal(problem: Problem, x: float, y: float) -> Problem:
    return replace(problem, goal=goal_state(x, y))


def _law(law: Motion) -> str | float:
    if law.is_constant:
        return float(law.evaluate(np.zeros(1))[0])
    return "".join(law.source.split())


def circles_of(problem: Problem) -> tuple[MovingCentre, ...]:
    """The problem's obstacles as the moving circles a costate model is learned among;
    ProblemError (at ``obstacles``) if one has no costate term."""
    circles = barriers(problem.obstacles)
    if circles is None:
        names = ", ".join(repr(n) for n in without_barrier(problem.obstacles))
        raise ProblemError(
            ("obstacles",),
            f"method ics plans among moving circles only; obstacles {names} have no costate term",
        )
    return circles


def scenario_dict(problem: Problem) -> dict[str, Any]:
    """The scenario in canonical form: what the costates depend on, except the goal.

    Obstacle names and their order are left out (they change nothing), constant laws are
    numbers and expressions are compared without their white space."""
    v = problem.vehicle
    obstacles = sorted(
        ([_law(ob.x), _law(ob.y), float(ob.clearance)] for ob in circles_of(problem)),
        key=lambda o: json.dumps(o),
    )
    return {
        "start": [float(s) for s in problem.start],
        "horizon": float(problem.horizon),
        "obstacles": obstacles,
        "limits": [None if b is None else float(b) for b in problem.limits],
        "vehicle": {
            "mass": [float(m) for m in v.mass],
            "coriolis": [float(c) for c in v.coriolis],
            "linear_damping": [float(d) for d in v.linear_damping],
            "quadratic_damping": [float(d) for d in v.quadratic_damping],
        },
    }


def scenario_hash(problem: Problem) -> str:
    """SHA-256 of the canonical scenario (JSON, sorted keys, shortest float repr)."""
    text = json.dumps(scenario_dict(problem), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
