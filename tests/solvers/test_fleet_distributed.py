"""The distributed fleet (buffered half-planes): its rows at the points, its proof against
dense scans of the plans' own interpolants, and the same plans whichever map runs it."""

from __future__ import annotations

import itertools
import math

import numpy as np

from solvers.budget import Budget
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.planner import PlanOptions
from solvers.fleet import Fleet, FleetOutcome, plan_alone, plan_distributed, plan_fleet
from solvers.fleet.distributed import (
    MARGIN,
    VehicleTask,
    half_planes,
    positions,
    process_pool,
    solve_vehicle,
)
from solvers.fleet.schemes import runs_distributed
from solvers.indirect.options import IndirectOptions
from solvers.model.problem import Problem
from solvers.plan import MethodOptions

NODES = 30
OPTIONS = MethodOptions("collocation", PlanOptions(nodes=NODES), IndirectOptions())


def circle(n: int, radius: float = 6.0) -> Fleet:
    """n vehicles on a circle, each crossing to the opposite point in ``radius`` s (alone,
    every path meets every other at the centre)."""
    problems = []
    for k in range(n):
        a = 2 * math.pi * k / n + 0.3
        x, y = radius * math.cos(a), radius * math.sin(a)
        problems.append(Problem((x, y, 0, 0, 0, 0), (-x, -y, 0, 0, 0, 0), radius))
    return Fleet(tuple(f"v{k}" for k in range(n)), tuple(problems), 3.0)


def scanned(out: FleetOutcome, fleet: Fleet, samples: int = 4001) -> dict[tuple[int, int], float]:
    """Each pair's least distance over ``samples`` times of [0, T], from the interpolants."""
    t = np.linspace(0.0, max(p.horizon for p in fleet.problems), samples)
    pos = [o.plan.trajectory.states(np.minimum(t, o.plan.trajectory.states.tf))[:2]
           for o in out.outcomes]  # fmt: skip
    return {
        (i, j): float(np.min(np.hypot(*(pos[i] - pos[j]))))
        for i, j in itertools.combinations(range(fleet.size), 2)
    }


def test_three_vehicles_distributed_are_proven_and_never_closer_than_the_separation() -> None:
    fleet = circle(3)
    alone = plan_alone(fleet, [OPTIONS] * 3, Budget(60))
    assert not alone.proven  # they all meet at the centre
    out = plan_distributed(fleet, [OPTIONS] * 3, Budget(120), alone)
    assert out.scheme == "distributed" and out.proven
    assert all(o.plan.status == "optimal" for o in out.outcomes)
    for (i, j), least in scanned(out, fleet).items():
        assert least >= fleet.required(i, j) * (1 - 1e-6), (i, j, least)
    for pair in out.pairs:
        assert pair.satisfied and pair.lower_bound >= 3.0 * (1 - 1e-6)
    assert out.total_energy > alone.total_energy  # the separation costs something


def test_the_half_planes_are_opposite_for_the_two_vehicles_of_a_pair() -> None:
    fleet = circle(3)
    rng = np.random.default_rng(3)
    pos = [rng.normal(size=(2, 2 * NODES + 1)) for _ in range(3)]
    for keep_right in (False, True):
        n0, b0 = half_planes(fleet, 0, pos, keep_right=keep_right)
        n1, b1 = half_planes(fleet, 1, pos, keep_right=keep_right)
        np.testing.assert_allclose(np.hypot(n0[:, 0], n0[:, 1]), 1.0)
        np.testing.assert_allclose(n1[0], -n0[0])  # 1's row against 0, 0's row against 1
        # both rows at the midpoint leave half the buffered separation each
        mid = (pos[0] + pos[1]) / 2
        np.testing.assert_allclose(np.sum(n0[0] * mid, axis=0) - b0[0], -1.5 * (1 + MARGIN))
        np.testing.assert_allclose(np.sum(n1[0] * mid, axis=0) - b1[0], -1.5 * (1 + MARGIN))


def test_the_half_plane_rows_hold_at_the_points_and_keep_the_pair_apart() -> None:
    fleet = circle(2)
    alone = plan_alone(fleet, [OPTIONS] * 2, Budget(60))
    breaks = np.linspace(0.0, fleet.problems[0].horizon, NODES + 1)
    trs = [transcription(StructureKey.of(p, NODES, "hermite-simpson")) for p in fleet.problems]
    ws = [
        tr.initial_guess(breaks, o.plan.trajectory.states, o.plan.trajectory.controls, p)
        for tr, o, p in zip(trs, alone.outcomes, fleet.problems, strict=True)
    ]
    pos = [positions(tr, w) for tr, w in zip(trs, ws, strict=True)]
    assert np.min(np.hypot(*(pos[0] - pos[1]))) < 1.0  # alone they meet
    new = []
    for i, problem in enumerate(fleet.problems):
        normals, offsets = half_planes(fleet, i, pos, keep_right=True)
        answer = solve_vehicle(VehicleTask(problem, NODES, ws[i], normals, offsets, 30.0))
        assert answer.converged, answer.status
        p = positions(trs[i], answer.w)
        rows = np.sum(normals[0] * p, axis=0) - offsets[0]
        assert np.min(rows) >= -1e-6  # every point on its side of the half-plane
        new.append(p)
    # each on its side of one plane per point: the pair apart by the buffered separation
    assert np.min(np.hypot(*(new[0] - new[1]))) >= 3.0 * (1 + MARGIN) - 1e-6


def test_a_process_pool_gives_the_plans_of_the_sequential_map() -> None:
    fleet = circle(2)
    alone = plan_alone(fleet, [OPTIONS] * 2, Budget(60))
    seq = plan_distributed(fleet, [OPTIONS] * 2, Budget(120), alone, iterations=3)
    with process_pool(2) as pool:
        par = plan_distributed(fleet, [OPTIONS] * 2, Budget(120), alone, pool.map, iterations=3)
    assert seq.proven and par.proven
    t = np.linspace(0.0, fleet.problems[0].horizon, 1001)
    for a, b in zip(seq.outcomes, par.outcomes, strict=True):
        np.testing.assert_allclose(a.plan.trajectory.states(t), b.plan.trajectory.states(t),
                                   atol=1e-9)  # fmt: skip
    assert seq.total_energy == par.total_energy


def test_plan_fleet_runs_the_distributed_scheme_when_asked() -> None:
    fleet = circle(2)
    out = plan_fleet(fleet, [OPTIONS] * 2, Budget(120), "distributed")
    assert out.scheme == "distributed" and out.proven


def test_auto_runs_the_distributed_scheme_from_5_to_8_vehicles_only() -> None:
    assert [n for n in range(2, 17) if runs_distributed("auto", n)] == [5, 6, 7, 8]
    assert all(runs_distributed("distributed", n) for n in (2, 16))
    assert not any(runs_distributed(s, 6) for s in ("prioritized", "joint"))
