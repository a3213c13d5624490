"""The indirect stage on case 1: per-iteration time, iterations, build and compile time.

    .venv/bin/python bench/indirect.py [--repeats 8] [--compile]

Each configuration runs in its own process (the shooting functions are built once per
process): the VM (``AUVPLAN_CODEGEN=off``) and the compiled functions (from the cache
directory; ``--compile`` first compiles them into a fresh temporary one and reports how
long that took); the obstacle's law the same on every request, or new on every request (its
speed changed by 0.001 m/s: the obstacle stays active); the direct jump to eps_final or the
full continuation. Figures are process CPU medians (the machine may be shared), the first
request left out; the collocation plan of the same request is timed alongside. A script,
not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, sys, time
sys.path.insert(0, {root!r})
from schemas.plan import PlanRequest
from service.inputs.problems import build_problem
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.indirect import method as indirect, prepare
from solvers.indirect.shooting import shooting_functions
from solvers.model.vehicle import NEROV
t0 = time.process_time()
fns = shooting_functions(NEROV, 1, 40, 12)
build = time.process_time() - t0
if {wait!r}:
    fns.prepare()
rows = []
for k in range({n}):
    d = json.load(open({case!r}))
    d["obstacles"][0]["x"] = f"{{2.1 + {step} * k:.4f}}*t"
    problem = build_problem(PlanRequest.model_validate(d))
    opts = PlanOptions(nodes=100, reuse_solutions=False)
    c0 = time.process_time(); plan = plan_collocation(problem, opts); c1 = time.process_time()
    ind, res = indirect.indirect_plan(
        problem, plan, opts, indirect.IndirectOptions(direct={direct!r}))
    c2 = time.process_time()
    rows.append({{"colloc": c1 - c0, "indirect": c2 - c1, "solve": res.solve_time,
                 "iterations": res.iterations, "status": ind.status, "codegen": res.codegen,
                 "objective": res.objective, "gap": res.objective / plan.energy.objective - 1,
                 "iteration": prepare.ITER_SECONDS.get((40, 12))}})
print(json.dumps({{"build": fns.build_time, "build_cpu": build, "rows": rows}}))
"""


def run(env: dict[str, str], n: int, step: float, direct: bool, wait: bool) -> dict[str, object]:
    code = CHILD.format(
        root=str(ROOT),
        case=str(ROOT / "examples" / "case1.json"),
        n=n,
        step=step,
        direct=direct,
        wait=wait,
    )
    out = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", code],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--compile", action="store_true", help="time a compile in a fresh cache")
    args = ap.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if args.compile:
        tmp = tempfile.mkdtemp(prefix="auvplan-cache-")
        env["AUVPLAN_CACHE_DIR"] = tmp
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "solvers.indirect.codegen", "--warm", "--obstacles", "1"],
            env=env,
            cwd=ROOT,
            check=True,
        )
        print(f"compile of the 0- and 1-obstacle structures: {time.perf_counter() - t0:.1f} s")
    print(f"load: {os.getloadavg()[0]:.2f}")
    print(
        "| functions | law | Newton start | indirect CPU ms | colloc CPU ms | iterations | "
        "last Newton step ms | status |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, extra in (("VM", {"AUVPLAN_CODEGEN": "off"}), ("compiled", {})):
        for law, step in (("same", 0.0), ("new", 0.001)):
            for direct in (True, False):
                res = run({**env, **extra}, args.repeats + 1, step, direct, label == "compiled")
                rows = res["rows"][1:]  # type: ignore[index]
                med = statistics.median
                its = med([r["iterations"] for r in rows])
                per = med([r["iteration"] for r in rows]) * 1e3
                print(
                    f"| {label} (build {res['build']:.2f} s) | {law} | "
                    f"{'eps_final first' if direct else 'continuation'} | "
                    f"{med([r['indirect'] for r in rows]) * 1e3:.0f} | "
                    f"{med([r['colloc'] for r in rows]) * 1e3:.0f} | {its:g} | {per:.1f} | "
                    f"{','.join(sorted({r['status'] for r in rows}))} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
