"""Planning by direct collocation: the entry point, and the memory of exact repeats.

The problem is nonconvex (the vehicle may pass either side of each obstacle), so IPOPT is
started from several initial guesses: the straight line, a detour to either side of each
obstacle, and combinations, up to ``max_starts``. The search lives in :mod:`solvers.direct.search`
as named stages (screen -> solve -> verify and refine -> choose, :class:`MultiStart`); where
the continuous-time clearance fails, the mesh is refined around the violation or the
constraint backed off by the shortfall, and the NLP solved again, up to ``max_refinements``
times. Only a verified plan is ``optimal``.

The names the rest of the project uses (:class:`PlanOptions`, :class:`PlanResult`,
:func:`assess`, :class:`Guess`, :func:`straight_line`, ...) are importable from here.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from solvers.budget import Budget
from solvers.certify.assessment import VERIFY_FLOOR, assess, verify_plan
from solvers.direct.search.guesses import Guess, homotopy_class, initial_guesses, straight_line
from solvers.direct.search.memory import (
    MEMORY,
    REPEATS,
    Remembered,
    Repeat,
    RepeatMemory,
    SolutionMemory,
    repeat_key,
    scenario_key,
)
from solvers.direct.search.options import (
    SCREEN_MARGIN,
    SCREEN_MIN_NODES,
    PlanOptions,
    screening_intervals,
)
from solvers.direct.search.refine import BACKOFF_ONLY, MAX_DIP_WINDOWS, verify_and_refine
from solvers.direct.search.solve import BUILD_SHARE, Candidate, solve_on_mesh, zero_controls
from solvers.direct.search.stages import (
    MAX_VERIFIED_CANDIDATES,
    MultiStart,
    margins_by_name,
    swept_names,
)
from solvers.model.problem import Problem
from solvers.report import ChosenReport, SearchReport, SolverReport
from solvers.result import PlanResult, Progress

__all__ = [
    "BACKOFF_ONLY",
    "BUILD_SHARE",
    "MAX_DIP_WINDOWS",
    "MAX_VERIFIED_CANDIDATES",
    "MEMORY",
    "REPEATS",
    "SCREEN_MARGIN",
    "SCREEN_MIN_NODES",
    "VERIFY_FLOOR",
    "Guess",
    "MultiStart",
    "PlanOptions",
    "PlanResult",
    "Progress",
    "Remembered",
    "RepeatMemory",
    "SolutionMemory",
    "assess",
    "homotopy_class",
    "initial_guesses",
    "plan_collocation",
    "repeat_key",
    "scenario_key",
    "screening_intervals",
    "straight_line",
    "verify_plan",
]


def plan_collocation(
    problem: Problem,
    options: PlanOptions,
    progress: Progress | None = None,
    budget: Budget | None = None,
) -> PlanResult:
    """Plan by collocation with multi-start; verify; refine where verification fails.

    With ``options.reuse_solutions`` true (the default), a problem this process has planned
    before with the same options (an exact repeat) is confirmed from the verified plan it
    ended with (a warm start on its final mesh, then verification), not searched again; any
    other problem is searched from the guesses alone. So the plan chosen for a request never
    depends on what the process solved before: a repeat only gets there faster. With
    ``"scenario"`` the search also starts from remembered solutions of other start and goal
    states of the same scenario (a replanning loop): faster, but the plan may then depend on
    the process's history, and ``solver.history_dependent`` says so.

    ``progress``, when given, is called with a small dict (phase, starts done, IPOPT
    iterations so far) after every IPOPT run. ``budget`` is the plan's clock (default:
    ``options.max_wall_time`` from now); every IPOPT run gets at most what is left of it, and
    one that cannot start in time is not started. Out of time, the plan is ``time_limit``:
    the best verified solution so far (on the screening mesh, if the full one was not
    reached), else the least-infeasible iterate, else the straight-line guess."""
    budget = budget if budget is not None else Budget(options.max_wall_time)
    if options.reuse_solutions is not True:
        result = MultiStart(problem, options, budget, progress).run()
        _search_of(result).history_dependent = options.reuse_solutions == "scenario"
        return result
    key = repeat_key(problem, options)
    item = REPEATS.get(key)
    if item is not None:
        confirmed = confirm(problem, options, item, budget)
        if confirmed is not None:
            return confirmed
    fresh = replace(options, reuse_solutions=False)
    result = MultiStart(problem, fresh, budget, progress).run()
    _search_of(result).history_dependent = False
    if (
        result.status == "optimal"
        and result.nlp is not None
        and result.structure is not None
        and not budget.ran_out
    ):
        REPEATS.put(key, _repeat_of(problem, result))
    return result


def _repeat_of(problem: Problem, result: PlanResult) -> Repeat:
    """What REPEATS keeps of a verified plan: its mesh, NLP solution, margins, start, swept."""
    chosen = result.report.chosen
    assert result.nlp is not None and chosen is not None  # the caller checked: optimal
    margins = np.array([chosen.clearance_margins[ob.name] for ob in problem.obstacles], float)
    swept = tuple(ob.name in chosen.swept_keep_outs for ob in problem.obstacles)
    breaks = result.trajectory.states.breaks
    return Repeat(breaks, result.nlp, margins, chosen.chosen_start, swept, result.planned)


def _search_of(result: PlanResult) -> SearchReport:
    """The search's report of a collocation plan (every plan of the search has one)."""
    assert result.report.search is not None
    return result.report.search


def confirm(
    problem: Problem, options: PlanOptions, item: Repeat, budget: Budget
) -> PlanResult | None:
    """Re-solve a repeated problem warm from its verified plan (same mesh, margins) and verify
    it; None when that does not end verified (the caller then searches afresh)."""
    t_start = time.perf_counter()
    if item.planned is not None:  # the NLP it was planned in (screened), proven as a whole
        problem = replace(problem, obstacles=item.planned)
    solved = solve_on_mesh(
        problem, options.scheme, item.breaks, zero_controls, zero_controls, item.margins,
        budget, "confirmation of a repeated request", item.outcome, same_problem=True,
        swept=item.swept,
    )  # fmt: skip
    if solved is None:
        return None
    key, outcome, traj = solved
    if not outcome.converged:
        return None
    candidate = Candidate(item.guess, outcome, key, item.breaks, traj, item.margins, item.swept)
    checked = verify_and_refine(problem, replace(options, max_refinements=0), candidate, budget)
    if not checked.verified:
        return None
    attempt = {
        "guess": f"repeat:{item.guess}",
        "intervals": int(item.breaks.size - 1),
        "status": outcome.return_status,
        "objective": outcome.objective,
        "iterations": outcome.iterations,
        "wall_time": outcome.wall_time,
    }
    search = SearchReport(
        scheme=options.scheme,
        starts_tried=1,
        starts_skipped=[],
        starts_converged=1,
        starts=[attempt],
        repeat=True,
        history_dependent=False,
    )
    chosen = ChosenReport(
        0,
        checked.history,
        margins_by_name(problem, item.margins),
        item.guess,
        swept_names(problem, item.swept),
    )
    result = assess(
        problem, options, "optimal", "", traj, item.breaks,
        SolverReport(search=search, chosen=chosen), list(checked.warnings),
        t_start, outcome, (checked.reports, checked.resim), key, budget,
        verify_time=checked.verify_time,
    )  # fmt: skip
    result.planned = item.planned
    return result
