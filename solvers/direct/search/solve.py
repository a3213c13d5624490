"""One IPOPT run of the collocation NLP on a given mesh, within the plan's budget.

:func:`solve_on_mesh` builds (or finds) the NLP of the mesh's structure, sets its parameters
and bounds (the clearance rows with their margins, swept keep-outs where flagged), starts
IPOPT from a guess or warm from a solution of the same structure, and returns the run as a
:class:`Solved`; a converged run becomes a :class:`Candidate` of the search.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.direct.backend import (
    INFEASIBLE,
    TIME_LIMIT,
    IpoptSettings,
    NlpOutcome,
    build_estimate,
    ipopt_solver,
    solve_nlp,
)
from solvers.direct.collocation import Scheme, StructureKey, transcription
from solvers.model.problem import Problem
from solvers.result import Trajectory

FloatArray = NDArray[np.float64]
#: Maps times (n,) to values (rows, n): a guess's states or controls, or an interpolant.
TimeFunction = Callable[[FloatArray], FloatArray]


@dataclass
class Candidate:
    """A converged IPOPT run of the search: the start it came from (``guess``), the NLP
    outcome, its structure, mesh ``breaks`` (N + 1,), trajectory, the clearance ``margins``
    (m, per obstacle) it was solved with, ``swept`` (per obstacle: swept keep-outs on) and its
    ``homotopy`` class (:func:`solvers.direct.search.guesses.homotopy_class`; () when not
    computed)."""

    guess: str
    outcome: NlpOutcome
    key: StructureKey
    breaks: FloatArray
    trajectory: Trajectory
    margins: FloatArray
    swept: tuple[bool, ...] = ()
    homotopy: tuple[int, ...] = ()


#: One IPOPT run: the NLP structure, IPOPT's outcome and the trajectory of its last iterate.
Solved = tuple[StructureKey, NlpOutcome, Trajectory]


def zero_controls(t: FloatArray) -> FloatArray:
    """Zero controls (3, n) at times t (n,): the controls of every path guess."""
    return np.zeros((3, np.size(t)))


def status_of_failures(outcomes: list[NlpOutcome]) -> str:
    """The plan's status when no run converged: infeasible, time_limit or not_converged."""
    statuses = {o.return_status for o in outcomes}
    if statuses and statuses <= INFEASIBLE:
        return "infeasible"
    if statuses & TIME_LIMIT:
        return "time_limit"
    return "not_converged"


#: An IPOPT run whose solver must be built first starts only if the expected build takes at
#: most this share of the time left (the rest is for the solve and the verification).
BUILD_SHARE = 0.8


def solve_on_mesh(
    problem: Problem,
    scheme: Scheme,
    breaks: FloatArray,
    states_fn: TimeFunction,
    controls_fn: TimeFunction,
    margins: FloatArray,
    budget: Budget,
    stage: str,
    warm: NlpOutcome | None = None,
    same_problem: bool = False,
    swept: tuple[bool, ...] = (),
    ipopt_options: tuple[tuple[str, str | int | float], ...] = (),
) -> Solved | None:
    """One IPOPT run on the mesh ``breaks``, for at most what is left of ``budget``; from the
    guess callables, or with ``warm`` (a solution of this same structure) from that
    primal-dual point. None (and the cut recorded as ``stage``) when it cannot start in time:
    the time is up, or the NLP's solver is not built and would take too long to build. The
    obstacles flagged in ``swept`` are constrained by their swept disks where they are fast
    (:mod:`solvers.certify.swept`)."""
    key = StructureKey.of(problem, breaks.size - 1, scheme)
    settings = IpoptSettings(
        max_wall_time=budget.remaining(),
        warm_start=warm is not None,
        same_problem=warm is not None and same_problem,
        ipopt_options=ipopt_options,
    )
    if not can_start(key, settings, budget, stage):
        return None
    tr = transcription(key)
    is_warm = warm is not None and warm.w.size == tr.n_w
    settings = replace(settings, warm_start=is_warm, same_problem=settings.same_problem and is_warm)
    ipopt_solver(key, settings)  # built (or found) first: the run gets what is left after it
    if budget.expired():
        budget.cut(stage, intervals=key.intervals, why="the time was up once its NLP was built")
        return None
    settings = replace(settings, max_wall_time=budget.remaining())
    keep = tr.keep_outs(problem, breaks, margins if margins.size else None, swept)
    lbx, ubx, lbg, ubg = tr.bounds(problem, breaks, keep)
    p = tr.parameters(problem, breaks, keep)
    if warm is not None and is_warm:
        outcome = solve_nlp(
            key,
            settings,
            warm.w,
            p,
            (lbx, ubx, lbg, ubg),
            (warm.lam_x, warm.lam_g),
        )
    else:
        w0 = tr.initial_guess(breaks, states_fn, controls_fn, problem)
        outcome = solve_nlp(key, settings, w0, p, (lbx, ubx, lbg, ubg))
    return key, outcome, tr.trajectory(outcome.w, breaks, problem)


def can_start(key: StructureKey, settings: IpoptSettings, budget: Budget, stage: str) -> bool:
    """Whether an IPOPT run of ``key`` may start: the time is not up, and its solver is built
    or would take at most BUILD_SHARE of what is left to build; if not, the cut is recorded
    as ``stage``."""
    if budget.expired():
        budget.cut(stage, intervals=key.intervals, why="the time was up")
        return False
    build = build_estimate(key, settings)
    if build > BUILD_SHARE * budget.remaining():
        budget.cut(
            stage,
            intervals=key.intervals,
            why=f"building its NLP takes about {build:.2g} s, {budget.remaining():.2g} s were left",
        )
        return False
    return True
