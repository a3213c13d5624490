"""Another vehicle of a fleet: a keep-out circle of radius ``separation`` about that vehicle's
planned position, its plan's own piecewise polynomial (:class:`solvers.motion.PlanCoordinate`,
held at its goal after its arrival).

It is a :class:`solvers.obstacles.circle.MovingCircle` in every stage: the NLP's rows are the
other vehicle's positions at the constraint points, the certificate is the moving-centre
branch and bound of :mod:`solvers.certify.clearance` on the difference of the two plans' paths
(rounding included), and the indirect method's barrier the same circle. What differs is where
an error points (the fleet's vehicles) and the words of an end too close.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import ProblemError
from solvers.motion import MotionLawError, check_law, plan_coordinates
from solvers.obstacles.base import End
from solvers.obstacles.circle import MovingCircle


@dataclass(frozen=True)
class OtherVehicle(MovingCircle):
    """A fleet's vehicle ``name`` planned before: keep ``clearance`` (the separation, m) from
    its plan's position (``x`` and ``y`` are PlanCoordinates)."""

    kind = "vehicle"

    def check(self, index: int, horizon: float, ends: Sequence[End]) -> None:
        """The separation finite and > 0, the plan finite, no end closer than it."""
        if not (math.isfinite(self.clearance) and self.clearance > 0):
            raise ProblemError(
                ("separation",), f"expected a finite separation > 0 m, got {self.clearance}"
            )
        for law in (self.x, self.y):
            try:
                check_law(law, horizon)
            except MotionLawError as exc:
                raise ProblemError(("vehicles", self.name), str(exc)) from exc
        self.check_ends(ends)

    def check_ends(self, ends: Sequence[End]) -> None:
        """No end closer than the separation to the vehicle's plan at its time."""
        for key, state, t in ends:
            centre = self.position(np.array([t]))[:, 0]
            dist = math.hypot(state[0] - centre[0], state[1] - centre[1])
            if dist < self.clearance:
                raise ProblemError(
                    (key,),
                    f"the {key} ({state[0]:g}, {state[1]:g}) is {dist:.6g} m from vehicle "
                    f"{self.name!r} at t = {t:g} s, closer than the separation "
                    f"{self.clearance:g} m",
                )


def other_vehicle(name: str, states: PiecewisePolynomial, separation: float) -> OtherVehicle:
    """The vehicle ``name`` whose plan's states (rows 0, 1: x, y in m) are ``states``, as a
    keep-out of radius ``separation`` (m) for the vehicles planned after it."""
    x, y = plan_coordinates(states.breaks, states.coeffs[:, 0:2, :])
    return OtherVehicle(name, x, y, float(separation))
