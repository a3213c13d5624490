"""What a plan is: the trajectory as its method's own interpolant (:class:`Trajectory`, kept
beside the interpolant so that the transcription needs nothing of this module), the
result of any method (:class:`PlanResult`: status, figures, certificate, the typed report of
:mod:`solvers.report`), and the progress callback. Every method returns these; nothing here
imports a method (the NLP's types are named for annotations only).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from solvers.interpolant import Trajectory

if TYPE_CHECKING:
    from solvers.certify.energy import Energy
    from solvers.certify.resimulation import ClearanceReport, ResimulationReport
    from solvers.direct.backend import NlpOutcome
    from solvers.direct.collocation import StructureKey
    from solvers.obstacles.base import Obstacle
    from solvers.report import SolverReport


@dataclass
class PlanResult:
    """Outcome of :func:`plan_collocation`; the schemas turn it into the HTTP response."""

    status: str
    message: str
    trajectory: Trajectory
    energy: Energy
    clearance: list[ClearanceReport]
    resimulation: ResimulationReport
    report: SolverReport
    warnings: list[str] = field(default_factory=list)
    nlp: NlpOutcome | None = None
    structure: StructureKey | None = None
    #: the obstacles as the plan's NLP had them when a screening left parts of them out
    #: (:meth:`solvers.obstacles.base.Obstacle.screened`), else None
    planned: tuple[Obstacle, ...] | None = None

    @property
    def solver(self) -> dict[str, Any]:
        """The report as the response's ``solver`` object (a fresh dict: read, not written)."""
        return self.report.as_dict()


#: Called with a small dict (phase, starts done, IPOPT iterations so far) as a plan proceeds.
Progress = Callable[[dict[str, Any]], None]
