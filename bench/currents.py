"""The cost of a plan in a water current: a uniform current given by its numbers against the
same current compiled into the dynamics (the baseline: how every field is planned), in one run.

Case 1 in ``--currents`` fresh uniform currents (random, up to 0.3 m/s), each planned twice,
interleaved: once as given (a uniform field: one NLP and one set of shooting functions for
all of them, the numbers as parameters) and once written as a field that varies in space by a
negligible 1e-12 * x (compiled into the NLP and the shooting functions, built per field).
Prints process CPU times (collocation, then the indirect method from its plan) as medians,
the ratio, and the largest objective difference between the two forms. Still water is
planned first, so the shared parts are built before anything is timed.

    OMP_NUM_THREADS=1 .venv/bin/python bench/currents.py --currents 8
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")  # the VM in both forms: like with like
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.indirect.method import IndirectOptions, solve_indirect
from solvers.model.current import compile_current
from solvers.model.problem import Problem
from tests.problems import case1


def timed(problem: Problem) -> tuple[float, float, float, float]:
    """(collocation CPU s, indirect CPU s, collocation objective, indirect objective)."""
    t0 = time.process_time()
    plan = plan_collocation(problem, PlanOptions())
    t1 = time.process_time()
    ind = solve_indirect(problem, plan, IndirectOptions())
    t2 = time.process_time()
    if plan.status != "optimal" or not ind.converged:
        raise SystemExit(f"not solved: {plan.status}, indirect {ind.converged}")
    return t1 - t0, t2 - t1, plan.trajectory.objective, ind.objective


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--currents", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    base = case1()
    timed(base)
    rng = np.random.default_rng(args.seed)
    rows: dict[str, list[tuple[float, float, float, float]]] = {"uniform": [], "field": []}
    for _ in range(args.currents):
        vx, vy = (round(float(v), 4) for v in rng.uniform(-0.3, 0.3, 2))
        forms = {
            "uniform": compile_current(vx, vy),
            "field": compile_current(f"{vx} + 1e-12*x", vy),
        }
        for name, current in forms.items():
            rows[name].append(timed(replace(base, current=current)))
    print(f"load average {os.getloadavg()[0]:.2f}; {args.currents} fresh uniform currents")
    print(f"{'form':<10}{'collocation CPU s':>20}{'indirect CPU s':>18}")
    med = {}
    for name, got in rows.items():
        med[name] = (statistics.median(r[0] for r in got), statistics.median(r[1] for r in got))
        print(f"{name:<10}{med[name][0]:>20.3f}{med[name][1]:>18.3f}")
    print(
        f"field / uniform: collocation {med['field'][0] / med['uniform'][0]:.1f} x, "
        f"indirect {med['field'][1] / med['uniform'][1]:.1f} x"
    )
    gaps = [
        abs(u[k] - f[k]) / f[k]
        for u, f in zip(rows["uniform"], rows["field"], strict=True)
        for k in (2, 3)
    ]
    print(f"largest relative objective difference between the forms: {max(gaps):.2e}")


if __name__ == "__main__":
    main()
