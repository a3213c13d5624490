"""Verify and refine: check a candidate in continuous time; where a check fails, change the
mesh or the clearance margins and solve again, up to ``options.max_refinements`` rounds.

One round is :func:`check_candidate` (the clearance proof, the re-simulation, the actuator
limits), then, if it failed in a way a re-solve can mend, :func:`plan_refinement` (what the next
NLP changes: clearance back-off, constraint points across the dips, swept keep-outs for an
obstacle too fast for the points, halved intervals where the dynamics drift) and
:func:`resolve` (the IPOPT run on the new mesh). :func:`verify_and_refine` is the loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.certify.assessment import verify_plan
from solvers.certify.limits import LimitReport, check_limits, relative_excess
from solvers.certify.resimulation import (
    CLEARANCE_RTOL,
    ClearanceReport,
    ResimulationReport,
    resimulate,
)
from solvers.direct.search.options import PlanOptions
from solvers.direct.search.solve import Candidate, solve_on_mesh
from solvers.model.problem import Problem

FloatArray = NDArray[np.float64]

#: Largest clearance shortfall, relative to the clearance, closed by backing the constraint off
#: on the same mesh (larger ones refine the mesh first).
BACKOFF_ONLY = 1e-2
#: At most this many dip windows get new constraint points in one refinement.
MAX_DIP_WINDOWS = 8


@dataclass
class Verified:
    """A candidate after verification and refinement: the last solution (``candidate``), its
    clearance reports and re-simulation, whether it passed every check, the refinement rounds
    done, one history entry per round checked, warnings, and the seconds spent checking."""

    candidate: Candidate
    reports: list[ClearanceReport]
    resim: ResimulationReport
    verified: bool
    refinements: int
    history: list[dict[str, Any]]
    warnings: list[str]
    verify_time: float


@dataclass
class Check:
    """One verification round of a candidate: clearance reports (per obstacle), the
    re-simulation, the actuator-limit reports, whether the re-simulated positions drift beyond
    ``options.dynamics_tolerance``, and the seconds the clearance and re-simulation took."""

    reports: list[ClearanceReport]
    resim: ResimulationReport
    limits: list[LimitReport]
    drift: bool
    seconds: float

    @property
    def violated(self) -> list[ClearanceReport]:
        return [r for r in self.reports if not r.satisfied]

    @property
    def unprovable(self) -> bool:
        """A clear path whose clearance could not be proven: a finer mesh gains nothing."""
        return any(r.shortfall <= CLEARANCE_RTOL * r.required for r in self.violated)

    @property
    def verified(self) -> bool:
        return not (self.violated or self.drift) and all(r.satisfied for r in self.limits)

    def history_entry(self, candidate: Candidate) -> dict[str, Any]:
        """What the response's ``refinement_history`` says about this round."""
        return {
            "intervals": int(candidate.breaks.size - 1),
            "objective": candidate.outcome.objective,
            "worst_shortfall": max((max(r.shortfall, 0.0) for r in self.violated), default=0.0),
            "dynamics_max_position_gap": self.resim.max_position_gap,
            "control_limit_excess": relative_excess(self.limits),
        }


def check_candidate(
    problem: Problem, options: PlanOptions, candidate: Candidate, budget: Budget
) -> Check:
    """Verify ``candidate``: clearance proofs (within what is left of ``budget``), the
    re-simulation of its controls and its actuator limits."""
    t0 = time.perf_counter()
    traj = candidate.trajectory
    reports, resim = verify_plan(problem, traj, candidate.breaks, options.samples, budget)
    seconds = time.perf_counter() - t0
    drift = not (resim.max_position_gap <= options.dynamics_tolerance)
    limits = check_limits(traj.controls, problem.input_bounds()[1])
    return Check(reports, resim, limits, drift, seconds)


@dataclass(frozen=True)
class Refinement:
    """What the next solve of a candidate changes: its mesh ``breaks`` (the same array object
    when only the margins change), clearance ``margins`` (m, per obstacle) and ``swept``
    keep-outs (per obstacle)."""

    breaks: FloatArray
    margins: FloatArray
    swept: tuple[bool, ...]


def plan_refinement(
    problem: Problem, options: PlanOptions, current: Candidate, check: Check, round_: int
) -> Refinement:
    """The next NLP of round ``round_`` (1, 2, ...) after ``check`` failed.

    Clearance: a small dip between constraint points (at most BACKOFF_ONLY of the clearance)
    is closed by backing the constraint off by 1.2 times the shortfall on the same mesh
    (warm-started: a few IPOPT iterations). A larger one means the mesh is too coarse for the
    obstacle's motion: refine the mesh around the violation (the dip shrinks with the spacing
    squared), and from the second round on also back off. An obstacle seen violated in more
    windows than a refinement can serve is too fast for the constraint points (aliasing): from
    now on its swept disks are constrained. Dynamics: split the intervals whose local
    integration error is largest."""
    reports, violated = check.reports, check.violated
    margins = current.margins.copy()
    small = all(r.required - r.min_distance <= BACKOFF_ONLY * r.required for r in violated)
    if small or round_ > 1:
        for i, r in enumerate(reports):
            if not r.satisfied:
                margins[i] += 1.2 * max(r.required - r.min_distance, 1e-7 * r.required)
    swept = list(current.swept or (False,) * len(reports))
    aliased = [
        i
        for i, r in enumerate(reports)
        if not r.satisfied and r.shortfall > 0 and len(r.dips) > MAX_DIP_WINDOWS and not swept[i]
    ]
    for i in aliased:
        swept[i] = True
    breaks = current.breaks
    to_refine = [r for i, r in enumerate(reports) if r in violated and i not in aliased]
    if to_refine and not small:
        spacing = float(np.max(np.diff(breaks)))
        breaks = refine_around(breaks, [r.at_time for r in to_refine], 2 * spacing, 4)
        breaks = refine_dips(breaks, [w for r in to_refine for w in r.dips])
    if check.drift:
        traj = current.trajectory
        local = resimulate(
            problem, traj.states, traj.controls, options.samples, local_errors=True
        ).local_position_errors
        breaks = refine_where(current.breaks, breaks, local)
    return Refinement(breaks, margins, tuple(swept))


