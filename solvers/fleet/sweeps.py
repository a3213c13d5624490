"""Best-response sweeps: a prioritized fleet's plans improved one vehicle at a time.

After prioritized planning the first vehicle has planned as if it were alone and the others
have gone round it. A sweep (Gauss-Seidel, in the planning order) plans each vehicle again
against the current plans of *all* the others (:func:`solvers.fleet.prioritized.plan_one`)
and keeps the new plan only when it is ``optimal`` (proven clear of the obstacles and of every
other vehicle's current plan), costs less, and every pair it is in is proven over both
horizons (:func:`solvers.fleet.pairs.check_pair`). The others are fixed while one is planned, so
every pair stays proven after each step and the total energy never rises: what a sweep
returns is a proven fleet whenever it was given one. The pairs are proven again at the end.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

from solvers.budget import Budget
from solvers.fleet.pairs import check_pair, check_pairs
from solvers.fleet.prioritized import FleetOutcome, plan_one, share
from solvers.fleet.problem import Fleet
from solvers.plan import MethodOptions, Outcome


def _apart(fleet: Fleet, k: int, new: Outcome, plans: Sequence[Outcome]) -> bool:
    """Vehicle k's new plan proven apart from every other's current plan over both horizons
    (its own certificate covers its horizon only)."""
    names, mine = fleet.names, new.plan.trajectory.states
    return all(
        check_pair(
            names[k], mine, names[j], o.plan.trajectory.states, fleet.required(k, j)
        ).satisfied
        for j, o in enumerate(plans)
        if j != k
    )


def improve(
    fleet: Fleet,
    outcome: FleetOutcome,
    options: Sequence[MethodOptions],
    budget: Budget,
    sweeps: int = 1,
) -> FleetOutcome:
    """``outcome`` improved by up to ``sweeps`` best-response sweeps within ``budget``
    (stopping early when a sweep changes nothing or the budget is spent)."""
    t0 = time.perf_counter()
    plans = list(outcome.outcomes)
    for _ in range(sweeps):
        changed = False
        for step, k in enumerate(outcome.order):
            if budget.expired():
                break
            others = [(i, plans[i]) for i in outcome.order if i != k]
            left = len(outcome.order) - step
            new = plan_one(fleet, k, others, options[k], share(budget, left))
            old = plans[k].plan
            cheaper = new.plan.energy.objective < old.energy.objective
            if new.plan.status == "optimal" and cheaper and _apart(fleet, k, new, plans):
                plans[k], changed = new, True
        if not changed:
            break
    pairs = check_pairs(fleet, [o.plan.trajectory.states for o in plans])
    seconds = outcome.seconds + time.perf_counter() - t0
    return replace(
        outcome, scheme=f"{outcome.scheme}+sweeps", outcomes=tuple(plans), pairs=pairs,
        seconds=seconds,
    )  # fmt: skip
