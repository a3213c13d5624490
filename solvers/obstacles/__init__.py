"""Obstacles: one protocol (:mod:`.base`), one module per kind.

* :mod:`.circle` -- a circle whose centre moves by motion laws (the paper's obstacles);
* :mod:`.track` -- the same circle about a sampled track's interpolant;
* :mod:`.uncertain` -- a track's circle widened by its positions' uncertainty;
* :mod:`.vehicle` -- another vehicle of a fleet: a circle about that vehicle's plan;

:func:`moving_circle` picks the kind from the motions it is given.
"""

from __future__ import annotations

from solvers.motion import Motion, TrackCoordinate
from solvers.obstacles.base import KeepOut, KeepOutShape, Obstacle, Sketch
from solvers.obstacles.circle import MovingCircle
from solvers.obstacles.track import TrackedCircle
from solvers.obstacles.uncertain import UncertainCircle, Widening
from solvers.obstacles.vehicle import OtherVehicle, other_vehicle


def moving_circle(
    name: str, x: Motion, y: Motion, clearance: float, widening: Widening | None = None
) -> MovingCircle:
    """A keep-out circle of radius ``clearance`` (m) about (x(t), y(t)): a TrackedCircle when
    the motions are a track's (an UncertainCircle with a ``widening`` that is not zero), a
    MovingCircle (motion laws) otherwise."""
    if isinstance(x, TrackCoordinate):
        if (
            widening is not None
            and widening.factor > 0
            and (widening.growth > 0 or max(widening.sigma) > 0)
        ):
            return UncertainCircle(name, x, y, clearance, widening)
        return TrackedCircle(name, x, y, clearance)
    return MovingCircle(name, x, y, clearance)


__all__ = [
    "KeepOut",
    "KeepOutShape",
    "MovingCircle",
    "Obstacle",
    "OtherVehicle",
    "Sketch",
    "TrackedCircle",
    "UncertainCircle",
    "Widening",
    "moving_circle",
    "other_vehicle",
]
