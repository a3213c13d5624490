"""A circle about a sampled track: the centre is the C1 cubic interpolant of reported positions
(:class:`solvers.motion.TrackCoordinate`), continued at constant velocity beyond them where
asked. Everything a :class:`solvers.obstacles.circle.MovingCircle` does holds; what differs is where
an error points (the track, not a law) and that the samples are drawn."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.motion import TrackCoordinate
from solvers.obstacles.base import FloatArray, Sketch
from solvers.obstacles.circle import MovingCircle


@dataclass(frozen=True)
class TrackedCircle(MovingCircle):
    """A keep-out circle about a sampled track; ``x`` and ``y`` are TrackCoordinates."""

    kind = "track"

    def _law_field(self, axis: str) -> tuple[str, ...]:
        return ("track",)

    def sketch(self, times: FloatArray) -> Sketch:
        """The centres at ``times`` and the samples within their range, (t, x, y)."""
        x, y = self.x, self.y
        assert isinstance(x, TrackCoordinate) and isinstance(y, TrackCoordinate)
        t = x.times
        keep = (t >= np.min(times)) & (t <= np.max(times)) if times.size else t < t
        samples = np.vstack([t[keep], x.values[keep], y.values[keep]])
        return Sketch(self.kind, self.name, self.clearance, self.position(times), samples)
