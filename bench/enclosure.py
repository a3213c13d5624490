"""Rigorous bounds: what they cost, against the kept libraries that could give them.

Prints, in one run:

* interval enclosures of a motion law over n boxes of time: ours (numpy, vectorised, outward
  rounding) against python-flint's arb balls and mpmath's ``iv`` (inf-sup intervals), box by
  box, and the widths each gives;
* the rigorous clearance check of the paper's case 1 plan and of a fast-rotation obstacle
  (ms per check, boxes evaluated).

Run: ``.venv/bin/python bench/enclosure.py`` (needs the dev dependencies).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flint
import mpmath

from solvers.certify.clearance import check_clearance
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.model.problem import Problem
from solvers.motion import compile_law
from solvers.motion.enclosure import enclose
from solvers.obstacles import moving_circle

LAW = "10 + 2.5*cos(20*t + 0.3)"


def _timed(fn, repeats: int = 5) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def enclosures(n: int) -> None:
    law = compile_law(LAW)
    edges = np.linspace(0.0, 10.0, n + 1)
    lo, hi = edges[:-1], edges[1:]
    ours = _timed(lambda: enclose(law, lo, hi))
    e = enclose(law, lo, hi)

    def arb_all() -> list[flint.arb]:
        out = []
        for a, b in zip(lo, hi, strict=True):
            t = flint.arb(0.5 * (a + b), 0.5 * (b - a))
            out.append(10 + 2.5 * (20 * t + flint.arb(0.3)).cos())
        return out

    m = min(n, 2000)  # mpmath is slow: timed on the first m boxes, scaled to n

    def iv_some() -> list[object]:
        out = []
        for a, b in zip(lo[:m], hi[:m], strict=True):
            t = mpmath.iv.mpf([a, b])
            out.append(10 + 2.5 * mpmath.iv.cos(20 * t + 0.3))
        return out

    arb = _timed(arb_all, 3)
    iv = _timed(iv_some, 1) * (n / m)
    balls = arb_all()
    w_arb = float(np.median([2 * float(b.rad()) for b in balls]))
    print(f"enclosure of {LAW!r} over {n} boxes of [0, 10] s:")
    print(f"  ours (numpy)      {1e3 * ours:9.2f} ms   median width {np.median(e.hi - e.lo):.3g}")
    print(f"  python-flint arb  {1e3 * arb:9.2f} ms   median width {w_arb:.3g}   "
          f"({arb / ours:.0f}x ours)")  # fmt: skip
    print(f"  mpmath iv         {1e3 * iv:9.2f} ms   ({iv / ours:.0f}x ours)")


def clearance() -> None:
    def problem(x: str, y: str, a: float) -> Problem:
        ob = moving_circle("ob1", compile_law(x), compile_law(y), a)
        return Problem((0, 0, 0, 0, 0, 0), (10, 10, 0, 0, 0, 0), 10.0, (ob,), (700.0, None, None))

    for name, (x, y, a) in {
        "case 1": ("2.1*t", "11 - 2.1*t", 4.0),
        "fast rotation": ("5 + cos(100000*t)", "5 + sin(100000*t)", 1.0),
    }.items():
        p = problem(x, y, a)
        res = plan_collocation(p, PlanOptions(reuse_solutions=False))
        ob = p.obstacles[0]
        rep = check_clearance(res.trajectory.states, ob)
        ms = 1e3 * _timed(lambda: check_clearance(res.trajectory.states, ob), 5)  # noqa: B023
        print(
            f"rigorous clearance, {name}: {ms:8.2f} ms per check, {rep.samples} boxes, "
            f"min {rep.min_distance:.7g} m, lower bound {rep.lower_bound:.7g} m "
            f"(gap {rep.min_distance - rep.lower_bound:.2g}), plan {res.status}, "
            f"{res.trajectory.states.breaks.size - 1} intervals"
        )


if __name__ == "__main__":
    for n in (1000, 100_000):
        enclosures(n)
    clearance()
    print(f"(python {sys.version.split()[0]}, numpy {np.__version__}, flint {flint.__version__})")
