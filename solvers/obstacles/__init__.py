"""Obstacles: one protocol (:mod:`.base`), one module per kind.

* :mod:`.circle` -- a circle whose centre moves by motion laws (the paper's obstacles);
* :mod:`.track` -- the same circle about a sampled track's interpolant.

:func:`moving_circle` picks the kind from the motions it is given.
"""

from __future__ import annotations

from solvers.motion import Motion, TrackCoordinate
from solvers.obstacles.base import KeepOut, KeepOutShape, Obstacle, Sketch
from solvers.obstacles.circle import Circle
from solvers.obstacles.track import TrackedCircle


def moving_circle(name: str, x: Motion, y: Motion, clearance: float) -> Circle:
    """A keep-out circle of radius ``clearance`` (m) about (x(t), y(t)): a TrackedCircle when
    the motions are a track's, a Circle (motion laws) otherwise."""
    if isinstance(x, TrackCoordinate):
        return TrackedCircle(name, x, y, clearance)
    return Circle(name, x, y, clearance)


__all__ = [
    "Circle",
    "KeepOut",
    "KeepOutShape",
    "Obstacle",
    "Sketch",
    "TrackedCircle",
    "moving_circle",
]
