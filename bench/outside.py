"""The time outside the solver against another revision's, both measured in one run.

    .venv/bin/python bench/outside.py --baseline REV [--repeats 50]

REV (a commit, a branch) is checked out into a temporary git worktree; a uvicorn server runs
its code and another this checkout's (one solver worker each, this venv's packages, one BLAS
thread), side by side. Case 1 collocation requests on fresh scenarios (request k moves the
obstacle at ``(2.1 + 1e-3 k) t``, as bench/speed.py's (c)) go to the two in turn, after a few
unmeasured ones; for each answer the HTTP wall time seen by the client less the answer's
``solver.total_time``. Prints the p50 and p90 of each and their ratio. A script, not a test.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from serving import checkout, server
from speed import fresh_case1, post

WARMUP = 5


def quantile(values: list[float], q: float) -> float:
    return float(statistics.quantiles(values, n=100)[int(q * 100) - 1])


def measure(clients: dict[str, httpx.Client], repeats: int) -> dict[str, list[float]]:
    """Outside-the-solver times (s) per server, requests interleaved between them."""
    out: dict[str, list[float]] = {name: [] for name in clients}
    for k in range(WARMUP + repeats):
        for i, (name, client) in enumerate(clients.items()):
            row: dict[str, Any] = post(client, fresh_case1(10_000 + 2 * k + i, "collocation"))
            if k >= WARMUP:
                out[name].append(row["wall"] - row["solver"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="the revision to compare against")
    ap.add_argument("--repeats", type=int, default=50, help="measured requests per server")
    args = ap.parse_args()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    with (
        checkout(args.baseline) as base,
        server(1, root=base) as old_url,
        server(1) as new_url,
        httpx.Client(base_url=old_url, timeout=60) as old,
        httpx.Client(base_url=new_url, timeout=60) as new,
    ):
        times = measure({args.baseline: old, "this checkout": new}, args.repeats)
    print(f"time outside the solver, case 1 collocation, {args.repeats} requests a side:")
    for name, values in times.items():
        p50, p90 = statistics.median(values), quantile(values, 0.9)
        print(f"  {name:<16} p50 {1e3 * p50:6.2f} ms   p90 {1e3 * p90:6.2f} ms")
    (a, b) = (statistics.median(v) for v in times.values())
    print(f"  this checkout / {args.baseline}: {b / a:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
