"""The stages of the collocation search, each on its own (solvers.direct.search)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from schemas.plan import PlanRequest
from service.inputs.problems import build_problem
from solvers.budget import Budget
from solvers.certify.resimulation import ClearanceReport, ResimulationReport
from solvers.direct.backend import NlpOutcome
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.planner import plan_collocation
from solvers.direct.search import stages
from solvers.direct.search.guesses import homotopy_class, straight_line
from solvers.direct.search.options import SCREEN_MARGIN, PlanOptions
from solvers.direct.search.refine import (
    BACKOFF_ONLY,
    MAX_DIP_WINDOWS,
    Check,
    Verified,
    plan_refinement,
)
from solvers.direct.search.solve import Candidate
from solvers.direct.search.stages import MultiStart, choose, coarse_shortfall, screen_classes
from solvers.model.problem import Problem
from solvers.result import PlanResult
from tests.problems import case1, example, obstacle


def rock(offset: float, clearance: float = 1.0) -> Problem:
    """A static rock at (5, offset) between start (0, 0) and goal (10, 0), at rest at both
    ends: the path passes below it (deflected by about clearance - offset) or above it
    (clearance + offset)."""
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 0, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(obstacle("rock", "5", str(offset), clearance),),
    )


def fake_candidate(label: str, objective: float, cls: tuple[int, ...]) -> Candidate:
    """A candidate with only what the screening and the chooser read (objective, class)."""
    problem = case1()
    outcome = NlpOutcome(
        np.zeros(1), np.zeros(1), np.zeros(1), objective, "Solve_Succeeded", 1, 0.0, 0.0
    )
    traj = straight_line(problem)
    key = StructureKey.of(problem, 100, "hermite-simpson")
    return Candidate(label, outcome, key, traj.states.breaks, traj, np.zeros(1), homotopy=cls)


# ---------------------------------------------------------------------------- screen
def test_screen_classes_keeps_the_best_of_each_class_within_the_margin() -> None:
    best = 100.0
    coarse = [
        fake_candidate("b", 120.0, (1,)),
        fake_candidate("a2", 110.0, (0,)),  # a worse start of class (0,)
        fake_candidate("a1", 100.0, (0,)),
        fake_candidate("c", (1 + SCREEN_MARGIN) * best, (2,)),  # on the margin: kept
        fake_candidate("d", (1 + SCREEN_MARGIN) * best * (1 + 1e-9), (3,)),  # just beyond
        fake_candidate("e", 101.0, (4,)),  # its class is solved on the full mesh already
    ]
    verdict = screen_classes(coarse, best, {(4,)}, SCREEN_MARGIN)
    assert [c.guess for c in verdict.kept] == ["a1", "b", "c"]
    why = {o["guess"]: o["why"] for o in verdict.screened_out}
    assert why == {"a2": "same class", "e": "same class", "d": "objective"}


@pytest.mark.parametrize(
    ("offset", "classes_kept"),
    [(0.05, 2), (1.5, 1)],  # near-symmetric: both sides within the margin; lopsided: one
)
def test_screening_keeps_exactly_the_classes_within_the_margin(
    offset: float, classes_kept: int
) -> None:
    problem = rock(offset, clearance=3.0)
    search = MultiStart(problem, PlanOptions(nodes=50), Budget(30.0))
    kept = search.screen()
    assert search.screen_intervals == 10
    assert all(c.breaks.size == 11 for c in search.coarse)
    best = min(c.outcome.objective for c in search.coarse)
    within = {c.homotopy for c in search.coarse if c.outcome.objective <= 1.25 * best}
    assert {c.homotopy for c in kept} == within and len(kept) == len(within) == classes_kept
    if classes_kept == 2:  # the two sides, one whole turn apart
        assert abs(kept[0].homotopy[0] - kept[1].homotopy[0]) == 1
    else:  # below (1.5 m deflection) is kept; above (4.5 m) costs more than twice as much
        below = homotopy_class(problem, lambda t: np.vstack([t, -3 * np.sin(np.pi * t / 10)]))
        assert kept[0].homotopy == below
        (out,) = [o for o in search.screened_out if o["why"] == "objective"]
        assert out["coarse_objective"] > 2 * best


# ---------------------------------------------------------------------------- solve
def test_a_detour_in_a_class_already_found_is_skipped() -> None:
    problem = rock(0.3)
    search = MultiStart(problem, PlanOptions(nodes=20, screening=False), Budget(30.0))
    assert all(search.same_class_as(g, search.breaks) is None for g in search.guesses)
    search.solve_guesses(search.breaks)
    straight = next(c for c in search.candidates if c.guess == "straight")
    (skip,) = search.skipped
    assert skip["same_class_as"] == "straight"
    guess = next(g for g in search.guesses if g.label == skip["guess"])
    # the skipped detour's own path passes the rock on the side the straight start ended on
    assert homotopy_class(problem, lambda t: guess.path(problem, t)) == straight.homotopy
    tried = [a["guess"] for a in search.attempts]
    assert skip["guess"] not in tried and len(tried) == len(search.guesses) - 1
    # the other detour was solved and reached the other class
    assert {c.homotopy for c in search.candidates} == {
        straight.homotopy,
        search.candidates[1].homotopy,
    }
    assert search.candidates[1].homotopy != straight.homotopy


# ---------------------------------------------------------------------------- verify, choose
def verified(label: str, objective: float, ok: bool) -> Verified:
    resim = ResimulationReport(0.0, 0.0, 0.0, 0.0, "test", np.zeros(0))
    return Verified(fake_candidate(label, objective, (0,)), [], resim, ok, 0, [], [], 0.0)


def test_the_chooser_takes_the_lowest_objective_that_verified() -> None:
    checked = [verified("best", 1.0, False), verified("next", 2.0, True), verified("x", 3.0, True)]
    assert choose(checked).candidate.guess == "next"
    assert choose([verified("a", 1.0, False), verified("b", 2.0, False)]).candidate.guess == "a"


def test_verification_stops_at_the_first_verified_candidate() -> None:
    search = MultiStart(rock(0.3), PlanOptions(nodes=20, screening=False), Budget(30.0))
    search.solve_guesses(search.breaks)
    ordered = sorted(search.candidates, key=lambda c: c.outcome.objective)
    assert len(ordered) == 2
    checked = search.verify(ordered)
    assert len(checked) == 1 and checked[0].verified
    assert choose(checked).candidate.guess == ordered[0].guess


def report(shortfall: float, dips: int = 1, at: float = 5.0) -> ClearanceReport:
    required = 1.0
    windows = tuple((at + 0.01 * k, at + 0.01 * k + 0.001) for k in range(dips))
    d = required - shortfall
    return ClearanceReport("rock", required, d, at, d, shortfall <= 0, 10, True, windows)


def check_of(*reports: ClearanceReport) -> Check:
    resim = ResimulationReport(0.0, 0.0, 0.0, 0.0, "test", np.zeros(0))
    return Check(list(reports), resim, [], False, 0.0)


def test_refinement_backs_off_small_dips_and_refines_around_large_ones() -> None:
    problem = rock(0.3)
    start = replace(fake_candidate("s", 1.0, (0,)), margins=np.zeros(1))
    options = PlanOptions(nodes=100)
    # a dip of half BACKOFF_ONLY: the same mesh (the same array), margin 1.2 x the shortfall
    small = plan_refinement(problem, options, start, check_of(report(0.5 * BACKOFF_ONLY)), 1)
    assert small.breaks is start.breaks
    assert small.margins[0] == pytest.approx(1.2 * 0.5 * BACKOFF_ONLY)
    # a dip of 5 %: intervals near t = 5 s split, no back-off in the first round, in the second
    deep = plan_refinement(problem, options, start, check_of(report(0.05)), 1)
    h = np.diff(deep.breaks)
    assert (
        deep.breaks.size > start.breaks.size and np.min(h[np.abs(deep.breaks[1:] - 5) < 0.2]) < 0.05
    )
    assert np.all(h[np.abs(deep.breaks[1:] - 5) > 1] == pytest.approx(0.1))
    assert deep.margins[0] == 0.0 and deep.swept == (False,)
    second = plan_refinement(problem, options, start, check_of(report(0.05)), 2)
    assert second.margins[0] == pytest.approx(0.06)
    # violated in more windows than the constraint points can serve: swept keep-outs
    fast = plan_refinement(problem, options, start, check_of(report(0.05, MAX_DIP_WINDOWS + 1)), 1)
    assert fast.swept == (True,) and fast.breaks is start.breaks


# ---------------------------------------------------------------------------- budget
class ManualClock:
    """A clock that moves only when told."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_out_of_time_between_screening_and_the_full_mesh_gives_the_best_coarse_plan() -> None:
    clock = ManualClock()
    budget = Budget(30.0, clock=clock)
    options = PlanOptions(nodes=60)
    search = MultiStart(case1(), options, budget)
    kept = search.screen()
    assert kept and not budget.ran_out
    clock.now = 31.0  # the time runs out between the stages
    search.solve_full(kept)
    assert not search.candidates
    assert budget.cuts[0]["stage"] == f"start {kept[0].guess} on the full mesh (60 intervals)"
    # run() would now go on to verify and choose; here from the state the stages left
    ordered = sorted(search.coarse, key=lambda c: c.outcome.objective)
    checked = search.verify(ordered)
    result = search.result(choose(checked), checked, on_coarse=True)
    assert result.status == "time_limit"
    assert "12-interval screening mesh" in result.message
    assert result.solver["intervals"] == 12
    assert result.nlp is not None and result.nlp.objective == ordered[0].outcome.objective
    assert result.nlp.objective == min(a["objective"] for a in result.solver["starts"])


