"""The response's ``solver`` object: :class:`SolverReport`, the mirror of
:class:`solvers.report.SolverReport` (its stages' figures flat, as
:meth:`solvers.report.SolverReport.as_dict` writes them).

Every key is optional, and absent (not null) when it does not apply: which stages ran depends
on the method (collocation: search, chosen candidate, NLP; indirect: the indirect method; ics:
the model), and a figure that is not finite (a failed solve's) is left out. The keys come in
the order of the fields here. Times are in s, distances in m, headings in rad.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class StartOut(BaseModel):
    """One IPOPT run of the multi-start."""

    model_config = ConfigDict(validate_by_name=True, serialize_by_alias=True)

    guess: str = Field(description="the guess it started from (repeat:, remembered: prefixes)")
    intervals: int = Field(description="intervals of its mesh")
    from_: str | None = Field(
        default=None, alias="from", description="the coarse solution a full-mesh start came from"
    )
    clearance_margins: list[float] | None = Field(
        default=None, description="a remembered start's margins (m, one per obstacle)"
    )
    status: str = Field(description="IPOPT's return status")
    objective: float | None = None
    iterations: int = Field(description="IPOPT iterations")
    wall_time: float | None = Field(default=None, description="s")
    homotopy_class: list[int] | None = Field(
        default=None, description="a converged start's whole turns about each obstacle"
    )


class SkippedStartOut(BaseModel):
    """A guess not solved: its homotopy class was already found."""

    guess: str
    same_class_as: str


class ScreenedOutOut(BaseModel):
    """A class not solved on the full mesh after the coarse screening."""

    guess: str
    coarse_objective: float | None = None
    why: str


class RefinementOut(BaseModel):
    """One verify-refine round of the chosen candidate."""

    intervals: int
    objective: float | None = None
    worst_shortfall: float | None = Field(default=None, description="m, of the clearance")
    dynamics_max_position_gap: float | None = Field(default=None, description="m")
    control_limit_excess: float | None = Field(default=None, description="max |u| / b - 1")


class ContinuationOut(BaseModel):
    """One barrier stage of the indirect method."""

    eps: float | None = Field(default=None, description="relative barrier weight")
    barrier_weight: float | None = None
    relaxation: float | None = None
    converged: bool
    iterations: int = Field(description="Newton iterations")
    residual_norm: float | None = None
    objective: float | None = Field(default=None, description="integral tau'tau dt, converged")
    barrier_cost: float | None = Field(default=None, description="the barrier's cost, converged")


class BudgetCutOut(BaseModel):
    """A stage skipped or stopped for want of time; further keys (``needed`` s, ``why``, ...)
    depend on the stage."""

    model_config = ConfigDict(extra="allow")

    stage: str
    at: float = Field(description="s since the budget started")


class BudgetOut(BaseModel):
    """The plan's clock."""

    max_wall_time: float = Field(description="s")
    elapsed: float = Field(description="s")
    ran_out: bool
    cut: list[BudgetCutOut]


class WarmStartOut(BaseModel):
    """Method indirect: the collocation plan it started from."""

    status: str
    objective: float | None = None
    used: bool = Field(description="its multipliers started the indirect method")


class IcsOut(BaseModel):
    """Method ics: the learned model's prediction, or why it was not used."""

    model: str | None = Field(default=None, description="the model's id")
    prediction_time: float | None = Field(default=None, description="s")
    integration_time: float | None = Field(default=None, description="s")
    terminal_error: float | None = Field(default=None, description="m, from the goal")
    knot_gap: float | None = Field(default=None, description="integrated against predicted knots")
    knots: int | None = None
    used: bool | None = Field(default=None, description="its answer is the plan")
    reason: str | None = Field(default=None, description="why it was not used")
    polish: bool | None = Field(default=None, description="Newton from the prediction")


class EvaluationOut(BaseModel):
    """One plan of a free arrival time's search."""

    horizon: float = Field(description="T (s)")
    status: str
    objective: float | None = Field(default=None, description="J(T)")
    total_cost: float | None = Field(default=None, description="J(T) + time_weight T")
    wall_time: float | None = Field(default=None, description="s")


class TransversalityOut(BaseModel):
    """The indirect method's H(T) against -time_weight."""

    hamiltonian_at_T: float | None = None
    target: float | None = Field(default=None, description="-time_weight")
    residual: float | None = Field(default=None, description="H(T) + time_weight")
    applies: bool = Field(description="the chosen T is interior")


class FreeTimeOut(BaseModel):
    """A free arrival time's search."""

    range: list[float] = Field(description="[min, max] (s)")
    time_weight: float
    horizon: float = Field(description="the chosen T (s)")
    why: str = Field(description="interior, lower end, upper end, ...")
    complete: bool = Field(description="ran to its tolerance (not stopped for want of time)")
    search: str
    tolerance: float = Field(description="s")
    evaluations: list[EvaluationOut]
    transversality: TransversalityOut | None = None


