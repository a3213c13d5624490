"""The cost of verifying a plan, part by part, against a baseline revision, in one run.

    .venv/bin/python bench/verify.py [--baseline main] [--repeats 41]

Verifies two plans, each part timed in process CPU time (``time.process_time``), the
baseline's and this tree's calls interleaved, medians over the repeats:

* the ICS ``approximate`` answer of the paper's ICS case (examples/ics.json, two obstacles):
  cubic Hermite states and controls on the 480-step RK4 grid of a small model trained first
  (9 exact solutions, about 40 s);
* a collocation plan of case 1 (examples/case1.json, 100 intervals).

Parts: the clearance proofs (solvers/certify/clearance.py, every obstacle), the re-simulation
(solvers/certify/resimulation.py) and the energy figures (solvers/certify/energy.py). The
baseline's modules (and the interval arithmetic and enclosures they use) are loaded from ``git show
<baseline>:<path>``; the figures each side reports are printed too (lower bounds, gaps,
energies), so a faster part that changed its answer shows.
"""

from __future__ import annotations

import argparse
import atexit
import importlib.util
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("OMP_NUM_THREADS", "1")

from schemas.plan import PlanRequest
from service.inputs.problems import build_problem
from solvers.certify import clearance, energy
from solvers.certify import resimulation as verify
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.ics.data import TrainSettings, train
from solvers.ics.scenario import GoalRegion, with_goal
from solvers.ics.use import Discretisation, barrier_weight, ics_forward, substep_trajectory
from solvers.model.problem import Problem
from solvers.result import Trajectory

ROOT = Path(__file__).resolve().parent.parent
#: Where the baseline revision's modules are written to be imported (importlib, from files).
_BASELINE_DIR = Path(tempfile.mkdtemp(prefix="auvplan-baseline-"))
atexit.register(shutil.rmtree, _BASELINE_DIR, True)
_RENAMES = {
    "solvers.motion.intervals": "_baseline.intervals",
    "solvers.motion.enclosure": "_baseline.enclosure",
}


def _load(rev: str, path: str, name: str) -> types.ModuleType:
    """A module of revision ``rev``, importing the baseline's intervals and enclosures."""
    src = subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout
    for old, new in _RENAMES.items():
        src = src.replace(old, new)
    file = _BASELINE_DIR / f"{name.rsplit('.', 1)[-1]}.py"
    file.write_text(src)
    spec = importlib.util.spec_from_file_location(name, file)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _load_first(rev: str, paths: tuple[str, ...], name: str) -> types.ModuleType:
    """The first of ``paths`` that revision ``rev`` has (a module renamed since)."""
    for path in paths[:-1]:
        probe = subprocess.run(["git", "cat-file", "-e", f"{rev}:{path}"], cwd=ROOT, check=False)
        if probe.returncode == 0:
            return _load(rev, path, name)
    return _load(rev, paths[-1], name)


def baseline(rev: str) -> dict[str, types.ModuleType]:
    sys.modules["_baseline"] = types.ModuleType("_baseline")
    _load(rev, "solvers/motion/intervals.py", "_baseline.intervals")
    _load(rev, "solvers/motion/enclosure.py", "_baseline.enclosure")
    return {
        "clearance": _load(rev, "solvers/certify/clearance.py", "_baseline.clearance"),
        "verify": _load_first(
            rev,
            ("solvers/certify/resimulation.py", "solvers/certify/verify.py"),
            "_baseline.verify",
        ),
        "energy": _load(rev, "solvers/certify/energy.py", "_baseline.energy"),
    }


def ics_answer() -> tuple[Problem, Trajectory]:
    body = json.loads((ROOT / "examples" / "ics.json").read_text())
    body["method"] = "indirect"
    problem = build_problem(PlanRequest.model_validate(body))
    region = GoalRegion((9.5, 10.5), (12.5, 13.5))
    settings = TrainSettings(samples=9, plan_nodes=40, plan_starts=1)
    model = train(problem, region, settings, model_id="bench-verify")
    p = with_goal(problem, 10.12, 12.93)
    fwd = ics_forward(model, p)
    disc = Discretisation.from_dict(model.meta["discretisation"])
    weight = barrier_weight(disc.eps_final, disc.j_ref, p.horizon)
    return p, substep_trajectory(p, disc, fwd, weight)


def case1_plan() -> tuple[Problem, Trajectory]:
    body = json.loads((ROOT / "examples" / "case1.json").read_text())
    body["method"] = "collocation"
    problem = build_problem(PlanRequest.model_validate(body))
    return problem, plan_collocation(problem, PlanOptions(nodes=100)).trajectory


def parts(mods: dict[str, Any], problem: Problem, traj: Trajectory) -> dict[str, Callable[[], Any]]:
    s, c = traj.states, traj.controls
    return {
        "clearance": lambda: [mods["clearance"].check_clearance(s, ob) for ob in problem.obstacles],
        "resimulation": lambda: mods["verify"].resimulate(problem, s, c, 201),
        "energy": lambda: mods["energy"].energy(s, c),
    }


def measure(
    old: dict[str, Callable[[], Any]], new: dict[str, Callable[[], Any]], repeats: int
) -> dict[str, tuple[float, float]]:
    """Median CPU ms of every part, old and new interleaved call by call."""
    times: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in old}
    for fn in (*old.values(), *new.values()):
        fn()  # builds and caches (integrators, law programs)
    for _ in range(repeats):
        for k in old:
            for side, fn in ((0, old[k]), (1, new[k])):
                t0 = time.process_time()
                fn()
                times[k][side].append(time.process_time() - t0)
    return {
        k: (1e3 * statistics.median(a), 1e3 * statistics.median(b)) for k, (a, b) in times.items()
    }


def figures(out: dict[str, Any]) -> str:
    reps, resim, e = out["clearance"], out["resimulation"], out["energy"]
    bounds = ", ".join(f"{r.name} {r.lower_bound:.10g} ({r.min_distance:.10g})" for r in reps)
    return (
        f"lower bounds (min distance) {bounds}; position gap {resim.max_position_gap:.8g} m, "
        f"final error {resim.final_state_error:.8g}; objective {e.objective:.12g}, "
        f"positive work {e.positive_work:.10g}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", default="main")
    ap.add_argument("--repeats", type=int, default=41)
    args = ap.parse_args()
    base = baseline(args.baseline)
    here = {"clearance": clearance, "verify": verify, "energy": energy}
    print(f"load: {os.getloadavg()}", flush=True)
    for label, (problem, traj) in (("ICS answer", ics_answer()), ("case 1 plan", case1_plan())):
        old, new = parts(base, problem, traj), parts(here, problem, traj)
        med = measure(old, new, args.repeats)
        n = traj.states.breaks.size - 1
        print(f"\n{label} ({n} pieces), CPU ms, median of {args.repeats}:")
        print(f"  {'part':<14}{args.baseline:>10}{'this tree':>11}{'ratio':>8}")
        for k, (a, b) in med.items():
            print(f"  {k:<14}{a:>10.2f}{b:>11.2f}{a / b:>8.1f}")
        a, b = sum(v[0] for v in med.values()), sum(v[1] for v in med.values())
        print(f"  {'total':<14}{a:>10.2f}{b:>11.2f}{a / b:>8.1f}")
        print(f"  {args.baseline}: {figures({k: f() for k, f in old.items()})}")
        print(f"  this tree: {figures({k: f() for k, f in new.items()})}")
    print(f"\nload: {os.getloadavg()}")


if __name__ == "__main__":
    main()