def test_out_of_time_after_screening_the_whole_run_is_time_limit() -> None:
    """The same through run(): the clock jumps once the screening's last start reports."""
    clock = ManualClock()
    budget = Budget(30.0, clock=clock)
    reports: list[dict[str, object]] = []

    def progress(report: dict[str, object]) -> None:
        reports.append(report)
        if len(reports) == 2:  # straight and ob1:right on the coarse mesh
            clock.now = 31.0

    result = MultiStart(case1(), PlanOptions(nodes=60), budget, progress).run()
    assert result.status == "time_limit"
    assert all(a["intervals"] == 12 for a in result.solver["starts"])
    assert result.solver["starts_tried"] == 2
    assert any("full mesh" in c["stage"] for c in result.solver["budget"]["cut"])


# ---------------------------------------------------------------------------- the dual start
def test_lifting_multipliers_onto_the_same_mesh_changes_nothing() -> None:
    """With h / h_coarse = 1 and identical times the lift is the identity on every multiplier
    (the interior state bounds are infinite, so theirs are zero already)."""
    plan = plan_collocation(case1(), PlanOptions(nodes=20, screening=False, reuse_solutions=False))
    assert plan.nlp is not None and plan.structure is not None
    tr = transcription(plan.structure)
    breaks = plan.trajectory.states.breaks  # the last mesh (refined where the path dipped)
    lifted = tr.lift_multipliers(tr, breaks, breaks, plan.nlp.lam_x, plan.nlp.lam_g)
    assert lifted is not None
    np.testing.assert_allclose(lifted[1], plan.nlp.lam_g, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lifted[0], plan.nlp.lam_x, rtol=1e-12, atol=1e-9)