class CurrentOut(BaseModel):
    """The request's water current: its components as given and its structure."""

    x: str
    y: str
    uniform: bool = Field(description="no dependence on x, y")
    steady: bool = Field(description="no dependence on t")


class BackstopOut(BaseModel):
    """The service's own time_limit answer."""

    waited: float = Field(description="s")
    max_wall_time: float = Field(description="s")


class _Verdict(BaseModel):
    status: str = Field(description="the indirect method's status (not_run: it did not run)")
    message: str


class PlanFigures(BaseModel):
    """The report of one plan: its stages' figures (solvers.report: SearchReport,
    ChosenReport, IndirectReport, NlpReport, VerificationReport), the budget and method ics's."""

    backend: str | None = Field(default=None, description="ipopt, the Newton solver or ics")
    # the collocation multi-start (SearchReport)
    linear_solver: str | None = None
    scheme: str | None = Field(default=None, description="hermite-simpson or radau")
    starts_tried: int | None = None
    starts_skipped: list[SkippedStartOut] | None = None
    starts_converged: int | None = None
    starts: list[StartOut] | None = None
    distinct_local_optima: int | None = None
    screening_intervals: int | None = Field(default=None, description="0: no screening")
    screened_out: list[ScreenedOutOut] | None = None
    repeat: bool | None = Field(default=None, description="a repeat confirmed from its plan")
    history_dependent: bool | None = Field(
        default=None, description="whether an earlier request's solution seeded this one"
    )
    candidates_verified: int | None = None
    # the chosen candidate (ChosenReport)
    mesh_refinements: int | None = None
    refinement_history: list[RefinementOut] | None = None
    clearance_margins: dict[str, float] | None = Field(
        default=None, description="m added to each obstacle's clearance, by name"
    )
    chosen_start: str | None = None
    swept_keep_outs: list[str] | None = Field(
        default=None, description="obstacles constrained by their swept disks"
    )
    # the indirect method (IndirectReport)
    bvp: str | None = None
    segments: int | None = None
    substeps: int | None = Field(default=None, description="RK4 steps per segment")
    newton_iterations: int | None = None
    bvp_residual: float | None = None
    warm_start: str | None = Field(
        default=None, description="what the indirect solve (or a replanning step) started from"
    )
    next_margins: list[float] | None = Field(
        default=None,
        description="a replanning step whose proof failed: the clearance margins (m, per "
        "obstacle) suggested for the next step (StepReport)",
    )
    obstacle_formulation: str | None = None
    continuation: list[ContinuationOut] | None = None
    indirect_solve_time: float | None = Field(default=None, description="s")
    codegen: bool | None = Field(default=None, description="compiled C, not CasADi's VM")
    hamiltonian_at_T: float | None = Field(default=None, description="H(T) = dJ/dT, converged")
    collocation_warm_start: WarmStartOut | None = None
    # the collocation NLP of the plan (NlpReport)
    status_ipopt: str | None = None
    iterations: int | None = Field(default=None, description="IPOPT iterations")
    nlp_objective: float | None = None
    constraint_violation: float | None = None
    intervals: int | None = None
    mesh: list[float] | None = Field(
        default=None, description="break times (s); null past 2001 breaks"
    )
    # the checks of the plan (VerificationReport)
    boundary_error: float | None = Field(
        default=None, description="largest boundary state error (m, rad, m/s, rad/s)"
    )
    dynamics_max_position_gap: float | None = Field(default=None, description="m")
    dynamics_max_heading_gap: float | None = Field(default=None, description="rad")
    dynamics_max_velocity_gap: float | None = Field(default=None, description="m/s")
    dynamics_final_state_error: float | None = None
    integrator: str | None = None
    control_limit_excess: float | None = Field(
        default=None, description="proven bound of max |u(t)| / b - 1 (0: within)"
    )
    verify_time: float | None = Field(default=None, description="s")
    solve_time: float | None = Field(default=None, description="s")
    total_time: float | None = Field(default=None, description="s")
    budget: BudgetOut | None = None
    ics: IcsOut | None = None
    terminal_error: float | None = Field(default=None, description="method ics: m from the goal")


class IndirectOut(PlanFigures, _Verdict):
    """``solver.indirect``: the indirect method beside the collocation plan (method both, or a
    method indirect that did not run): its status, message and, when it ran, its report."""


class SolverReport(PlanFigures):
    """The diagnostics of the solve (``solver``); see the module for which keys are present."""

    indirect: IndirectOut | None = None
    current: CurrentOut | None = None
    free_time: FreeTimeOut | None = None
    backstop: BackstopOut | None = None
