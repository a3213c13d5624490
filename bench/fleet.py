"""Fleets: planning time and total energy of each scheme for 2, 4, 8 (and 16) vehicles.

    .venv/bin/python bench/fleet.py [--sizes 2 4 8 16] [--json FILE] [--sweeps 2] [--no-dask]
        [--only-distributed]

The scenario: n vehicles evenly on a circle of radius R = max(6, 1.2 n) m, each crossing to the
opposite point in T = R s (about 2 m/s), separation 3 m, still water, NEROV, no obstacles (every
path alone meets every other at the centre). Each size is planned in this process
(compiled functions off, one BLAS thread) by

* ``alone``: each vehicle as if the others were not there (the energy without separation;
  its pairs are proven or not like any fleet's: they all meet at the centre);
* ``prioritized``: each vehicle against the plans of the ones before it, swaps on failure and
  on cost (a vehicle dearer than 1.5 times its plan alone tried one place earlier), then
  the same without the swaps on cost (``no swaps on cost``);
* ``prioritized+sweeps``: that, improved by ``--sweeps`` best-response sweeps (each vehicle
  planned again against all the others' plans, kept when proven and cheaper); its time
  includes the prioritized pass;
* ``joint``: one NLP of all the vehicles and the pairs' rows, started from the prioritized
  plans (its time includes the prioritized pass; ``prioritized`` is printed again when the
  joint answer was not proven or not cheaper);
* ``distributed``: buffered half-planes (:mod:`solvers.fleet.distributed`) from the plans
  alone, each iteration's per-vehicle solves one after the other (``map``), then the same on a
  pool of 2 processes (``2 processes``: a ``ProcessPoolExecutor`` of spawned processes, one
  BLAS thread each, started and warmed before the clock), and on a Dask ``LocalCluster`` of 2
  single-threaded worker processes (``dask 2``, started before the clock; ``--no-dask`` leaves
  it out); their times include the plans alone;
* ``joint (from distributed)``: the joint NLP started from the distributed fleet instead.

``--only-distributed`` runs the plans alone and the distributed rows only (for 16 vehicles,
where the prioritized pass alone takes minutes).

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
from dataclasses import replace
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
from solvers.fleet.distributed import Mapper, one_thread, plan_distributed, process_pool  # noqa: E402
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


def row(n: int, out: FleetOutcome, alone_energy: float, label: str = "") -> dict[str, Any]:
    closest = out.closest
    return {
        "vehicles": n,
        "scheme": out.scheme + (f" ({label})" if label else ""),
        "seconds": round(out.seconds, 2),
        "per_vehicle": round(out.seconds / n, 2),
        "total_energy": round(out.total_energy),
        "energy_ratio": round(out.total_energy / alone_energy, 4),
        "proven": out.proven,
        "closest_m": None if closest is None else round(closest.min_distance, 4),
        "swaps": out.swaps,
        "not_optimal": sum(o.plan.status != "optimal" for o in out.outcomes),
    }


def mappers(dask: bool) -> tuple[dict[str, Mapper], list[Any]]:
    """The parallel mappers (started and warmed), and what to close after."""
    pool = process_pool(2)
    list(pool.map(abs, [0, 0]))  # the workers started before the clock
    found: dict[str, Mapper] = {"2 processes": pool.map}
    closing: list[Any] = [pool]
    if dask:
        from dask.distributed import Client, LocalCluster

        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
        client.run(one_thread)

        def dask_map(f: Any, items: Any) -> list[Any]:
            return list(client.gather(client.map(f, list(items), pure=False)))

        found["dask 2"] = dask_map
        closing += [client, cluster]
    return found, closing


def schemes(
    fleet: Fleet,
    opts: list[MethodOptions],
    sweeps: int,
    parallel: dict[str, Mapper],
    only_distributed: bool = False,
) -> list[tuple[FleetOutcome, str]]:
    """Every scheme's fleet (see the module), with its label; with ``only_distributed``
    the plans alone and the distributed rows only."""
    alone = plan_alone(fleet, opts, Budget(600))
    out = [(alone, "")]
    if not only_distributed:
        prio = plan_prioritized(fleet, opts, Budget(600))
        plain = plan_prioritized(fleet, opts, Budget(600), cost_ratio=math.inf)
        out += [(prio, ""), (plain, "no swaps on cost")]
        if sweeps:
            out.append((improve(fleet, prio, opts, Budget(600), sweeps=sweeps), ""))
        out.append((plan_joint(fleet, opts, Budget(600), prio), ""))
    dist = plan_distributed(fleet, opts, Budget(600), alone)
    out.append(_named(dist, "map"))
    for label, mapper in parallel.items():
        out.append(_named(plan_distributed(fleet, opts, Budget(600), alone, mapper), label))
    joint = plan_joint(fleet, opts, Budget(600), dist)
    out.append((joint, "from distributed") if joint is not dist else (dist, "joint fell back"))
    return out


def _named(out: FleetOutcome, label: str) -> tuple[FleetOutcome, str]:
    """A distributed row, named so also when its answer was not proven (the start returned)."""
    if out.scheme == "distributed":
        return out, label
    return replace(out, scheme="distributed"), f"{label}; not proven: the {out.scheme} start"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--sweeps", type=int, default=2)
    parser.add_argument("--no-dask", action="store_true")
    parser.add_argument("--only-distributed", action="store_true")
    args = parser.parse_args()
    options = MethodOptions("collocation", PlanOptions(), IndirectOptions())
    parallel, closing = mappers(not args.no_dask)
    rows = []
    print(
        "n  scheme                          time s  per veh s  energy N^2 s   ratio  proven  "
        "closest m  swaps"
    )
    try:
        for n in args.sizes:
            fleet = circle_swap(n)
            found = schemes(fleet, [options] * n, args.sweeps, parallel, args.only_distributed)
            alone_energy = found[0][0].total_energy
            for out, label in found:
                r = row(n, out, alone_energy, label)
                rows.append(r)
                print(
                    f"{n:<2} {r['scheme']:<31} {r['seconds']:>6} {r['per_vehicle']:>10} "
                    f"{r['total_energy']:>13} {r['energy_ratio']:>7} {r['proven']!s:>7} "
                    f"{r['closest_m']:>10} {r['swaps']:>6}",
                    flush=True,
                )
            if args.json is not None:
                args.json.write_text(json.dumps(rows, indent=1) + "\n")
    finally:
        for thing in reversed(closing):
            if hasattr(thing, "shutdown"):
                thing.shutdown()
            else:
                thing.close()


if __name__ == "__main__":
    main()