def _full_mesh_runs(plan: PlanResult) -> list[dict[str, object]]:
    return [a for a in plan.solver["starts"] if a["intervals"] == 100]


def test_the_full_mesh_starts_from_the_coarse_multipliers_where_the_coarse_path_is_clear(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Case 1: the same plan as from the coarse states alone, in fewer IPOPT iterations."""
    opts = PlanOptions(nodes=100, reuse_solutions=False)
    lifted = plan_collocation(case1(), opts)
    monkeypatch.setattr(stages, "LIFT_SHORTFALL", -1.0)  # never lift
    primal = plan_collocation(case1(), opts)
    assert lifted.status == primal.status == "optimal"
    assert lifted.energy.objective == pytest.approx(primal.energy.objective, rel=1e-9)
    (a,), (b,) = _full_mesh_runs(lifted), _full_mesh_runs(primal)
    assert str(a["from"]).endswith("with its multipliers")
    assert not str(b["from"]).endswith("with its multipliers")
    assert int(str(a["iterations"])) < int(str(b["iterations"]))


def test_a_coarse_path_short_of_a_clearance_at_the_full_mesh_points_is_not_lifted() -> None:
    """Case 2's spinning obstacle is aliased on the coarse mesh: its coarse paths cut into the
    keep-out at the full mesh's points by far more than LIFT_SHORTFALL."""
    problem = build_problem(PlanRequest.model_validate(example("case2")))
    plan = plan_collocation(problem, PlanOptions(nodes=100, reuse_solutions=False))
    runs = _full_mesh_runs(plan)
    assert runs and not any(str(a["from"]).endswith("with its multipliers") for a in runs)


def test_coarse_shortfall_is_the_largest_relative_cut_into_a_keep_out() -> None:
    """A straight path along y = 0 past a rock at (5, 0.5) of clearance 1: d = 0.5 at t = 5."""
    problem = rock(0.5)
    c = Candidate(
        "straight",
        fake_candidate("x", 1.0, (0,)).outcome,
        StructureKey.of(problem, 20, "hermite-simpson"),
        np.linspace(0, 10, 21),
        straight_line(problem),
        np.zeros(1),
    )
    assert coarse_shortfall(problem, c, np.array([0.0, 5.0, 10.0])) == pytest.approx(0.5)
    assert coarse_shortfall(problem, c, np.array([0.0, 10.0])) == 0.0
