"""The verifier's re-simulation against an independent integrator, homotopy classes, and the
back-off that closes a small clearance dip on the same mesh."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from solvers.certify.resimulation import resimulate
from solvers.direct.planner import MEMORY, REPEATS, PlanOptions, homotopy_class, plan_collocation
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import Problem
from solvers.model.vehicle import dynamics
from solvers.obstacles.circle import CIRCLE_SHAPE
from tests.problems import case1, obstacle


@pytest.fixture(scope="module")
def case1_plan():  # type: ignore[no-untyped-def]
    return plan_collocation(case1(), PlanOptions(nodes=60))


def _dop853_gap(problem: Problem, states: PiecewisePolynomial, controls: PiecewisePolynomial):  # type: ignore[no-untyped-def]
    """scipy's DOP853 over the whole horizon (stopping at every mesh time), compared with the
    plan at 20 points per interval: max position gap and the final state."""
    f = dynamics(problem.vehicle)
    breaks = controls.breaks
    x = problem.start_array.copy()
    worst = 0.0
    for k in range(breaks.size - 1):
        t0, t1 = float(breaks[k]), float(breaks[k + 1])
        t_eval = np.linspace(t0, t1, 21)

        def rhs(t: float, y: np.ndarray) -> np.ndarray:
            return np.asarray(f(y, controls(np.array([t]))[:, 0], t)).ravel()

        sol = solve_ivp(rhs, (t0, t1), x, method="DOP853", t_eval=t_eval, rtol=1e-11, atol=1e-11)
        assert sol.success
        gap = sol.y[:2] - states(t_eval)[:2]
        worst = max(worst, float(np.max(np.hypot(*gap))))
        x = sol.y[:, -1]
    return worst, x


def test_resimulation_agrees_with_dop853(case1_plan) -> None:  # type: ignore[no-untyped-def]
    problem = case1()
    tr = case1_plan.trajectory
    rep = resimulate(problem, tr.states, tr.controls, samples=1200)
    ref_gap, ref_final = _dop853_gap(problem, tr.states, tr.controls)
    assert rep.max_position_gap == pytest.approx(ref_gap, rel=1e-2, abs=1e-8)
    assert rep.final_state_error == pytest.approx(
        float(np.max(np.abs(ref_final - problem.goal_array))), rel=1e-2, abs=1e-8
    )


def test_resimulation_sees_wrong_controls(case1_plan) -> None:  # type: ignore[no-untyped-def]
    """Controls 2 % too strong drift the vehicle: both integrators see the same large gap."""
    problem = case1()
    tr = case1_plan.trajectory
    strong = PiecewisePolynomial(tr.controls.breaks, 1.02 * tr.controls.coeffs)
    rep = resimulate(problem, tr.states, strong, samples=1200)
    ref_gap, _ = _dop853_gap(problem, tr.states, strong)
    assert rep.max_position_gap > 1e-2
    assert rep.max_position_gap == pytest.approx(ref_gap, rel=1e-3)


def test_resimulation_local_errors_flag_the_bad_interval(case1_plan) -> None:  # type: ignore[no-untyped-def]
    problem = case1()
    tr = case1_plan.trajectory
    coeffs = tr.controls.coeffs.copy()
    coeffs[30] *= 1.5  # one interval with wrong controls
    rep = resimulate(
        problem, tr.states, PiecewisePolynomial(tr.controls.breaks, coeffs), local_errors=True
    )
    local = rep.local_position_errors
    assert int(np.argmax(local)) == 30
    assert local[30] > 100 * np.median(local)


def test_resimulation_of_nonfinite_controls_is_nan(case1_plan) -> None:  # type: ignore[no-untyped-def]
    tr = case1_plan.trajectory
    coeffs = tr.controls.coeffs.copy()
    coeffs[5, 0, 0] = np.nan
    rep = resimulate(case1(), tr.states, PiecewisePolynomial(tr.controls.breaks, coeffs))
    assert math.isnan(rep.max_position_gap)


def _split_pieces(pp: PiecewisePolynomial, parts: int) -> PiecewisePolynomial:
    """The same piecewise polynomial on a mesh with every interval cut in ``parts`` equal
    pieces (each piece's coefficients re-expanded in its own local coordinate)."""
    n, dim, order = pp.coeffs.shape
    inner = pp.breaks[:-1, None] + np.diff(pp.breaks)[:, None] * np.arange(parts) / parts
    breaks = np.concatenate([inner.ravel(), pp.breaks[-1:]])
    coeffs = np.zeros((n * parts, dim, order))
    w = 1.0 / parts
    for q in range(parts):
        a = q * w
        # s = a + w sigma: sum_j c_j (a + w sigma)^j, expanded by the binomial theorem
        for j in range(order):
            for i in range(j + 1):
                coeffs[q::parts, :, i] += pp.coeffs[:, :, j] * math.comb(j, i) * a ** (j - i) * w**i
    return PiecewisePolynomial(breaks, coeffs)


@pytest.mark.parametrize("factor", [1.0, 1.02])
def test_one_call_resimulation_agrees_with_per_interval(case1_plan, factor: float) -> None:  # type: ignore[no-untyped-def]
    """The same plan on its own 60 intervals (integrated interval by interval) and cut into
    240 pieces (one CVODES call over the mesh): the same trajectory, so the same gaps, and
    both agree with DOP853; with controls 2 % too strong as well."""
    from solvers.certify.resimulation import ONE_CALL_INTERVALS

    problem = case1()
    tr = case1_plan.trajectory
    controls = PiecewisePolynomial(tr.controls.breaks, factor * tr.controls.coeffs)
    fine_states, fine_controls = _split_pieces(tr.states, 4), _split_pieces(controls, 4)
    assert fine_controls.breaks.size - 1 >= ONE_CALL_INTERVALS > controls.breaks.size - 1
    t = np.linspace(0.0, problem.horizon, 1001)
    np.testing.assert_allclose(fine_controls(t), controls(t), rtol=1e-12, atol=1e-9)
    coarse = resimulate(problem, tr.states, controls, samples=960)
    fine = resimulate(problem, fine_states, fine_controls, samples=960)
    assert "one call" in fine.integrator and "per mesh interval" in coarse.integrator
    ref_gap, ref_final = _dop853_gap(problem, tr.states, controls)
    for rep in (coarse, fine):
        assert rep.max_position_gap == pytest.approx(ref_gap, rel=1e-3, abs=1e-8)
        assert rep.final_state_error == pytest.approx(
            float(np.max(np.abs(ref_final - problem.goal_array))), rel=1e-3, abs=1e-8
        )
    assert fine.max_position_gap == pytest.approx(coarse.max_position_gap, rel=1e-3, abs=1e-8)
    assert fine.max_velocity_gap == pytest.approx(coarse.max_velocity_gap, rel=1e-3, abs=1e-8)


def test_homotopy_class_sides() -> None:
    """A static obstacle at (5, 0) between start (0, 0) and goal (10, 0): paths above and below
    it differ by one whole turn, and a path that circles it once more differs by one again."""
    problem = Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 0, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(obstacle("rock", "5", "0.3", 1.0),),
    )

    def arc(sign: float):  # type: ignore[no-untyped-def]
        def path(t: np.ndarray) -> np.ndarray:
            s = t / 10.0
            return np.vstack([10 * s, sign * 3 * np.sin(np.pi * s)])

        return path

    above, below = homotopy_class(problem, arc(1.0)), homotopy_class(problem, arc(-1.0))
    assert abs(above[0] - below[0]) == 1

    def circling(t: np.ndarray) -> np.ndarray:
        # below the rock, then once around it counter-clockwise (radius 2), then on to the goal
        s = t / 10.0
        base = arc(-1.0)(t)
        ang = 2 * np.pi * np.clip((s - 0.3) / 0.4, 0, 1)
        ring = np.vstack([5 + 2 * np.sin(ang), 0.3 - 2 * np.cos(ang)])
        inside = (s > 0.3) & (s < 0.7)
        return np.where(inside, ring, base)

    looped = homotopy_class(problem, circling)
    assert abs(looped[0] - below[0]) == 1 and looped != above
    # the planner's own solutions: straight (rock 0.3 m above the line: it passes below) and
    # the detours; every converged start records its class
    res = plan_collocation(problem, PlanOptions(nodes=40))
    assert res.status == "optimal", res.message
    classes = {tuple(a["homotopy_class"]) for a in res.solver["starts"] if "homotopy_class" in a}
    assert classes <= {above, below}
    chosen = homotopy_class(problem, res.trajectory.states)
    assert chosen == below  # below the rock is shorter: it sits 0.3 m above the line


