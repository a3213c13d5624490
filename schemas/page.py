"""The live page's helper routes, their request and answer models: POST /obstacles (obstacle
paths at given times), POST /zones (the zones' rings in the plans' plane), POST /current (the
water's velocity on a grid)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field, field_validator, model_validator

from schemas.base import StrictModel
from schemas.chart import MAX_ZONES, FrameIn, RegionIn, ZoneIn
from schemas.contacts import ContactIn
from schemas.forecast import AnyCurrent
from schemas.plan import (
    DEFAULT_UNCERTAINTY_FACTOR,
    MAX_OBSTACLES,
    PlanRequest,
    TrackIn,
)
from solvers.motion import compile_law

#: Most sample times of one POST /obstacles (the most output samples of a plan).
MAX_TIMES = 20001
#: Most grid points along an axis of one POST /current.
MAX_GRID = 200

#: Strict: a JSON number only (lax mode would take true as 1.0 and "2" as 2.0).
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]


class LawObstacle(StrictModel):
    """An obstacle's motion laws or track (as in a /plan request; the clearance is optional
    here)."""

    name: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    x: str | Finite | None = Field(default=None, description="motion law in t, or a number")
    y: str | Finite | None = Field(default=None, description="motion law in t, or a number")
    track: TrackIn | None = Field(default=None, description="the centre as samples")
    clearance: Annotated[float, Field(gt=0, strict=True, allow_inf_nan=False)] | None = None

    @field_validator("x", "y")
    @classmethod
    def _law_compiles(cls, value: str | float | None) -> str | float | None:
        if value is not None:
            compile_law(value)  # a MotionLawError (ValueError) names what and where
        return value

    @model_validator(mode="after")
    def _laws_or_track(self) -> LawObstacle:
        if (self.track is None) != (self.x is not None and self.y is not None) or (
            self.track is not None and (self.x is not None or self.y is not None)
        ):
            raise ValueError("give the motion laws x and y, or a track")
        return self


class ObstaclesRequest(StrictModel):
    """Obstacles and the times at which to place them."""

    obstacles: Annotated[list[LawObstacle], Field(max_length=MAX_OBSTACLES)]
    times: Annotated[list[Finite], Field(min_length=1, max_length=MAX_TIMES)] = Field(
        description="times (s) at which to evaluate every obstacle's centre"
    )
    uncertainty_factor: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = Field(
        default=DEFAULT_UNCERTAINTY_FACTOR,
        description="k of an uncertain track's keep-out clearance + k sigma(t) (as /plan's)",
    )
    frame: FrameIn | None = Field(default=None, description="the chart frame of ``contacts``")
    contacts: Annotated[list[ContactIn], Field(max_length=MAX_OBSTACLES)] = Field(
        default_factory=list,
        description="AIS contacts (as in a /plan request): placed after the obstacles, as "
        "the tracks /plan makes of them",
    )

    @model_validator(mode="after")
    def _contacts_as_tracks(self) -> ObstaclesRequest:
        """The contacts as /plan decodes them (its own validator), appended as tracks."""
        if not self.contacts:
            return self
        plan = PlanRequest.model_validate(
            {
                "frame": None if self.frame is None else self.frame.model_dump(),
                "start": {"x": 0.0, "y": 0.0},
                "goal": {"x": 0.0, "y": 0.0},
                "horizon": 1.0,
                "contacts": [c.model_dump() for c in self.contacts],
            }
        )
        for ob in plan.obstacles:
            track = ob.track
            self.obstacles.append(LawObstacle(name=ob.name, track=track, clearance=ob.clearance))
        self.contacts = []
        return self


class ObstaclePath(BaseModel):
    name: str
    clearance: float | None
    x: list[float]
    y: list[float]
    radius: list[float] | None = Field(
        default=None,
        description="an uncertain track's keep-out radius clearance + k sigma(t) at the times "
        "(m); null when it is the clearance",
    )


class ObstaclesResponse(BaseModel):
    t: list[float]
    obstacles: list[ObstaclePath]


class ZonesRequest(StrictModel):
    """A request's chart parts: its frame, zones and region (as in a /plan request)."""

    frame: FrameIn | None = None
    zones: Annotated[list[ZoneIn], Field(max_length=MAX_ZONES)] = Field(default_factory=list)
    region: RegionIn | None = None


class RingOut(BaseModel):
    x: list[float] = Field(description="x of the ring's positions (m, north with a frame)")
    y: list[float] = Field(description="y (m, east with a frame)")
    hole: bool


class ZoneOut(BaseModel):
    name: str
    kind: Literal["zone", "region"]
    clearance: float = Field(description="a zone's clearance, the region's margin (m)")
    outline_only: bool = Field(
        description="the rings bound where the vehicle may be (the region: draw its edge), "
        "not an area it keeps out of (a zone: fill it)"
    )
    rings: list[RingOut]


class ZonesResponse(BaseModel):
    zones: list[ZoneOut]


class CurrentRequest(StrictModel):
    """A water current and the grid points and times at which to sample it."""

    current: AnyCurrent
    request: PlanRequest | None = Field(
        default=None,
        description="the /plan request a forecast's or a grid's current belongs to (its frame, "
        "start, goal, horizon: what the field is cut to); not needed for a formula",
    )
    x: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID)] = Field(
        description="the grid's x coordinates (m)"
    )
    y: Annotated[list[Finite], Field(min_length=1, max_length=MAX_GRID)] = Field(
        description="the grid's y coordinates (m)"
    )
    times: Annotated[list[Finite], Field(min_length=1, max_length=MAX_TIMES)] = Field(
        description="times (s); a steady field is answered at the first one only"
    )


class CurrentResponse(BaseModel):
    t: list[float] = Field(description="the times answered (the first only if steady)")
    x: list[float]
    y: list[float]
    vx: list[list[float | None]] = Field(
        description="Vx (m/s) per time, row-major over the grid: index j * len(x) + i for the "
        "point (x[i], y[j]); null where not finite"
    )
    vy: list[list[float | None]] = Field(description="Vy (m/s), as vx")
    steady: bool = Field(description="no dependence on t")
    uniform: bool = Field(description="no dependence on x, y")
    max_speed: float | None = Field(description="largest |V_c| of the samples (m/s)")
    land: list[dict[str, list[float]]] = Field(
        default_factory=list, description="a forecast's land near the plan: rings x, y (m)"
    )
