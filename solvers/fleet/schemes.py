"""The one entry of fleet planning: which schemes run, decided here only.

The rule (``auto``; measured by ``bench/fleet.py`` on 2, 4, 8 and 16 vehicles swapping
across a circle, docs/guide/fleet.md):

* up to :data:`DISTRIBUTED_FROM` - 1 (4) vehicles: the prioritized plans without the swaps on
  cost (they changed nothing at 2 and 4 vehicles, for 2 to 8 s), then the joint NLP from
  them: at 4 it answered 2.5 % less energy than the distributed scheme and 2.5 % less than the
  joint NLP started from the distributed fleet; at 2 all three tie;
* from :data:`DISTRIBUTED_FROM` (5) to :data:`JOINT_UP_TO` (8): the distributed scheme from
  the plans alone (buffered half-planes, :mod:`solvers.fleet.distributed`), then the joint
  NLP from its fleet: at 8 the lowest energy measured (1.32 times alone, against 1.42 by the
  joint NLP from the prioritized fleet and 1.49 by priorities) in a fifth of their time;
* beyond 8: the distributed scheme alone (the joint NLP is not run: at 16 it did not answer a
  cheaper proven fleet from the prioritized one).

When the distributed answer is not proven, the prioritized fleet is planned instead (with the
swaps on cost). ``prioritized`` runs the prioritized pass with the swaps on cost; ``joint``
that pass, then the joint NLP; ``distributed`` the distributed scheme only. Best-response
sweeps run only when asked (``sweeps``): they lost at every size. What lost: the sweeps; the
distributed scheme's process pool and Dask cluster on this 2-core machine shared with other
work (no faster than the sequential map at 8 vehicles; see the guide); the swaps on cost
before the joint NLP.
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
#: ... and starts from the distributed scheme (not the prioritized plans) from this many.
DISTRIBUTED_FROM = 5


def distributed(
    fleet: Fleet, options: Sequence[MethodOptions], budget: Budget, mapper: Mapper = map
) -> FleetOutcome:
    """The distributed scheme from the vehicles' plans alone; when its answer is not proven,
    the prioritized fleet (its time included)."""
    alone = plan_alone(fleet, options, budget)
    outcome = plan_distributed(fleet, options, budget, alone, mapper)
    if outcome.proven:
        return outcome
    prioritized = plan_prioritized(fleet, options, budget)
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
    if scheme == "distributed" or (auto and fleet.size >= DISTRIBUTED_FROM):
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