def test_same_class_detour_is_skipped() -> None:
    """Case 1: the straight start already ends on ob1's left, so the left detour is skipped and
    the right one tried; the plan is the same as with every start solved."""
    res = plan_collocation(case1(), PlanOptions(nodes=60, screening=False))
    assert res.status == "optimal", res.message
    tried = [a["guess"] for a in res.solver["starts"]]
    skipped = res.solver["starts_skipped"]
    assert tried == ["straight", "ob1:right"]
    assert skipped == [{"guess": "ob1:left", "same_class_as": "straight"}]
    classes = [tuple(a["homotopy_class"]) for a in res.solver["starts"]]
    assert classes[0] != classes[1]


def test_small_dip_backed_off_on_the_same_mesh(case1_plan) -> None:  # type: ignore[no-untyped-def]
    """The first solution dips below the clearance between constraint points by well under
    1 %: one warm-started re-solve on the same mesh with the constraint backed off closes it."""
    hist = case1_plan.solver["refinement_history"]
    assert hist[0]["worst_shortfall"] > 0
    assert hist[0]["worst_shortfall"] < 1e-2 * 4.0
    assert hist[-1]["worst_shortfall"] == 0.0
    assert {h["intervals"] for h in hist} == {60}
    margin = case1_plan.solver["clearance_margins"]["ob1"]
    assert margin == pytest.approx(1.2 * hist[0]["worst_shortfall"], rel=1e-6)
    (rep,) = case1_plan.clearance
    assert rep.satisfied and rep.lower_bound >= 4.0 * (1 - 1e-6)


