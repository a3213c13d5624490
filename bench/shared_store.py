"""The shared store's figures, in one run: jobs per second through one and two replicas on
one PostgreSQL store against the SQLite default on one replica, and the time from a replica's
death (SIGKILL) to its job done by another (the lease).

Replicas are uvicorns of this tree on this machine, each with AUVPLAN_WORKERS workers and its
own data directory; PostgreSQL is a throw-away cluster (tests/postgres.py). The jobs go to
the replicas in turn, as the compose file's proxy spreads them (at random there). A script,
not a test: it prints the figures and asserts nothing.

    .venv/bin/python bench/shared_store.py [--jobs 24] [--workers 1] [--lease 5]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.postgres import Postgres, binaries
from tests.servers import Server


def quick(i: int) -> dict[str, Any]:
    body: dict[str, Any] = json.loads(Path("examples/case1.json").read_text())
    body["method"] = "collocation"
    body["options"] = {**body["options"], "nodes": 30 + i % 5, "samples": 51}
    return body


def wait(url: str, job_id: str, timeout: float = 600) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        job: dict[str, Any] = httpx.get(f"{url}/jobs/{job_id}", timeout=30).json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        if time.monotonic() > deadline:
            raise RuntimeError(f"job {job_id} still {job['status']}")
        time.sleep(0.05)


def throughput(servers: list[Server], jobs: int) -> float:
    """Jobs per second: ``jobs`` submitted in turn to the replicas, until all are done."""
    for i in range(2):  # warm every worker a little
        for s in servers:
            wait(s.url, httpx.post(s.url + "/jobs", json=quick(i), timeout=30).json()["id"])
    t0 = time.monotonic()
    ids = []
    for i in range(jobs):
        url = servers[i % len(servers)].url
        ids.append((url, httpx.post(url + "/jobs", json=quick(i), timeout=30).json()["id"]))
    done = [wait(url, job_id) for url, job_id in ids]
    took = time.monotonic() - t0
    bad = [j["status"] for j in done if j["status"] != "done"]
    if bad:
        raise RuntimeError(f"jobs not done: {bad}")
    return jobs / took


def takeover(servers: list[Server]) -> float:
    """Seconds from the SIGKILL of the replica running a job to that job done by another."""
    first, second = servers
    body = quick(0)
    body["options"] = {**body["options"], "nodes": 300}
    job_id = httpx.post(first.url + "/jobs", json=body, timeout=30).json()["id"]
    while httpx.get(f"{first.url}/jobs/{job_id}", timeout=30).json()["status"] != "running":
        time.sleep(0.05)
    first.kill()
    killed = time.monotonic()
    job = wait(second.url, job_id)
    if job["status"] != "done":
        raise RuntimeError(f"job {job_id} is {job['status']}")
    return time.monotonic() - killed


def run(args: argparse.Namespace, root: Path) -> dict[str, float]:
    bindir = binaries()
    if bindir is None:
        raise SystemExit("PostgreSQL server binaries (initdb, pg_ctl) are not installed")
    pg = Postgres(bindir).start()
    figures: dict[str, float] = {}
    env = {"AUVPLAN_WORKERS": str(args.workers), "AUVPLAN_JOB_LEASE": str(args.lease)}
    try:
        layouts = {
            "sqlite, 1 replica": [{}],
            "postgresql, 1 replica": [{"AUVPLAN_DATABASE_URL": pg.new_database()}],
        }
        url = pg.new_database()
        layouts["postgresql, 2 replicas"] = [{"AUVPLAN_DATABASE_URL": url}] * 2
        for name, replicas in layouts.items():
            servers = [
                Server(root / f"{name}-{i}".replace(" ", ""), root / "log", **env, **extra)
                for i, extra in enumerate(replicas)
            ]
            try:
                for s in servers:
                    s.start()
                figures[f"jobs/s, {name}"] = throughput(servers, args.jobs)
                if len(servers) == 2:
                    figures[f"lease {args.lease:g} s: kill to done elsewhere, s"] = takeover(
                        servers
                    )
            finally:
                for s in servers:
                    s.stop()
    finally:
        pg.destroy()
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=24)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--lease", type=float, default=5.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="auvplan-bench-") as tmp:
        figures = run(args, Path(tmp))
    base = figures["jobs/s, sqlite, 1 replica"]
    print(f"| figure ({args.jobs} jobs, {args.workers} worker(s) a replica) | value | / sqlite |")
    print("|---|---|---|")
    for name, value in figures.items():
        ratio = f"{value / base:.2f}" if name.startswith("jobs/s") else ""
        print(f"| {name} | {value:.2f} | {ratio} |")


if __name__ == "__main__":
    main()
