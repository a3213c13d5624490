"""Fleets in process: prioritized planning, its swaps, the sweeps, and the pairs' proof against
dense scans of the plans' own interpolants (independent of the enclosures)."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np

from solvers.budget import Budget
from solvers.direct.planner import PlanOptions
from solvers.fleet import (
    Fleet,
    FleetOutcome,
    improve,
    plan_alone,
    plan_fleet,
    plan_joint,
    plan_prioritized,
)
from solvers.indirect.options import IndirectOptions
from solvers.model.problem import Problem
from solvers.plan import MethodOptions

OPTIONS = MethodOptions("collocation", PlanOptions(), IndirectOptions())


def head_on() -> Fleet:
    """Two vehicles swapping places on a diagonal (alone they meet at the middle)."""
    a = Problem((0, 0, 0, 0, 0, 0), (10, 10, 0, 0, 0, 0), 10.0)
    b = Problem((10, 10, 0, 0, 0, 0), (0, 0, 0, 0, 0, 0), 10.0)
    return Fleet(("a", "b"), (a, b), 3.0)


def scanned(out: FleetOutcome, fleet: Fleet) -> dict[tuple[str, str], float]:
    """Each pair's least distance over 200001 times of [0, T], from the interpolants."""
    t = np.linspace(0.0, max(p.horizon for p in fleet.problems), 200_001)
    pos = [o.plan.trajectory.states(np.minimum(t, o.plan.trajectory.states.tf))[:2]
           for o in out.outcomes]  # fmt: skip
    return {
        (fleet.names[i], fleet.names[j]): float(np.min(np.hypot(*(pos[i] - pos[j]))))
        for i, j in itertools.combinations(range(fleet.size), 2)
    }


def test_head_on_swap_is_proven_apart_and_alone_is_not() -> None:
    fleet = head_on()
    alone = plan_alone(fleet, [OPTIONS] * 2, Budget(60))
    assert not alone.proven
    (failure,) = alone.failures(fleet.names)
    assert "'a' and 'b'" in failure  # the pair and the time
    at = float(failure.split("at t = ")[1].split(" s")[0])
    assert abs(at - 5.0) < 0.1
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(60))
    assert out.proven and out.scheme == "prioritized" and out.order == (0, 1)
    scan = scanned(out, fleet)
    (pair,) = out.pairs
    assert scan[("a", "b")] >= 3.0 * (1 - 1e-6)
    assert pair.lower_bound <= scan[("a", "b")] + 1e-12
    assert abs(pair.min_distance - scan[("a", "b")]) < 1e-6
    assert out.total_energy > alone.total_energy  # the separation costs energy


def test_sweeps_keep_the_fleet_proven_and_never_cost_more() -> None:
    fleet = head_on()
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(60))
    better = improve(fleet, out, [OPTIONS] * 2, Budget(60), sweeps=2)
    assert better.proven and better.scheme == "prioritized+sweeps"
    assert better.total_energy <= out.total_energy
    assert min(scanned(better, fleet).values()) >= 3.0 * (1 - 1e-6)


def test_a_vehicle_that_cannot_get_out_of_the_way_is_planned_first() -> None:
    """b holds station where a's straight path runs, too weak to dodge a: planned after a it
    fails, so the order is swapped and a goes round it."""
    a = Problem((0, 0, 0, 0, 0, 0), (20, 2, 0, 0, 0, 0), 10.0)
    b = Problem((10, 1, 0, 0, 0, 0), (10, 1, 0, 0, 0, 0), 10.0, limits=(20.0, 20.0, 20.0))
    fleet = Fleet(("a", "b"), (a, b), 3.0)
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(120))
    assert out.swaps >= 1 and out.order == (1, 0)
    assert out.proven, out.failures(fleet.names)
    assert scanned(out, fleet)[("a", "b")] >= 3.0 * (1 - 1e-6)


def test_a_pair_keeps_its_own_separation() -> None:
    a, b = head_on().problems
    fleet = Fleet(("a", "b"), (a, b), 3.0, {("a", "b"): 5.0})
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(60))
    assert out.proven and out.pairs[0].required == 5.0
    assert scanned(out, fleet)[("a", "b")] >= 5.0 * (1 - 1e-6)


