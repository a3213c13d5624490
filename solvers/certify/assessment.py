"""The verdict on a plan: continuous-time verification, energy figures and the status.

:func:`verify_plan` proves the clearance of every obstacle
(each obstacle's :meth:`~solvers.obstacles.base.Obstacle.certify`) and re-simulates the controls
(:func:`solvers.certify.resimulation.resimulate`); :func:`assess` adds the boundary and
actuator-limit checks and the energy figures, and keeps a plan offered as ``optimal`` only if
every check passes. Shared by the collocation search, the indirect method and the ICS model's plans.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.certify.energy import energy
from solvers.certify.limits import LimitReport, check_limits, limit_problems, relative_excess
from solvers.certify.resimulation import ClearanceReport, ResimulationReport, resimulate
from solvers.model.problem import Problem
from solvers.report import NlpReport, SolverReport, VerificationReport
from solvers.result import PlanResult, Trajectory

if TYPE_CHECKING:
    from solvers.direct.backend import NlpOutcome
    from solvers.direct.collocation import StructureKey
    from solvers.direct.search.options import PlanOptions

FloatArray = NDArray[np.float64]


def verify_plan(
    problem: Problem,
    traj: Trajectory,
    breaks: FloatArray,
    samples: int,
    budget: Budget | None = None,
) -> tuple[list[ClearanceReport], ResimulationReport]:
    """Continuous-time clearance of every obstacle and the re-simulation of the controls. The
    clearance proofs get what is left of ``budget`` (at least VERIFY_FLOOR s each): a proof
    cut short is valid but does not certify."""
    reports = []
    for ob in problem.obstacles:
        limit = math.inf if budget is None else max(budget.remaining(), VERIFY_FLOOR)
        reports.append(ob.certify(traj.states, limit))
    return reports, resimulate(problem, traj.states, traj.controls, samples)


#: Least time (s) a clearance proof gets even when the budget is spent (an easy one takes ms).
VERIFY_FLOOR = 0.1


def assess(
    problem: Problem,
    options: PlanOptions,
    status: str,
    message: str,
    traj: Trajectory,
    breaks: FloatArray,
    report: SolverReport,
    warnings: list[str],
    t_start: float,
    outcome: NlpOutcome | None = None,
    verified: tuple[list[ClearanceReport], ResimulationReport] | None = None,
    key: StructureKey | None = None,
    budget: Budget | None = None,
    verify_time: float = 0.0,
) -> PlanResult:
    """Verify a candidate plan (unless ``verified`` is given), compute its energy figures and
    diagnostics, and decide its status: a candidate offered as ``optimal`` keeps that status
    only if the clearance, re-simulation, boundary and actuator-limit checks pass (the
    limits proven on the returned control interpolant, :mod:`solvers.certify.limits`).

    ``breaks`` are the times where the interpolant's pieces join (the mesh, or the shooting
    grid of the indirect method); ``outcome`` and ``key`` describe the collocation NLP when
    there is one. A plan that fails verification is ``time_limit`` when ``budget`` ran out
    (without a budget: when more than max_wall_time passed since ``t_start``), else
    ``not_converged``. ``report`` (the stages before) gains the NLP's, the verification's
    and the budget's figures; ``verify_time`` (s) is what verifying the plan took before.
    """
    t_verify = time.perf_counter()
    reports, resim = verified or verify_plan(problem, traj, breaks, options.samples, budget)
    verify_time += time.perf_counter() - t_verify
    figures = energy(traj.states, traj.controls, problem.water)
    start_err = float(np.max(np.abs(traj.states(0.0) - problem.start_array)))
    goal_err = float(np.max(np.abs(traj.states(problem.horizon) - problem.goal_array)))
    _, limits = problem.input_bounds()
    limit_reports = check_limits(traj.controls, limits)
    limit_excess = relative_excess(limit_reports)
    if status == "optimal":
        problems = failed_checks(options, reports, resim, max(start_err, goal_err), limit_reports)
        if problems:
            ran_out = (
                budget.ran_out
                if budget is not None
                else time.perf_counter() - t_start > options.max_wall_time
            )
            status = "time_limit" if ran_out else "not_converged"
            message = "the plan failed verification: " + "; ".join(problems)
        else:
            message = (
                f"locally optimal plan verified: clearance holds in continuous time, "
                f"re-simulated controls stay within {resim.max_position_gap:.2g} m"
            )
    elif limit_excess > 0.0:
        warnings.extend(limit_problems(limit_reports))
    report.nlp = nlp_report(outcome, breaks)
    report.verification = VerificationReport(
        boundary_error=max(start_err, goal_err),
        dynamics_max_position_gap=resim.max_position_gap,
        dynamics_max_heading_gap=resim.max_heading_gap,
        dynamics_max_velocity_gap=resim.max_velocity_gap,
        dynamics_final_state_error=resim.final_state_error,
        integrator=resim.integrator,
        control_limit_excess=limit_excess,
        verify_time=verify_time,
        solve_time=time.perf_counter() - t_start - verify_time,
        total_time=time.perf_counter() - t_start,
    )
    if budget is not None:
        report.budget = budget.report()
    return PlanResult(
        status, message, traj, figures, reports, resim, report, warnings, outcome, key
    )


def failed_checks(
    options: PlanOptions,
    reports: list[ClearanceReport],
    resim: ResimulationReport,
    boundary_error: float,
    limit_reports: list[LimitReport],
) -> list[str]:
    """What keeps a plan from being ``optimal``, in true figures (empty when nothing does):
    an unproven clearance, drift of the re-simulated controls beyond
    ``options.dynamics_tolerance``, boundary states missed by more than 1e-6, a limit
    exceeded."""
    problems = [f for f in (r.failure() for r in reports) if f is not None]
    if not (resim.max_position_gap <= options.dynamics_tolerance):
        problems.append(
            f"re-simulated controls drift {resim.max_position_gap:.3g} m from the plan "
            f"(tolerance {options.dynamics_tolerance:g} m)"
        )
    if boundary_error > 1e-6:
        problems.append(f"boundary states missed by {boundary_error:.3g}")
    problems.extend(limit_problems(limit_reports))
    return problems


def nlp_report(outcome: NlpOutcome | None, breaks: FloatArray) -> NlpReport | None:
    """The report of the collocation NLP a plan came from (None without one)."""
    if outcome is None:
        return None
    return NlpReport(
        status_ipopt=outcome.return_status,
        iterations=outcome.iterations,
        nlp_objective=outcome.objective,
        constraint_violation=outcome.constraint_violation,
        intervals=int(breaks.size - 1),
        mesh=breaks.tolist() if breaks.size <= 2001 else None,
    )
