"""Behaviour kept: the same requests planned by two revisions of the service give the same plans.

    .venv/bin/python bench/same_plans.py --baseline REV [--only NAME ...]

REV (a commit, a branch, ``HEAD~3``) is checked out into a temporary git worktree; each of
the requests below is planned there and here by ``service.work.planning.run_plan`` in a child
process of its own (each revision's own code, this venv's packages, one BLAS thread,
compiled functions off so that both run the same VM code), and the answers are compared:
status, the number of starts tried, converged and skipped, the mesh (interval count) and the
refinements, every objective (collocation, indirect, the free time's evaluations) to a
relative 1e-12, the clearance bounds and the trajectory samples to 1e-9 of their scale.
Timings and anything measured in seconds are left out. Prints one row per request and the
differences found; exit status 1 when any request differs. A script, not a test.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from serving import checkout  # noqa: E402


def _example(name: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((ROOT / "examples" / f"{name}.json").read_text())
    return body


def requests() -> dict[str, dict[str, Any]]:
    """At least fifteen requests: the paper's cases, both schemes, each method, currents,
    tracks, a free arrival time, ICS's fallback, tracking, limits, a custom vehicle."""
    c1 = _example("case1")
    out: dict[str, dict[str, Any]] = {"case1 both": c1}
    out["case1 collocation"] = {**c1, "method": "collocation"}
    out["case1 indirect"] = {**c1, "method": "indirect"}
    radau = {**c1["options"], "scheme": "radau"}
    out["case1 radau"] = {**c1, "method": "collocation", "options": radau}
    out["case1 cold indirect"] = {
        **c1,
        "method": "indirect",
        "options": {**c1["options"], "warm_start": "none"},
    }
    out["case2"] = {**_example("case2"), "method": "collocation"}
    out["current"] = _example("current")
    out["track"] = _example("track")
    out["free time"] = {**_example("free-time"), "method": "collocation"}
    ics = _example("ics")
    out["ics fallback"] = {**ics, "method": "ics"}
    out["ics case both"] = {**ics, "method": "both"}
    out["rest to rest"] = {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 6, "y": -3, "psi": 0.5},
        "horizon": 8.0,
        "method": "both",
    }
    two = copy.deepcopy(c1)
    two["obstacles"].append({"name": "ob2", "x": "8 - 0.5*t", "y": "3", "clearance": 1.5})
    out["two obstacles"] = two
    out["limits XYZ"] = {**c1, "limits": {"X": 700, "Y": 300, "Z": 200}, "method": "collocation"}
    out["tracking"] = {**c1, "method": "collocation", "tracking": {"dt": 0.01}}
    fast = copy.deepcopy(c1)
    fast["method"] = "collocation"
    spin = {"name": "spin", "x": "5 + 2*cos(20*t)", "y": "5 + 2*sin(20*t)", "clearance": 1.0}
    fast["obstacles"] = [spin]
    out["fast obstacle"] = fast
    out["free time both"] = {**_example("free-time"), "method": "both"}
    return out


CHILD = r"""
import json, os, sys
sys.path.insert(0, os.getcwd())
import service
assert service.__file__.startswith(os.getcwd()), service.__file__  # this checkout's code
try:
    from service.work.planning import run_plan
except ModuleNotFoundError:  # the layout before service/ was split by role
    from service.planning import run_plan
from solvers.model.problem import ProblemError
body = json.loads(sys.stdin.read())
try:
    out = run_plan(body)
except ProblemError as exc:
    out = {"problem": str(exc)}
print(json.dumps(out, default=str))
"""

CHILD_OLD = CHILD.replace("from solvers.model.problem", "from solvers.problem")


def plan_in(checkout: Path, body: dict[str, Any]) -> dict[str, Any]:
    """The answer of ``checkout``'s ``run_plan`` to ``body`` (a child process)."""
    env = {
        **os.environ,
        "AUVPLAN_CODEGEN": "off",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "PYTHONPATH": str(checkout),
    }
    old = not (checkout / "solvers" / "model").is_dir()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD_OLD if old else CHILD],
        input=json.dumps(body),
        capture_output=True,
        text=True,
        cwd=checkout,
        env=env,
        timeout=900,
    )
    if proc.returncode != 0:
        return {"crash": proc.stderr[-2000:]}
    answer: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return answer


#: Keys whose values are times or depend on the machine's speed.
TIMED = ("time", "seconds", "latency", "elapsed", "budget", "_s", "rss", "cut", "started")


def _timed(key: str) -> bool:
    return any(t in key for t in TIMED)


def compare(a: Any, b: Any, path: str, out: list[str]) -> None:
    """Differences between two answers (recursively), timings left out."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if _timed(k):
                continue
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'baseline' if k in a else 'this revision'}")
                continue
            compare(a[k], b[k], f"{path}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} items against {len(b)}")
            return
        if a and all(isinstance(v, int | float) for v in a + b):
            scale = max(1.0, *(abs(float(v)) for v in a))
            worst = max(abs(float(x) - float(y)) for x, y in zip(a, b, strict=True))
            if worst > 1e-9 * scale:
                out.append(f"{path}: differs by {worst:.3g} (scale {scale:.3g})")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            compare(x, y, f"{path}[{i}]", out)
    elif isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return
        if abs(a - b) > 1e-12 * max(1.0, abs(a), abs(b)):
            out.append(f"{path}: {a!r} against {b!r}")
    elif a != b:
        out.append(f"{path}: {a!r} against {b!r}"[:300])


def summary(ans: dict[str, Any]) -> str:
    if "crash" in ans or "problem" in ans:
        return next(iter(ans))
    s = ans.get("solver", {})
    obj = (ans.get("energy") or {}).get("objective")
    return (
        f"{ans.get('status')}, starts {s.get('starts_tried')}, refinements "
        f"{s.get('mesh_refinements')}, objective {obj}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="the revision to compare against")
    ap.add_argument("--only", nargs="*", help="these requests only")
    args = ap.parse_args()
    cases = requests()
    names = args.only or list(cases)
    failed = 0
    with checkout(args.baseline) as base:
        for name in names:
            old, new = plan_in(base, cases[name]), plan_in(ROOT, cases[name])
            diffs: list[str] = []
            compare(old, new, "", diffs)
            verdict = "same" if not diffs else f"{len(diffs)} differences"
            print(f"{name:<22} {verdict:<16} {summary(new)}", flush=True)
            for d in diffs[:12]:
                print(f"    {d}")
            failed += bool(diffs)
    print(f"{len(names) - failed} of {len(names)} requests planned the same")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
