"""The rules of the road in a request (``options.colregs``) and in the answer (``colregs``).

``options.colregs: true`` applies the rules, with the settings below at their defaults, to
every obstacle that is a vessel (``obstacles[].vessel``; AIS contacts are vessels); an
object sets them. Angles in radians (the defaults are 22.5 degrees,
the literature's sectors); lengths of the keep-outs in multiples of the vessel's clearance.
How the encounters are told apart and kept: :mod:`solvers.colregs`.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, Field

from schemas.base import StrictModel

Angle = Annotated[float, Field(gt=0, lt=0.5 * math.pi, allow_inf_nan=False, strict=True)]
Encounter = Literal[
    "head_on", "crossing_give_way", "crossing_stand_on", "overtaking", "overtaken", "none"
]
Size = Annotated[float, Field(gt=0, le=100, allow_inf_nan=False, strict=True)]


class ColregsIn(StrictModel):
    """How encounters are classified, and the size of the rules' keep-outs."""

    head_on_sector: Angle = Field(
        default=math.radians(22.5),
        description="head-on when each vessel is within this of dead ahead of the other and "
        "their courses are reciprocal within it (rad)",
    )
    abaft_beam: Angle = Field(
        default=math.radians(22.5),
        description="overtaking when one approaches from more than this abaft the other's "
        "beam (rad)",
    )
    risk_distance: Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)] | None = Field(
        default=None,
        description="an encounter only when the first-guess path comes nearer than this to "
        "the vessel (m); default risk_factor times its clearance",
    )
    risk_factor: Size = Field(default=3.0, description="see risk_distance")
    bow_length: Size = Field(
        default=6.0, description="crossing, giving way: the keep-out's length ahead of the bow"
    )
    beam_length: Size = Field(
        default=2.0, description="head-on: the keep-out's half-length along the vessel"
    )
    beam_width: Size = Field(
        default=3.0, description="head-on: the keep-out's width off the starboard side"
    )
    overtaking_margin: Size = Field(
        default=1.6, description="overtaking: the keep-out's half-length and half-width"
    )
    keep_out_clearance: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = Field(
        default=0.25, description="the distance kept from a rule's keep-out (m)"
    )
    stand_on_weight: Annotated[float, Field(ge=0, le=1e9, allow_inf_nan=False)] = Field(
        default=1e4,
        description="standing on (rule 17): the cost of leaving the straight course while the "
        "vessel is within the risk distance, per m^2 s of squared deviation (N^2 s, the "
        "objective's units; 0: none)",
    )
    encounters: dict[str, Encounter] | None = Field(
        default=None,
        description="encounters fixed by vessel name instead of classified (a replanning "
        "session keeps its start's: a vessel stays head-on while it is passed)",
    )


class ColregsOut(BaseModel):
    """One vessel's encounter and how the plan met it."""

    name: str = Field(description="the vessel (its obstacle's name)")
    encounter: Encounter
    rule: str | None = Field(description="the rule that applies ('rule 14', ...), or null")
    side_required: str | None = Field(
        description="'port' (pass on the vessel's port side: port to port), 'astern', 'clear' "
        "(keep out of the wider keep-out), or null (no keep-out: standing on, or no risk)"
    )
    side_taken: str | None = Field(
        description="'port' or 'starboard' where the plan comes abeam of the vessel (an "
        "overtaken one: either, clear of the keep-out), 'ahead' or 'astern' where it crosses "
        "a crossing vessel's course line; null if neither"
    )
    keep_out: str | None = Field(description="the rule's keep-out obstacle, or null")
    t_cpa: float = Field(description="time of closest approach of the first-guess path (s)")
    d_cpa: float = Field(description="its distance then (m)")
    plan_t_cpa: float | None = Field(description="time of the plan's closest approach (s)")
    plan_d_cpa: float | None = Field(description="the plan's closest distance (m)")
    proven: bool = Field(
        description="the plan keeps the vessel's clearance and its rule's keep-out, proven in "
        "continuous time"
    )
    note: str | None = Field(default=None, description="e.g. the vessel is expected to give way")
    keep_out_polygon: dict[str, list[float]] | None = Field(
        default=None,
        description="the keep-out's outline in the vessel's own frame, {x: ahead, y: to "
        "starboard} (m): moved with the vessel and turned to its course",
    )
