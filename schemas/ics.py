"""Request and response models of the learned costate models (ICS): /ics/models."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, field_validator

# the scenario of a model is that of a plan request without its goal
from schemas.base import StrictModel
from schemas.plan import Finite, Scenario

#: Shooting segments of a model (the default of /plan's indirect method).
SEGMENTS = 40
KNOT_CHOICES = tuple(k for k in range(1, SEGMENTS + 1) if SEGMENTS % k == 0)

ModelStatus = Literal["training", "ready", "failed"]


class GoalRegionIn(StrictModel):
    """Goal positions x in [lo, hi], y in [lo, hi] (heading and velocities zero)."""

    x: tuple[Finite, Finite]
    y: tuple[Finite, Finite]

    @field_validator("x", "y")
    @classmethod
    def _ordered(cls, value: tuple[float, float]) -> tuple[float, float]:
        if value[0] > value[1]:
            raise ValueError(f"expected [lo, hi] with lo <= hi, got {list(value)}")
        return value


class IcsModelRequest(StrictModel):
    """Train a model mapping goals in the region to the costates of their optimal paths."""

    scenario: Scenario
    goal_region: GoalRegionIn
    samples: Annotated[int, Field(ge=4, le=1000)] = Field(
        default=200, description="goals solved exactly (or costates sampled, mode forward)"
    )
    mode: Literal["exact", "forward"] = Field(
        default="exact",
        description="exact: BVP solutions over the region; forward: the paper's way "
        "(costates sampled around one solution, integrated forward)",
    )
    hidden: Annotated[list[Annotated[int, Field(ge=1, le=256)]], Field(max_length=4)] = Field(
        default_factory=lambda: [17], description="hidden layer widths (the paper: [17])"
    )
    knots: int = Field(
        default=8,
        description=f"predicted knot times, dividing {SEGMENTS}; 1 = lambda(0) alone (the "
        "paper's, numerically unstable for this vehicle)",
    )

    @field_validator("knots")
    @classmethod
    def _divides(cls, value: int) -> int:
        if value not in KNOT_CHOICES:
            raise ValueError(f"expected one of {list(KNOT_CHOICES)}, got {value}")
        return value


class IcsModelCreated(StrictModel):
    id: str
    status: ModelStatus


class IcsModelOut(StrictModel):
    id: str
    status: ModelStatus
    created_at: str = Field(description="ISO 8601, UTC")
    finished_at: str | None = None
    error: str | None = Field(default=None, description="why it failed")
    goal_region: dict[str, list[float]]
    samples: int = Field(description="samples requested")
    report: dict[str, Any] | None = Field(
        default=None, description="the training report, once ready"
    )


class IcsModelList(StrictModel):
    items: list[IcsModelOut] = Field(description="newest first")
