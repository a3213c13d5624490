"""A fleet's receding steps in process: every vehicle replanned from its measured state and
the pairs proven (checked against dense scans of the step's own interpolants and controls
re-integrated by scipy), and the previous plans kept with both offsets in every pair."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from solvers.budget import Budget
from solvers.direct.collocation import transcription
from solvers.direct.planner import PlanOptions
from solvers.fleet import Fleet, plan_fleet
from solvers.fleet.pairs import check_pair
from solvers.fleet.replan import (
    FleetStep,
    FleetWarm,
    fleet_kept,
    fleet_step,
    measured_apart,
    settled_fleet,
    warm_fleet,
)
from solvers.replan import window_problem
from tests.currents import relative_velocity_rhs, still_water
from tests.solvers.test_fleet import OPTIONS, head_on

KEEP = 0.05
STEPS = PlanOptions(nodes=40, max_refinements=1, reuse_solutions=False)


@pytest.fixture(scope="module")
def started() -> tuple[Fleet, FleetWarm]:
    fleet = head_on()
    out = plan_fleet(fleet, [OPTIONS] * 2, Budget(60), "prioritized")
    warm = warm_fleet(out, keep_margin=KEEP)
    assert out.proven and warm is not None
    return fleet, settled_fleet(fleet, warm, STEPS, KEEP, 30.0)


def windows(fleet: Fleet, warm: FleetWarm, t: float, nudge: float) -> Fleet:
    """The fleet's windows at ``t``, each vehicle measured ``nudge`` m off its plan in y."""
    problems = []
    for k, mission in enumerate(fleet.problems):
        state = list(warm.position(k, t))
        state[1] += nudge
        problems.append(window_problem(mission, t, tuple(state)))
    return replace(fleet, problems=tuple(problems))


def least_distance(step: FleetStep) -> float:
    """The pairs' least distance over 20001 times of the windows, from the interpolants."""
    plans = [r.trajectory.states for r in step.results if r is not None]
    t = np.linspace(0.0, max(p.tf for p in plans), 20_001)
    pos = [p(np.minimum(t, p.tf))[:2] for p in plans]
    return min(
        float(np.min(np.hypot(*(pos[i] - pos[j]))))
        for i, j in itertools.combinations(range(len(pos)), 2)
    )


def test_a_step_replans_every_vehicle_and_proves_every_pair(
    started: tuple[Fleet, FleetWarm],
) -> None:
    fleet, warm = started
    t = 3.0
    step = fleet_step(
        windows(fleet, warm, t, 0.05), warm, warm.order, t, STEPS, Budget(30), keep_margin=KEEP
    )
    assert step.proven, step.failure
    assert step.warm is not None and step.warm.order == warm.order
    assert all(w.t0 == t for w in step.warm.plans)
    assert least_distance(step) >= 3.0 * (1 - 1e-6)
    (pair,) = step.pairs  # b's own certificate of a's new plan (a keep-out 3 m + the margin)
    assert pair.required == 3.0 and pair.satisfied and pair.proven
    assert 3.0 <= pair.lower_bound <= least_distance(step) + 1e-9
    a, b = (r.trajectory.states for r in step.results if r is not None)
    alone = check_pair("a", a, "b", b, 3.0)  # the pair proven on its own agrees
    assert alone.satisfied and alone.lower_bound <= least_distance(step) + 1e-9
    for k, r in enumerate(step.results):  # its vehicle's motion, from the measured state
        assert r is not None
        states, controls = r.trajectory.states, r.trajectory.controls
        x0 = np.asarray(states(np.array([0.0])))[:, 0]
        assert x0[1] == pytest.approx(warm.position(k, t)[1] + 0.05, abs=1e-6)
        rhs = relative_velocity_rhs(still_water, lambda s, c=controls: c(np.array([s]))[:, 0])
        sol = solve_ivp(rhs, (0.0, states.tf), x0, method="DOP853", rtol=1e-10, atol=1e-10)
        end = np.asarray(states(np.array([states.tf])))[:, 0]
        assert np.max(np.abs(sol.y[:2, -1] - end[:2])) < 1e-2


def test_the_later_vehicle_plans_around_the_earlier_ones_new_plan(
    started: tuple[Fleet, FleetWarm],
) -> None:
    fleet, warm = started
    step = fleet_step(
        windows(fleet, warm, 2.0, 0.0), warm, warm.order, 2.0, STEPS, Budget(30), keep_margin=KEEP
    )
    first, second = warm.order
    assert [ob.name for ob in step.windows[first].obstacles] == []
    assert [ob.name for ob in step.windows[second].obstacles] == [fleet.names[first]]


