"""The messages a client sends on ``WS /replan``: a tagged union on ``type``.

* ``auth`` ``{"key"}``: the API key, as the first message (for browsers, which cannot set the
  ``Authorization`` header of a WebSocket);
* ``start`` ``{"request", "deadline"}``: a /plan request (a fixed horizon; method collocation
  or both), or a fleet's (a body with ``vehicles``), and the seconds within which every
  update is answered;
* ``update`` ``{"t", "state", "obstacles", "goal"}``: the measured state at mission time t
  (s) and, optionally, what is known now (the last obstacles and goal stand otherwise); a
  fleet's ``{"t", "vehicles", "obstacles"}``: the measured state (and goal) of any of its
  vehicles (one not given is where its plan has it);
* ``resume`` ``{"session"}``: instead of ``start``, go on with a session opened before
  (the id its first answer gave), on whichever replica this connection reached;
* ``close``.

What the server sends is documented in docs/guide/contract.md ("WS /replan").
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Discriminator, Field, Tag, TypeAdapter, model_validator

from schemas.base import StrictModel
from schemas.fleet import MAX_VEHICLES, FleetRequest, Name
from schemas.plan import MAX_OBSTACLES, ObstacleIn, PlanRequest, State

#: The longest deadline a session may ask for (s).
MAX_DEADLINE = 10.0
#: The default mesh of a step (intervals over the remaining window): bench/replan.py measured
#: 100, 60, 40 and 30 intervals; 40 halves the step of 100 on case 1, all steps verified.
DEFAULT_STEP_NODES = 40
#: The extra clearance (m) a session's steps plan with, so that a plan can be kept from a
#: measured state up to this far off it (its proof is the plan's own, without a new search).
DEFAULT_KEEP_MARGIN = 0.1
MAX_KEEP_MARGIN = 10.0


class AuthMessage(StrictModel):
    """The API key, sent as the first message instead of the ``Authorization`` header."""

    type: Literal["auth"]
    key: Annotated[str, Field(min_length=1, max_length=512)]


def _request_kind(value: Any) -> str:
    """``fleet`` for a body with ``vehicles`` (or a fleet request), else ``plan``."""
    if isinstance(value, FleetRequest) or (isinstance(value, dict) and "vehicles" in value):
        return "fleet"
    return "plan"


#: A session's request: a single plan's, or a fleet's (a body with ``vehicles``).
SessionRequest = Annotated[
    Annotated[PlanRequest, Tag("plan")] | Annotated[FleetRequest, Tag("fleet")],
    Discriminator(_request_kind),
]


class StartMessage(StrictModel):
    """Start a session: plan ``request`` (a single plan's or a fleet's) as POST /plan does
    (its own max_wall_time) and answer ``seq`` 0; every later update is answered within
    ``deadline`` seconds."""

    type: Literal["start"]
    request: SessionRequest
    deadline: Annotated[float, Field(gt=0, le=MAX_DEADLINE, allow_inf_nan=False)] = Field(
        default=0.1, description="seconds within which each update is answered"
    )
    step_nodes: Annotated[int, Field(ge=4, le=2000)] | None = Field(
        default=None,
        description="mesh intervals of each update's plan (default: the request's "
        f"options.nodes, at most {DEFAULT_STEP_NODES})",
    )
    keep_margin: Annotated[float, Field(ge=0, le=MAX_KEEP_MARGIN, allow_inf_nan=False)] = Field(
        default=DEFAULT_KEEP_MARGIN,
        description="extra clearance (m) each update's plan keeps, so that it can be kept "
        "(status kept) from a measured state up to this far off it",
    )


class VehicleUpdateIn(StrictModel):
    """One vehicle of a fleet's session: its measured state and, if given, its goal now."""

    name: Name = Field(description="the vehicle's name in the session's request")
    state: State
    goal: State | None = None


class UpdateMessage(StrictModel):
    """The vehicle's measured state at mission time ``t`` (s, counted like the request's
    motion laws) and, if given, the obstacles and the goal known now. A fleet's session
    takes ``vehicles`` instead of ``state`` and ``goal``."""

    type: Literal["update"]
    t: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    state: State | None = Field(default=None, description="a single vehicle's measured state")
    obstacles: Annotated[list[ObstacleIn], Field(max_length=MAX_OBSTACLES)] | None = None
    goal: State | None = None
    vehicles: Annotated[list[VehicleUpdateIn], Field(max_length=MAX_VEHICLES)] | None = Field(
        default=None,
        description="a fleet's vehicles measured now (each at most once); one not given is "
        "where its plan has it",
    )

    @model_validator(mode="after")
    def _one_vehicle_or_a_fleet(self) -> UpdateMessage:
        if self.vehicles is None:
            if self.state is None:
                raise ValueError("state: expected the measured state (or a fleet's vehicles)")
            return self
        if self.state is not None or self.goal is not None:
            which = "state" if self.state is not None else "goal"
            raise ValueError(
                f"{which}: a fleet's update gives each vehicle's state and goal in vehicles"
            )
        seen: dict[str, int] = {}
        for i, v in enumerate(self.vehicles):
            if v.name in seen:
                raise ValueError(f"vehicles.{i}.name: {v.name!r} is given twice")
            seen[v.name] = i
        return self


class ResumeMessage(StrictModel):
    """Go on with the session ``session`` (the id its first answer gave), whose last plan
    the store kept: answered ``resumed`` with that plan, then updates as before."""

    type: Literal["resume"]
    session: Annotated[str, Field(pattern=r"^[0-9a-f]{32}$")]


class CloseMessage(StrictModel):
    """End the session."""

    type: Literal["close"]


ClientMessage = Annotated[
    AuthMessage | StartMessage | ResumeMessage | UpdateMessage | CloseMessage,
    Field(discriminator="type"),
]
#: Validates one client message (JSON text) into its model.
CLIENT_MESSAGE: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)

__all__ = [
    "CLIENT_MESSAGE",
    "DEFAULT_KEEP_MARGIN",
    "DEFAULT_STEP_NODES",
    "MAX_DEADLINE",
    "AuthMessage",
    "ClientMessage",
    "CloseMessage",
    "ResumeMessage",
    "SessionRequest",
    "StartMessage",
    "UpdateMessage",
    "VehicleUpdateIn",
]
