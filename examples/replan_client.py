"""A live replanning client of WS /replan (the ``websockets`` library).

    python examples/replan_client.py [--url ws://127.0.0.1:8000/replan] [--key KEY]
                                     [--request examples/case1.json] [--deadline 0.1]

Starts a session with a /plan request, then plays a vehicle that follows the latest plan
with a small drift: every 0.5 s of mission time (sped up: no waiting) it sends its measured
state and prints the answer's status, latency and energy; half-way it reports a new track
for the first obstacle (the same law, sampled, with a little noise), as a tracker would.
With a fleet's request (``--request examples/fleet.json``) every vehicle follows its plan
and each update carries every vehicle's measured state; the answer's total energy and
closest pair are printed.
Without a key the service must be anonymous; with one, it is sent in the handshake's
``Authorization`` header (a browser would send ``{"type": "auth", "key": ...}`` first).
"""

from __future__ import annotations

import argparse
import json
import random
from pathlib import Path
from typing import Any

from websockets.sync.client import connect

STATE = ("x", "y", "psi", "u", "v", "r")


def state_at(plan: dict[str, Any], t: float) -> dict[str, float]:
    """The plan's state at mission time t, linearly between its samples."""
    traj = plan["trajectory"]
    times = traj["t"]
    k = max(0, min(len(times) - 2, next((i for i, s in enumerate(times) if s > t), 0) - 1))
    w = (t - times[k]) / (times[k + 1] - times[k])
    return {n: traj[n][k] + w * (traj[n][k + 1] - traj[n][k]) for n in STATE}


def drifted(state: dict[str, float]) -> dict[str, float]:
    """The state a little off: the vehicle drifts from its plan (1 cm)."""
    return {
        **state,
        "x": state["x"] + random.gauss(0, 0.01),
        "y": state["y"] + random.gauss(0, 0.01),
    }


def measured(request: dict[str, Any], plan: dict[str, Any], t: float) -> dict[str, Any]:
    """An update at t: the vehicle's measured state, or every vehicle's for a fleet."""
    if "vehicles" in request:
        given = [{"name": v["name"], "state": drifted(state_at(v["plan"], t))}
                 for v in plan["vehicles"]]  # fmt: skip
        return {"type": "update", "t": t, "vehicles": given}
    return {"type": "update", "t": t, "state": drifted(state_at(plan, t))}


def summary(answer: dict[str, Any]) -> str:
    """The answer's objective (N^2 s): a fleet's total and its closest pair."""
    if "vehicles" in answer:
        if answer["closest"] is None:
            return "no plans"
        closest = answer["closest"]
        pair = " and ".join(closest["vehicles"])
        total = answer["total_energy"] or float("nan")
        return f"total objective {total:.6g}, closest {pair} {closest['min_distance']:.3g} m"
    energy = answer["energy"]["objective"] if answer["energy"] else float("nan")
    return f"objective {energy:.6g}"


def sampled_track(law_x: str, law_y: str, until: float) -> dict[str, Any]:
    """The first obstacle as a tracker reports it: case 1's law sampled every 0.5 s up to
    ``until`` with 2 cm of noise, continued at constant velocity."""
    ts = [0.5 * k for k in range(int(until / 0.5) + 1)]
    if law_x != "2.1*t" or law_y != "11 - 2.1*t":
        raise SystemExit("the track demo knows case 1's obstacle only")
    xs = [2.1 * t + random.gauss(0, 0.02) for t in ts]
    ys = [11 - 2.1 * t + random.gauss(0, 0.02) for t in ts]
    return {"t": ts, "x": xs, "y": ys, "extrapolate": "constant_velocity"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", default="ws://127.0.0.1:8000/replan")
    ap.add_argument("--key", default=None, help="an API key of the service")
    ap.add_argument("--request", type=Path, default=Path(__file__).with_name("case1.json"))
    ap.add_argument("--deadline", type=float, default=0.1, help="seconds per answer")
    args = ap.parse_args()
    request = json.loads(args.request.read_text())
    request["method"] = "collocation"  # a session's steps are collocation plans
    horizons = [v.get("horizon") or request["horizon"] for v in request.get("vehicles", [])]
    headers = {"Authorization": f"Bearer {args.key}"} if args.key else None
    with connect(args.url, additional_headers=headers, max_size=2**24) as ws:
        ws.send(json.dumps({"type": "start", "request": request, "deadline": args.deadline}))
        plan = json.loads(ws.recv())
        print(f"seq 0: {plan['status']} in {plan['latency']:.2f} s: {plan['message']}")
        if plan["status"] != "optimal":
            return
        horizon = float(max([request["horizon"], *horizons]))
        t = 0.0
        while t + 0.5 < horizon:
            t += 0.5
            update = measured(request, plan, t)
            if t == 5.0 and request.get("obstacles") and "vehicles" not in request:
                ob = dict(request["obstacles"][0])
                ob["track"] = sampled_track(str(ob.pop("x")), str(ob.pop("y")), t)
                update["obstacles"] = [ob, *request["obstacles"][1:]]
            ws.send(json.dumps(update))
            answer = json.loads(ws.recv())
            if answer["type"] == "error":
                print(f"t = {t:4.1f} s: error: {answer['detail']}")
                continue
            print(
                f"t = {t:4.1f} s: seq {answer['seq']:2d} {answer['status']:8s} "
                f"{1e3 * answer['latency']:6.1f} ms{' LATE' if answer['late'] else ''}, "
                f"skipped {answer['skipped']}, {summary(answer)}"
            )
            if answer["status"] == "no_plan":
                print(f"    {answer['message']}")  # the vehicle must act on its own
            else:
                plan = answer
        ws.send(json.dumps({"type": "close"}))
        print(json.loads(ws.recv()))


if __name__ == "__main__":
    main()
