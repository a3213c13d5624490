"""Live replanning: the latency of a step over WS /replan against its baselines, in one run.

    .venv/bin/python bench/replan.py --levers        # in process: what makes a step fast
    .venv/bin/python bench/replan.py [--updates 90]  # through a server: WS against HTTP

Two scenarios: case 1 of the paper (``examples/case1.json``) and two obstacles (case 1 with a
second vessel crossing). A stream of updates every 0.1 s of mission time: the measured state
is the last plan's state at t with Gaussian noise (sd 1 cm on x and y, 5 mm/s on u and v).

``--levers`` (this process, no HTTP): the warm step of :mod:`solvers.replan` on the same
stream under each lever, p50 and p99 of its wall time, IPOPT iterations and the share of
``optimal`` steps: the mesh (100, 60, 40, 30 intervals), the dual start (the previous plan's
multipliers interpolated onto the new mesh, or IPOPT's own), the barrier (IPOPT's adaptive
one from mu_init 1e-6, the warm default, or a monotone one) and a small iteration cap (4).

``--sea [--busy]`` (servers just started, two workers, every step counted): the harbour
(``examples/harbour.json``, its vessel a track reported every second, one update a second,
deadline 0.1 s), case 1 (an update every 0.1 s; with ``--busy`` also beside two CPU-bound
processes) and case 1 with an uncertain track (sigma 0.5 m, k 2: every step must require
and keep 5 m): status shares, late answers, p50 and p99 latency.

Default (a server with one worker, ``bench/serving.py``): per scenario one WS session
(deadline 0.1 s) and, after each of its answers, the same update as a POST /plan of its
window (start the measured state, horizon T - t, the laws in t + t0) with
``reuse_solutions: "scenario"`` (baseline a); then the same updates through a hand-written
warm-started CasADi Opti loop in this process (baseline b, :class:`OptiLoop`: 40 intervals
like the steps, no proof); p50 and p99 latency as the client sees it, the status shares of
the session, the share of optimal /plan answers and of converged Opti steps. A script, not a test:
nothing here asserts a target (p50 <= 20 ms, p99 <= the deadline).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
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
DEADLINE = 0.1
SECOND = {"name": "ob2", "x": "12 - 1.2*t", "y": "1 + 0.6*t", "clearance": 2.0}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def scenario(name: str) -> dict[str, Any]:
    """A /plan body (method collocation): ``case1`` or ``two`` (a second obstacle)."""
    body: dict[str, Any] = json.loads((ROOT / "examples" / "case1.json").read_text())
    body["method"] = "collocation"
    body["options"] = {"nodes": 100, "samples": 101, "max_wall_time": 30}
    if name == "two":
        body["obstacles"] = [*body["obstacles"], dict(SECOND)]
    return body


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else float("nan")


def noisy(state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The measured state: sd 1 cm on x, y and 5 mm/s on u, v."""
    return state + np.r_[rng.normal(0, 0.01, 2), 0.0, rng.normal(0, 0.005, 2), 0.0]


def times(updates: int) -> list[float]:
    return [round(0.1 * (k + 1), 6) for k in range(updates)]


# ---------------------------------------------------------------------------- levers
LEVERS: list[tuple[str, dict[str, Any]]] = [
    ("100 intervals, primal + dual, adaptive mu (warm default)", {"nodes": 100}),
    ("100 intervals, primal only", {"nodes": 100, "duals": False}),
    ("100 intervals, monotone mu", {"nodes": 100, "ipopt": (("mu_strategy", "monotone"),)}),
    ("100 intervals, max_iter 4", {"nodes": 100, "ipopt": (("max_iter", 4),)}),
    ("60 intervals", {"nodes": 60}),
    ("40 intervals", {"nodes": 40}),
    ("30 intervals", {"nodes": 30}),
    ("40 intervals, monotone mu", {"nodes": 40, "ipopt": (("mu_strategy", "monotone"),)}),
]


