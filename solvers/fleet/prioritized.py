"""Prioritized planning of a fleet, and its vehicles planned alone.

Prioritized planning (Erdmann and Lozano-Perez, "On multiple moving objects", 1987): the
vehicles are planned one at a time in an order, each by the one planner
(:func:`solvers.plan.plan`) among the shared obstacles and, as moving keep-outs, the plans of
the vehicles before it (:func:`solvers.obstacles.other_vehicle`: a circle of the pair's
separation about that plan's own interpolant). Each vehicle's plan is then proven as any plan
(its certificate includes the vehicles before it); every pair is proven again on the final
plans (:func:`solvers.fleet.pairs.check_pairs`).

The order: the request's, the vehicles that arrive earlier first (a vehicle planned later
then keeps clear of an earlier one over its whole horizon, the earlier one held at its goal
after its arrival), improved by swaps. When a vehicle's plan is not ``optimal`` (it could
not get past the ones before it), it is moved one place earlier and the plans from there on are
made again, at most ``max_swaps`` times; a vehicle that still fails keeps its plan, and the
answer names what is not proven.

Then swaps on cost: when a vehicle's plan costs more than :data:`COST_RATIO` (1.5) times its
plan alone (it went round the ones before it), it is tried one place earlier and the plans
from there on are made again; the new order is kept only when the whole fleet is proven and
costs less, the dearest vehicle (by that ratio) first. Every change of order kept, on failure
or on cost, counts in ``swaps``, and the tries together stay within ``max_swaps``. The plans
alone are made for this only (the first vehicle's plan is its plan alone already).

Each vehicle's solve gets an equal share of what is left of the budget.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

from solvers.budget import Budget
from solvers.fleet.pairs import PairReport, check_pairs
from solvers.fleet.problem import Fleet
from solvers.obstacles import other_vehicle
from solvers.plan import MethodOptions, Outcome, plan

#: the least share (s) of the budget a vehicle's solve gets.
MIN_SHARE = 0.5
#: a vehicle whose plan costs more than this many times its plan alone is tried one place
#: earlier (swaps on cost).
COST_RATIO = 1.5


@dataclass(frozen=True)
class FleetOutcome:
    """What a fleet's planning answers.

    Attributes
    ----------
    scheme : ``"prioritized"`` or ``"alone"`` (each vehicle as if the others were not there).
    order : the order the vehicles were planned in (indices into the fleet).
    outcomes : each vehicle's outcome, in the fleet's order.
    pairs : every pair's proof, pairs (i, j) i < j.
    swaps : how many times the order was changed.
    seconds : the wall time of planning and proving (s).
    """

    scheme: str
    order: tuple[int, ...]
    outcomes: tuple[Outcome, ...]
    pairs: tuple[PairReport, ...]
    swaps: int
    seconds: float

    @property
    def proven(self) -> bool:
        """Every vehicle's plan ``optimal`` and every pair's separation proven."""
        vehicles = all(o.plan.status == "optimal" for o in self.outcomes)
        return vehicles and all(p.satisfied for p in self.pairs)

    @property
    def closest(self) -> PairReport | None:
        """The pair that comes closest (None for a fleet of one)."""
        return min(self.pairs, key=lambda p: p.min_distance, default=None)

    @property
    def total_energy(self) -> float:
        """The sum of the vehicles' objectives, integral (X^2 + Y^2 + Z^2) dt (N^2 s)."""
        return float(sum(o.plan.energy.objective for o in self.outcomes))

    def failures(self, names: Sequence[str]) -> list[str]:
        """What is not proven: each vehicle's plan that is not optimal, each pair."""
        out = [
            f"vehicle {names[i]!r}: {o.plan.status}: {o.plan.message}"
            for i, o in enumerate(self.outcomes)
            if o.plan.status != "optimal"
        ]
        return out + [f for p in self.pairs if (f := p.failure()) is not None]


def share(budget: Budget, left: int) -> Budget:
    """An equal share of what is left of ``budget`` for one of ``left`` solves."""
    return Budget(max(MIN_SHARE, budget.remaining() / max(1, left)))


def plan_one(
    fleet: Fleet, k: int, before: Sequence[tuple[int, Outcome]], opts: MethodOptions, b: Budget
) -> Outcome:
    """Vehicle k among the shared obstacles and the plans of the vehicles ``before`` it."""
    problem = fleet.problems[k]
    others = tuple(
        other_vehicle(fleet.names[i], o.plan.trajectory.states, fleet.required(i, k))
        for i, o in before
    )
    return plan(replace(problem, obstacles=(*problem.obstacles, *others)), opts, b)


