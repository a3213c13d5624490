"""Fleets through WS /replan: the latency of a fleet's step against a single vehicle's.

    .venv/bin/python bench/fleet_replan.py [--sizes 2 4] [--deadline 1.0] [--updates 8]

The scenario is bench/fleet.py's: n vehicles on a circle of radius max(6, 1.2 n) m, each
crossing to the opposite point in R s, separation 3 m, still water. A server is started for
each size (one solver worker, compiled functions off). Two sessions run on it, one after the
other: the first on the server just started, the second on the same server once it is warm.
Each session plans the fleet (``scheme`` prioritized), then sends ``--updates`` updates at
even mission times over the first 80 % of the horizon. Every vehicle is measured 0.02 m off
its last plan (a seeded random direction). The baseline, in the same run and on the same
server, is one vehicle of the fleet (v0) alone in a single plan's session with the same
updates.

Printed per size and session: the answers' statuses (optimal, kept, no_plan), the latency
p50, p90 and max (s), how many were late, and the p50 against the single vehicle's p50.
A script, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.serving import server  # noqa: E402

STATE = ("x", "y", "psi", "u", "v", "r")
SEPARATION = 3.0
OFF = 0.02


def circle_swap(n: int) -> dict[str, Any]:
    """The fleet's /plan body (bench/fleet.py's scenario)."""
    radius = max(6.0, 1.2 * n)
    vehicles = []
    for k in range(n):
        a = 2 * math.pi * k / n + 0.3
        x, y = radius * math.cos(a), radius * math.sin(a)
        vehicles.append({"name": f"v{k}", "start": {"x": x, "y": y}, "goal": {"x": -x, "y": -y}})
    return {
        "vehicles": vehicles,
        "separation": SEPARATION,
        "horizon": radius,
        "scheme": "prioritized",
        "options": {"samples": 201, "max_wall_time": 300},
    }


def single(body: dict[str, Any]) -> dict[str, Any]:
    """Vehicle v0 of the fleet alone, as a single plan's request."""
    v = body["vehicles"][0]
    return {"start": v["start"], "goal": v["goal"], "horizon": body["horizon"],
            "options": body["options"]}  # fmt: skip


def state_at(plan: dict[str, Any], t: float, rng: np.random.Generator) -> dict[str, float]:
    traj = plan["trajectory"]
    out = {n: float(np.interp(t, traj["t"], traj[n])) for n in STATE}
    a = rng.uniform(0, 2 * math.pi)
    out["x"] += OFF * math.cos(a)
    out["y"] += OFF * math.sin(a)
    return out


def run_session(url: str, body: dict[str, Any], deadline: float, updates: int) -> dict[str, Any]:
    """One session's statuses and latencies (a fleet's when ``body`` has vehicles)."""
    from websockets.sync.client import connect

    fleet = "vehicles" in body
    rng = np.random.default_rng(7)
    ws_url = url.replace("http://", "ws://") + "/replan"
    statuses: dict[str, int] = {}
    latencies, late = [], 0
    with connect(ws_url, proxy=None, max_size=2**26) as ws:
        ws.send(json.dumps({"type": "start", "request": body, "deadline": deadline}))
        first = json.loads(ws.recv(timeout=600))
        if first.get("status") != "optimal":
            raise SystemExit(f"the start is not optimal: {first.get('message', first)}")
        start_latency = float(first["latency"])
        last = first
        horizon = float(body["horizon"])
        for t in np.linspace(0.0, 0.8 * horizon, updates + 1)[1:]:
            if fleet:
                given = [{"name": v["name"], "state": state_at(v["plan"], t, rng)}
                         for v in last["vehicles"]]  # fmt: skip
                message = {"type": "update", "t": t, "vehicles": given}
            else:
                message = {"type": "update", "t": t, "state": state_at(last, t, rng)}
            ws.send(json.dumps(message))
            answer = json.loads(ws.recv(timeout=120))
            statuses[answer["status"]] = statuses.get(answer["status"], 0) + 1
            latencies.append(float(answer["latency"]))
            late += bool(answer["late"])
            if answer["status"] == "optimal":
                last = answer
        ws.send(json.dumps({"type": "close"}))
    lat = np.asarray(latencies)
    return {
        "start_s": round(start_latency, 2),
        "statuses": statuses,
        "p50": float(np.percentile(lat, 50)),
        "p90": float(np.percentile(lat, 90)),
        "max": float(lat.max()),
        "late": late,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4])
    parser.add_argument("--deadline", type=float, default=1.0)
    parser.add_argument("--updates", type=int, default=8)
    args = parser.parse_args()
    head = "n  server  session  start s  statuses" + " " * 23
    print(head + "p50 s   p90 s   max s  late  p50 / single")
    for n in args.sizes:
        body = circle_swap(n)
        with server(1, AUVPLAN_CODEGEN="off", AUVPLAN_WARM_UP="0", OMP_NUM_THREADS="1") as url:
            rows = []
            for which in ("fresh", "warm"):
                rows.append((which, "fleet", run_session(url, body, args.deadline, args.updates)))
            alone = run_session(url, single(body), args.deadline, args.updates)
            rows.append(("warm", "single", alone))
            for which, kind, r in rows:
                ratio = r["p50"] / alone["p50"]
                figures = f"{r['p50']:>6.3f} {r['p90']:>7.3f} {r['max']:>7.3f} {r['late']:>5}"
                statuses = json.dumps(r["statuses"])
                print(
                    f"{n:<2} {which:<7} {kind:<8} {r['start_s']:>7} {statuses:<30} "
                    f"{figures} {ratio:>13.2f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
