"""The multi-start search as an object with one method per stage.

:class:`MultiStart` holds the problem, the options, the budget and what the search has found
(candidates, failed runs, the attempts the response reports, the homotopy classes seen). Its
stages, in the order :meth:`MultiStart.run` calls them:

1. **screen** (:meth:`MultiStart.screen`): the guesses on a coarse mesh (a fifth of the
   intervals), skipping a detour whose path is in a class already found; only the classes within
   SCREEN_MARGIN of the best coarse objective go on (:func:`screen_classes`).
2. **solve** (:meth:`MultiStart.solve_full`): each kept class on the full mesh, from its coarse
   solution (without screening: the guesses on the full mesh, :meth:`MultiStart.solve_guesses`).
3. **verify and refine** (:meth:`MultiStart.verify`): the candidates from the best objective
   down, until one ends verified (:func:`solvers.direct.search.refine.verify_and_refine`).
4. **choose** (:func:`choose`): the first verified, else the best; :meth:`MultiStart.result`
   turns it into the :class:`~solvers.direct.search.options.PlanResult`.

With ``reuse_solutions="scenario"`` the remembered solutions of the scenario are solved first
(:meth:`MultiStart.solve_remembered`) and the memory is updated at the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.certify.assessment import assess
from solvers.direct.backend import NlpOutcome
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.search.guesses import Guess, homotopy_class, initial_guesses, straight_line
from solvers.direct.search.memory import MEMORY, MemoryKey, Remembered, moved_to, scenario_key
from solvers.direct.search.options import SCREEN_MARGIN, PlanOptions, screening_intervals
from solvers.direct.search.refine import Verified, verify_and_refine
from solvers.direct.search.solve import (
    Candidate,
    Solved,
    TimeFunction,
    solve_on_mesh,
    status_of_failures,
    zero_controls,
)
from solvers.model.problem import Problem
from solvers.obstacles.base import is_screened, screened
from solvers.report import ChosenReport, SearchReport, SolverReport
from solvers.result import PlanResult, Progress

FloatArray = NDArray[np.float64]

#: How many converged candidates (best objective first) may go through verification.
MAX_VERIFIED_CANDIDATES = 3


@dataclass(frozen=True)
class Failure:
    """An IPOPT run that did not converge, with the structure and mesh it ran on."""

    outcome: NlpOutcome
    key: StructureKey
    breaks: FloatArray


@dataclass(frozen=True)
class Screening:
    """The verdict of the screening stage: the coarse candidates that go on to the full mesh
    (one per class, best coarse objective first) and the response's ``screened_out`` entries
    of those that do not (why: "same class" or "objective")."""

    kept: list[Candidate]
    screened_out: list[dict[str, Any]]


def screen_classes(
    coarse: list[Candidate], best: float, covered: set[tuple[int, ...]], margin: float
) -> Screening:
    """Keep the best coarse candidate of every homotopy class not in ``covered`` (classes
    already solved on the full mesh) whose objective is at most (1 + margin) ``best``."""
    kept: dict[tuple[int, ...], Candidate] = {}
    out: list[dict[str, Any]] = []
    for c in sorted(coarse, key=lambda c: c.outcome.objective):
        same = c.homotopy in kept or c.homotopy in covered
        if same or c.outcome.objective > (1 + margin) * best:
            why = "same class" if same else "objective"
            out.append({"guess": c.guess, "coarse_objective": c.outcome.objective, "why": why})
            continue
        kept[c.homotopy] = c
    return Screening(list(kept.values()), out)


def choose(checked: list[Verified]) -> Verified:
    """The plan among the candidates verified (in the order they were, best objective first):
    the first that ended verified, else the first (whose failure assess() reports)."""
    return next((c for c in checked if c.verified), checked[0])


#: The coarse solution's multipliers start the full mesh when its path keeps every clearance at
#: the full mesh's constraint points to within this share of the clearance: its active set is
#: then the full mesh's. Case 1 (5e-9 short): 5 IPOPT iterations instead of 9; case 2, whose
#: spinning obstacle is aliased on the coarse mesh (19 % short), would take 42 instead of 24.
LIFT_SHORTFALL = 1e-2
#: The lifted start is nearly optimal: a monotone barrier from the warm start's mu_init.
LIFTED_OPTIONS: tuple[tuple[str, str | int | float], ...] = (("mu_strategy", "monotone"),)


def coarse_shortfall(problem: Problem, coarse: Candidate, points: FloatArray) -> float:
    """The largest relative clearance shortfall, max_j max_i (1 - d_ij / a_j), of the coarse
    candidate's path at the times ``points`` (0 when clear everywhere or without obstacles)."""
    pos = coarse.trajectory.states(points)[:2]
    worst = 0.0
    for ob in problem.obstacles:
        worst = max(worst, float(np.max(1 - ob.distances(pos, points) / ob.clearance)))
    return worst


