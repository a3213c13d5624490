"""Learned costate models (ICS): training data from exact BVP solutions, the numpy model,
prediction + one integration, polish, the domain and scenario checks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solvers.direct.planner import PlanOptions
from solvers.ics import applicability, ics_forward, ics_plan, load_model, scenario_hash
from solvers.ics.data import TrainSettings, exact_data, train
from solvers.ics.model import IcsModel
from solvers.ics.scenario import GoalRegion, with_goal
from solvers.model.problem import Problem
from tests.problems import obstacle

REGION = GoalRegion((9.5, 10.5), (12.5, 13.5))
#: goals inside the region that are not training points
HELD_OUT = ((9.62, 12.71), (10.33, 13.41), (10.12, 12.93))
SETTINGS = TrainSettings(samples=9, plan_nodes=40, plan_starts=1)


def scenario() -> Problem:
    """The paper's ICS case without its obstacles (cheap to solve); goal = region centre."""
    return Problem(start=(1, 1, 0, 0, 0, 0), goal=(10, 13, 0, 0, 0, 0), horizon=10.0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[IcsModel, Path]:
    model = train(scenario(), REGION, SETTINGS, model_id="m1")
    stem = tmp_path_factory.mktemp("ics") / "m1"
    model.save(stem)
    return model, stem


def _mean_model(model: IcsModel) -> IcsModel:
    """An untrained guess: the training set's mean outputs whatever the goal."""
    return replace(
        model,
        affine=np.zeros_like(model.affine),
        weights=[np.zeros_like(w) for w in model.weights],
        biases=[np.zeros_like(b) for b in model.biases],
    )


def test_trains_and_saves(trained: tuple[IcsModel, Path]) -> None:
    model, stem = trained
    meta = model.meta
    assert meta["samples"] == 9 and meta["samples_failed"] == 0
    assert meta["train_samples"] + meta["validation_samples"] == 9
    assert meta["scenario_hash"] == scenario_hash(scenario())
    assert meta["goal_region"] == {"x": [9.5, 10.5], "y": [12.5, 13.5]}
    assert meta["warm_starts"]["neighbour"] >= 7  # all but the centre from a neighbour
    assert meta["validation"]["terminal_error_max"] < 0.05
    assert stem.with_suffix(".npz").is_file() and stem.with_suffix(".json").is_file()
    with np.load(stem.with_suffix(".npz"), allow_pickle=False) as data:  # plain arrays
        assert data["w0"].shape == (2, 17)


def test_prediction_beats_an_untrained_guess(trained: tuple[IcsModel, Path]) -> None:
    model, _ = trained
    baseline = _mean_model(model)
    for gx, gy in HELD_OUT:
        problem = with_goal(scenario(), gx, gy)
        fwd = ics_forward(model, problem)
        base = ics_forward(baseline, problem)
        assert fwd.terminal_error < 0.05, (gx, gy, fwd.terminal_error)
        assert fwd.terminal_error < 0.1 * base.terminal_error, (fwd.terminal_error, base)
        assert fwd.predict_time + fwd.integrate_time < 0.5


def test_approximate_plan_and_polish(trained: tuple[IcsModel, Path]) -> None:
    model, _ = trained
    problem = with_goal(scenario(), *HELD_OUT[1])
    opts = PlanOptions(samples=51)
    plan, fwd, reason = ics_plan(model, problem, opts)
    assert reason is None and plan is not None and fwd is not None
    assert plan.status == "approximate"
    assert plan.solver["terminal_error"] == pytest.approx(fwd.terminal_error)
    assert plan.solver["ics"]["model"] == "m1"
    polished, _, reason = ics_plan(model, problem, opts, polished=True)
    assert reason is None and polished is not None
    assert polished.status == "optimal", polished.message
    assert polished.solver["warm_start"] == "ics prediction"
    assert polished.solver["newton_iterations"] <= 6
    assert polished.solver["terminal_error"] < 1e-6


def test_outside_the_domain_or_another_scenario_is_refused(
    trained: tuple[IcsModel, Path],
) -> None:
    model, _ = trained
    far = with_goal(scenario(), 12.0, 13.0)
    reason = applicability(model, far)
    assert reason is not None and "outside the model's domain" in reason
    plan, fwd, why = ics_plan(model, far, PlanOptions())
    assert plan is None and fwd is None and why == reason
    other = replace(scenario(), horizon=11.0)
    assert "scenario" in str(applicability(model, other))
    moving = replace(scenario(), goal=(10, 13, 0, 0.5, 0, 0))
    assert "at rest" in str(applicability(model, moving))


def test_a_saved_model_loads_and_predicts_the_same(trained: tuple[IcsModel, Path]) -> None:
    model, stem = trained
    fresh = load_model(stem)
    goals = np.array(HELD_OUT)
    assert np.array_equal(fresh.predict(goals), model.predict(goals))
    problem = with_goal(scenario(), *HELD_OUT[0])
    assert ics_forward(fresh, problem).terminal_error == ics_forward(model, problem).terminal_error
    assert fresh.meta["id"] == "m1" and fresh.meta["format_version"] == 1


def test_scenario_hash_is_canonical() -> None:
    a = replace(scenario(), obstacles=(obstacle("a", 6, 8, 2.0), obstacle("b", "5 - 2*t", 4, 1)))
    b = replace(scenario(), obstacles=(obstacle("z", "5-2*t", 4.0, 1.0), obstacle("y", 6.0, 8, 2)))
    assert scenario_hash(a) == scenario_hash(b)
    assert scenario_hash(a) == scenario_hash(replace(a, goal=(3, 4, 0, 0, 0, 0)))
    assert scenario_hash(a) != scenario_hash(replace(a, limits=(100.0, None, None)))


def test_generation_runs_in_batches_through_an_executor() -> None:
    calls: list[int] = []

    def executor(fn: Any, tasks: Any) -> Any:
        batch = list(tasks)
        calls.append(len(batch))
        return map(fn, batch)

    st = replace(SETTINGS, samples=5, batch=2)
    data = exact_data(scenario(), REGION, st, executor=executor)
    # the centre alone first (every solve goes through the executor), then batches of 2
    assert calls == [1, 2, 2] and len(data.samples) == 5 and not data.failed
    assert all(s.how == "neighbour" for s in data.samples[1:])


def test_the_papers_forward_sampling_fails_loudly_here() -> None:
    """Costates sampled around a solution and integrated once over [0, T] diverge for this
    vehicle (the reason the model predicts knots): training says so instead of fitting."""
    st = replace(SETTINGS, samples=6, mode="forward")
    with pytest.raises(ValueError, match="diverged"):
        train(scenario(), REGION, st)


def test_the_approximate_trajectory_is_the_one_integration(trained: tuple[IcsModel, Path]) -> None:
    """The returned states are the RK4 steps ics_forward takes: each segment's end is its
    integrated end, each segment's start the predicted one; between them the pieces agree
    with integrating every grid time from its segment's start (the indirect method's
    interpolant) to RK4 accuracy, and the control pieces stay within the limits."""
    from solvers.ics.use import Discretisation, substep_trajectory
    from solvers.indirect.method import GridShooting, barrier_weight, hermite_trajectory

    model, _ = trained
    problem = replace(with_goal(scenario(), *HELD_OUT[0]), limits=(300.0, None, None))
    fwd = ics_forward(model, problem)
    disc = Discretisation.from_dict(model.meta["discretisation"])
    weight = barrier_weight(disc.eps_final, disc.j_ref, problem.horizon)
    traj = substep_trajectory(problem, disc, fwd, weight)
    K, S = disc.segments, disc.substeps
    assert traj.states.breaks.size == K * S + 1
    seg_t = np.arange(K) * problem.horizon / K
    np.testing.assert_allclose(traj.states(seg_t), fwd.starts[:6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.states(problem.horizon), fwd.final_state, rtol=0, atol=1e-9)
    oracle = hermite_trajectory(
        GridShooting(problem, disc.options()), fwd.starts, weight, fwd.objective
    )
    t = np.linspace(0.0, problem.horizon, 1001)
    assert np.max(np.abs(traj.states(t)[:2] - oracle.states(t)[:2])) < 1e-4
    assert np.max(np.abs(traj.controls(t)[0])) <= 300.0 * (1 + 1e-6)  # X, the one limited
