"""Response models of POST /plan (the HTTP contract, shared/design/API.md): what the service
answers, built as plain JSON by :mod:`service.outputs.responses` and documented here (the OpenAPI
document's schemas)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from schemas.colregs import ColregsOut
from schemas.plan import Method
from schemas.report import SolverReport


class TrajectorySamples(BaseModel):
    """The planned states sampled at ``options.samples`` uniform times (not the solvers'
    interpolant, :class:`solvers.direct.collocation.Trajectory`)."""

    t: list[float]
    x: list[float]
    y: list[float]
    psi: list[float]
    u: list[float]
    v: list[float]
    r: list[float]
    lat: list[float] | None = Field(
        default=None, description="with a frame: the positions' latitudes (degrees, WGS84)"
    )
    lon: list[float] | None = Field(default=None, description="with a frame: longitudes (degrees)")
    heading: list[float] | None = Field(
        default=None,
        description="with a frame: the heading on the chart (degrees clockwise from true north): "
        "psi plus the meridian convergence",
    )


class Controls(BaseModel):
    t: list[float]
    X: list[float]
    Y: list[float]
    Z: list[float]


class EnergyOut(BaseModel):
    objective: float = Field(description="integral (X^2 + Y^2 + Z^2) dt")
    paper_work: float = Field(description="the paper's eq. (31): integral X dx + Y dy + Z dpsi")
    mechanical_work: float = Field(description="integral (X u + Y v + Z r) dt")
    positive_work: float = Field(description="integral max(0, X u + Y v + Z r) dt")
    total_cost: float | None = Field(
        default=None,
        description="objective + time_weight * horizon: what a free arrival time minimises",
    )


class ClearanceOut(BaseModel):
    name: str
    required: float
    min_distance: float = Field(
        description="a distance the path reaches (at at_time): the minimum over continuous "
        "time on [0, T], within 1e-5 of the margin above lower_bound"
    )
    at_time: float
    satisfied: bool = Field(description="lower_bound >= required (1 - 1e-6): proven clear")
    lower_bound: float = Field(
        description="proven lower bound of the distance on [0, T] (interval arithmetic with "
        "outward rounding over the returned interpolant and the motion law)"
    )
    proven: bool = Field(
        default=True,
        description="the bound's branch and bound finished within its budget; when false the "
        "bound is valid but may be loose, and the plan is not optimal unless it still proves "
        "the clearance",
    )


class CrossCheck(BaseModel):
    """Collocation against the indirect method (null where the indirect solve failed)."""

    collocation_objective: float | None
    indirect_objective: float | None
    relative_gap: float | None = Field(description="|J_indirect - J_collocation| / J_collocation")
    max_position_gap: float | None = Field(description="max over t of the distance of the paths")
    hamiltonian_at_T: float | None = Field(
        default=None,
        description="the indirect solution's H(T) = tau'tau + lambda'f at t = T (= dJ/dT)",
    )
    transversality_residual: float | None = Field(
        default=None,
        description="H(T) + time_weight (= d total_cost / dT): 0 at a free arrival time's "
        "interior optimum",
    )
    checked_by_collocation_only: list[str] | None = Field(
        default=None,
        description="obstacles of a kind the indirect method has no costate term for (zones, "
        "the region): the plan's keep-out of them is the collocation's and its certificate's "
        "alone, and the indirect method did not run",
    )


class TrackingOut(BaseModel):
    """The closed loop: trajectory and applied inputs at every controller step, and figures."""

    t: list[float]
    x: list[float]
    y: list[float]
    psi: list[float]
    u: list[float]
    v: list[float]
    r: list[float]
    lat: list[float] | None = Field(
        default=None, description="with a frame: the positions' latitudes (degrees, WGS84)"
    )
    lon: list[float] | None = Field(default=None, description="with a frame: longitudes (degrees)")
    heading: list[float] | None = Field(
        default=None,
        description="with a frame: the heading on the chart (degrees clockwise from true north): "
        "psi plus the meridian convergence",
    )
    X: list[float]
    Y: list[float]
    Z: list[float]
    rms_position_error: float = Field(description="m, against the plan")
    max_position_error: float = Field(description="m")
    final_position_error: float = Field(description="m, at t = T")
    rms_heading_error: float = Field(description="rad")
    max_heading_error: float = Field(description="rad")
    energy_spent: float = Field(description="integral tau'tau dt of the applied inputs")
    planned_energy: float = Field(description="the plan's integral tau'tau dt")
    saturation_fraction: float = Field(description="fraction of steps with an input saturated")
    max_input_jump: float = Field(description="largest step-to-step input change (N or N m)")
    reference: Literal["smooth", "ramps"]


class Costates(BaseModel):
    """lambda(t) of the indirect solution, one series per state, at the trajectory's times."""

    t: list[float]
    x: list[float]
    y: list[float]
    psi: list[float]
    u: list[float]
    v: list[float]
    r: list[float]


class PlanResponse(BaseModel):
    status: Literal["optimal", "infeasible", "not_converged", "time_limit", "approximate"]
    message: str
    method: Method
    trajectory: TrajectorySamples
    controls: Controls
    energy: EnergyOut | None = Field(
        description="null only when no plan was produced (the time_limit answer of the "
        "service's backstop, with empty trajectory and controls)"
    )
    clearance: list[ClearanceOut]
    cross_check: CrossCheck | None = None
    costates: Costates | None = None
    solver: SolverReport
    tracking: TrackingOut | None = None
    warnings: list[str]
    horizon: float | None = Field(
        default=None, description="T (s): the request's, or the chosen one of a range"
    )
    colregs: list[ColregsOut] | None = Field(
        default=None, description="with options.colregs: each vessel's encounter and rule"
    )
