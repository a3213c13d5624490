"""Fleets: planning time and total energy of each scheme for 2, 4, 8 (and 16) vehicles.

    .venv/bin/python bench/fleet.py [--sizes 2 4 8 16] [--json FILE]

The scenario: n vehicles evenly on a circle of radius R = max(6, 1.2 n) m, each crossing to the
opposite point in T = R s (about 2 m/s), separation 3 m, still water, NEROV, no obstacles (every
path alone meets every other at the centre). Each size is planned in this process
(compiled functions off, one BLAS thread) by

* ``alone``: each vehicle as if the others were not there (the energy without separation;
  its pairs are proven or not like any fleet's: they all meet at the centre);
* ``prioritized``: each vehicle against the plans of the ones before it, swaps on failure;
* ``prioritized+sweeps``: that, improved by ``--sweeps`` best-response sweeps (each vehicle
  planned again against all the others' plans, kept when proven and cheaper); its time
  includes the prioritized pass;
* ``joint``: one NLP of all the vehicles and the pairs' rows, started from the prioritized
  plans (its time includes the prioritized pass; ``prioritized`` is printed again when the
  joint answer was not proven or not cheaper).

Printed per size and scheme: the wall time of planning and proving (s), the per-vehicle time,
the total energy (N^2 s) and its ratio to ``alone`` (what the separation costs), whether all
of it is proven, the closest pair's distance, and the swaps. A script, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solvers.budget import Budget  # noqa: E402
from solvers.direct.planner import PlanOptions  # noqa: E402
from solvers.fleet import (  # noqa: E402
    Fleet,
    FleetOutcome,
    improve,
    plan_alone,
    plan_joint,
    plan_prioritized,
)
from solvers.indirect.options import IndirectOptions  # noqa: E402
from solvers.model.problem import Problem  # noqa: E402
from solvers.plan import MethodOptions  # noqa: E402

SEPARATION = 3.0


def circle_swap(n: int) -> Fleet:
    """n vehicles on a circle, each crossing to the opposite point (see the module)."""
    radius = max(6.0, 1.2 * n)
    problems = []
    for k in range(n):
        a = 2 * math.pi * k / n + 0.3  # off the axes: no vehicle alone on a pure surge line
        x, y = radius * math.cos(a), radius * math.sin(a)
        problems.append(Problem((x, y, 0, 0, 0, 0), (-x, -y, 0, 0, 0, 0), radius))
    return Fleet(tuple(f"v{k}" for k in range(n)), tuple(problems), SEPARATION)


def row(n: int, out: FleetOutcome, alone_energy: float) -> dict[str, Any]:
    closest = out.closest
    return {
        "vehicles": n,
        "scheme": out.scheme,
        "seconds": round(out.seconds, 2),
        "per_vehicle": round(out.seconds / n, 2),
        "total_energy": round(out.total_energy),
        "energy_ratio": round(out.total_energy / alone_energy, 4),
        "proven": out.proven,
        "closest_m": None if closest is None else round(closest.min_distance, 4),
        "swaps": out.swaps,
        "not_optimal": sum(o.plan.status != "optimal" for o in out.outcomes),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--sweeps", type=int, default=2)
    args = parser.parse_args()
    options = MethodOptions("collocation", PlanOptions(), IndirectOptions())
    rows = []
    header = (
        "n  scheme                time s  per veh s  energy N^2 s   ratio  proven  closest m  swaps"
    )
    print(header)
    for n in args.sizes:
        fleet = circle_swap(n)
        opts = [options] * n
        alone = plan_alone(fleet, opts, Budget(600))
        prio = plan_prioritized(fleet, opts, Budget(600))
        swept = improve(fleet, prio, opts, Budget(600), sweeps=args.sweeps)
        joint = plan_joint(fleet, opts, Budget(600), prio)
        for out in (alone, prio, swept, joint):
            r = row(n, out, alone.total_energy)
            rows.append(r)
            print(
                f"{n:<2} {r['scheme']:<21} {r['seconds']:>6} {r['per_vehicle']:>10} "
                f"{r['total_energy']:>13} {r['energy_ratio']:>7} {r['proven']!s:>7} "
                f"{r['closest_m']:>10} {r['swaps']:>6}",
                flush=True,
            )
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