def test_remembered_solutions_warm_start_the_next_plan() -> None:
    """With reuse, a second plan of the same structure starts from the first one's solutions
    (one per homotopy class, warm): few iterations, and the same plan as a fresh solve."""
    MEMORY.clear()
    opts = PlanOptions(nodes=60, reuse_solutions="scenario")
    first = plan_collocation(case1(), opts)
    assert first.status == "optimal", first.message
    again = plan_collocation(case1(), opts)
    assert again.status == "optimal", again.message
    (side,) = homotopy_class(case1(), first.trajectory.states)  # ob1's side of the plan
    fine = [a for a in again.solver["starts"] if a["intervals"] == 60]
    assert [a["guess"] for a in fine] == [f"remembered:{side}"]
    first_fine = [a for a in first.solver["starts"] if a["intervals"] == 60]
    assert fine[0]["iterations"] < min(a["iterations"] for a in first_fine)
    # the other side is still explored, from its remembered coarse solution, and screened out
    coarse = [a for a in again.solver["starts"] if a["intervals"] == 12]
    other = [a["guess"] for a in coarse]
    assert other in (["remembered:-1"], ["remembered:0"], ["remembered:1"])
    assert other != [f"remembered:{side}"] and coarse[0]["iterations"] <= 8
    assert [o["guess"] for o in again.solver["screened_out"]] == other
    # every guess is skipped: each went last time to a class already covered
    assert {k["guess"] for k in again.solver["starts_skipped"]} == {
        "straight",
        "ob1:left",
        "ob1:right",
    }
    assert sum(a["iterations"] for a in again.solver["starts"]) < sum(
        a["iterations"] for a in first.solver["starts"]
    )
    assert again.energy.objective == pytest.approx(first.energy.objective, rel=1e-7)
    # a different goal: the remembered starts still lead to the plan a fresh solve finds
    moved = dataclasses.replace(case1(), goal=(10.4, 9.7, 0.0, 0.0, 0.0, 0.0))
    warm = plan_collocation(moved, opts)
    fresh = plan_collocation(moved, PlanOptions(nodes=60))
    assert warm.status == fresh.status == "optimal"
    assert [a["guess"] for a in warm.solver["starts"] if a["intervals"] == 60] == [
        f"remembered:{side}"
    ]
    assert warm.energy.objective == pytest.approx(fresh.energy.objective, rel=1e-4)
    MEMORY.clear()


