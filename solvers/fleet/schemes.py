"""The one entry of fleet planning: which schemes run, decided here only.

The rule (``auto``; measured by ``bench/fleet.py`` on 2, 4, 8 and 16 vehicles swapping
across a circle, docs/guide/fleet.md):

* up to 4 vehicles (:data:`DISTRIBUTED_FROM` - 1): the prioritized plans, then the joint NLP
  from them. At 4 it answered 2.5 % less energy than the distributed scheme (and than the
  joint NLP started from the distributed fleet); at 2 all of them tie (the distributed
  scheme was a second quicker there, but its midpoints share every detour equally, which the
  joint NLP does not have to);
* from 5 to 8 vehicles (:data:`DISTRIBUTED_FROM` to :data:`JOINT_UP_TO`): the distributed
  scheme from the plans alone (buffered half-planes, :mod:`solvers.fleet.distributed`), then
  the joint NLP from its fleet. At 8: 1.32 times the energy alone, the least measured
  (1.42 by the joint NLP from the prioritized fleet, 1.49 by priorities), in a third of the
  joint NLP's time from the prioritized fleet;
* beyond 8: the prioritized plans only. At 16 the distributed scheme lost: its first
  iteration from the plans alone (all sixteen meeting at the centre) was infeasible for every
  vehicle, and the joint NLP did not answer a cheaper proven fleet from the prioritized one.

``auto`` runs the prioritized pass without the swaps on cost: at 2 and 4 vehicles they kept
no swap, for 1.7 and 7.8 s more; at 8 they kept three, 2.9 % less energy for 5 times the
time (96 s more). ``prioritized`` (and ``joint``, whose start it is) run them. When the
distributed answer is not proven, the prioritized fleet is planned instead. ``distributed``
runs the distributed scheme only. Best-response sweeps run only when asked (``sweeps``):
they saved nothing at 2, 4 and 8 vehicles. The distributed scheme's parallel maps did not win
clearly on this 2-core machine shared with other work: at 8 vehicles a pool of 2 processes
took 36, 12 and 23 s against the sequential map's 26, 34 and 27 s in three runs, Dask's two
workers 45, 15 and 31 s (the guide); the service's worker runs the solves one after the other
unless the setting ``fleet_processes`` asks for a pool.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from solvers.budget import Budget
from solvers.fleet.distributed import Mapper, plan_distributed
from solvers.fleet.joint import plan_joint
from solvers.fleet.prioritized import COST_RATIO, FleetOutcome, plan_alone, plan_prioritized
from solvers.fleet.problem import Fleet
from solvers.fleet.sweeps import improve
from solvers.plan import MethodOptions

Scheme = Literal["auto", "prioritized", "joint", "distributed"]
#: ``auto`` runs the joint NLP for fleets of at most this many vehicles ...
JOINT_UP_TO = 8
#: ... started from the distributed fleet (not the prioritized one) from this many.
DISTRIBUTED_FROM = 5


def runs_distributed(scheme: Scheme, size: int) -> bool:
    """Whether ``scheme`` runs the distributed scheme for a fleet of ``size`` vehicles."""
    return scheme == "distributed" or (scheme == "auto" and DISTRIBUTED_FROM <= size <= JOINT_UP_TO)


def distributed(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    mapper: Mapper = map,
    cost_ratio: float = COST_RATIO,
) -> FleetOutcome:
    """The distributed scheme from the vehicles' plans alone; when its answer is not proven,
    the prioritized fleet (swaps on cost above ``cost_ratio``; its time included)."""
    alone = plan_alone(fleet, options, budget)
    outcome = plan_distributed(fleet, options, budget, alone, mapper)
    if outcome.proven:
        return outcome
    prioritized = plan_prioritized(fleet, options, budget, cost_ratio=cost_ratio)
    return FleetOutcome(
        prioritized.scheme, prioritized.order, prioritized.outcomes, prioritized.pairs,
        prioritized.swaps, prioritized.seconds + outcome.seconds,
    )  # fmt: skip


def plan_fleet(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    scheme: Scheme = "auto",
    sweeps: int = 0,
    mapper: Mapper = map,
) -> FleetOutcome:
    """Plan ``fleet`` by ``scheme`` (see the module); ``options`` per vehicle; ``mapper`` runs
    the distributed scheme's per-vehicle solves (default: one after the other)."""
    auto = scheme == "auto"
    joint = scheme == "joint" or (auto and fleet.size <= JOINT_UP_TO)
    if runs_distributed(scheme, fleet.size):
        outcome = distributed(fleet, options, budget, mapper)
    else:
        outcome = plan_prioritized(
            fleet, options, budget, cost_ratio=math.inf if auto else COST_RATIO
        )
    if sweeps and not budget.expired():
        outcome = improve(fleet, outcome, options, budget, sweeps)
    if joint and not budget.expired():
        outcome = plan_joint(fleet, options, budget, outcome)
    return outcome