def _plan_from(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    sequence: list[int],
    done: list[tuple[int, Outcome]],
    swaps: int,
    limit: int,
) -> tuple[list[tuple[int, Outcome]], int]:
    """The pass from the plans ``done`` (the first of ``sequence``, which it may reorder):
    each next vehicle against the ones before it, moved one place earlier when it fails
    (counted in the swaps, at most ``limit``); the plans in order and the swaps."""
    done = list(done)
    while len(done) < fleet.size:
        pos = len(done)
        k = sequence[pos]
        out = plan_one(fleet, k, done, options[k], share(budget, fleet.size - pos))
        if out.plan.status != "optimal" and pos > 0 and swaps < limit and not budget.expired():
            sequence[pos - 1], sequence[pos] = sequence[pos], sequence[pos - 1]
            swaps += 1
            done.pop()  # the one before is planned again after it
            continue
        done.append((k, out))
    return done, swaps


def _outcome(
    fleet: Fleet, sequence: Sequence[int], done: Sequence[tuple[int, Outcome]], swaps: int,
    t0: float,
) -> FleetOutcome:  # fmt: skip
    """The fleet of the plans ``done``, every pair proven."""
    outcomes = dict(done)
    ordered = tuple(outcomes[i] for i in range(fleet.size))
    pairs = check_pairs(fleet, [o.plan.trajectory.states for o in ordered])
    return FleetOutcome(
        "prioritized", tuple(sequence), ordered, pairs, swaps, time.perf_counter() - t0
    )


def _costly(
    fleet: Fleet, done: Sequence[tuple[int, Outcome]], alone: Sequence[float], ratio: float
) -> list[int]:
    """The places (>= 1) whose vehicle's plan costs more than ``ratio`` times its plan alone
    (``alone``, N^2 s, in the fleet's order), the dearest (by that ratio) first."""
    worst = sorted(
        ((o.plan.energy.objective / max(alone[k], 1e-12), pos) for pos, (k, o) in enumerate(done)),
        reverse=True,
    )
    return [pos for r, pos in worst if pos > 0 and r > ratio]


def plan_prioritized(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    order: Sequence[int] | None = None,
    max_swaps: int | None = None,
    cost_ratio: float = COST_RATIO,
) -> FleetOutcome:
    """Plan the fleet by priorities (see the module); ``options`` per vehicle, in the fleet's
    order; ``order`` the first priorities (default: the fleet's order, earlier arrivals first);
    ``cost_ratio`` the swaps on cost' threshold (inf: none)."""
    t0 = time.perf_counter()
    if order is None:
        order = sorted(range(fleet.size), key=lambda i: fleet.problems[i].horizon)
    sequence = list(order)
    limit = fleet.size if max_swaps is None else max_swaps
    done, swaps = _plan_from(fleet, options, budget, sequence, [], 0, limit)
    best = _outcome(fleet, sequence, done, swaps, t0)
    if not best.proven or not math.isfinite(cost_ratio) or swaps >= limit:
        return best
    first, first_plan = done[0]
    alone = [
        first_plan.plan.energy.objective
        if k == first
        else plan(fleet.problems[k], options[k], share(budget, fleet.size)).plan.energy.objective
        for k in range(fleet.size)
    ]
    tries = swaps
    costly = _costly(fleet, done, alone, cost_ratio)
    while costly and tries < limit and not budget.expired():
        pos, tries = costly.pop(0), tries + 1
        trial = list(best.order)
        trial[pos - 1], trial[pos] = trial[pos], trial[pos - 1]
        prefix = [(k, best.outcomes[k]) for k in trial[: pos - 1]]
        plans, n = _plan_from(fleet, options, budget, trial, prefix, best.swaps + 1, limit)
        out = _outcome(fleet, trial, plans, n, t0)
        if out.proven and out.total_energy < best.total_energy:
            best, done = out, plans
            costly = _costly(fleet, done, alone, cost_ratio)
    return replace(best, seconds=time.perf_counter() - t0)


def plan_alone(fleet: Fleet, options: Sequence[MethodOptions], budget: Budget) -> FleetOutcome:
    """Each vehicle planned as if the others were not there (the energy the separation costs
    is measured against it; its pairs are proven or not like any fleet's)."""
    t0 = time.perf_counter()
    ordered = tuple(
        plan(p, options[k], share(budget, fleet.size - k)) for k, p in enumerate(fleet.problems)
    )
    pairs = check_pairs(fleet, [o.plan.trajectory.states for o in ordered])
    order = tuple(range(fleet.size))
    return FleetOutcome("alone", order, ordered, pairs, 0, time.perf_counter() - t0)
