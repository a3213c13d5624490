"""Benchmark of the learned costate models (ICS) on the paper's ICS case.

    .venv/bin/python bench/ics.py [--samples 40] [--held-out 10] [--out bench/results-ics.json]

Trains a model for goals in x [9.5, 10.5], y [12.5, 13.5] (exact BVP solutions), then on
held-out goals in that region (a scrambled Halton set, disjoint from the training points):

1. ICS latency: predict + integrate (median over repeats), against the paper's 1.5 s;
2. terminal error |x(T) - goal| of the integrated prediction, against the paper's ~0.2 m;
3. time to a verified optimal plan by Newton: from the ICS prediction (polish), from a cold
   start (straight line, zero costates, barrier continuation) and from the collocation
   multipliers (the service's default; the collocation time counted too).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from schemas.plan import PlanRequest
from service.work.planning import build_problem
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.ics.data import TrainSettings, train
from solvers.ics.scenario import GoalRegion, with_goal
from solvers.ics.use import forward_trajectory_plan, ics_forward, polish
from solvers.indirect.method import IndirectOptions, indirect_plan

ROOT = Path(__file__).resolve().parent.parent
REGION = GoalRegion((9.5, 10.5), (12.5, 13.5))
PAPER_TIME = 1.5
PAPER_ERROR = float(np.hypot(10.2 - 10.0, 13.1 - 13.0))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--held-out", type=int, default=10)
    ap.add_argument("--newton-goals", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results-ics.json"))
    args = ap.parse_args()

    body = json.loads((ROOT / "examples" / "ics.json").read_text())
    body["method"] = "indirect"
    problem = build_problem(PlanRequest.model_validate(body))
    t0 = time.perf_counter()
    model = train(problem, REGION, TrainSettings(samples=args.samples), model_id="bench")
    train_time = time.perf_counter() - t0
    print(f"trained on {model.meta['samples']} goals in {train_time:.1f} s", flush=True)

    goals = REGION.lo + qmc.Halton(d=2, scramble=True, seed=7).random(args.held_out) * REGION.span
    latency, errors, gaps, plan_times = [], [], [], []
    opts = PlanOptions(samples=201)
    for gx, gy in goals:
        p = with_goal(problem, float(gx), float(gy))
        ics_forward(model, p)  # first call builds the integrator
        runs = []
        for _ in range(args.repeats):
            fwd = ics_forward(model, p)
            runs.append(fwd.predict_time + fwd.integrate_time)
        latency.append(statistics.median(runs))
        errors.append(fwd.terminal_error)
        gaps.append(fwd.knot_gap)
        t = time.perf_counter()
        forward_trajectory_plan(model, p, opts, fwd)
        plan_times.append(time.perf_counter() - t)

    newton: list[dict[str, Any]] = []
    for gx, gy in goals[: args.newton_goals]:
        p = with_goal(problem, float(gx), float(gy))
        row: dict[str, Any] = {"goal": [float(gx), float(gy)]}
        t = time.perf_counter()
        fwd = ics_forward(model, p)
        plan, res = polish(model, p, opts, fwd)
        row["ics"] = _row(plan.status, res.iterations, time.perf_counter() - t)
        t = time.perf_counter()
        plan, res = indirect_plan(p, None, opts, IndirectOptions())
        row["cold"] = _row(plan.status, res.iterations, time.perf_counter() - t)
        t = time.perf_counter()
        col = plan_collocation(p, opts)
        t_col = time.perf_counter() - t
        plan, res = indirect_plan(p, col, opts, IndirectOptions())
        row["collocation_warm"] = _row(plan.status, res.iterations, time.perf_counter() - t)
        row["collocation_warm"]["collocation_time"] = t_col
        newton.append(row)
        print(json.dumps(row), flush=True)

    def summary(key: str) -> dict[str, Any]:
        rows = [r[key] for r in newton]
        return {
            "optimal": sum(r["status"] == "optimal" for r in rows),
            "of": len(rows),
            "iterations_median": statistics.median(r["iterations"] for r in rows),
            "time_median": statistics.median(r["time"] for r in rows),
        }

    results = {
        "date": time.strftime("%Y-%m-%d"),
        "scenario": "examples/ics.json",
        "goal_region": REGION.as_dict(),
        "training": {
            "samples": model.meta["samples"],
            "failed": model.meta["samples_failed"],
            "time": train_time,
            "data_time": model.meta["data_time"],
            "fit_time": model.meta["fit_time"],
            "validation": model.meta["validation"],
            "knots": model.meta["discretisation"]["knots"],
            "hidden": model.meta["hidden"],
        },
        "held_out": len(goals),
        "ics_latency_median": statistics.median(latency),
        "ics_latency_max": max(latency),
        "paper_time": PAPER_TIME,
        "approximate_plan_time_median": statistics.median(plan_times),
        "terminal_error_max": max(errors),
        "terminal_error_median": statistics.median(errors),
        "paper_terminal_error": PAPER_ERROR,
        "knot_gap_max": max(gaps),
        "newton": {k: summary(k) for k in ("ics", "cold", "collocation_warm")},
        "newton_rows": newton,
    }
    Path(args.out).write_text(json.dumps(results, indent=2))
    print(json.dumps({k: v for k, v in results.items() if k != "newton_rows"}, indent=2))


def _row(status: str, iterations: int, seconds: float) -> dict[str, Any]:
    return {"status": status, "iterations": iterations, "time": seconds}


if __name__ == "__main__":
    main()