def lifted_start(
    problem: Problem, coarse: Candidate, key: StructureKey, breaks: FloatArray
) -> NlpOutcome | None:
    """A primal-dual start on ``breaks`` from a coarse candidate: its interpolants and its
    multipliers lifted onto the full mesh (:meth:`Transcription.lift_multipliers`), or None
    when the scheme has no lift or the coarse path falls short of a clearance at the full
    mesh's points by more than LIFT_SHORTFALL."""
    tr = transcription(key)
    if coarse_shortfall(problem, coarse, tr.point_times(breaks)) > LIFT_SHORTFALL:
        return None
    duals = tr.lift_multipliers(
        transcription(coarse.key), coarse.breaks, breaks, coarse.outcome.lam_x, coarse.outcome.lam_g
    )
    if duals is None:
        return None
    w0 = tr.initial_guess(breaks, coarse.trajectory.states, coarse.trajectory.controls, problem)
    return replace(coarse.outcome, w=w0, lam_x=duals[0], lam_g=duals[1])


def distinct_objectives(values: list[float], rtol: float = 1e-6) -> int:
    """How many of ``values`` differ from each other by more than ``rtol`` relative."""
    distinct: list[float] = []
    for v in sorted(values):
        if not distinct or abs(v - distinct[-1]) > rtol * max(1.0, abs(v)):
            distinct.append(v)
    return len(distinct)