def test_solution_memory_is_bounded() -> None:
    from solvers.direct.backend import NlpOutcome
    from solvers.direct.collocation import StructureKey
    from solvers.direct.search.memory import Remembered as _Remembered
    from solvers.direct.search.memory import SolutionMemory

    mem = SolutionMemory(structures=2, classes=2)
    vehicle = case1().vehicle

    def outcome(obj: float) -> NlpOutcome:
        z = np.zeros(1)
        return NlpOutcome(z, z, z, obj, "Solve_Succeeded", 1, 0.0, 0.0)

    def remembered(cls: tuple[int, ...], obj: float) -> _Remembered:
        return _Remembered(cls, outcome(obj), np.zeros(1), (0.0,) * 6, (1.0,) * 6)

    keys = [
        (StructureKey(vehicle, (CIRCLE_SHAPE,), n, "hermite-simpson"), "scenario")
        for n in (10, 20, 30)
    ]
    for i in range(3):
        mem.put(keys[0], remembered((i,), float(10 - i)))
    assert [r.homotopy for r in mem.get(keys[0])] == [(2,), (1,)]  # best first, oldest gone
    mem.put(keys[1], remembered((0,), 1.0))
    mem.get(keys[0])  # keys[0] used last
    mem.put(keys[2], remembered((0,), 1.0))
    assert mem.get(keys[1]) == [] and mem.get(keys[0]) and mem.get(keys[2])


def test_screening_keeps_the_plan_and_drops_the_far_worse_class() -> None:
    """Case 1: on the coarse mesh the right detour costs 11 times the left one, so only the left
    class is solved on the full mesh, from its coarse solution; the plan is the one found with
    every class solved on the full mesh."""
    full = plan_collocation(case1(), PlanOptions(nodes=60, screening=False))
    screened = plan_collocation(case1(), PlanOptions(nodes=60))
    assert full.status == screened.status == "optimal"
    assert screened.energy.objective == pytest.approx(full.energy.objective, rel=1e-6)
    s = screened.solver
    assert s["screening_intervals"] == 12
    coarse = [a for a in s["starts"] if a["intervals"] == 12]
    fine = [a for a in s["starts"] if a["intervals"] == 60]
    assert [a["guess"] for a in coarse] == ["straight", "ob1:right"]
    assert [a["guess"] for a in fine] == ["straight"] and "coarse" in fine[0]["from"]
    (out,) = s["screened_out"]
    assert out["guess"] == "ob1:right" and out["why"] == "objective"
    assert out["coarse_objective"] > 5 * coarse[0]["objective"]
    # the coarse objective ranks the classes: it is within 1e-3 of the full-mesh one
    assert coarse[0]["objective"] == pytest.approx(fine[0]["objective"], rel=1e-3)


def test_screening_keeps_classes_within_the_margin() -> None:
    """The ICS scenario: passing the static obstacle on its other side costs 7 % more, within
    the margin, so both classes are solved on the full mesh and the cheaper one wins."""
    from schemas.plan import PlanRequest
    from service.inputs.problems import build_problem
    from tests.problems import example

    problem = build_problem(PlanRequest.model_validate(example("ics")))
    res = plan_collocation(problem, PlanOptions(nodes=50))
    assert res.status == "optimal", res.message
    fine = [a for a in res.solver["starts"] if a["intervals"] == 50]
    assert len({tuple(a["homotopy_class"]) for a in fine}) == len(fine) >= 2
    full = plan_collocation(problem, PlanOptions(nodes=50, screening=False))
    assert res.energy.objective == pytest.approx(full.energy.objective, rel=1e-6)


