"""The one entry of fleet planning: which schemes run, decided here only.

The rule (``bench/fleet.py``, docs/guide/fleet.md): the prioritized plans first (they are
proven, and the joint NLP starts from them), then best-response sweeps when asked, then the
joint NLP for fleets of at most :data:`JOINT_UP_TO` vehicles with one horizon (``auto``), or
whenever asked (``joint``); a joint answer is kept only when proven and cheaper.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from solvers.budget import Budget
from solvers.fleet.joint import plan_joint
from solvers.fleet.prioritized import FleetOutcome, plan_prioritized
from solvers.fleet.problem import Fleet
from solvers.fleet.sweeps import improve
from solvers.plan import MethodOptions

Scheme = Literal["auto", "prioritized", "joint"]
#: ``auto`` runs the joint NLP for fleets of at most this many vehicles.
JOINT_UP_TO = 8


def plan_fleet(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    scheme: Scheme = "auto",
    sweeps: int = 0,
) -> FleetOutcome:
    """Plan ``fleet`` by ``scheme`` (see the module); ``options`` per vehicle."""
    outcome = plan_prioritized(fleet, options, budget)
    if sweeps:
        outcome = improve(fleet, outcome, options, budget, sweeps)
    joint = scheme == "joint" or (scheme == "auto" and fleet.size <= JOINT_UP_TO)
    if joint and not budget.expired():
        outcome = plan_joint(fleet, options, budget, outcome)
    return outcome