def lever_stream(name: str, lever: dict[str, Any], updates: int) -> dict[str, Any]:
    """One stream of warm steps in this process under ``lever``."""
    from schemas.plan import PlanRequest
    from service.inputs.problems import build_problem, plan_options
    from service.work.replanning import step_options
    from solvers.budget import Budget
    from solvers.direct.planner import plan_collocation
    from solvers.model.problem import ProblemError, check_problem
    from solvers.replan import warm_of, warm_step, window_problem

    req = PlanRequest.model_validate(scenario(name))
    mission = build_problem(req)
    whole = step_options(plan_options(req), req.options.nodes)
    first = plan_collocation(mission, whole, None, Budget(30))
    warm = warm_of(first, mission, 0.0)
    assert warm is not None, first.message
    options = step_options(plan_options(req), lever["nodes"])
    rng = np.random.default_rng(7)
    walls, iterations, statuses = [], [], []
    for k, t in enumerate(times(updates)):
        state = noisy(warm.trajectory.states(np.array([t - warm.t0]))[:, 0], rng)
        t0 = time.perf_counter()
        window = window_problem(mission, t, tuple(state))
        try:
            check_problem(window)
        except ProblemError:  # the noise put the measured state inside a keep-out
            statuses.append("inside")
            continue
        result = warm_step(
            window, warm, t, options, Budget(1.0), lever.get("ipopt", ()), lever.get("duals", True)
        )
        wall = time.perf_counter() - t0
        status = result.status if result is not None else "no run"
        if k >= 2:  # the first steps build the NLP and the solver
            walls.append(wall)
            iterations.append(result.solver.get("iterations", 0) if result else 0)
            statuses.append(status)
        if result is not None and status == "optimal":
            warm = warm_of(result, window, t) or warm
    return {
        "p50_ms": 1e3 * percentile(walls, 50),
        "p99_ms": 1e3 * percentile(walls, 99),
        "iterations_p50": percentile(iterations, 50),
        "optimal_share": statuses.count("optimal") / max(len(statuses), 1),
        "inside_share": statuses.count("inside") / max(len(statuses), 1),
        "steps": len(statuses),
    }


