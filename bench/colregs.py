"""The rules of the road: what each rule costs in energy against the rule-free plan, and the
planning time.

    .venv/bin/python bench/colregs.py [--repeats N]

The four encounters of the guide (the vehicle north along x from (0, 0) to (24, 0) in 12 s,
NEROV, |X| <= 700 N): a ship met head-on a metre to starboard, one crossing from starboard,
one from port, and a slower one overtaken. Each is planned through
``service.work.planning.run_plan`` (compiled functions off, one BLAS thread) without and with
``options.colregs`` (solutions not reused): the first run (its NLPs built) and the median of
the repeats after it;
the status, the energy objective (integral of X^2 + Y^2 + Z^2), its ratio ruled / free, the
side the plan took and whether it is proven. A script, not a test: figures only.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.work.planning import run_plan  # noqa: E402

SHIPS: dict[str, dict[str, Any]] = {
    "head-on": {"name": "ship", "x": "26 - 1.0*t", "y": "1", "clearance": 3.0},
    "crossing from starboard": {"name": "ship", "x": "12", "y": "15 - 2*t", "clearance": 3.0},
    "crossing from port": {"name": "ship", "x": "12", "y": "-15 + 2*t", "clearance": 3.0},
    "overtaking": {"name": "ship", "x": "6 + 0.8*t", "y": "0.5", "clearance": 2.0},
}


def request(ship: dict[str, Any], colregs: bool) -> dict[str, Any]:
    return {
        "start": {"x": 0, "y": 0},
        "goal": {"x": 24, "y": 0},
        "horizon": 12.0,
        "obstacles": [{**ship, "vessel": True}],
        "limits": {"X": 700},
        "method": "collocation",
        "options": {"max_wall_time": 120, "colregs": colregs, "reuse_solutions": False},
    }


def timed(body: dict[str, Any], repeats: int) -> tuple[dict[str, Any], float, float]:
    """The answer, the first run's time and the median of the repeats' (s)."""
    t0 = time.perf_counter()
    answer = run_plan(body)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_plan(body)
        times.append(time.perf_counter() - t0)
    return answer, first, statistics.median(times) if times else first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'encounter':26} {'rules':5} {'status':8} {'energy':>12} {'ratio':>6} "
          f"{'first s':>8} {'median s':>8}  side (proven)")  # fmt: skip
    for label, ship in SHIPS.items():
        base = None
        for on in (False, True):
            answer, first, median = timed(request(ship, on), args.repeats)
            energy = answer["energy"]["objective"]
            base = energy if base is None else base
            rules = answer.get("colregs") or []
            side = ", ".join(f"{r['encounter']}: {r['side_taken']} ({r['proven']})" for r in rules)
            print(f"{label:26} {'on' if on else 'off':5} {answer['status']:8} {energy:12.6g} "
                  f"{energy / base:6.3f} {first:8.2f} {median:8.2f}  {side}")  # fmt: skip


if __name__ == "__main__":
    main()
