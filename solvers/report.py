"""The solver report of a plan: one dataclass per stage, composed into :class:`SolverReport`.

The solvers build it; the service serialises it with :meth:`SolverReport.as_dict` into the
response's ``solver`` object (flat: each stage's figures are top-level keys, except those the
HTTP contract nests: ``budget``, ``ics``, ``indirect`` (method both), ``current``,
``free_time``, ``backstop``). A stage that did not run is None and writes no keys; within a
stage, an optional figure that is None is left out (``mesh`` excepted: it is null for a mesh
too large to list). :mod:`schemas.report` mirrors these types for the OpenAPI document.

Entries of lists (``starts``, ``refinement_history``, ``continuation``, ``budget.cut``, ...)
are plain dicts of the stage that wrote them; their keys are documented in the schema.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Protocol

Entry = dict[str, Any]


class _Stage(Protocol):
    """A stage's report: its response entries."""

    def as_dict(self) -> dict[str, Any]: ...


def _entries(stage: Any, keep_none: tuple[str, ...] = ()) -> dict[str, Any]:
    """A stage's fields as response entries, in declaration order (None left out, except
    the names in ``keep_none``); nested reports become dicts."""
    out: dict[str, Any] = {}
    for f in fields(stage):
        value = getattr(stage, f.name)
        if value is None and f.name not in keep_none:
            continue
        if hasattr(value, "as_dict"):
            value = value.as_dict()
        elif isinstance(value, list):
            value = [v.as_dict() if hasattr(v, "as_dict") else v for v in value]
        out[f.name] = value
    return out


@dataclass
class SearchReport:
    """The collocation multi-start (:mod:`solvers.direct.search`), or the confirmation of a
    repeated request (``repeat``).

    Attributes
    ----------
    scheme : the collocation scheme (``hermite-simpson`` or ``radau``).
    starts_tried, starts_converged : IPOPT runs started, and those that converged.
    starts_skipped : ``{"guess", "same_class_as"}`` per guess not solved (its homotopy class
        already found).
    starts : one entry per IPOPT run (guess, intervals, status, objective, iterations,
        wall_time in s, homotopy_class when converged, from when warm from a coarse solution).
    distinct_local_optima : distinct objectives among the converged starts (None: repeat).
    screening_intervals : intervals of the coarse screening mesh (0: no screening).
    screened_out : ``{"guess", "coarse_objective", "why"}`` per class not solved on the full mesh.
    repeat : True when a repeated request was confirmed from its remembered plan.
    history_dependent : whether an earlier request's solution seeded this one.
    candidates_verified : converged candidates verified until one passed.
    """

    scheme: str
    starts_tried: int
    starts_skipped: list[Entry]
    starts_converged: int
    starts: list[Entry]
    backend: str = "ipopt"
    linear_solver: str = "mumps"
    distinct_local_optima: int | None = None
    screening_intervals: int | None = None
    screened_out: list[Entry] | None = None
    repeat: bool | None = None
    history_dependent: bool | None = None
    candidates_verified: int | None = None

    def as_dict(self) -> dict[str, Any]:
        head = {"backend": self.backend, "linear_solver": self.linear_solver}
        return {**head, **_entries(self)}


@dataclass
class StepReport:
    """A replanning step (:func:`solvers.replan.warm_step`): one warm IPOPT run.

    Attributes
    ----------
    scheme : the collocation scheme.  warm_start : what the run started from.
    next_margins : after a failed proof, the clearance margins (m, per obstacle) suggested
        for the next step.
    """

    scheme: str
    warm_start: str
    backend: str = "ipopt"
    next_margins: list[float] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"backend": self.backend, **_entries(self)}


@dataclass
class ChosenReport:
    """The chosen candidate of the search.

    Attributes
    ----------
    mesh_refinements : verify-refine rounds it went through.
    refinement_history : per round: intervals, objective, worst_shortfall (m),
        dynamics_max_position_gap (m), control_limit_excess (relative).
    clearance_margins : the margin (m) added to each obstacle's clearance, by name.
    chosen_start : the guess it came from.
    swept_keep_outs : the obstacles constrained by their swept disks.
    """

    mesh_refinements: int
    refinement_history: list[Entry]
    clearance_margins: dict[str, float]
    chosen_start: str
    swept_keep_outs: list[str]

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class NlpReport:
    """The collocation NLP the plan came from.

    Attributes
    ----------
    status_ipopt : IPOPT's return status.  iterations : its iterations.
    nlp_objective : the NLP's objective.  constraint_violation : its largest violation.
    intervals : mesh intervals.  mesh : the mesh's break times (s; None past 2001 breaks).
    """

    status_ipopt: str
    iterations: int
    nlp_objective: float
    constraint_violation: float
    intervals: int
    mesh: list[float] | None

    def as_dict(self) -> dict[str, Any]:
        return _entries(self, keep_none=("mesh",))


