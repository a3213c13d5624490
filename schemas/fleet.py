"""A fleet's request and response for POST /plan: several vehicles planned together.

A body with ``vehicles`` is a fleet (:class:`FleetRequest`); any other body is a single plan
(:class:`schemas.plan.PlanRequest`, unchanged). The obstacles, zones, region, frame, current,
limits, vehicle model and options are shared; each vehicle has a name, a start and a goal, and
may have its own coefficients, limits, arrival time and tracking. ``separation`` (m) is the
least distance between any two vehicles at every time; ``pairs`` gives a pair its own.

Each vehicle's part is translated into a :class:`schemas.plan.PlanRequest` of its own
(:meth:`FleetRequest.vehicle_request`, from the fields validated here: nothing is validated
twice); the response has one :class:`schemas.response.PlanResponse` per vehicle and the
fleet's figures.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, ValidationInfo, field_validator, model_validator

from schemas.base import StrictModel
from schemas.chart import MAX_ZONES, FrameIn, RegionIn, ZoneIn
from schemas.forecast import AnyCurrent
from schemas.plan import (
    MAX_OBSTACLES,
    Limits,
    ObstacleIn,
    Options,
    PlanRequest,
    Positive,
    State,
    TrackingIn,
    VehicleIn,
)
from schemas.response import PlanResponse

#: Most vehicles the schema takes (the setting AUVPLAN_MAX_VEHICLES may lower it).
MAX_VEHICLES = 32

Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$")]


class FleetVehicleIn(StrictModel):
    """One vehicle of a fleet: its name, start and goal, and what it does not share."""

    name: Name = Field(description="unique in the fleet")
    start: State
    goal: State
    horizon: Positive | None = Field(
        default=None, description="its own arrival time T (s); null = the fleet's"
    )
    vehicle: Literal["nerov"] | VehicleIn | None = Field(
        default=None, description="its own coefficients; null = the fleet's"
    )
    limits: Limits | None = Field(default=None, description="its own limits; null = the fleet's")
    tracking: TrackingIn | None = None


class PairSeparationIn(StrictModel):
    """A pair's own separation."""

    vehicles: tuple[Name, Name] = Field(description="the two vehicles' names")
    separation: Positive = Field(description="their least distance at every time (m)")