def levers(updates: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in ("case1", "two"):
        for label, lever in LEVERS:
            row = lever_stream(name, lever, updates)
            out[f"{name}: {label}"] = row
            log(
                f"{name:6s} {label:58s} p50 {row['p50_ms']:6.1f} ms  p99 {row['p99_ms']:6.1f} ms"
                f"  it {row['iterations_p50']:3.0f}  optimal {100 * row['optimal_share']:5.1f} %"
            )
    return out


# ---------------------------------------------------------------------------- the stream
def window_request(body: dict[str, Any], t: float, state: dict[str, float]) -> dict[str, Any]:
    """The update as a POST /plan of its window: start ``state``, horizon T - t, each law
    written in (t + t0); ``reuse_solutions: "scenario"``."""
    out = json.loads(json.dumps(body))
    out["start"] = state
    out["horizon"] = body["horizon"] - t
    for ob in out["obstacles"]:
        for axis in ("x", "y"):
            ob[axis] = re.sub(r"\bt\b", f"(t + {t})", str(ob[axis]))
    out["options"] = {**out["options"], "reuse_solutions": "scenario"}
    return out


def stream(url: str, name: str, updates: int, step_nodes: int | None) -> dict[str, Any]:
    """One WS session of ``updates`` updates and, after each answer, the same update as a
    POST /plan of its window."""
    import httpx
    from websockets.sync.client import connect

    body = scenario(name)
    rng = np.random.default_rng(11)
    ws_lat, http_lat, statuses, http_status, solver_ms = [], [], [], [], []
    late = 0
    reasons: list[str] = []
    sent_states: list[tuple[float, np.ndarray]] = []
    start: dict[str, Any] = {"type": "start", "request": body, "deadline": DEADLINE}
    if step_nodes is not None:
        start["step_nodes"] = step_nodes
    uri = url.replace("http", "ws") + "/replan"
    with (
        connect(uri, proxy=None, max_size=2**24) as ws,
        httpx.Client(base_url=url, timeout=60) as client,
    ):
        ws.send(json.dumps(start))
        plan = json.loads(ws.recv(timeout=120))
        assert plan["status"] == "optimal", plan["message"]
        for t in times(updates):
            traj = plan["trajectory"]
            exact = np.array([np.interp(t, traj["t"], traj[n]) for n in STATE])
            state = dict(zip(STATE, noisy(exact, rng).tolist(), strict=True))
            sent_states.append((t, np.array([state[k] for k in STATE])))
            sent = time.perf_counter()
            ws.send(json.dumps({"type": "update", "t": t, "state": state}))
            answer = json.loads(ws.recv(timeout=60))
            ws_lat.append(time.perf_counter() - sent)
            statuses.append(answer["status"])
            late += bool(answer["late"])
            if answer["status"] != "optimal":
                reasons.append(f"{answer['status']}: {answer['message'][:90]}")
            if answer["status"] in ("optimal", "kept"):
                plan = answer
            if "total_time" in answer.get("solver", {}):
                solver_ms.append(1e3 * answer["solver"]["total_time"])
            sent = time.perf_counter()
            r = client.post("/plan", json=window_request(body, t, state))
            http_lat.append(time.perf_counter() - sent)
            ok = r.status_code == 200
            http_status.append(str(r.json().get("status")) if ok else str(r.status_code))
        ws.send(json.dumps({"type": "close"}))
    n = len(statuses)
    return {
        "updates": n,
        "ws_p50_ms": 1e3 * percentile(ws_lat[2:], 50),
        "ws_p99_ms": 1e3 * percentile(ws_lat[2:], 99),
        "ws_step_solver_p50_ms": percentile(solver_ms, 50),
        "shares": {s: statuses.count(s) / n for s in ("optimal", "kept", "no_plan")},
        "late": late,
        "reasons": dict(Counter(reasons).most_common(6)),
        "http_p50_ms": 1e3 * percentile(http_lat[2:], 50),
        "http_p99_ms": 1e3 * percentile(http_lat[2:], 99),
        "http_optimal_share": http_status.count("optimal") / n,
        **opti_loop(body, sent_states),
    }


# ---------------------------------------------------------------------------- baseline (b)
class OptiLoop:
    """A hand-written warm-started CasADi Opti replanning loop (baseline b): the Hermite-
    Simpson NLP of the scenario on ``nodes`` intervals built once, the measured state, the
    window's length and the obstacles' centres at its points as parameters; each update
    solved by IPOPT warm from the last solution (primal and multipliers). It checks the
    clearance at its points only: no continuous-time proof, no re-simulation."""

    def __init__(self, body: dict[str, Any], nodes: int = 40) -> None:
        import casadi as ca
        from peers import IPOPT_OPTIONS

        from solvers.model.vehicle import N_INPUTS, N_STATES, NEROV, dynamics
        from solvers.motion import compile_law

        self.n, self.T = nodes, float(body["horizon"])
        self.laws = [(compile_law(o["x"]), compile_law(o["y"]), float(o["clearance"]))
                     for o in body["obstacles"]]  # fmt: skip
        goal = [float(body["goal"].get(k, 0.0)) for k in STATE]
        f, n = dynamics(NEROV), nodes
        opti = ca.Opti()
        self.x0, self.length = opti.parameter(N_STATES), opti.parameter()
        m = len(self.laws)
        self.centres = opti.parameter(2 * m, 2 * n + 1)  # nodes, then midpoints
        h = self.length / n
        X, U = opti.variable(N_STATES, n + 1), opti.variable(N_INPUTS, n + 1)
        Xm, Um = opti.variable(N_STATES, n), opti.variable(N_INPUTS, n)
        F, Fm = f.map(n + 1)(X, U, 0), f.map(n)(Xm, Um, 0)
        opti.subject_to(Xm == 0.5 * (X[:, :-1] + X[:, 1:]) + h / 8 * (F[:, :-1] - F[:, 1:]))
        opti.subject_to(X[:, 1:] == X[:, :-1] + h / 6 * (F[:, :-1] + 4 * Fm + F[:, 1:]))
        L, Lm = ca.sum1(U**2), ca.sum1(Um**2)
        opti.minimize(h / 6 * ca.sum2(L[:, :-1] + 4 * Lm + L[:, 1:]))
        opti.subject_to(X[:, 0] == self.x0)
        opti.subject_to(X[:, -1] == ca.DM(goal))
        limits = body.get("limits") or {}
        for i, key in enumerate("XYZ"):
            if limits.get(key) is not None:
                for Uc in (U, Um):
                    opti.subject_to(opti.bounded(-limits[key], Uc[i, :], limits[key]))
        pos = ca.horzcat(X[0:2, :], Xm[0:2, :])
        for j, (_, _, a) in enumerate(self.laws):
            opti.subject_to(ca.sum1((pos - self.centres[2 * j : 2 * j + 2, :]) ** 2) >= a**2)
        options = {**IPOPT_OPTIONS, "warm_start_init_point": "yes", "mu_init": 1e-6}
        opti.solver("ipopt", {"expand": True, "print_time": False}, options)
        self.opti, self.X, self.Xm = opti, X, Xm
        self.solution: Any = None

    def centres_at(self, t: float, length: float) -> np.ndarray:
        n = self.n
        tau = np.linspace(0.0, length, n + 1)
        pts = np.concatenate([tau, tau[:-1] + length / (2 * n)]) + t
        rows = []
        for lx, ly, _ in self.laws:
            rows += [lx.evaluate(pts), ly.evaluate(pts)]
        return np.vstack(rows)

    def step(self, t: float, state: np.ndarray) -> tuple[float, bool]:
        """Solve the window from (t, state); (wall time s, whether IPOPT converged)."""
        opti, length = self.opti, self.T - t
        t0 = time.perf_counter()
        opti.set_value(self.x0, state)
        opti.set_value(self.length, length)
        opti.set_value(self.centres, self.centres_at(t, length))
        if self.solution is not None:
            opti.set_initial(self.solution.value_variables())
            opti.set_initial(opti.lam_g, self.solution.value(opti.lam_g))
        else:
            s = np.linspace(0, 1, self.n + 1)
            goal = np.array([0.0] * 6)
            opti.set_initial(self.X, np.outer(state, 1 - s) + np.outer(goal, s))
        try:
            self.solution = opti.solve()
            ok = True
        except RuntimeError:
            self.solution, ok = None, False
        return time.perf_counter() - t0, ok


def opti_loop(body: dict[str, Any], updates: list[tuple[float, np.ndarray]]) -> dict[str, Any]:
    """Baseline (b) on the same updates as a session: p50 and p99 of its steps after the
    first two, and the share that converged."""
    loop = OptiLoop(body)
    loop.step(0.0, np.array([float(body["start"].get(k, 0.0)) for k in STATE]))
    walls, oks = [], []
    for k, (t, state) in enumerate(updates):
        wall, ok = loop.step(t, state)
        if k >= 2:
            walls.append(wall)
            oks.append(ok)
    return {
        "opti_p50_ms": 1e3 * percentile(walls, 50),
        "opti_p99_ms": 1e3 * percentile(walls, 99),
        "opti_converged_share": sum(oks) / max(len(oks), 1),
    }


# ---------------------------------------------------------------------------- at sea
def _state_at(plan: dict[str, Any], t: float) -> dict[str, float]:
    tr = plan["trajectory"]
    return {k: float(np.interp(t, tr["t"], tr[k])) for k in STATE}


def _harbour_vessel(t_now: float) -> dict[str, Any]:
    """The harbour's vessel (x 12, y 40 - 2 t) as the track a sensor reports by t_now: one
    sample a second up to now, continued at its velocity."""
    ts = [float(k) for k in range(int(t_now) + 1)] or [0.0]
    if len(ts) < 2:
        ts = [0.0, 1.0]
    return {
        "name": "vessel",
        "clearance": 3,
        "track": {
            "t": ts,
            "x": [12.0] * len(ts),
            "y": [40.0 - 2.0 * t for t in ts],
            "extrapolate": "constant_velocity",
        },
    }


def session(
    url: str, body: dict[str, Any], times_: list[float], deadline: float, gap: float,
    updates_of: Any = None, start_extra: dict[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """One WS session: the start, then an update at each mission time (the client's last
    plan's state with noise, sd 1 cm on x and y), ``gap`` s of wall time apart; the status
    shares, late answers, p50 and p99 of the server's latency and of what the client saw."""
    from websockets.sync.client import connect

    rng = np.random.default_rng(11)
    with connect(url.replace("http", "ws") + "/replan", proxy=None, max_size=2**24) as ws:
        t0 = time.monotonic()
        ws.send(json.dumps({"type": "start", "request": body, "deadline": deadline,
                            **(start_extra or {})}))  # fmt: skip
        plan = json.loads(ws.recv(timeout=300))
        start_s = time.monotonic() - t0
        rows = []
        for t in times_:
            state = _state_at(plan, t)
            state["x"] += float(rng.normal(0, 0.01))
            state["y"] += float(rng.normal(0, 0.01))
            msg: dict[str, Any] = {"type": "update", "t": t, "state": state}
            if updates_of is not None:
                msg["obstacles"] = updates_of(t)
            sent = time.monotonic()
            ws.send(json.dumps(msg))
            a = json.loads(ws.recv(timeout=60))
            seen = time.monotonic() - sent
            if a.get("status") in ("optimal", "kept"):
                plan = a
            rows.append((a.get("status", a.get("type")), a.get("latency", seen), seen,
                         bool(a.get("late")), a))  # fmt: skip
            time.sleep(max(0.0, gap - seen))
        ws.send(json.dumps({"type": "close"}))
    statuses = Counter(r[0] for r in rows)
    good = statuses["optimal"] + statuses["kept"]
    return {
        "start_s": round(start_s, 3),
        "updates": len(rows),
        "statuses": dict(statuses),
        "optimal_or_kept_share": round(good / max(len(rows), 1), 3),
        "late": sum(r[3] for r in rows),
        "latency_p50_ms": round(1e3 * percentile([r[1] for r in rows], 50), 1),
        "latency_p99_ms": round(1e3 * percentile([r[1] for r in rows], 99), 1),
        "seen_p50_ms": round(1e3 * percentile([r[2] for r in rows], 50), 1),
        "seen_max_ms": round(1e3 * max(r[2] for r in rows), 1),
        "answers": [r[4] for r in rows],
    }


def _busy() -> list[Any]:
    """Two CPU-bound processes beside the service."""
    import subprocess

    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]


def _uncertain_case1() -> dict[str, Any]:
    body = scenario("case1")
    t = np.linspace(0.0, 12.0, 25)
    body["obstacles"] = [{"name": "ob1", "clearance": 4.0, "track": {
        "t": t.tolist(), "x": (2.1 * t).tolist(), "y": (11 - 2.1 * t).tolist(),
        "sigma": [0.5] * t.size}}]  # fmt: skip
    body["options"]["uncertainty_factor"] = 2.0
    return body


def at_sea(busy: bool) -> dict[str, Any]:
    """The live-at-sea figures, each on a server just started (two workers): the harbour
    session with its vessel as a track reported every second, case 1 (and, with ``busy``,
    case 1 beside two CPU-bound processes), the uncertain-track session's distances."""
    from serving import server

    out: dict[str, Any] = {}
    env = {"AUVPLAN_RATE_LIMIT": "0"}
    harbour = json.loads((ROOT / "examples" / "harbour.json").read_text())
    harbour["method"] = "collocation"
    harbour["obstacles"] = [_harbour_vessel(0.0)]
    with server(2, **env) as url:
        row = session(url, harbour, [float(k) for k in range(2, 32, 2)], DEADLINE, 1.0,
                      lambda t: [_harbour_vessel(t)])  # fmt: skip
        row.pop("answers")
        out["harbour"] = row
        log(f"harbour: {json.dumps(row)}")
    with server(2, **env) as url:
        row = session(url, scenario("case1"), times(40), DEADLINE, 0.1)
        row.pop("answers")
        out["case1_fresh_idle"] = row
        log(f"case1 fresh idle: {json.dumps(row)}")
    if busy:
        procs = _busy()
        try:
            with server(2, **env) as url:
                row = session(url, scenario("case1"), times(40), DEADLINE, 0.1)
        finally:
            for p in procs:
                p.kill()
        row.pop("answers")
        out["case1_fresh_busy"] = row
        log(f"case1 fresh, two CPU-bound processes beside: {json.dumps(row)}")
    with server(2, **env) as url:
        row = session(url, _uncertain_case1(), [0.5 * k for k in range(1, 9)], 2.0, 0.0)
    kept = [a for a in row.pop("answers") if a.get("status") in ("optimal", "kept")]
    row["required_min"] = min(a["clearance"][0]["required"] for a in kept) if kept else None
    row["scanned_min"] = min(_scan_case1(a) for a in kept) if kept else None
    out["uncertain_track"] = row
    log(f"uncertain track: {json.dumps(row)}")
    return out


def _scan_case1(answer: dict[str, Any]) -> float:
    tr = answer["trajectory"]
    t = np.asarray(tr["t"])
    return float(
        np.min(np.hypot(np.asarray(tr["x"]) - 2.1 * t, np.asarray(tr["y"]) - 11 + 2.1 * t))
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--levers", action="store_true", help="the levers, in this process")
    ap.add_argument("--updates", type=int, default=90, help="updates per stream (0.1 s apart)")
    ap.add_argument("--step-nodes", type=int, default=None, help="the sessions' step mesh")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    ap.add_argument("--sea", action="store_true", help="the live-at-sea sessions (fresh servers)")
    ap.add_argument("--busy", action="store_true", help="with --sea: also beside 2 busy processes")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    if args.sea:
        res: dict[str, Any] = {"sea": at_sea(args.busy)}
    elif args.levers:
        res = {"levers": levers(args.updates)}
    else:
        from serving import server

        res = {"stream": {}}
        with server(1, AUVPLAN_WARM_UP="1", AUVPLAN_RATE_LIMIT="0") as url:
            for name in ("case1", "two"):
                row = stream(url, name, args.updates, args.step_nodes)
                res["stream"][name] = row
                log(f"{name}: {json.dumps(row)}")
    res["load_average"] = {"start": load, "end": os.getloadavg()[0]}
    print(json.dumps(res, indent=1))
    if args.out is not None:
        args.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