@dataclass
class WarmStartReport:
    """Method indirect: the collocation plan it started from (``used``: as its warm start)."""

    status: str
    objective: float
    used: bool

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class IndirectReport:
    """The indirect method (:mod:`solvers.indirect.method`).

    Attributes
    ----------
    backend, bvp : the Newton solver and the boundary-value transcription (text).
    clearance_margins : the margin (m) per obstacle name.
    segments, substeps : shooting segments and RK4 steps per segment.
    newton_iterations : in all.  bvp_residual : the final residual norm.
    warm_start : where the start came from.  obstacle_formulation : barrier or none.
    continuation : one entry per barrier stage (eps, barrier_weight, relaxation, converged,
        iterations, residual_norm, and objective, barrier_cost when converged).
    indirect_solve_time : s.  codegen : the shooting functions ran as compiled C.
    hamiltonian_at_T : H(T) = dJ/dT of a converged solve.
    collocation_warm_start : method indirect: the collocation plan it started from.
    """

    backend: str
    clearance_margins: dict[str, float]
    bvp: str
    segments: int
    substeps: int
    newton_iterations: int
    bvp_residual: float
    warm_start: str
    obstacle_formulation: str
    continuation: list[Entry]
    indirect_solve_time: float
    codegen: bool
    hamiltonian_at_T: float | None = None
    collocation_warm_start: WarmStartReport | None = None

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class ForwardReport:
    """Method ics without polish: the integrated prediction (one RK4 pass) is the plan."""

    backend: str

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class VerificationReport:
    """The checks of the returned plan (:func:`solvers.certify.assessment.assess`).

    Attributes
    ----------
    boundary_error : largest |x(0) - start|, |x(T) - goal| over the states (m, rad, m/s, rad/s).
    dynamics_max_position_gap : m, the re-simulated controls against the plan.
    dynamics_max_heading_gap : rad.  dynamics_max_velocity_gap : m/s.
    dynamics_final_state_error : at t = T.  integrator : the re-simulation's integrator.
    control_limit_excess : a proven bound of max |u(t)| / b - 1 (0 within the limits).
    verify_time, solve_time, total_time : s.
    """

    boundary_error: float
    dynamics_max_position_gap: float
    dynamics_max_heading_gap: float
    dynamics_max_velocity_gap: float
    dynamics_final_state_error: float
    integrator: str
    control_limit_excess: float
    verify_time: float
    solve_time: float
    total_time: float

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class BudgetReport:
    """The plan's clock: max_wall_time and elapsed (s), whether it ran out, and the stages cut
    for want of time (``{"stage", "at" (s), ...}``)."""

    max_wall_time: float
    elapsed: float
    ran_out: bool
    cut: list[Entry]

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class IcsReport:
    """Method ics: the model and its prediction, or why it was not used.

    Attributes
    ----------
    model : the model's id.  used : whether its answer is the plan.  polish : Newton from it.
    reason : why it was not used.  prediction_time, integration_time : s.
    terminal_error : m, the prediction's distance from the goal.  knot_gap : largest gap
    between the integrated and predicted knots.  knots : the model's knot count.
    """

    model: str | None = None
    prediction_time: float | None = None
    integration_time: float | None = None
    terminal_error: float | None = None
    knot_gap: float | None = None
    knots: int | None = None
    used: bool | None = None
    reason: str | None = None
    polish: bool | None = None

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class EvaluationReport:
    """One plan of a free arrival time's search: T (s), status, J(T), J(T) + w T, wall time (s)."""

    horizon: float
    status: str
    objective: float
    total_cost: float
    wall_time: float

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class TransversalityReport:
    """The indirect method's H(T) against ``target`` = -time_weight; ``applies`` at an
    interior optimum."""

    hamiltonian_at_T: float
    target: float
    residual: float
    applies: bool

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class FreeTimeReport:
    """A free arrival time's search (:mod:`solvers.freetime`): the range [a, b] (s), the
    time weight, the chosen T (s), why, whether it ran to its tolerance (s), and each plan."""

    range: list[float]
    time_weight: float
    horizon: float
    why: str
    complete: bool
    search: str
    tolerance: float
    evaluations: list[EvaluationReport]
    transversality: TransversalityReport | None = None

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class CurrentReport:
    """The water current of the problem: its components (as given) and structure."""

    x: str
    y: str
    uniform: bool
    steady: bool

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class IndirectBlock:
    """Method both (and indirect among kinds without a costate term): the indirect method's
    status, message and, when it ran, its report."""

    status: str
    message: str
    report: SolverReport | None = None

    def as_dict(self) -> dict[str, Any]:
        inner = self.report.as_dict() if self.report is not None else {}
        return {"status": self.status, "message": self.message, **inner}


@dataclass
class BackstopReport:
    """The service's own time_limit answer: how long it waited (s) and max_wall_time (s)."""

    waited: float
    max_wall_time: float

    def as_dict(self) -> dict[str, Any]:
        return _entries(self)


@dataclass
class SolverReport:
    """The report of one plan, stage by stage (None: the stage did not run).

    ``indirect`` is this plan's own indirect solve (method indirect, ics polished);
    ``indirect_check`` the indirect method beside a collocation plan (the response's
    ``solver.indirect``: method both, or a method indirect that did not run); ``terminal_error``
    (m) method ics's distance of the path's end from the goal."""

    forward: ForwardReport | None = None
    search: SearchReport | None = None
    step: StepReport | None = None
    chosen: ChosenReport | None = None
    indirect: IndirectReport | None = None
    nlp: NlpReport | None = None
    verification: VerificationReport | None = None
    budget: BudgetReport | None = None
    ics: IcsReport | None = None
    terminal_error: float | None = None
    indirect_check: IndirectBlock | None = None
    current: CurrentReport | None = None
    free_time: FreeTimeReport | None = None
    backstop: BackstopReport | None = None

    def as_dict(self) -> dict[str, Any]:
        """The response's ``solver`` object (plain JSON data; see the module)."""
        out: dict[str, Any] = {}
        flat: tuple[_Stage | None, ...] = (
            self.forward, self.search, self.step, self.chosen, self.indirect, self.nlp,
            self.verification,
        )  # fmt: skip
        for stage in flat:
            if stage is not None:
                out.update(stage.as_dict())
        nested = {
            "budget": self.budget,
            "ics": self.ics,
            "terminal_error": self.terminal_error,
            "indirect": self.indirect_check,
            "current": self.current,
            "free_time": self.free_time,
            "backstop": self.backstop,
        }
        for key, value in nested.items():
            if value is not None:
                out[key] = value if isinstance(value, float) else value.as_dict()
        return out