def test_the_remainders_are_kept_with_both_offsets(started: tuple[Fleet, FleetWarm]) -> None:
    fleet, warm = started
    near = fleet_kept(warm, windows(fleet, warm, 2.0, 0.01), 2.0, 10.0)
    assert near.proven, near.reason
    (pair,) = near.pairs
    assert pair.required == pytest.approx(3.0 + 2 * 0.01)
    assert all(v.offset == pytest.approx(0.01) for v in near.vehicles)
    # off by more than the pair's room: the grown separation is not proven
    room = float(near.pairs[0].lower_bound) - 3.0
    assert room > 1.9 * KEEP  # settled: the pair planned the separation + 2 keep margins apart
    far = fleet_kept(warm, windows(fleet, warm, 2.0, room), 2.0, 10.0)
    assert not far.proven and "'a' and 'b'" in far.reason


def test_measured_too_close_names_the_pair(started: tuple[Fleet, FleetWarm]) -> None:
    fleet, warm = started
    mission = fleet.problems
    close = replace(
        fleet,
        problems=(
            window_problem(mission[0], 1.0, (5, 5, 0, 0, 0, 0)),
            window_problem(mission[1], 1.0, (6, 5, 0, 0, 0, 0)),
        ),
    )
    assert "'a' and 'b' are 1 m apart" in (measured_apart(close) or "")
    assert measured_apart(windows(fleet, warm, 1.0, 0.0)) is None


def test_a_joint_fleet_starts_the_steps_from_each_vehicles_part_of_its_iterate() -> None:
    fleet = head_on()
    out = plan_fleet(fleet, [OPTIONS] * 2, Budget(60), "joint")
    assert out.scheme == "joint" and out.proven
    for o in out.outcomes:  # each vehicle's own objective, not the fleet's
        nlp = o.plan.report.nlp
        assert nlp is not None
        assert nlp.nlp_objective == pytest.approx(o.plan.energy.objective, rel=1e-3)
    warm = warm_fleet(out, keep_margin=KEEP)
    assert warm is not None
    ws = windows(fleet, warm, 2.0, 0.02)
    step = fleet_step(ws, warm, warm.order, 2.0, STEPS, Budget(30), keep_margin=KEEP)
    assert step.proven, step.failure
    assert least_distance(step) >= 3.0 * (1 - 1e-6)


def test_a_distributed_fleet_starts_the_steps_from_each_vehicles_own_run() -> None:
    fleet = head_on()
    out = plan_fleet(fleet, [OPTIONS] * 2, Budget(60), "distributed")
    assert out.scheme == "distributed" and out.proven
    warm = warm_fleet(out, keep_margin=KEEP)
    assert warm is not None
    for plan, o in zip(warm.plans, out.outcomes, strict=True):  # its own rows' multipliers
        assert plan.outcome.lam_g.size == transcription(plan.key).n_g
        assert o.plan.report.nlp is not None
    ws = windows(fleet, warm, 2.0, 0.02)
    step = fleet_step(ws, warm, warm.order, 2.0, STEPS, Budget(30), keep_margin=KEEP)
    assert step.proven, step.failure
    assert least_distance(step) >= 3.0 * (1 - 1e-6)


def test_a_kept_answer_has_every_vehicles_remainder_and_the_grown_pairs(
    started: tuple[Fleet, FleetWarm],
) -> None:
    from service.work.fleet_replanning import fleet_kept_body

    fleet, warm = started
    ws = windows(fleet, warm, 2.0, 0.01)
    kept = fleet_kept(warm, ws, 2.0, 10.0)
    assert kept.proven, kept.reason
    body = fleet_kept_body(ws, kept, 2.0, 101)
    assert [v["name"] for v in body["vehicles"]] == ["a", "b"]
    for v, k in zip(body["vehicles"], kept.vehicles, strict=True):
        plan = v["plan"]
        assert plan["status"] == "kept" and plan["solver"]["kept_offset"] == k.offset
        assert plan["trajectory"]["t"][0] == 2.0 and plan["trajectory"]["t"][-1] == 10.0
        assert len(plan["trajectory"]["x"]) == 101
    (pair,) = body["pairs"]
    assert pair["required"] == pytest.approx(3.02) and pair["satisfied"]
    assert body["closest"] == pair and 2.0 <= pair["at_time"] <= 10.0
    total = sum(k.energy.objective for k in kept.vehicles if k.energy is not None)
    assert body["total_energy"] == pytest.approx(total)
