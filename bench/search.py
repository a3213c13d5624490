"""The collocation search's outcomes and cost on a fixed set of problems, as a table.

For each problem (the examples and the tests' problems) one fresh plan (``reuse_solutions``
off): status, objective, starts tried / converged / skipped / screened out, IPOPT runs and
iterations, mesh refinements, and the process CPU time of a plan (median over ``--repeats``
after one warm-up call that builds the NLPs). ``--json OUT`` writes the rows; ``--compare
OLD.json`` prints each figure against an earlier run (objectives to 1e-9 relative).
``--baseline FILE`` loads another version of the planner (a copy of solvers/direct/planner.py or of
the solvers/search package's entry module) and times it interleaved with this one, plan by
plan, in the same process: the fair A/B on a shared machine.

    OMP_NUM_THREADS=1 .venv/bin/python bench/search.py --json before.json
    OMP_NUM_THREADS=1 .venv/bin/python bench/search.py --compare before.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import solvers.direct.search.solve
from bench.cases import example
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.model.problem import Problem, ProblemError
from tests.problems import case1, obstacle, rest_to_rest

Planner = Callable[..., Any]
#: IPOPT runs and iterations of every solve_nlp call (the planner's and the baseline's).
COUNT = {"runs": 0, "iterations": 0}
_solve_nlp = solvers.direct.search.solve.solve_nlp


def counted_solve_nlp(*args: Any, **kwargs: Any) -> Any:
    outcome = _solve_nlp(*args, **kwargs)
    COUNT["runs"] += 1
    COUNT["iterations"] += outcome.iterations
    return outcome


solvers.direct.search.solve.solve_nlp = counted_solve_nlp  # type: ignore[assignment]
#: Row entries not compared with an earlier run (the objective is compared to 1e-9 relative).
NOT_COMPARED = (
    "objective",
    "cpu_median",
    "baseline_cpu_median",
    "baseline",
    "all_runs",
    "all_iterations",
)


def _fast_crossing() -> Problem:
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 0, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(obstacle("sweeper", "5", "-200 + 40*t", 1.0),),
    )


def _rock() -> Problem:
    return Problem(
        start=(0, 0, 0, 0, 0, 0),
        goal=(10, 0, 0, 0, 0, 0),
        horizon=10.0,
        obstacles=(obstacle("rock", "5", "0.3", 1.0),),
    )


def cases() -> list[tuple[str, Callable[[], Problem], PlanOptions]]:
    """(name, problem factory, options) of every row."""
    return [
        ("examples/case1", lambda: example("case1"), PlanOptions(nodes=100)),
        ("examples/case2", lambda: example("case2"), PlanOptions(nodes=100, max_wall_time=60)),
        ("examples/case3", lambda: example("case3"), PlanOptions(nodes=100)),
        ("examples/ics", lambda: example("ics"), PlanOptions(nodes=100)),
        ("ics nodes=50", lambda: example("ics"), PlanOptions(nodes=50)),
        ("ics nodes=50 unscreened", lambda: example("ics"), PlanOptions(nodes=50, screening=False)),
        ("case1 nodes=60", case1, PlanOptions(nodes=60)),
        ("case1 nodes=60 unscreened", case1, PlanOptions(nodes=60, screening=False)),
        ("case1 nodes=200", case1, PlanOptions(nodes=200)),
        ("case1 radau 60", case1, PlanOptions(nodes=60, scheme="radau")),
        ("rest_to_rest hs 20", lambda: rest_to_rest(10, 5, 10), PlanOptions(nodes=20)),
        ("rest_to_rest radau 20", lambda: rest_to_rest(10, 5, 10),
         PlanOptions(nodes=20, scheme="radau")),
        ("static nodes=10", lambda: rest_to_rest(10, 0, 10), PlanOptions(nodes=10)),
        ("fast crossing 20 r0", _fast_crossing, PlanOptions(nodes=20, max_refinements=0)),
        ("fast crossing 20 r8", _fast_crossing, PlanOptions(nodes=20, max_refinements=8)),
        ("rock nodes=40", _rock, PlanOptions(nodes=40)),
    ]  # fmt: skip


def counted(planner: Planner, problem: Problem, options: PlanOptions) -> dict[str, Any]:
    """The row of one plan, with every IPOPT run and iteration it made (refinements too)."""
    COUNT.update(runs=0, iterations=0)
    r = row(planner(problem, options))
    r["all_runs"], r["all_iterations"] = COUNT["runs"], COUNT["iterations"]
    return r


def row(res: Any) -> dict[str, Any]:
    """The figures of one plan that must not change under a behaviour-preserving rework."""
    s = res.solver
    starts = s.get("starts", [])
    return {
        "status": res.status,
        "objective": res.energy.objective,
        "starts_tried": s.get("starts_tried"),
        "starts_converged": s.get("starts_converged"),
        "starts_skipped": len(s.get("starts_skipped", [])),
        "screened_out": len(s.get("screened_out", [])),
        "screening_intervals": s.get("screening_intervals"),
        "intervals": s.get("intervals"),
        "mesh_refinements": s.get("mesh_refinements"),
        "swept_keep_outs": s.get("swept_keep_outs"),
        "chosen_start": s.get("chosen_start"),
        "ipopt_runs": len(starts) + len(s.get("refinement_history", [1])) - 1,
        "ipopt_iterations": sum(a["iterations"] for a in starts),
    }


def cpu(planner: Planner, problem: Problem, options: PlanOptions) -> float:
    t0 = time.process_time()
    planner(problem, options)
    return time.process_time() - t0


def load_baseline(path: str) -> Planner:
    spec = importlib.util.spec_from_file_location("baseline_planner", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules["baseline_planner"] = module
    spec.loader.exec_module(module)
    for name in ("solve_nlp",):  # a planner.py copy (the search package's module otherwise)
        if hasattr(module, name):
            setattr(module, name, counted_solve_nlp)
    planner: Planner = module.plan_collocation
    return planner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json")
    ap.add_argument("--compare")
    ap.add_argument("--baseline")
    ap.add_argument("--only", help="substring of the case names to run")
    args = ap.parse_args()
    baseline = load_baseline(args.baseline) if args.baseline else None
    old = json.loads(Path(args.compare).read_text()) if args.compare else {}
    print(f"load: {os.getloadavg()}", file=sys.stderr)
    rows: dict[str, Any] = {}
    for name, factory, options in cases():
        if args.only and args.only not in name:
            continue
        try:
            problem = factory()
        except ProblemError as exc:
            rows[name] = {"status": "422", "message": str(exc)[:80]}
            print(f"{name:28s} 422 {str(exc)[:70]}")
            continue
        r = counted(plan_collocation, problem, options)
        times, base = [], []
        if baseline is not None:
            r["baseline"] = counted(baseline, problem, options)
        for _ in range(args.repeats):
            times.append(cpu(plan_collocation, problem, options))
            if baseline is not None:
                base.append(cpu(baseline, problem, options))
        r["cpu_median"] = statistics.median(times)
        if base:
            r["baseline_cpu_median"] = statistics.median(base)
        rows[name] = r
        line = (
            f"{name:28s} {r['status']:13s} {r['objective']:.10e} starts {r['starts_tried']}"
            f"/{r['starts_converged']} skip {r['starts_skipped']} out {r['screened_out']}"
            f" runs {r['all_runs']} it {r['all_iterations']} ref {r['mesh_refinements']}"
            f" cpu {1e3 * r['cpu_median']:.1f} ms"
        )
        if base:
            b = r["baseline"]
            line += (
                f" (baseline: runs {b['all_runs']} it {b['all_iterations']}"
                f" cpu {1e3 * r['baseline_cpu_median']:.1f} ms)"
            )
        print(line, flush=True)
        if name in old and "objective" in old[name]:
            o = old[name]
            figures = [k for k in r if k in o and k not in NOT_COMPARED]
            diffs = [k for k in figures if o[k] != r[k]]
            rel = abs(r["objective"] - o["objective"]) / max(1.0, abs(o["objective"]))
            changed = ", ".join(f"{k} {o[k]} -> {r[k]}" for k in diffs)
            print(
                f"    vs old: objective rel {rel:.1e}, cpu {1e3 * o['cpu_median']:.1f} ms"
                + (f", changed: {changed}" if diffs else "")
            )
    print(f"load: {os.getloadavg()}", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=str))


if __name__ == "__main__":
    main()
