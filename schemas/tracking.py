"""Request model of POST /track: a reference trajectory planned elsewhere, tracked here."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from schemas.base import StrictModel
from schemas.plan import (
    MAX_TRACKING_STEPS,
    Current,
    Finite,
    Limits,
    State,
    TrackingIn,
    VehicleIn,
)

MAX_REFERENCE_SAMPLES = 100_001


class ReferenceIn(StrictModel):
    """Desired poses eta_d(t) at increasing times from t = 0; a cubic spline joins them."""

    t: Annotated[list[Finite], Field(min_length=4, max_length=MAX_REFERENCE_SAMPLES)]
    x: list[Finite]
    y: list[Finite]
    psi: list[Finite] | None = Field(default=None, description="heading; null = 0 throughout")

    @model_validator(mode="after")
    def _consistent(self) -> ReferenceIn:
        n = len(self.t)
        for name in ("x", "y", "psi"):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                raise ValueError(f"reference.{name}: expected {n} values like t, got {len(values)}")
        if self.t[0] != 0:
            raise ValueError(f"reference.t: expected to start at 0, got {self.t[0]}")
        for i in range(1, n):
            if not self.t[i] > self.t[i - 1]:
                raise ValueError(
                    f"reference.t: expected strictly increasing times, got t[{i}] = {self.t[i]} "
                    f"after t[{i - 1}] = {self.t[i - 1]}"
                )
        if not math.isfinite(self.t[-1]):
            raise ValueError("reference.t: expected finite times")
        return self


class TrackRequest(StrictModel):
    """Track a posted reference with the Slotine-Li controller."""

    reference: ReferenceIn
    start: State | None = Field(
        default=None, description="start state; null = the reference's first pose and velocity"
    )
    vehicle: Literal["nerov"] | VehicleIn = "nerov"
    limits: Limits = Field(default_factory=Limits)
    current: Current | None = Field(
        default=None,
        description="the water's velocity the reference was planned in (m/s, numbers or text "
        "in t, x, y): the controller's feed-forward assumes it, and the simulated vehicle "
        "meets it unless tracking.current says otherwise; null = still water",
    )
    tracking: TrackingIn = Field(default_factory=TrackingIn)

    @model_validator(mode="after")
    def _steps(self) -> TrackRequest:
        if self.reference.t[-1] / self.tracking.dt > MAX_TRACKING_STEPS:
            raise ValueError(
                f"tracking.dt: {self.tracking.dt} s gives more than {MAX_TRACKING_STEPS} steps"
            )
        return self
