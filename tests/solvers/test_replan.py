"""solvers.replan in process: the window's shifted motions, the restricted remainder, the
verdict on keeping a plan and the window's refusals, against direct evaluations."""

from __future__ import annotations

import json

import numpy as np
import pytest

from schemas.plan import PlanRequest
from service.inputs.problems import build_problem, plan_options
from service.work.replanning import step_options
from solvers.budget import Budget
from solvers.direct.planner import plan_collocation
from solvers.interpolant import PiecewisePolynomial
from solvers.model.current import compile_current
from solvers.motion import compile_law, track_coordinates
from solvers.motion.enclosure import enclose
from solvers.replan import (
    ReplanError,
    kept_verdict,
    restrict,
    warm_of,
    warm_step,
    window_problem,
)
from tests.servers import ROOT


def test_a_shifted_law_is_the_law_later() -> None:
    law = compile_law("3 + sin(2*t) - 0.1*t**2")
    shifted = law.shifted(1.75)
    tau = np.linspace(0.0, 5.0, 57)
    for order in (0, 1, 2):
        assert np.allclose(
            shifted.evaluate(tau, order), law.evaluate(tau + 1.75, order), atol=1e-12
        )
    e = enclose(shifted, tau[:-1], tau[1:], derivative=True)
    fine = np.linspace(0.0, 5.0, 5601)
    k = np.minimum(np.searchsorted(tau, fine, side="right") - 1, tau.size - 2)
    values = law.evaluate(fine + 1.75)
    assert np.all(e.lo[k] <= values) and np.all(values <= e.hi[k])


def test_a_shifted_track_is_the_track_later() -> None:
    t = np.linspace(0.0, 10.0, 21)
    x, _ = track_coordinates(t, np.cos(t), np.sin(0.5 * t), "constant_velocity")
    sx = x.shifted(2.5)
    tau = np.linspace(0.0, 9.0, 91)
    for order in (0, 1):
        assert np.allclose(sx.evaluate(tau, order), x.evaluate(tau + 2.5, order), atol=1e-12)
    assert sx.source != x.source  # another motion for caches and scenario keys


def test_restrict_is_the_same_polynomial_from_a() -> None:
    rng = np.random.default_rng(3)
    poly = PiecewisePolynomial(np.array([0.0, 1.0, 2.5, 4.0]), rng.normal(size=(3, 2, 4)))
    for a in (0.0, 0.3, 1.0, 2.9, 3.99):
        part = restrict(poly, a)
        tau = np.linspace(0.0, 4.0 - a, 77)
        assert part.breaks[0] == 0.0 and part.breaks[-1] == pytest.approx(4.0 - a)
        assert np.allclose(part(tau), poly(tau + a), atol=1e-12)


@pytest.fixture(scope="module")
def case1() -> tuple[PlanRequest, object, object]:
    body = json.loads((ROOT / "examples" / "case1.json").read_text())
    req = PlanRequest.model_validate({**body, "method": "collocation"})
    problem = build_problem(req)
    result = plan_collocation(problem, step_options(plan_options(req), 100), None, Budget(30))
    warm = warm_of(result, problem, 0.0)
    assert warm is not None
    return req, problem, warm


def test_keeping_a_plan_is_proven_against_grown_keep_outs(case1: tuple) -> None:
    _, problem, warm = case1
    t = 6.0  # well past the obstacle: a clear remainder
    on_plan = tuple(warm.trajectory.states(np.array([t]))[:, 0])
    kept = kept_verdict(warm, window_problem(problem, t, on_plan), t, 5.0)
    assert kept.proven and kept.offset == pytest.approx(0.0, abs=1e-12)
    off = (on_plan[0] + 0.3, on_plan[1] - 0.4, *on_plan[2:])
    kept = kept_verdict(warm, window_problem(problem, t, off), t, 5.0)
    assert kept.proven and kept.offset == pytest.approx(0.5)
    assert kept.clearance[0].required == pytest.approx(4.5)
    # where the plan grazes the keep-out (4.00014 m at 3.27 s) a 1 cm offset cannot be kept
    t = 2.0
    on_plan = tuple(warm.trajectory.states(np.array([t]))[:, 0])
    off = (on_plan[0] + 0.01, *on_plan[1:])
    kept = kept_verdict(warm, window_problem(problem, t, off), t, 5.0)
    assert not kept.proven and "short of the clearance" in kept.reason
    moved = problem.__class__(**{**problem.__dict__, "goal": (10.5, 10, 0, 0, 0, 0)})
    kept = kept_verdict(warm, window_problem(moved, 6.0, on_plan), 6.0, 5.0)
    assert not kept.proven and "goal" in kept.reason
    assert not kept_verdict(None, window_problem(problem, t, on_plan), t, 5.0).proven


