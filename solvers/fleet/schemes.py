"""The one entry of fleet planning: which schemes run, decided here only.

The rule (measured by ``bench/fleet.py``, docs/guide/fleet.md): RULE_PENDING
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from solvers.budget import Budget
from solvers.fleet.distributed import Mapper, plan_distributed
from solvers.fleet.joint import plan_joint
from solvers.fleet.prioritized import FleetOutcome, plan_alone, plan_prioritized
from solvers.fleet.problem import Fleet
from solvers.fleet.sweeps import improve
from solvers.plan import MethodOptions

Scheme = Literal["auto", "prioritized", "joint", "distributed"]
#: ``auto`` runs the joint NLP for fleets of at most this many vehicles ...
JOINT_UP_TO = 4
#: ... and the distributed scheme for larger ones.
DISTRIBUTED_FROM = JOINT_UP_TO + 1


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
    if scheme == "distributed" or (scheme == "auto" and fleet.size >= DISTRIBUTED_FROM):
        outcome = distributed(fleet, options, budget, mapper)
    else:
        outcome = plan_prioritized(fleet, options, budget)
    if sweeps and not budget.expired():
        outcome = improve(fleet, outcome, options, budget, sweeps)
    joint = scheme == "joint" or (scheme == "auto" and fleet.size <= JOINT_UP_TO)
    if joint and not budget.expired():
        outcome = plan_joint(fleet, options, budget, outcome)
    return outcome
