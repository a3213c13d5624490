"""Fleets: several vehicles planned together, every pair kept apart in continuous time.

* :mod:`.problem` -- :class:`Fleet`: the vehicles' problems (shared obstacles), their names
  and the separation of each pair;
* :mod:`.pairs` -- the pairwise proof: each pair's distance bounded by the moving-centre branch
  and bound (:mod:`solvers.certify.clearance`) on the two plans' own interpolants;
* :mod:`.prioritized` -- prioritized planning (each vehicle planned against the ones before
  it as moving obstacles, the order improved by swaps when one fails or costs too much) and
  the vehicles planned alone (what the separation costs is measured against them);
* :mod:`.joint` -- one joint NLP (every vehicle's collocation, the pairs as rows) started from
  the prioritized fleet, kept when proven and cheaper;
* :mod:`.distributed` -- decoupled sequential convex programming: every vehicle its own NLP
  with buffered half-plane rows against the others' last iterate, the solves of an iteration
  independent (a process pool, a Dask cluster), the last iterates proven;
* :mod:`.schemes` -- the one entry, :func:`plan_fleet`: which schemes run (the rule);
* :mod:`.sweeps` -- best-response sweeps: each vehicle planned again against all the others'
  current plans, kept when proven and cheaper (the fleet stays proven, its energy falls).
"""

from __future__ import annotations

from solvers.fleet.distributed import plan_distributed
from solvers.fleet.joint import plan_joint
from solvers.fleet.pairs import PairReport, check_pairs
from solvers.fleet.prioritized import FleetOutcome, plan_alone, plan_prioritized
from solvers.fleet.problem import Fleet
from solvers.fleet.schemes import DISTRIBUTED_FROM, JOINT_UP_TO, plan_fleet
from solvers.fleet.sweeps import improve

__all__ = [
    "DISTRIBUTED_FROM",
    "JOINT_UP_TO",
    "Fleet",
    "FleetOutcome",
    "PairReport",
    "check_pairs",
    "improve",
    "plan_alone",
    "plan_distributed",
    "plan_fleet",
    "plan_joint",
    "plan_prioritized",
]