class MultiStart:
    """One multi-start collocation search of ``problem`` (memory only in "scenario" mode).

    Attributes
    ----------
    breaks : the full mesh (nodes + 1,), uniform on [0, T].
    guesses : the initial guesses (:func:`initial_guesses`).
    candidates : converged runs on the full mesh; ``coarse``: on the screening mesh.
    failures : runs that did not converge.
    attempts : one dict per IPOPT run of a start (the response's ``solver.starts``).
    found : the first start that reached each homotopy class.
    skipped : the starts not solved because their class was found (``starts_skipped``).
    """

    def __init__(
        self,
        problem: Problem,
        options: PlanOptions,
        budget: Budget,
        progress: Progress | None = None,
    ) -> None:
        self.problem = problem  # the full mesh's may be screened (:meth:`narrow`)
        self.whole = problem
        self.options = options
        self.budget = budget
        self.progress = progress
        self.t_start = time.perf_counter()
        self.breaks = np.linspace(0.0, problem.horizon, options.nodes + 1)
        self.guesses = initial_guesses(problem, options.max_starts)
        self.screen_intervals = screening_intervals(options)
        self.reuse = options.reuse_solutions == "scenario"
        self.key0 = StructureKey.of(problem, options.nodes, options.scheme)
        self.scenario = scenario_key(problem)
        self.no_margin = np.zeros(len(problem.obstacles))
        self.candidates: list[Candidate] = []
        self.coarse: list[Candidate] = []
        self.failures: list[Failure] = []
        self.attempts: list[dict[str, Any]] = []
        self.found: dict[tuple[int, ...], str] = {}
        self.skipped: list[dict[str, Any]] = []
        self.screened_out: list[dict[str, Any]] = []
        self.destinations: dict[tuple[MemoryKey, str], tuple[int, ...]] = {}

    # ------------------------------------------------------------------------ the driver
    def run(self) -> PlanResult:
        """Screen, solve, verify and refine, choose: the plan."""
        if self.reuse:
            self.solve_remembered(self.breaks, MEMORY.get((self.key0, self.scenario)))
        kept: list[Candidate] = []
        full = self.whole
        if self.screen_intervals:
            kept = self.screen()
            self.narrow(kept)
            self.solve_full(kept)
            if not self.candidates and not self.budget.ran_out:
                # nothing came through the screening: the guesses on the full mesh
                self.use(full)
                self.failures.clear()
                self.found.clear()
                self.skipped.clear()
                self.solve_guesses(self.breaks)
        else:
            self.solve_guesses(self.breaks)
        on_coarse = not self.candidates and bool(self.coarse)
        # out of time before the full mesh: the screening solutions compete
        ordered = sorted(self.coarse if on_coarse else self.candidates, key=_objective)
        if not ordered:
            return self.no_candidate()
        checked = self.verify(ordered)
        if self.problem is not full and not any(c.verified for c in checked):
            # a plan of the screened NLP came near a piece left out: all the pieces, again
            self.use(full)
            self.candidates.clear()
            self.solve_full(kept)
            if self.candidates:
                checked = self.verify(sorted(self.candidates, key=_objective))
        chosen = choose(checked)
        if self.reuse:
            self.remember(chosen)
        return self.result(chosen, checked, on_coarse)

    def narrow(self, kept: list[Candidate]) -> None:
        """The full mesh's problem: each obstacle as its NLP needs it near the screened
        candidates' coarse paths (a zone's far pieces left out, :meth:`Obstacle.screened`);
        the certificate still measures everything. Not in "scenario" mode (the memory holds
        solutions of the whole NLP)."""
        if self.reuse or not kept:
            return
        t = np.linspace(0.0, self.problem.horizon, 401)
        paths = [np.asarray(c.trajectory.states(t))[:2] for c in kept]
        obstacles = screened(self.problem.obstacles, paths)
        if is_screened(obstacles, self.problem.obstacles):
            self.use(replace(self.problem, obstacles=obstacles))

    def use(self, problem: Problem) -> None:
        """Plan ``problem`` from here on (the screened one, or the whole one again)."""
        self.problem = problem
        self.key0 = StructureKey.of(problem, self.options.nodes, self.options.scheme)

    # ------------------------------------------------------------------------ the stages
    def mesh(self, intervals: int) -> FloatArray:
        """The uniform mesh (intervals + 1,) on [0, T]."""
        return np.linspace(0.0, self.problem.horizon, intervals + 1)

    def memory_key(self, breaks: FloatArray) -> MemoryKey:
        return (replace(self.key0, intervals=int(breaks.size - 1)), self.scenario)

    def screen(self) -> list[Candidate]:
        """Stage 1: the guesses (and remembered solutions) on the coarse mesh; the coarse
        candidates whose classes go on to the full mesh (:func:`screen_classes`)."""
        coarse_mesh = self.mesh(self.screen_intervals)
        if self.reuse:
            self.solve_remembered(coarse_mesh, MEMORY.get(self.memory_key(coarse_mesh)))
        self.solve_guesses(coarse_mesh)
        if not self.coarse:
            return []
        best = min(c.outcome.objective for c in self.coarse + self.candidates)
        covered = {c.homotopy for c in self.candidates}  # remembered, on the full mesh
        verdict = screen_classes(self.coarse, best, covered, SCREEN_MARGIN)
        self.screened_out.extend(verdict.screened_out)
        return verdict.kept

    def solve_full(self, kept: list[Candidate]) -> None:
        """Stage 2: each screened candidate on the full mesh, from its coarse solution: primal
        and dual (:func:`lifted_start`) where the coarse path already keeps its clearances at
        the full mesh's points to within LIFT_SHORTFALL, else primal only."""
        for c in kept:
            warm = lifted_start(self.problem, c, self.key0, self.breaks)
            solved = solve_on_mesh(
                self.problem,
                self.options.scheme,
                self.breaks,
                c.trajectory.states,
                c.trajectory.controls,
                self.no_margin,
                self.budget,
                f"start {c.guess} on the full mesh ({self.options.nodes} intervals)",
                warm,
                ipopt_options=LIFTED_OPTIONS if warm is not None else (),
            )
            if solved is None:
                break
            came_from = {
                "from": f"coarse solution ({self.screen_intervals} intervals)"
                + (", with its multipliers" if warm is not None else "")
            }
            self.record(c.guess, self.breaks, solved, self.no_margin, came_from)

    def solve_guesses(self, breaks: FloatArray) -> None:
        """Each initial guess on the mesh ``breaks``, but not a detour whose class is found
        already (where it went last time on this mesh in "scenario" mode, else the side its
        own path takes): as a rule it would converge to that solution again."""
        for guess in self.guesses:
            same = self.same_class_as(guess, breaks)
            if same is not None:
                self.skipped.append({"guess": guess.label, "same_class_as": same})
                continue
            solved = solve_on_mesh(
                self.problem,
                self.options.scheme,
                breaks,
                _states_of(guess, self.problem),
                zero_controls,
                self.no_margin,
                self.budget,
                f"start {guess.label} ({breaks.size - 1} intervals)",
            )
            if solved is None:
                break
            cls = self.record(guess.label, breaks, solved, self.no_margin)
            if cls is not None:
                self.destinations[(self.memory_key(breaks), guess.label)] = cls
            self.report_progress()

    def same_class_as(self, guess: Guess, breaks: FloatArray) -> str | None:
        """The start that found the class ``guess`` would reach, if it was found (never
        for the straight line, unless in "scenario" mode)."""
        if not self.found or not (guess.offsets or self.reuse):
            return None
        target = MEMORY.destination(self.memory_key(breaks), guess.label) if self.reuse else None
        if target is None:
            target = homotopy_class(self.problem, lambda t: guess.path(self.problem, t))
        return self.found.get(target)

    def solve_remembered(self, breaks: FloatArray, items: list[Remembered]) -> None:
        """The remembered solutions of classes not found yet, warm, on ``breaks``, with
        their clearance margins."""
        for item in items:
            if item.homotopy in self.found:
                continue
            label = "remembered:" + ",".join(str(c) for c in item.homotopy)
            same = item.start == self.problem.start and item.goal == self.problem.goal
            solved = solve_on_mesh(
                self.problem,
                self.options.scheme,
                breaks,
                zero_controls,
                zero_controls,
                item.margins,
                self.budget,
                f"start {label}",
                moved_to(self.problem, item, self.memory_key(breaks)[0], breaks),
                same,
            )
            if solved is None:
                break
            margins = {"clearance_margins": item.margins.tolist()}
            self.record(label, breaks, solved, item.margins, margins)

    def record(
        self,
        label: str,
        breaks: FloatArray,
        solved: Solved,
        margins: FloatArray,
        extra: dict[str, Any] | None = None,
    ) -> tuple[int, ...] | None:
        """Report one IPOPT run as an attempt; a converged one becomes a candidate (on the
        full or the coarse mesh) and its homotopy class is recorded and returned (None when
        it did not converge)."""
        key, outcome, traj = solved
        attempt: dict[str, Any] = {
            "guess": label,
            "intervals": int(breaks.size - 1),
            **(extra or {}),
            "status": outcome.return_status,
            "objective": outcome.objective,
            "iterations": outcome.iterations,
            "wall_time": outcome.wall_time,
        }
        self.attempts.append(attempt)
        if not outcome.converged:
            self.failures.append(Failure(outcome, key, breaks))
            return None
        cls = homotopy_class(self.problem, traj.states)
        into = self.candidates if key.intervals == self.options.nodes else self.coarse
        into.append(Candidate(label, outcome, key, breaks, traj, margins, homotopy=cls))
        self.found.setdefault(cls, label)
        attempt["homotopy_class"] = list(cls)
        return cls

    def report_progress(self) -> None:
        if self.progress is not None:
            self.progress(
                {
                    "phase": "collocation: multi-start",
                    "starts_done": len(self.attempts) + len(self.skipped),
                    "starts": len(self.guesses),
                    "ipopt_iterations": sum(a["iterations"] for a in self.attempts),
                }
            )

    def verify(self, ordered: list[Candidate]) -> list[Verified]:
        """Stage 3: verify (and refine) the candidates from the best objective down, until one
        ends verified; at most MAX_VERIFIED_CANDIDATES, and the first one always."""
        checked: list[Verified] = []
        for candidate in ordered[:MAX_VERIFIED_CANDIDATES]:
            if checked and self.budget.expired():
                self.budget.cut(f"verification of start {candidate.guess}")
                break
            if self.progress is not None:
                self.progress(
                    {"phase": "collocation: verify and refine", "candidate": candidate.guess}
                )
            checked.append(verify_and_refine(self.problem, self.options, candidate, self.budget))
            if checked[-1].verified:
                break
        return checked

    # ------------------------------------------------------------------------ the outcome
    def summary(self) -> SearchReport:
        """The search's report as far as it goes."""
        distinct = max(
            distinct_objectives([c.outcome.objective for c in self.candidates]),
            distinct_objectives([c.outcome.objective for c in self.coarse]),
        )
        return SearchReport(
            scheme=self.options.scheme,
            starts_tried=len(self.attempts),
            starts_skipped=self.skipped,
            starts_converged=len(self.candidates) + len(self.coarse),
            starts=self.attempts,
            distinct_local_optima=distinct,
            screening_intervals=self.screen_intervals,
            screened_out=self.screened_out,
        )

    def result(self, chosen: Verified, checked: list[Verified], on_coarse: bool) -> PlanResult:
        """The plan of the chosen candidate, assessed (its verification reused)."""
        problem, options, budget = self.problem, self.options, self.budget
        current = chosen.candidate
        warnings = list(chosen.warnings)
        if chosen is not checked[0]:
            warnings.append(
                f"the best start ({checked[0].candidate.guess}) failed verification; the plan "
                f"is the next best that passed ({current.guess})"
            )
        search = self.summary()
        search.candidates_verified = len(checked)
        report = SolverReport(search=search, chosen=chosen_report(problem, chosen))
        if budget.ran_out and not on_coarse:
            cuts = "; ".join(c["stage"] for c in budget.cuts)
            warnings.append(
                "the time ran out before every start was tried or refined: " + cuts
                if budget.cuts
                else "the time ran out"
            )
        result = assess(
            problem, options, "optimal", "", current.trajectory, current.breaks, report,
            warnings, self.t_start, current.outcome, (chosen.reports, chosen.resim),
            current.key, budget, verify_time=sum(c.verify_time for c in checked),
        )  # fmt: skip
        if problem is not self.whole:
            result.planned = problem.obstacles
        if on_coarse:
            verdict = "verified" if result.status == "optimal" else "not verified"
            result.status = "time_limit"
            result.message = (
                f"the time ran out before the {options.nodes}-interval mesh was solved; shown is "
                f"the best solution on the {self.screen_intervals}-interval screening mesh "
                f"({verdict}): " + result.message
            )
        return result

    def no_candidate(self) -> PlanResult:
        """No start converged: the least-infeasible iterate (from the full mesh when there is
        one there), clearly not optimal; no start ran at all (out of time): the straight
        line."""
        problem, options, budget = self.problem, self.options, self.budget
        report, warnings = SolverReport(search=self.summary()), list[str]()
        if not self.failures:
            traj = straight_line(problem)
            return assess(
                problem,
                options,
                "time_limit",
                "no plan could be produced within max_wall_time "
                f"({options.max_wall_time:g} s): no IPOPT run could start in time; shown is "
                "the straight-line initial guess (not a solution)",
                traj,
                traj.states.breaks,
                report,
                warnings,
                self.t_start,
                budget=budget,
            )
        outcomes = [f.outcome for f in self.failures]
        status = "time_limit" if budget.ran_out else status_of_failures(outcomes)
        fine = [f for f in self.failures if f.key.intervals == options.nodes]
        best = min(fine or self.failures, key=lambda f: f.outcome.constraint_violation)
        o = best.outcome
        traj = transcription(best.key).trajectory(o.w, best.breaks, self.problem)
        return assess(
            problem, options, status,
            f"no start converged (IPOPT: {o.return_status}); the iterate shown violates "
            f"constraints by up to {o.constraint_violation:.3g}",
            traj, best.breaks, report, warnings, self.t_start, o, None, best.key, budget,
        )  # fmt: skip

    def remember(self, chosen: Verified) -> None:
        """Keep every converged start of this plan (on the full or the screening mesh) in the
        memory; the chosen one as it ended, with its margins, when it ended verified on the
        full mesh; and where each guess went."""
        problem = self.problem
        for c in sorted(self.candidates, key=_objective) + self.coarse:
            item = Remembered(c.homotopy, c.outcome, c.margins, problem.start, problem.goal)
            MEMORY.put((c.key, self.scenario), item)
        final = chosen.candidate
        on_full = any(c.guess == final.guess for c in self.candidates)
        if chosen.verified and final.key == self.key0 and on_full:
            item = Remembered(
                final.homotopy, final.outcome, final.margins, problem.start, problem.goal
            )
            MEMORY.put((self.key0, self.scenario), item)
        for (mkey, label), cls in self.destinations.items():
            MEMORY.put_destination(mkey, label, cls)


def chosen_report(problem: Problem, chosen: Verified) -> ChosenReport:
    """The report of the chosen candidate: refinements, margins, start, swept."""
    current = chosen.candidate
    return ChosenReport(
        chosen.refinements,
        chosen.history,
        margins_by_name(problem, current.margins),
        current.guess,
        swept_names(problem, current.swept),
    )


def margins_by_name(problem: Problem, margins: FloatArray) -> dict[str, float]:
    """Clearance margins (m, one per obstacle) by obstacle name."""
    names = [ob.name for ob in problem.obstacles]
    return {n: float(m) for n, m in zip(names, margins, strict=True)}


def swept_names(problem: Problem, swept: tuple[bool, ...]) -> list[str]:
    """The names of the obstacles constrained by their swept disks."""
    return [ob.name for ob, on in zip(problem.obstacles, swept, strict=False) if on]


def _objective(c: Candidate) -> float:
    return c.outcome.objective


def _states_of(guess: Guess, problem: Problem) -> TimeFunction:
    """The guess's states (6, n) at times (n,), as a callable of the times."""

    def states(t: FloatArray) -> FloatArray:
        return guess.states(problem, t)

    return states
