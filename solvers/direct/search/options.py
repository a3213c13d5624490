"""What a collocation plan is asked (:class:`PlanOptions`; what it returns is
:class:`solvers.result.PlanResult`), and the screening mesh the options imply."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from solvers.direct.collocation import Scheme


@dataclass(frozen=True)
class PlanOptions:
    """Settings of one collocation plan.

    Attributes
    ----------
    nodes : mesh intervals N of the initial, uniform mesh.
    scheme : "hermite-simpson" or "radau" (Legendre-Gauss-Radau, degree 3).
    samples : uniformly spaced output samples over [0, T], both ends included.
    max_wall_time : seconds for the whole plan (each IPOPT run gets what is left; a run whose
        NLP would take longer to build than is left is not started). The planner's
        ``budget`` argument, when given, is the clock instead.
    max_starts : cap on the initial guesses tried.
    max_refinements : cap on verify -> refine -> re-solve rounds.
    dynamics_tolerance : largest re-simulated position gap (m) a plan may have to be optimal.
    reuse_solutions : True: an exact repeat of a problem this process planned before is
        confirmed from its verified plan (see :func:`plan_collocation`); "scenario": also start
        from this process's earlier solutions of the same NLP structure and scenario (one per
        homotopy class, with their clearance margins), warm (primal-dual), before the usual
        guesses (history-dependent); False: neither.
    screening : solve the guesses on a coarse mesh first (a fifth of ``nodes``, when
        ``nodes`` >= 50) and only the homotopy classes within SCREEN_MARGIN of the best coarse
        objective on the full mesh, from their coarse solutions.
    """

    nodes: int = 100
    scheme: Scheme = "hermite-simpson"
    samples: int = 201
    max_wall_time: float = 30.0
    max_starts: int = 8
    max_refinements: int = 4
    dynamics_tolerance: float = 1e-2
    reuse_solutions: bool | Literal["scenario"] = False
    screening: bool = True


#: Coarse-mesh screening: classes whose coarse objective exceeds the best by more than this
#: fraction are not solved on the full mesh.
SCREEN_MARGIN = 0.25
#: Screening needs at least this many intervals on the full mesh (below, it saves little).
SCREEN_MIN_NODES = 50


def screening_intervals(options: PlanOptions) -> int:
    """Intervals of the coarse screening mesh (0: no screening): a fifth of the full mesh."""
    if not options.screening or options.nodes < SCREEN_MIN_NODES:
        return 0
    return max(10, options.nodes // 5)
