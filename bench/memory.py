"""Worker memory after a mixed run, with and without the RSS limit (AUVPLAN_WORKER_MAX_RSS_MB).

    .venv/bin/python bench/memory.py                       # default limit, then no limit
    .venv/bin/python bench/memory.py --limits 1024,512,0 --requests 100 --workers 2

For each limit it starts a server (bench/serving.py, warm-up on), sends the same mixed run of
POST /plan requests (mesh sizes 20..400, 0-2 obstacles, both collocation schemes, methods
collocation and both, about one in ten a repeat of an earlier request), ``--workers`` at a
time, and prints: how many answered 200 and how many failed; the wall time; from GET /health
each worker's RSS at its last task, the limit and how many workers were recycled; the largest
per-worker RSS seen at a task's end over the run (from /health after each answer); and the
workers' RSS now as the kernel reports it (/proc, the server runs on this machine). It is a
script, not a test.
"""

from __future__ import annotations

import argparse
import asyncio
import copy
import random
import time
from pathlib import Path
from typing import Any

import httpx
from serving import server

NODES = (20, 40, 60, 100, 150, 200, 300, 400)
OBSTACLES = (
    {"x": "5 + 0.2*t", "y": "1 + 0.1*t", "clearance": 1.0},
    {"x": "3 + 0.5*sin(0.3*t)", "y": "3", "clearance": 0.8},
)


def mixed_run(count: int, seed: int) -> list[dict[str, Any]]:
    """``count`` /plan bodies: random structures, about one in ten a repeat of an earlier one."""
    rng = random.Random(seed)
    bodies: list[dict[str, Any]] = []
    for _ in range(count):
        if bodies and rng.random() < 0.1:
            bodies.append(copy.deepcopy(rng.choice(bodies)))
            continue
        obstacles = list(OBSTACLES[: rng.randint(0, 2)])
        bodies.append(
            {
                "start": {"x": 0, "y": 0},
                "goal": {"x": round(rng.uniform(8, 12), 2), "y": round(rng.uniform(2, 6), 2)},
                "horizon": 10.0,
                "obstacles": obstacles,
                "method": rng.choice(("collocation", "both")),
                "options": {
                    "nodes": rng.choice(NODES),
                    "scheme": rng.choice(("hermite-simpson", "radau")),
                    "samples": 51,
                    "max_starts": 2,
                    "max_wall_time": 60,
                },
            }
        )
    return bodies


def _kernel_rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


async def _run(url: str, bodies: list[dict[str, Any]], concurrency: int) -> dict[str, Any]:
    statuses: dict[int, int] = {}
    peak = 0.0
    todo = list(enumerate(bodies))

    async def client(http: httpx.AsyncClient) -> None:
        nonlocal peak
        while todo:
            _, body = todo.pop(0)
            r = await http.post(url + "/plan", json=body)
            statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
            memory = (await http.get(url + "/health")).json()["memory"]
            for worker in memory["workers"]:
                peak = max(peak, worker["rss_mb"] or 0.0)
            peak = max(peak, memory["last_recycled_rss_mb"] or 0.0)

    start = time.perf_counter()
    async with httpx.AsyncClient(timeout=300) as http:
        await asyncio.gather(*(client(http) for _ in range(concurrency)))
        seconds = time.perf_counter() - start
        await asyncio.sleep(2)  # a worker retired by the last answer is replaced by now
        health = (await http.get(url + "/health")).json()
    return {
        "statuses": statuses,
        "seconds": seconds,
        "peak": peak,
        "memory": health["memory"],
    }


def measure(limit: str | None, workers: int, bodies: list[dict[str, Any]]) -> None:
    env = {"AUVPLAN_QUEUE_SIZE": str(2 * workers), "AUVPLAN_WARM_UP": "1"}
    if limit is not None:
        env["AUVPLAN_WORKER_MAX_RSS_MB"] = limit
    with server(workers, **env) as url:
        start = httpx.get(url + "/health", timeout=10).json()["memory"]
        out = asyncio.run(_run(url, bodies, workers))
        memory = out["memory"]
        kernel = [_kernel_rss_mb(w["pid"]) for w in memory["workers"]]
    failed = sum(n for status, n in out["statuses"].items() if status != 200)
    label = "default" if limit is None else limit
    print(f"\nlimit {label} (max_rss_mb {memory['max_rss_mb']:g}):")
    print(f"  answers {out['statuses']} ({failed} not 200) in {out['seconds']:.0f} s")
    warm = [w["rss_mb"] for w in start["workers"]]
    print(f"  after warm-up: worker RSS {warm} MB")
    after = [w["rss_mb"] for w in memory["workers"]]
    print(f"  after the run: worker RSS at its last task {after} MB, recycled {memory['recycled']}")
    print(f"  after the run: worker RSS now (kernel) {[round(k or 0, 1) for k in kernel]} MB")
    print(f"  largest worker RSS at a task's end during the run: {out['peak']:.0f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=13)
    parser.add_argument(
        "--limits",
        default="default,0",
        help="comma-separated AUVPLAN_WORKER_MAX_RSS_MB values ('default': the setting's own)",
    )
    args = parser.parse_args()
    bodies = mixed_run(args.requests, args.seed)
    repeats = len(bodies) - len({repr(b) for b in bodies})
    print(f"{len(bodies)} requests ({repeats} repeats), {args.workers} workers")
    for limit in args.limits.split(","):
        measure(None if limit == "default" else limit, args.workers, bodies)


if __name__ == "__main__":
    main()