def test_a_warm_step_starts_at_the_measured_state(case1: tuple) -> None:
    req, problem, warm = case1
    t = 1.5
    state = tuple(warm.trajectory.states(np.array([t]))[:, 0] + [0.03, -0.02, 0, 0.01, 0, 0])
    window = window_problem(problem, t, state)
    result = warm_step(window, warm, t, step_options(plan_options(req)), Budget(10))
    assert result is not None and result.status == "optimal", result and result.message
    assert np.allclose(result.trajectory.states(np.array([0.0]))[:, 0], state, atol=1e-6)
    assert result.solver["warm_start"] == "previous plan, with its multipliers"
    assert result.trajectory.states.breaks.size == 41  # the steps' 40 intervals
    tau = np.linspace(0.0, window.horizon, 4001)
    pos = result.trajectory.states(tau)[:2]
    centre = np.vstack([2.1 * (tau + t), 11 - 2.1 * (tau + t)])
    assert np.hypot(*(pos - centre)).min() >= 4.0 * (1 - 1e-6)


def test_a_window_refuses_what_it_cannot_plan(case1: tuple) -> None:
    _, problem, _ = case1
    with pytest.raises(ReplanError) as exc:
        window_problem(problem, 10.0, problem.start)
    assert exc.value.loc == ("t",)
    flowing = problem.__class__(**{**problem.__dict__, "current": compile_current("0.1*t", 0)})
    window_problem(flowing, 0.0, problem.start)  # at t = 0 the window is the mission
    with pytest.raises(ReplanError) as exc:
        window_problem(flowing, 1.0, problem.start)
    assert exc.value.loc == ("request", "current")


def test_a_window_keeps_its_zones_and_steps_round_them() -> None:
    """A static zone is the same in every window; a warm step from a measured state plans
    round it and the remainder's verdict proves it (an independent shapely scan)."""
    import shapely
    from shapely.geometry import box

    from solvers.direct.planner import PlanOptions
    from solvers.model.problem import Problem
    from solvers.obstacles.zone import Zone
    from tests.problems import double_integrator

    wall = Zone("wall", box(5, 0.6, 15, 40), 1.0)
    problem = Problem((0, 0, 0, 0, 0, 0), (20, 0, 0, 0, 0, 0), 10.0, (wall,),
                      vehicle=double_integrator())  # fmt: skip
    planned = plan_collocation(problem, PlanOptions(nodes=40))
    warm = warm_of(planned, problem, 0.0)
    assert warm is not None
    t = 2.0
    state = tuple(warm.trajectory.states(np.array([t]))[:, 0] + [0.02, -0.01, 0, 0, 0, 0])
    window = window_problem(problem, t, state)
    assert window.obstacles == (wall,)
    req = PlanRequest.model_validate(
        {
            "start": {"x": 0, "y": 0},
            "goal": {"x": 20, "y": 0},
            "horizon": 10,
            "method": "collocation",
        }
    )
    result = warm_step(window, warm, t, step_options(plan_options(req)), Budget(10))
    assert result is not None and result.status == "optimal", result and result.message
    tau = np.linspace(0.0, window.horizon, 4001)
    p = result.trajectory.states(tau)[:2]
    assert np.min(shapely.distance(wall.geometry, shapely.points(p[0], p[1]))) >= 1.0 - 1e-6
    kept = kept_verdict(warm, window, t, 5.0)
    assert kept.clearance[0].name == "wall" and kept.clearance[0].required == pytest.approx(
        1.0 + kept.offset
    )


def test_kept_reuses_the_proof_of_the_remainders_boxes_only(case1: tuple) -> None:
    """Past the closest approach (4.00014 m at 3.27 s) the plan's stored proof bounds the
    remainder by its own boxes: a 0.3 m offset, far beyond the whole plan's margin, is kept
    without a new search, and the remainder is scanned independently at the grown keep-out;
    before the approach the same offset is not kept."""
    _, problem, warm = case1
    ids = [ob.identity() for ob in problem.obstacles]
    (proof,) = warm.proofs
    assert proof.margin < 1e-3 and proof.bound(6.0) > 0.5  # the whole plan against after 6 s
    t = 6.0
    on_plan = warm.trajectory.states(np.array([t]))[:, 0]
    off = (on_plan[0] + 0.3, *on_plan[1:])
    kept = kept_verdict(warm, window_problem(problem, t, off), t, 5.0, ids)
    assert kept.proven and kept.reused == 1
    tau = np.linspace(0.0, problem.horizon - t, 20001)
    p = kept.states(tau)[:2]
    d = np.hypot(p[0] - 2.1 * (tau + t), p[1] - 11 + 2.1 * (tau + t))
    assert np.min(d) >= 4.0 + 0.3
    assert kept.clearance[0].lower_bound <= np.min(d) + 1e-9  # a lower bound of the distance
    early = 2.0
    on_plan = warm.trajectory.states(np.array([early]))[:, 0]
    off = (on_plan[0] + 0.3, *on_plan[1:])
    kept = kept_verdict(warm, window_problem(problem, early, off), early, 5.0, ids)
    assert not kept.proven and kept.reused == 0