@pytest.mark.parametrize("scheme", ["hermite-simpson", "radau"])
def test_shift_states_moves_the_boundary_states(scheme: str) -> None:
    """A remembered solution moved onto new boundary states: exactly the new start and goal,
    the change at the mesh nodes linear in time, the controls untouched."""
    from solvers.direct.collocation import StructureKey, transcription

    problem = case1()
    res = plan_collocation(problem, PlanOptions(nodes=20, scheme=scheme))  # type: ignore[arg-type]
    assert res.nlp is not None and res.structure is not None
    breaks = res.trajectory.states.breaks
    key = StructureKey(problem.vehicle, (CIRCLE_SHAPE,), breaks.size - 1, scheme)  # type: ignore[arg-type]
    tr = transcription(key)
    d0 = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.0])
    d1 = np.array([-0.5, 0.4, 0.1, 0.0, 0.0, 0.0])

    def delta(t: np.ndarray) -> np.ndarray:
        s = (t / problem.horizon)[None, :]
        return d0[:, None] * (1 - s) + d1[:, None] * s

    w = tr.shift_states(res.nlp.w, breaks, delta)
    moved, old = tr.trajectory(w, breaks, problem), tr.trajectory(res.nlp.w, breaks, problem)
    t = breaks[:-1]  # each interval's polynomial starts at the state variable of its node
    np.testing.assert_allclose(moved.states(t) - old.states(t), delta(t), atol=1e-9)
    first = "X" if scheme == "hermite-simpson" else "Z"
    end_moved, end_old = tr._split(w)[first][:, -1], tr._split(res.nlp.w)[first][:, -1]
    np.testing.assert_allclose(end_moved - end_old, d1, atol=1e-12)
    np.testing.assert_allclose(moved.controls(t), old.controls(t), atol=1e-12)


def test_memory_is_not_shared_between_scenarios() -> None:
    """Two problems of the same structure (one obstacle, 60 intervals) but different obstacles:
    the second plan starts from its own guesses, not from the first one's solutions, and
    ends where a plan without reuse ends."""
    MEMORY.clear()
    opts = PlanOptions(nodes=60, reuse_solutions="scenario")
    other = dataclasses.replace(case1(), obstacles=(obstacle("rock", "5", "3", 1.5),))
    assert plan_collocation(other, opts).status == "optimal"
    res = plan_collocation(case1(), opts)
    assert not any(a["guess"].startswith("remembered") for a in res.solver["starts"])
    fresh = plan_collocation(case1(), PlanOptions(nodes=60))
    assert res.energy.objective == pytest.approx(fresh.energy.objective, rel=1e-9)
    MEMORY.clear()


def test_an_exact_repeat_is_confirmed_and_a_new_goal_searched_afresh() -> None:
    """The default memory: the same problem again is confirmed from its verified plan (a few
    IPOPT iterations, the same objective); a moved goal is searched from the guesses alone,
    ending where a plan without any memory ends."""
    REPEATS.clear()
    opts = PlanOptions(nodes=60, reuse_solutions=True)
    first = plan_collocation(case1(), opts)
    again = plan_collocation(case1(), opts)
    assert first.status == again.status == "optimal"
    assert [a["guess"] for a in again.solver["starts"]] == [
        f"repeat:{first.solver['chosen_start']}"
    ]
    assert again.solver["starts"][0]["iterations"] <= 5 and again.solver["repeat"]
    assert again.energy.objective == pytest.approx(first.energy.objective, rel=1e-9)
    moved = dataclasses.replace(case1(), goal=(10.4, 9.7, 0.0, 0.0, 0.0, 0.0))
    warm = plan_collocation(moved, opts)
    fresh = plan_collocation(moved, PlanOptions(nodes=60, reuse_solutions=False))
    assert not any(a["guess"].startswith(("repeat", "remembered")) for a in warm.solver["starts"])
    assert warm.energy.objective == fresh.energy.objective
    assert not warm.solver["history_dependent"] and not fresh.solver["history_dependent"]
    REPEATS.clear()