def test_arrival_times_differ_the_arrived_vehicle_is_held_at_its_goal() -> None:
    """b arrives at 14 s, a at 8 s and then holds station at its goal: the pair is proven
    over [0, 14] s, and the scan holds a at its goal after 8 s. Listed b first, a is planned
    first (earlier arrivals first)."""
    b = Problem((12, 0, 0, 0, 0, 0), (0, 12, 0, 0, 0, 0), 14.0)
    a = Problem((0, 0, 0, 0, 0, 0), (3, 9, 0, 0, 0, 0), 8.0)  # on b's line, b there at 10.5 s
    fleet = Fleet(("b", "a"), (b, a), 3.0)
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(60))
    assert out.order == (1, 0)
    assert out.proven, out.failures(fleet.names)
    assert scanned(out, fleet)[("b", "a")] >= 3.0 * (1 - 1e-6)
    alone = plan_alone(fleet, [OPTIONS] * 2, Budget(60))
    assert not alone.proven  # b's straight line runs through a's goal after a arrived
    (pair,) = alone.pairs
    assert pair.at_time > 8.0 and pair.min_distance < 3.0


def test_the_joint_nlp_shares_the_detour_proven_and_cheaper() -> None:
    fleet = head_on()
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(60))
    joint = plan_joint(fleet, [OPTIONS] * 2, Budget(60), out)
    assert joint.scheme == "joint" and joint.proven
    assert joint.total_energy < out.total_energy
    scan = scanned(joint, fleet)
    assert scan[("a", "b")] >= 3.0 * (1 - 1e-6)
    assert joint.pairs[0].lower_bound <= scan[("a", "b")] + 1e-12
    for o in joint.outcomes:  # each proven as a plan among the other's joint plan
        assert o.plan.status == "optimal" and o.plan.resimulation.max_position_gap < 1e-2
        assert any(c.name in fleet.names for c in o.plan.clearance)
    # the one entry: auto runs it for a small fleet, prioritized does not
    assert plan_fleet(fleet, [OPTIONS] * 2, Budget(60)).scheme == "joint"
    assert plan_fleet(fleet, [OPTIONS] * 2, Budget(60), "prioritized").scheme == "prioritized"


def test_the_joint_nlp_keeps_the_start_when_horizons_differ() -> None:
    a, b = head_on().problems
    fleet = Fleet(("a", "b"), (a, replace(b, horizon=12.0)), 3.0)
    out = plan_prioritized(fleet, [OPTIONS] * 2, Budget(60))
    assert plan_joint(fleet, [OPTIONS] * 2, Budget(60), out) is out


def slow_and_fast() -> Fleet:
    """'slow' creeps 2 m across the middle of 'fast''s 20 m line (rotated off the axes), both
    in 10 s: slow planned first, fast goes round it at about 1.18 times its cost alone; fast
    first, slow steps aside for far less."""
    c, s = math.cos(0.3), math.sin(0.3)

    def at(x: float, y: float, heading: float) -> tuple[float, ...]:
        return (c * x - s * y, s * x + c * y, heading + 0.3, 0.0, 0.0, 0.0)

    slow = Problem(at(10, -1, math.pi / 2), at(10, 1, math.pi / 2), 10.0)
    fast = Problem(at(0, 0, 0), at(20, 0, 0), 10.0)
    return Fleet(("slow", "fast"), (slow, fast), 3.0)


def test_a_vehicle_that_costs_too_much_is_moved_earlier_when_the_fleet_is_cheaper() -> None:
    fleet = slow_and_fast()
    opts = [MethodOptions("collocation", PlanOptions(nodes=40), IndirectOptions())] * 2
    kept = plan_prioritized(fleet, opts, Budget(60), cost_ratio=math.inf)
    assert kept.proven and kept.order == (0, 1) and kept.swaps == 0
    alone = plan_alone(fleet, opts, Budget(60))
    ratio = kept.outcomes[1].plan.energy.objective / alone.outcomes[1].plan.energy.objective
    assert 1.1 < ratio < 1.5  # the default threshold leaves it
    assert plan_prioritized(fleet, opts, Budget(60)).order == (0, 1)
    swapped = plan_prioritized(fleet, opts, Budget(60), cost_ratio=1.1)
    assert swapped.order == (1, 0) and swapped.swaps == 1
    assert swapped.proven, swapped.failures(fleet.names)
    assert swapped.total_energy < kept.total_energy
    assert scanned(swapped, fleet)[("slow", "fast")] >= 3.0 * (1 - 1e-6)
    # fast first, slow costs many times its plan alone, but slow first costs the fleet more:
    # the swap is tried and not kept
    first = plan_prioritized(fleet, opts, Budget(60), order=(1, 0))
    assert first.outcomes[0].plan.energy.objective > 1.5 * alone.outcomes[0].plan.energy.objective
    assert first.order == (1, 0) and first.swaps == 0 and first.proven
    # no swap at all: the tries stay within max_swaps
    assert plan_prioritized(fleet, opts, Budget(60), max_swaps=0, cost_ratio=1.1).order == (0, 1)
