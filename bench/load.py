"""Load test: hold a stated rate of mixed requests for a bounded time, report per endpoint.

    .venv/bin/python bench/load.py                      # 20 req/s for 30 s on a server it starts
    .venv/bin/python bench/load.py --rate 50 --duration 60 --workers 2 --queue 8
    .venv/bin/python bench/load.py --url http://127.0.0.1:8000   # a running server (loopback)

Arrivals are open-loop: request i is sent at ``i / rate`` seconds whatever the answers do, so a
slow server sees the stated rate rather than a politely slowed one (a closed loop would hide
queueing). The mix (by default) is GET /health 40 %, POST /obstacles 30 %, POST /plan (a small
collocation solve) 20 %, GET /jobs 10 %. For each endpoint it prints how many were sent, the
statuses, p50/p90/p99 latency (ms) of all answers, and the errors: 503s (refused as busy,
with Retry-After: load shedding, not failure), other 5xx, and transport errors (refused or
dropped connections, timeouts). The achieved rate is printed too: if it falls short of the
stated one, the client (not the server) was the bottleneck. It is a script, not a test.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import ipaddress
import json
import random
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
from serving import server

SMALL_PLAN: dict[str, Any] = {
    "start": {"x": 0, "y": 0},
    "goal": {"x": 10, "y": 4},
    "horizon": 10.0,
    "obstacles": [{"name": "ob1", "x": "5 + 0.2*t", "y": "1 + 0.1*t", "clearance": 1.0}],
    "method": "collocation",
    "options": {"nodes": 20, "samples": 21, "max_starts": 1, "max_wall_time": 5},
}
OBSTACLES: dict[str, Any] = {
    "obstacles": [
        {"name": "ob1", "x": "2.1*t", "y": "11 - 2.1*t", "clearance": 4},
        {"name": "ob2", "x": "5 + 3*cos(0.5*t)", "y": "5 + 3*sin(0.5*t)"},
    ],
    "times": [i * 0.05 for i in range(201)],
}


@dataclass(frozen=True)
class Endpoint:
    name: str
    method: str
    path: str
    body: dict[str, Any] | None
    weight: float


MIX = (
    Endpoint("GET /health", "GET", "/health", None, 0.4),
    Endpoint("POST /obstacles", "POST", "/obstacles", OBSTACLES, 0.3),
    Endpoint("POST /plan", "POST", "/plan", SMALL_PLAN, 0.2),
    Endpoint("GET /jobs", "GET", "/jobs?limit=20", None, 0.1),
)


@dataclass
class Tally:
    latencies: list[float] = field(default_factory=list)
    statuses: Counter[int] = field(default_factory=Counter)
    transport_errors: Counter[str] = field(default_factory=Counter)
    busy_without_retry_after: int = 0


def _loopback(url: str) -> bool:
    host = urlsplit(url).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def local_server(workers: int, queue: int) -> contextlib.AbstractContextManager[str]:
    """The service on a free loopback port with its own data dir (bench/serving.py)."""
    one = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return server(workers, AUVPLAN_QUEUE_SIZE=str(queue), **one)


def schedule(rate: float, duration: float, seed: int) -> list[tuple[float, Endpoint]]:
    """(send time, endpoint) of every request: evenly spaced, the endpoint drawn by weight."""
    rng = random.Random(seed)
    n = int(rate * duration)
    weights = [e.weight for e in MIX]
    return [(i / rate, rng.choices(MIX, weights)[0]) for i in range(n)]


async def run(url: str, rate: float, duration: float, seed: int, timeout: float) -> dict[str, Any]:
    plan = schedule(rate, duration, seed)
    tallies = {e.name: Tally() for e in MIX}
    limits = httpx.Limits(max_connections=1000, max_keepalive_connections=200)
    async with httpx.AsyncClient(base_url=url, timeout=timeout, limits=limits) as client:

        async def one(endpoint: Endpoint) -> None:
            tally = tallies[endpoint.name]
            start = time.perf_counter()
            try:
                resp = await client.request(endpoint.method, endpoint.path, json=endpoint.body)
            except httpx.HTTPError as exc:
                tally.transport_errors[type(exc).__name__] += 1
                return
            tally.latencies.append(time.perf_counter() - start)
            tally.statuses[resp.status_code] += 1
            if resp.status_code == 503 and "retry-after" not in resp.headers:
                tally.busy_without_retry_after += 1

        tasks: list[asyncio.Task[None]] = []
        t0 = time.perf_counter()
        for at, endpoint in plan:
            delay = at - (time.perf_counter() - t0)
            if delay > 0:
                await asyncio.sleep(delay)
            tasks.append(asyncio.create_task(one(endpoint)))
        sent_in = time.perf_counter() - t0
        await asyncio.gather(*tasks)
        total = time.perf_counter() - t0
    return {"tallies": tallies, "sent": len(plan), "sent_in": sent_in, "total": total}


def _pct(values: list[float], q: float) -> float:
    """The q-quantile (nearest rank) of values, in ms."""
    ordered = sorted(values)
    k = max(0, min(len(ordered) - 1, round(q * (len(ordered) - 1))))
    return ordered[k] * 1000


def report(result: dict[str, Any], rate: float, duration: float) -> dict[str, Any]:
    print(
        f"\nstated {rate:g} req/s for {duration:g} s: sent {result['sent']} in "
        f"{result['sent_in']:.1f} s ({result['sent'] / result['sent_in']:.1f} req/s achieved), "
        f"all answered or failed after {result['total']:.1f} s\n"
    )
    head = f"{'endpoint':<17}{'sent':>6}{'p50 ms':>9}{'p90 ms':>9}{'p99 ms':>9}"
    head += f"{'503':>6}{'5xx':>6}{'conn':>6}  statuses"
    print(head)
    print("-" * len(head))
    summary: dict[str, Any] = {}
    for name, t in result["tallies"].items():
        sent = len(t.latencies) + sum(t.transport_errors.values())
        other_5xx = sum(n for s, n in t.statuses.items() if s >= 500 and s != 503)
        conn = sum(t.transport_errors.values())
        lat = [_pct(t.latencies, q) for q in (0.5, 0.9, 0.99)] if t.latencies else [0.0] * 3
        statuses = ", ".join(f"{s}: {n}" for s, n in sorted(t.statuses.items()))
        print(
            f"{name:<17}{sent:>6}{lat[0]:>9.1f}{lat[1]:>9.1f}{lat[2]:>9.1f}"
            f"{t.statuses.get(503, 0):>6}{other_5xx:>6}{conn:>6}  {statuses}"
        )
        summary[name] = {
            "sent": sent,
            "p50_ms": round(lat[0], 1),
            "p90_ms": round(lat[1], 1),
            "p99_ms": round(lat[2], 1),
            "statuses": dict(t.statuses),
            "transport_errors": dict(t.transport_errors),
            "busy_without_retry_after": t.busy_without_retry_after,
        }
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--rate", type=float, default=20.0, help="requests per second")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds (at most 600)")
    parser.add_argument("--url", help="a running server on loopback (default: start one)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the server started")
    parser.add_argument("--queue", type=int, default=8, help="queue size of the server started")
    parser.add_argument("--timeout", type=float, default=60.0, help="per-request timeout (s)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the endpoint mix")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    if not 0 < args.duration <= 600 or args.rate <= 0:
        parser.error("need 0 < duration <= 600 and rate > 0")
    if args.url and not _loopback(args.url):
        parser.error("load goes to loopback only (127.0.0.0/8, ::1, localhost)")

    def go(url: str) -> dict[str, Any]:
        httpx.post(url + "/plan", json=SMALL_PLAN, timeout=60)  # one solve first: warm caches
        return asyncio.run(run(url, args.rate, args.duration, args.seed, args.timeout))

    if args.url:
        result = go(args.url.rstrip("/"))
    else:
        with local_server(args.workers, args.queue) as url:
            print(f"server: {url}, {args.workers} workers, queue {args.queue}", file=sys.stderr)
            result = go(url)
    summary = report(result, args.rate, args.duration)
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    failed = sum(
        sum(v["transport_errors"].values())
        + sum(n for s, n in v["statuses"].items() if s >= 500 and s != 503)
        + v["busy_without_retry_after"]
        for v in summary.values()
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