class FleetRequest(StrictModel):
    """Several vehicles planned together, every pair at least ``separation`` apart at every
    time, all of it proven. Only ``vehicles``, ``separation`` and ``horizon`` are required."""

    frame: FrameIn | None = Field(
        default=None, description="a chart frame (positions may then be lat/lon)"
    )
    vehicles: Annotated[list[FleetVehicleIn], Field(min_length=2, max_length=MAX_VEHICLES)] = Field(
        description="at least two vehicles, each with a unique name"
    )
    separation: Positive = Field(description="the least distance between any two vehicles (m)")
    pairs: Annotated[list[PairSeparationIn], Field(max_length=512)] = Field(
        default_factory=list, description="pairs with their own separation"
    )
    horizon: Positive = Field(description="T (s), each vehicle's unless it gives its own")
    obstacles: Annotated[list[ObstacleIn], Field(max_length=MAX_OBSTACLES)] = Field(
        default_factory=list
    )
    zones: Annotated[list[ZoneIn], Field(max_length=MAX_ZONES)] = Field(default_factory=list)
    region: RegionIn | None = None
    current: AnyCurrent | None = Field(
        default=None,
        description="the water every vehicle meets, as a plan's (components, a forecast, a grid)",
    )
    limits: Limits = Field(default_factory=Limits)
    vehicle: Literal["nerov"] | VehicleIn = "nerov"
    method: Literal["collocation"] = Field(
        default="collocation", description="each vehicle is planned by collocation"
    )
    scheme: Literal["auto", "prioritized", "joint", "distributed"] = Field(
        default="auto",
        description="prioritized: each vehicle against the plans of those before it, the "
        "order improved by swaps when one fails or costs too much; joint: then one NLP of all "
        "the vehicles from those plans, kept when proven and cheaper; distributed: every "
        "vehicle its own NLP, kept on its side of each other's by half-planes renewed every "
        "iteration, from the plans alone (the prioritized fleet when not proven); auto: joint "
        "for small fleets, distributed for larger ones",
    )
    sweeps: Annotated[int, Field(ge=0, le=4, strict=True)] = Field(
        default=0,
        description="best-response sweeps after the prioritized pass: each vehicle planned "
        "again against all the others' plans, kept when proven and cheaper",
    )
    options: Options = Field(default_factory=Options)

    @field_validator("vehicles")
    @classmethod
    def _vehicles(cls, value: list[FleetVehicleIn], info: ValidationInfo) -> list[FleetVehicleIn]:
        frame = info.data.get("frame")
        seen: dict[str, int] = {}
        for i, v in enumerate(value):
            if v.name in seen:
                raise ValueError(
                    f"vehicles.{i}.name: the name {v.name!r} is already vehicle {seen[v.name]}'s"
                )
            seen[v.name] = i
            v.start.localise(frame, f"vehicles.{i}.start")
            v.goal.localise(frame, f"vehicles.{i}.goal")
        return value

    @field_validator("obstacles")
    @classmethod
    def _obstacles_on_chart(cls, value: list[ObstacleIn], info: ValidationInfo) -> list[ObstacleIn]:
        frame = info.data.get("frame")
        for i, ob in enumerate(value):
            ob.localise(frame, f"obstacles.{i}")
            ob.name = ob.name or f"ob{i + 1}"
        return value

    @model_validator(mode="after")
    def _pairs_and_zones(self) -> FleetRequest:
        names = {v.name for v in self.vehicles}
        for i, pair in enumerate(self.pairs):
            for k, name in enumerate(pair.vehicles):
                if name not in names:
                    raise ValueError(f"pairs.{i}.vehicles.{k}: no vehicle is named {name!r}")
            if pair.vehicles[0] == pair.vehicles[1]:
                raise ValueError(f"pairs.{i}.vehicles: a pair is two different vehicles")
        for i, zone in enumerate(self.zones):
            zone.name = zone.name or f"zone{i + 1}"
        return self

    def pair_separation(self) -> dict[tuple[str, str], float]:
        """The pairs' own separations, keyed by the two names sorted (m)."""
        out: dict[tuple[str, str], float] = {}
        for p in self.pairs:
            a, b = sorted(p.vehicles)
            out[(a, b)] = p.separation
        return out

    def vehicle_request(self, i: int) -> PlanRequest:
        """Vehicle i's own plan request among the shared obstacles (built from the fields
        validated here, not validated again)."""
        v = self.vehicles[i]
        fields: dict[str, Any] = {
            "frame": self.frame,
            "start": v.start,
            "goal": v.goal,
            "horizon": v.horizon if v.horizon is not None else self.horizon,
            "obstacles": self.obstacles,
            "limits": v.limits if v.limits is not None else self.limits,
            "vehicle": v.vehicle if v.vehicle is not None else self.vehicle,
            "current": self.current,
            "method": self.method,
            "options": self.options,
            "tracking": v.tracking,
            "zones": self.zones,
            "region": self.region,
            "contacts": [],
            "time_weight": 0.0,
        }
        return PlanRequest.model_construct(**fields)


class PairOut(BaseModel):
    """Two vehicles' least distance over continuous time."""

    vehicles: tuple[str, str]
    required: float = Field(description="their separation (m)")
    min_distance: float = Field(description="the least distance found, a value it takes (m)")
    at_time: float = Field(description="when (s)")
    lower_bound: float = Field(description="the distance is at least this at every time (m)")
    satisfied: bool = Field(description="the separation is proven")
    proven: bool = Field(description="the search finished within its budget")


class FleetVehicleOut(BaseModel):
    """One vehicle's answer: its name and its plan (the fields of a /plan response)."""

    name: str
    plan: PlanResponse


class FleetResponse(BaseModel):
    """A fleet's answer: ``status`` ``optimal`` only when every vehicle's plan is and every
    pair's separation is proven; otherwise ``message`` names what is not (the pair and the
    time)."""

    status: str
    message: str
    scheme: str = Field(description="how the fleet was planned")
    order: list[str] = Field(description="the vehicles in the order they were planned")
    swaps: int = Field(description="how often the order was changed")
    total_energy: float = Field(description="the sum of the vehicles' objectives (N^2 s)")
    closest: PairOut = Field(description="the pair that comes closest, and when")
    pairs: list[PairOut]
    vehicles: list[FleetVehicleOut]
    planning_seconds: float = Field(description="wall time of planning and proving (s)")
    warnings: list[str] = Field(default_factory=list)
