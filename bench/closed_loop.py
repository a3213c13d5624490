"""A closed loop through WS /replan: a simulated vehicle follows the latest plan while the
"truth" obstacle changes course half-way, unknown to the plan.

    .venv/bin/python bench/closed_loop.py [--seed 1] [--out closed_loop.json]

The plant is the Slotine-Li closed loop of solvers/following.py (RK4 steps of 0.01 s under
zero-order hold): the controller's model is NEROV in still water, the simulated vehicle has
30 % more linear damping and meets a current of (0.05, -0.03) m/s. The session starts from
case 1 (the obstacle at (2.1 t, 11 - 2.1 t)); the truth follows that law until t = 5 s and
then turns to (-1.0, 0.9) m/s. The client sends the measured state (1 cm noise on x, y)
every 0.1 s and, every 0.5 s, the obstacle as a track of its noisy samples so far (2 cm,
continued at constant velocity); the reference is the latest `optimal` or `kept` plan (the
previous one after a `no_plan`). Simulated time runs as fast as the answers come (an answer
is applied at the time of its update: its latency is not simulated).

Checked here, independently of the service: the true distance (the plant's position against
the truth law, every 0.01 s) and its minimum against the 4 m clearance; the position error
at T; the energy spent (integral of tau' tau over the applied inputs) against the offline
optimum planned by POST /plan with the truth known. A script, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

STATE = ("x", "y", "psi", "u", "v", "r")
TRUTH = ("2.1*min(t, 5) - 1.0*max(t - 5, 0)", "11 - 2.1*min(t, 5) + 0.9*max(t - 5, 0)")
CLEARANCE = 4.0
H = 0.01  # the plant's step (s)


def truth(t: np.ndarray) -> np.ndarray:
    """The truth obstacle's centre (2, n), evaluated here."""
    t = np.asarray(t, dtype=float)
    a, b = np.minimum(t, 5.0), np.maximum(t - 5.0, 0.0)
    return np.vstack([2.1 * a - 1.0 * b, 11 - 2.1 * a + 0.9 * b])


def reference(plan: dict[str, Any], t: float) -> np.ndarray:
    """[eta_d, eta_d_dot, eta_d_ddot] (9,) at t from a plan's samples: eta_d interpolated,
    its rate J(psi) nu, the second derivative by central differences of that rate."""

    def rate(s: float) -> np.ndarray:
        traj = plan["trajectory"]
        x = [float(np.interp(s, traj["t"], traj[n])) for n in STATE]
        c, si = np.cos(x[2]), np.sin(x[2])
        return np.array([c * x[3] - si * x[4], si * x[3] + c * x[4], x[5]]), np.array(x[:3])

    d, eta = rate(t)
    acc = (rate(t + 1e-3)[0] - rate(t - 1e-3)[0]) / 2e-3
    return np.concatenate([eta, d, acc])


def track(upto: float, rng: np.random.Generator) -> dict[str, Any]:
    ts = np.arange(0.0, upto + 1e-9, 0.5)
    xy = truth(ts) + rng.normal(0.0, 0.02, (2, ts.size))
    return {"t": ts.tolist(), "x": xy[0].tolist(), "y": xy[1].tolist(),
            "extrapolate": "constant_velocity"}  # fmt: skip


def run(url: str, seed: int) -> dict[str, Any]:
    import httpx
    from websockets.sync.client import connect

    from solvers.following import closed_loop_step
    from solvers.model.current import compile_current
    from solvers.model.vehicle import NEROV, VehicleParams

    rng = np.random.default_rng(seed)
    body: dict[str, Any] = json.loads((ROOT / "examples" / "case1.json").read_text())
    body["method"] = "collocation"
    body["options"] = {"nodes": 100, "samples": 401, "max_wall_time": 30}
    plant = VehicleParams(NEROV.mass, NEROV.coriolis, (91.0, 130.0, 65.0), NEROV.quadratic_damping)
    step = closed_loop_step(NEROV, plant, None, compile_current(0.05, -0.03))
    lo, hi = [-700.0, -np.inf, -np.inf], [700.0, np.inf, np.inf]
    T = float(body["horizon"])
    x = np.array([body["start"][n] for n in STATE], dtype=float)
    distances, energy, statuses, latencies = [], 0.0, [], []
    with connect(url.replace("http", "ws") + "/replan", proxy=None, max_size=2**24) as ws:
        ws.send(json.dumps({"type": "start", "request": body, "deadline": 0.1}))
        plan = json.loads(ws.recv(timeout=120))
        assert plan["status"] == "optimal", plan["message"]
        steps = round(T / H)
        for k in range(steps):
            t = k * H
            if k and k % 10 == 0 and t < T - 0.05:  # every 0.1 s
                measured = x + np.r_[rng.normal(0, 0.01, 2), 0, 0, 0, 0]
                update: dict[str, Any] = {
                    "type": "update", "t": round(t, 6),
                    "state": dict(zip(STATE, measured.tolist(), strict=True)),
                }  # fmt: skip
                if k % 50 == 0:  # every 0.5 s: the tracker's samples so far
                    ob = {"name": "ob1", "clearance": CLEARANCE, "track": track(t, rng)}
                    update["obstacles"] = [ob]
                ws.send(json.dumps(update))
                answer = json.loads(ws.recv(timeout=60))
                if answer["type"] == "plan":
                    statuses.append(answer["status"])
                    latencies.append(answer["latency"])
                    if answer["status"] in ("optimal", "kept"):
                        plan = answer
                else:
                    statuses.append("error: " + answer["detail"][:60])
            ref = reference(plan, t)
            out = step(x, ref, t, H, [8.5] * 3, [1.0] * 3, lo, hi)
            tau = np.asarray(out[1]).ravel()
            energy += float(tau @ tau) * H
            x = np.asarray(out[0]).ravel()
            distances.append(float(np.hypot(*(x[:2] - truth(np.array([t + H]))[:, 0]))))
        ws.send(json.dumps({"type": "close"}))
    offline = dict(body)
    offline["obstacles"] = [{"name": "ob1", "x": TRUTH[0], "y": TRUTH[1], "clearance": CLEARANCE}]
    best = httpx.post(url + "/plan", json=offline, timeout=120).json()
    optimum = best["energy"]["objective"] if best.get("status") == "optimal" else None
    goal = np.array([body["goal"]["x"], body["goal"]["y"]])
    return {
        "min_true_distance": min(distances),
        "clearance": CLEARANCE,
        "final_position_error": float(np.hypot(*(x[:2] - goal))),
        "energy": energy,
        "offline_optimum": optimum,
        "energy_ratio": energy / optimum if optimum else None,
        "statuses": dict(Counter(statuses)),
        "latency_p50_ms": 1e3 * float(np.median(latencies)),
        "latency_max_ms": 1e3 * float(np.max(latencies)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from serving import server

    with server(1, AUVPLAN_WARM_UP="1", AUVPLAN_RATE_LIMIT="0") as url:
        res = run(url, args.seed)
    print(json.dumps(res, indent=1))
    if args.out is not None:
        args.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