def resolve(
    problem: Problem,
    options: PlanOptions,
    current: Candidate,
    step: Refinement,
    budget: Budget,
    round_: int,
) -> Candidate | str:
    """Solve the refined NLP from ``current`` (warm, primal-dual, when the mesh is unchanged;
    else from its interpolants): the new candidate, or a warning saying why there is none."""
    same_mesh = step.breaks is current.breaks
    prev = current.trajectory
    # Only the margins moved (by at most 1.2 % of a clearance, on the same mesh): the solution
    # is all but optimal already, and the confirming barrier (monotone from mu 1e-9) gets there
    # in fewer iterations than the adaptive one (case 1: 3 against 5). Should it not converge,
    # the adaptive warm start runs as before.
    only_margins = same_mesh and (current.swept or (False,) * len(step.swept)) == step.swept
    solved = None
    for confirming in (True, False) if only_margins else (False,):
        solved = solve_on_mesh(
            problem, options.scheme, step.breaks, prev.states, prev.controls, step.margins,
            budget, f"mesh refinement {round_} of start {current.guess}",
            current.outcome if same_mesh else None, same_problem=confirming, swept=step.swept,
        )  # fmt: skip
        if solved is None or solved[1].converged:
            break
    if solved is None:
        return f"mesh refinement {round_} was not solved: {budget.cuts[-1]['why']}"
    key, outcome, traj = solved
    if not outcome.converged:
        return (
            f"re-solve after mesh refinement {round_} did not converge "
            f"(IPOPT: {outcome.return_status})"
        )
    return Candidate(
        current.guess, outcome, key, step.breaks, traj, step.margins, step.swept, current.homotopy
    )


def verify_and_refine(
    problem: Problem, options: PlanOptions, current: Candidate, budget: Budget
) -> Verified:
    """Verify a candidate; where a check fails refine and re-solve, up to the cap (stopping
    early when the clearance is unprovable rather than violated, when only a limit fails, or
    when the time is up)."""
    refinements = 0
    history: list[dict[str, Any]] = []
    warnings: list[str] = []
    verify_time = 0.0
    while True:
        check = check_candidate(problem, options, current, budget)
        verify_time += check.seconds
        history.append(check.history_entry(current))
        if check.verified or check.unprovable or refinements >= options.max_refinements:
            break
        if not (check.violated or check.drift):
            # only a limit fails: the NLP bounds every control piece's Bernstein coefficients,
            # so only IPOPT's tolerance can leave one beyond, and a re-solve would not change it
            break
        if budget.expired():
            budget.cut(f"mesh refinement {refinements + 1} of start {current.guess}")
            break
        refinements += 1
        step = plan_refinement(problem, options, current, check, refinements)
        solved = resolve(problem, options, current, step, budget, refinements)
        if isinstance(solved, str):
            warnings.append(solved)
            break
        current = solved
    return Verified(
        current,
        check.reports,
        check.resim,
        check.verified,
        refinements,
        history,
        warnings,
        verify_time,
    )


# ---------------------------------------------------------------------------- mesh refinement
def refine_around(breaks: FloatArray, times: list[float], window: float, split: int) -> FloatArray:
    """Split every interval of ``breaks`` (N + 1,) that intersects [t - window, t + window]
    for any t in ``times`` into ``split`` equal parts."""
    h = np.diff(breaks)
    hit = np.zeros(h.size, dtype=bool)
    for t in times:
        hit |= (breaks[1:] >= t - window) & (breaks[:-1] <= t + window)
    pieces = [breaks[:1]]
    for k in range(h.size):
        m = split if hit[k] else 1
        pieces.append(breaks[k] + h[k] * np.arange(1, m + 1) / m)
    return np.concatenate(pieces)


def refine_dips(breaks: FloatArray, dips: list[tuple[float, float]]) -> FloatArray:
    """Constraint points where the clearance check found a dip: 9 breaks evenly over every
    window [a, b] widened by its width on both sides, so an event shorter than the mesh
    spacing (a fast pass, a pulse) is seen by the next solve."""
    t0, tf = float(breaks[0]), float(breaks[-1])
    points = [breaks]
    widest = sorted(dips, key=lambda d: d[1] - d[0], reverse=True)[:MAX_DIP_WINDOWS]
    for a, b in widest:
        w = max(b - a, 1e-9 * (tf - t0))
        points.append(np.clip(np.linspace(a - w, b + w, 9), t0, tf))
    merged = np.unique(np.concatenate(points))
    keep = np.concatenate([[True], np.diff(merged) > 1e-9 * (tf - t0)])
    out = merged[keep]
    out[-1] = tf
    return out


def refine_where(old: FloatArray, breaks: FloatArray, local_errors: FloatArray) -> FloatArray:
    """Halve the intervals of ``old`` whose local error is within 10x of the largest; merge
    the new points into ``breaks`` (which may already be refined elsewhere)."""
    worst = float(np.max(local_errors))
    hit = local_errors >= 0.1 * worst
    mids = 0.5 * (old[:-1] + old[1:])[hit]
    merged = np.unique(np.concatenate([breaks, mids]))
    keep = np.concatenate([[True], np.diff(merged) > 1e-9 * (merged[-1] - merged[0])])
    return merged[keep]
