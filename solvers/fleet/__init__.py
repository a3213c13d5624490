"""Fleets: several vehicles planned together, every pair kept apart in continuous time.

* :mod:`.problem` -- :class:`Fleet`: the vehicles' problems (shared obstacles), their names
  and the separation of each pair;
* :mod:`.pairs` -- the pairwise proof: each pair's distance bounded by the moving-centre branch
  and bound (:mod:`solvers.certify.clearance`) on the two plans' own interpolants;
* :mod:`.prioritized` -- prioritized planning (each vehicle planned against the ones before
  it as moving obstacles, the order improved by swaps when one fails) and the vehicles planned
  alone (what the separation costs is measured against them);
* :mod:`.sweeps` -- best-response sweeps: each vehicle planned again against all the others'
  current plans, kept when proven and cheaper (the fleet stays proven, its energy falls).
"""

from __future__ import annotations

from solvers.fleet.pairs import PairReport, check_pairs
from solvers.fleet.prioritized import FleetOutcome, plan_alone, plan_prioritized
from solvers.fleet.problem import Fleet
from solvers.fleet.sweeps import improve

__all__ = [
    "Fleet",
    "FleetOutcome",
    "PairReport",
    "check_pairs",
    "improve",
    "plan_alone",
    "plan_prioritized",
]
