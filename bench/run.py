"""Benchmarks of the planner, side by side with peers, all measured in the same run.

    bench/.venv/bin/python bench/run.py [--quick] [--out bench/results.json]

Sections (bench/README.md explains every figure):

1. latency and objective on case 1 and the ICS case: ours (``plan_collocation``) cold (first
   call in a fresh process) and warm (median of repeats here), a hand-written CasADi Opti
   built per request, rockit (if importable); on obstacle-free case 1, scipy's solve_bvp on
   the Pontryagin BVP against ``solve_indirect``;
2. HTTP: latency of POST /plan on a uvicorn subprocess with one worker, the share of it
   outside the solver, and the share of the solver's time spent verifying;
3. scaling of the warm solve time with the mesh size and with the obstacle count, with the
   fitted log-log exponent;
4. throughput with one and with two worker processes, and their ratio;
5. random scenarios with 1-4 moving obstacles: success rate and median time.

Timings are medians over repeats; ratios compare figures measured in the same run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import functools
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread per process, as the service runs

import numpy as np  # noqa: E402  (after the thread settings)

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import cases  # noqa: E402
import peers  # noqa: E402
from serving import server  # noqa: E402

from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation  # noqa: E402

CASES = ("case1", "ics")


@dataclass(frozen=True)
class Config:
    """How much to measure."""

    repeats: int  # warm repeats in-process (ours and Opti)
    rockit_repeats: int
    rockit_methods: tuple[str, ...]
    cold_methods: tuple[str, ...]
    http_repeats: int
    throughput_requests: int
    scaling_nodes: tuple[int, ...]
    scaling_obstacles: tuple[int, ...]
    scaling_repeats: int
    scenarios: int
    nodes: int = 100


FULL = Config(
    repeats=7,
    rockit_repeats=3,
    rockit_methods=("multiple-shooting", "collocation"),
    cold_methods=("ours", "opti-hermite-simpson", "rockit-multiple-shooting"),
    http_repeats=15,
    throughput_requests=20,
    scaling_nodes=(50, 100, 200, 400, 800),
    scaling_obstacles=(1, 2, 4, 8),
    scaling_repeats=3,
    scenarios=10,
)
QUICK = Config(
    repeats=3,
    rockit_repeats=1,
    rockit_methods=("multiple-shooting",),
    cold_methods=("ours", "opti-hermite-simpson"),
    http_repeats=5,
    throughput_requests=8,
    scaling_nodes=(50, 100, 200),
    scaling_obstacles=(1, 2, 4, 8),
    scaling_repeats=1,
    scenarios=10,
)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def median(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def rel_diff(value: float, reference: float) -> float:
    return (value - reference) / abs(reference) if reference else float("nan")


def fit_exponent(x: list[float], y: list[float]) -> float:
    """Slope of the least-squares line through (log x, log y)."""
    ok = [(a, b) for a, b in zip(x, y, strict=True) if a > 0 and b > 0]
    if len(ok) < 2:
        return float("nan")
    lx, ly = np.log([a for a, _ in ok]), np.log([b for _, b in ok])
    return float(np.polyfit(lx, ly, 1)[0])


# ---------------------------------------------------------------------------- machine
def _read(path: str) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def machine_info() -> dict[str, Any]:
    from importlib.metadata import version

    model = "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "cores": os.cpu_count(),
        "cpu_model": model,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "casadi": version("casadi"),
        "numpy": np.__version__,
        "rockit": peers.rockit_version() if peers.rockit_available() else None,
        "cpu_affinity": len(os.sched_getaffinity(0)),
        "cgroup_cpu_max": _read("/sys/fs/cgroup/cpu.max"),
        "load_average_start": list(os.getloadavg()),
        "threads_per_process": os.environ.get("OMP_NUM_THREADS"),
    }


# ---------------------------------------------------------------------------- section 1
def ours(problem: Any, nodes: int = 100, reuse: bool | str = False) -> tuple[float, PlanResult]:
    """One plan in this process. ``reuse`` is ``options.reuse_solutions``: True (the
    service's default) confirms an exact repeat from its verified plan, "scenario" also starts
    from the process's earlier solutions of the same scenario (a replanning loop, opt-in);
    False solves every plan from the guesses (the compiled NLPs are cached either way)."""
    t0 = time.perf_counter()
    result = plan_collocation(problem, PlanOptions(nodes=nodes, reuse_solutions=reuse))
    return time.perf_counter() - t0, result


#: replanning: the goal of each request moves by up to this much (m) in x and y.
REPLAN_JITTER = 0.5


def replan_sequence(problem: Any, count: int, seed: int = 7) -> list[Any]:
    """``count`` variants of ``problem`` with the goal moved at random (as a replanning loop
    sends them: same structure, new data)."""
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        goal = list(problem.goal)
        goal[0] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        goal[1] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        out.append(replace(problem, goal=tuple(goal)))
    return out


def section_replan(problem: Any, cfg: Config) -> dict[str, Any]:
    """A replanning loop: perturbed problems solved in turn with the scenario memory (ours,
    ``reuse_solutions: "scenario"``), from scratch (ours without reuse, which is also what the
    default gives a new goal), and by the Opti peer built per request."""
    from solvers.direct.planner import MEMORY

    seq = replan_sequence(problem, cfg.repeats)
    MEMORY.clear()
    ours(problem, cfg.nodes, reuse="scenario")  # the loop's first plan fills the memory
    reuse_t, fresh_t, opti_t, diffs, diffs_opti, statuses = [], [], [], [], [], []
    for prob in seq:
        w, r = ours(prob, cfg.nodes, reuse="scenario")
        wf, rf = ours(prob, cfg.nodes, reuse=False)
        po = peers.opti_plan(prob, cfg.nodes, "hermite-simpson")
        reuse_t.append(w)
        fresh_t.append(wf)
        opti_t.append(po.total_time)
        statuses.append(r.status)
        diffs.append(abs(rel_diff(r.energy.objective, rf.energy.objective)))
        diffs_opti.append(abs(rel_diff(po.objective, r.energy.objective)))
    MEMORY.clear()
    return {
        "requests": len(seq),
        "goal_jitter": REPLAN_JITTER,
        "latency_reuse": median(reuse_t),
        "latency_fresh": median(fresh_t),
        "latency_opti": median(opti_t),
        "opti_over_reuse": median(opti_t) / median(reuse_t),
        "all_optimal": all(st == "optimal" for st in statuses),
        "max_rel_diff_reuse_vs_fresh": max(diffs),
        "max_rel_diff_opti_vs_reuse": max(diffs_opti),
    }


def ours_record(wall: float, result: PlanResult) -> dict[str, Any]:
    s = result.solver
    starts = s.get("starts", [])
    history = s.get("refinement_history") or [{}]
    n0 = history[0].get("intervals")  # the full mesh the plan started on
    first = next(
        (a for a in starts if a.get("intervals") == n0 and not any(a.get("clearance_margins", []))),
        None,
    )
    return {
        "latency": wall,
        "status": result.status,
        "objective": result.energy.objective,
        "total_time": s.get("total_time"),
        "solve_time": s.get("solve_time"),
        "verify_time": s.get("verify_time"),
        "starts_tried": s.get("starts_tried"),
        "mesh_refinements": s.get("mesh_refinements"),
        "intervals": s.get("intervals"),
        # the first IPOPT run on the full uniform mesh without clearance margins: the same
        # NLP as the Opti peer (with screening it starts from the coarse solution)
        "first_start_objective": first["objective"] if first else None,
        "first_start_time": first["wall_time"] if first else None,
    }


_COLD_CALLS: dict[str, tuple[str, str]] = {
    "ours": (
        "from solvers.direct.planner import PlanOptions, plan_collocation",
        "r = plan_collocation(problem, PlanOptions(nodes={nodes}))\n"
        "objective, ok = r.energy.objective, r.status == 'optimal'",
    ),
    "opti-hermite-simpson": (
        "import peers",
        "r = peers.opti_plan(problem, {nodes}, 'hermite-simpson')\n"
        "objective, ok = r.objective, r.success",
    ),
    "rockit-multiple-shooting": (
        "import peers, rockit",
        "r = peers.rockit_plan(problem, {nodes}, 'multiple-shooting')\n"
        "objective, ok = r.objective, r.success",
    ),
}

_COLD_TEMPLATE = """
import time
t0 = time.perf_counter()
import json, sys
sys.path.insert(0, {bench!r})
import cases
{imports}
t1 = time.perf_counter()
problem = cases.example({case!r})
t2 = time.perf_counter()
{call}
t3 = time.perf_counter()
print(json.dumps({{"import": t1 - t0, "first_call": t3 - t2, "objective": objective,
                  "success": bool(ok)}}))
"""


def cold(method: str, case: str, nodes: int) -> dict[str, Any]:
    """First call in a fresh interpreter: imports and first solve, timed inside it."""
    imports, call = _COLD_CALLS[method]
    code = _COLD_TEMPLATE.format(
        bench=str(BENCH), imports=imports, case=case, call=call.format(nodes=nodes)
    )
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1:], "process_wall": wall}
    out: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_wall"] = wall
    return out


def repeat_peer(fn: Callable[[], peers.PeerResult], n: int) -> dict[str, Any]:
    runs = [fn() for _ in range(n)]
    last = runs[-1]
    return {
        "name": last.name,
        "success": all(r.success for r in runs),
        "status": last.status,
        "objective": last.objective,
        "latency": median([r.total_time for r in runs]),
        "build_time": median([r.build_time for r in runs]),
        "solve_time": median([r.solve_time for r in runs]),
        "iterations": last.iterations,
        "repeats": n,
        "extra": last.extra,
    }


def section_inprocess(cfg: Config) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for case in CASES:
        log(f"[1] {case}: cold runs")
        colds = {m: cold(m, case, cfg.nodes) for m in cfg.cold_methods}
        problem = cases.example(case)
        log(f"[1] {case}: ours, warm")
        ours(problem, cfg.nodes)  # warm-up: builds and caches the NLPs of this structure
        runs = [ours_record(*ours(problem, cfg.nodes)) for _ in range(cfg.repeats)]
        ref = runs[-1]["objective"]
        log(f"[1] {case}: ours, repeated request with reuse")
        from solvers.direct.planner import MEMORY

        MEMORY.clear()
        ours(problem, cfg.nodes, reuse=True)
        repeat = [ours_record(*ours(problem, cfg.nodes, reuse=True)) for _ in range(cfg.repeats)]
        MEMORY.clear()
        log(f"[1] {case}: replanning loop (ours with and without reuse, Opti)")
        replan = section_replan(problem, cfg)
        entry: dict[str, Any] = {
            "ours": {
                "latency": median([r["latency"] for r in runs]),
                "solve_time": median([r["solve_time"] for r in runs]),
                "verify_time": median([r["verify_time"] for r in runs]),
                "first_start_time": median([r["first_start_time"] or 0.0 for r in runs]),
                "repeats": cfg.repeats,
                **{
                    k: runs[-1][k]
                    for k in runs[-1]
                    if k not in ("latency", "solve_time", "verify_time", "first_start_time")
                },
                "cold": colds.get("ours"),
            },
            "ours_repeat": {
                "latency": median([r["latency"] for r in repeat]),
                "solve_time": median([r["solve_time"] for r in repeat]),
                "verify_time": median([r["verify_time"] for r in repeat]),
                "objective": repeat[-1]["objective"],
                "status": repeat[-1]["status"],
                "rel_diff_vs_fresh": rel_diff(repeat[-1]["objective"], ref),
            },
            "replan": replan,
        }
        peer_fns: dict[str, tuple[Callable[[], peers.PeerResult], int]] = {
            "opti-hermite-simpson": (
                functools.partial(peers.opti_plan, problem, cfg.nodes, "hermite-simpson"),
                cfg.repeats,
            ),
            "opti-trapezoidal": (
                functools.partial(peers.opti_plan, problem, cfg.nodes, "trapezoidal"),
                cfg.repeats,
            ),
        }
        if peers.rockit_available():
            for m in cfg.rockit_methods:
                peer_fns[f"rockit-{m}"] = (
                    functools.partial(peers.rockit_plan, problem, cfg.nodes, m),
                    cfg.rockit_repeats,
                )
        else:
            entry["rockit"] = {"error": "rockit is not importable in this interpreter"}
        for name, (fn, n) in peer_fns.items():
            log(f"[1] {case}: {name}")
            if n > 1 or not name.startswith("rockit"):
                fn()  # warm-up (imports, first Function compilations); rockit rebuilds anyway
            rec = repeat_peer(fn, n)
            rec["rel_diff_vs_ours"] = rel_diff(rec["objective"], ref)
            rec["rel_diff_vs_ours_first_start"] = rel_diff(
                rec["objective"], runs[-1]["first_start_objective"]
            )
            rec["latency_ratio_vs_ours"] = rec["latency"] / entry["ours"]["latency"]
            rec["latency_ratio_vs_ours_repeat"] = rec["latency"] / entry["ours_repeat"]["latency"]
            rec["cold"] = colds.get(name)
            entry[name] = rec
        out[case] = entry
    out["bvp"] = section_bvp(cfg)
    return out


def section_bvp(cfg: Config) -> dict[str, Any]:
    """Obstacle-free case 1: solve_indirect (multiple shooting) against scipy's solve_bvp,
    both warm-started from the same collocation plan, and both cold."""
    from solvers.indirect.method import costates_from_plan, solve_indirect

    log("[1] obstacle-free case 1: solve_indirect vs solve_bvp")
    problem = cases.obstacle_free("case1")
    _, plan = ours(problem, cfg.nodes)
    lam_t, lam = costates_from_plan(plan)
    tm = plan.trajectory.states.breaks
    z0 = np.vstack(
        [plan.trajectory.states(tm), np.vstack([np.interp(tm, lam_t, row) for row in lam])]
    )
    solve_indirect(problem, plan)  # warm-up (builds the shooting functions)
    out: dict[str, Any] = {"collocation_objective": plan.energy.objective}
    n = max(1, cfg.repeats // 2)
    for label, use_plan in (("warm", True), ("cold", False)):
        times, res = [], None
        for _ in range(n):
            t0 = time.perf_counter()
            res = solve_indirect(problem, plan if use_plan else None)
            times.append(time.perf_counter() - t0)
        assert res is not None
        bvp = repeat_peer(
            (lambda: peers.bvp_plan(problem, tm, z0))
            if use_plan
            else (lambda: peers.bvp_plan(problem)),
            n,
        )
        bvp["rel_diff_vs_ours"] = rel_diff(bvp["objective"], res.objective)
        bvp["latency_ratio_vs_ours"] = bvp["latency"] / median(times)
        out[label] = {
            "ours": {
                "latency": median(times),
                "converged": res.converged,
                "objective": res.objective,
                "residual_norm": res.residual_norm,
                "warm_start": res.warm_start,
                "rel_diff_vs_collocation": rel_diff(res.objective, plan.energy.objective),
            },
            "solve_bvp": bvp,
        }
    return out


# ---------------------------------------------------------------------------- HTTP
def http_bodies(mode: str, count: int) -> list[dict[str, Any]]:
    """Case 1 request bodies: "fresh" (reuse_solutions off: every request solved from the
    guesses), "repeat" (the same request, the service's defaults), "replan" (the goal moved
    at random per request, with ``reuse_solutions: "scenario"``)."""
    body = cases.request_body("case1", "collocation")
    if mode == "fresh":
        body["options"]["reuse_solutions"] = False
        return [body] * count
    if mode == "repeat":
        return [body] * count
    body["options"]["reuse_solutions"] = "scenario"
    rng = np.random.default_rng(11)
    out = []
    for _ in range(count):
        b = json.loads(json.dumps(body))
        b["goal"]["x"] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        b["goal"]["y"] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        out.append(b)
    return out


def section_http(url: str, cfg: Config) -> dict[str, Any]:
    return {mode: http_latency(url, mode, cfg) for mode in ("fresh", "repeat", "replan")}


def http_latency(url: str, mode: str, cfg: Config) -> dict[str, Any]:
    import httpx

    warm_up = cases.request_body("case1", "collocation")
    rows: list[dict[str, float]] = []
    with httpx.Client(base_url=url, timeout=120) as client:
        for _ in range(2):  # warm the worker's caches (and its memory, for repeat/replan)
            client.post("/plan", json=warm_up).raise_for_status()
        for body in http_bodies(mode, cfg.http_repeats):
            t0 = time.perf_counter()
            r = client.post("/plan", json=body)
            latency = time.perf_counter() - t0
            r.raise_for_status()
            data = r.json()
            solver = data["solver"]
            rows.append(
                {
                    "latency": latency,
                    "total_time": float(solver["total_time"]),
                    "verify_time": float(solver["verify_time"]),
                    "bytes": len(r.content),
                    "optimal": data["status"] == "optimal",
                    "objective": float(data["energy"]["objective"]),
                }
            )
    lat = median([r["latency"] for r in rows])
    return {
        "mode": mode,
        "all_optimal": all(r["optimal"] for r in rows),
        "objective": rows[-1]["objective"],
        "repeats": len(rows),
        "latency": lat,
        "solver_total_time": median([r["total_time"] for r in rows]),
        "verify_time": median([r["verify_time"] for r in rows]),
        "non_solver_share": median([1 - r["total_time"] / r["latency"] for r in rows]),
        # the issue's definition: HTTP, validation and verification, i.e. all but the solving
        "non_solver_share_with_verification": median(
            [1 - (r["total_time"] - r["verify_time"]) / r["latency"] for r in rows]
        ),
        "verify_share_of_solver": median([r["verify_time"] / r["total_time"] for r in rows]),
        "verify_share_of_http": median([r["verify_time"] / r["latency"] for r in rows]),
        "response_bytes": int(median([r["bytes"] for r in rows])),
    }


async def _burst(url: str, body: dict[str, Any], total: int, in_flight: int) -> dict[str, Any]:
    import httpx

    sem = asyncio.Semaphore(in_flight)
    statuses: list[int] = []
    solver_times: list[float] = []

    async def one(client: httpx.AsyncClient) -> None:
        async with sem:
            r = await client.post("/plan", json=body)
            statuses.append(r.status_code)
            if r.status_code == 200:
                solver_times.append(float(r.json()["solver"]["total_time"]))

    async with httpx.AsyncClient(base_url=url, timeout=300) as client:
        t0 = time.perf_counter()
        await asyncio.gather(*(one(client) for _ in range(total)))
        wall = time.perf_counter() - t0
    ok = sum(s == 200 for s in statuses)
    return {
        "requests": total,
        "ok": ok,
        "wall": wall,
        "requests_per_s": ok / wall,
        # the solver's own time per request: if it grows with the workers, the cores are
        # contended (by the workers or by other processes), not the service serialised
        "median_solver_time": median(solver_times),
    }


def throughput(url: str, workers: int, cfg: Config, warm: bool = False) -> dict[str, Any]:
    body = http_bodies("fresh", 1)[0]  # every request a full solve: the cores do the work
    in_flight = 2 * workers
    if not warm:  # warm every worker's caches: a burst of concurrent requests, not timed
        asyncio.run(_burst(url, body, 2 * workers, workers))
    out = asyncio.run(_burst(url, body, cfg.throughput_requests, in_flight))
    out.update({"workers": workers, "in_flight": in_flight})
    return out


# ---------------------------------------------------------------------------- section 3
def section_scaling(cfg: Config) -> dict[str, Any]:
    def measure(problem: Any, nodes: int) -> dict[str, Any]:
        ours(problem, nodes)  # warm-up: NLP build for this structure
        recs = [ours_record(*ours(problem, nodes)) for _ in range(cfg.scaling_repeats)]
        return {
            "latency": median([r["latency"] for r in recs]),
            "solve_time": median([r["solve_time"] for r in recs]),
            "verify_time": median([r["verify_time"] for r in recs]),
            "starts_tried": recs[-1]["starts_tried"],
            "mesh_refinements": recs[-1]["mesh_refinements"],
            "final_intervals": recs[-1]["intervals"],
            "status": recs[-1]["status"],
            "objective": recs[-1]["objective"],
            "solve_time_per_start": median(
                [r["solve_time"] / max(1, r["starts_tried"]) for r in recs]
            ),
        }

    case1 = cases.example("case1")
    by_nodes: dict[str, Any] = {}
    for n in cfg.scaling_nodes:
        log(f"[3] case 1 at {n} nodes")
        by_nodes[str(n)] = measure(case1, n)
    by_obs: dict[str, Any] = {}
    for m in cfg.scaling_obstacles:
        log(f"[3] {m} obstacles at {cfg.nodes} nodes")
        by_obs[str(m)] = measure(cases.spread_obstacles(m), cfg.nodes)
    xs_n = [float(n) for n in cfg.scaling_nodes]
    xs_m = [float(m) for m in cfg.scaling_obstacles]
    return {
        "nodes": by_nodes,
        "obstacles": by_obs,
        "exponent_nodes_latency": fit_exponent(
            xs_n, [by_nodes[str(int(n))]["latency"] for n in xs_n]
        ),
        "exponent_nodes_solve": fit_exponent(
            xs_n, [by_nodes[str(int(n))]["solve_time"] for n in xs_n]
        ),
        "exponent_obstacles_latency": fit_exponent(
            xs_m, [by_obs[str(int(m))]["latency"] for m in xs_m]
        ),
        "exponent_obstacles_per_start": fit_exponent(
            xs_m, [by_obs[str(int(m))]["solve_time_per_start"] for m in xs_m]
        ),
    }


# ---------------------------------------------------------------------------- section 5
def section_random(cfg: Config, seed: int = 20240611) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    for i in range(cfg.scenarios):
        problem = cases.random_scenario(rng, i)
        wall, res = ours(problem, cfg.nodes)
        rows.append(
            {
                "obstacles": len(problem.obstacles),
                "goal": list(problem.goal[:2]),
                "status": res.status,
                "latency": wall,
                "objective": res.energy.objective,
                "starts_tried": res.solver.get("starts_tried"),
            }
        )
        log(f"[5] scenario {i}: {len(problem.obstacles)} obstacles, {res.status}, {wall:.2f} s")
    ok = [r for r in rows if r["status"] == "optimal"]
    return {
        "seed": seed,
        "scenarios": rows,
        "success_rate": len(ok) / len(rows) if rows else float("nan"),
        "median_latency": median([r["latency"] for r in rows]),
        "median_latency_successful": median([r["latency"] for r in ok]),
    }


# ---------------------------------------------------------------------------- report
def fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        if not np.isfinite(x):
            return "nan"
        return f"{x:.{digits}g}"
    return str(x)


def pct(x: float | None) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def peer_ratios(res: dict[str, Any], latency: float) -> tuple[float, float | None]:
    """Case 1's in-process Opti and rockit (multiple shooting) latencies over ``latency``;
    None for rockit when it did not run."""
    e1 = res["inprocess"]["case1"]
    rockit = e1.get("rockit-multiple-shooting", {}).get("latency")
    opti = e1["opti-hermite-simpson"]["latency"] / latency
    return opti, (rockit / latency if rockit else None)


def print_report(res: dict[str, Any]) -> str:
    """Print the plain-text tables; return the Markdown summary."""
    lines: list[str] = []
    p = lines.append
    m = res["machine"]
    p(
        f"machine: {m['cores']} cores, {m['cpu_model']}, python {m['python']}, "
        f"casadi {m['casadi']}, rockit {m['rockit']}, {m['date']}, "
        f"load average at start {m['load_average_start'][0]:.2f}"
    )
    p("")
    p("1. in-process latency (s) and objective integral tau'tau dt")
    head = (
        f"{'case':6} {'method':26} {'cold':>7} {'warm':>7} {'x ours':>7} "
        f"{'objective':>14} {'rel.diff':>10} {'vs uniform':>10} status"
    )
    p(head)
    for case in CASES:
        e = res["inprocess"][case]
        o = e["ours"]
        c = o.get("cold") or {}
        p(
            f"{case:6} {'ours (plan_collocation)':26} {fmt(c.get('first_call')):>7} "
            f"{fmt(o['latency']):>7} {'1':>7} {o['objective']:14.6f} {'0':>10} "
            f"{fmt(rel_diff(o['objective'], o['first_start_objective'])):>10} "
            f"{o['status']} ({o['starts_tried']} starts, {o['mesh_refinements']} refinements)"
        )
        p(
            f"{case:6} {'  ours: 1st full-mesh run':26} {'-':>7} {fmt(o['first_start_time']):>7} "
            f"{fmt(o['first_start_time'] / o['latency']):>7} "
            f"{o['first_start_objective']:14.6f} "
            f"{fmt(rel_diff(o['first_start_objective'], o['objective'])):>10} {'0':>10} "
            "IPOPT alone, uniform mesh, no margins, no verification"
        )
        rp = e["ours_repeat"]
        p(
            f"{case:6} {'  ours: same request, reuse':26} {'-':>7} {fmt(rp['latency']):>7} "
            f"{fmt(rp['latency'] / o['latency']):>7} {rp['objective']:14.6f} "
            f"{fmt(rp['rel_diff_vs_fresh']):>10} {'-':>10} {rp['status']}"
        )
        for name, r in e.items():
            if name in ("ours", "ours_repeat") or "objective" not in r:
                continue
            cc = r.get("cold") or {}
            p(
                f"{case:6} {name:26} {fmt(cc.get('first_call')):>7} {fmt(r['latency']):>7} "
                f"{fmt(r['latency_ratio_vs_ours']):>7} {r['objective']:14.6f} "
                f"{fmt(r['rel_diff_vs_ours']):>10} {fmt(r['rel_diff_vs_ours_first_start']):>10} "
                f"{r['status']}"
            )
        if "rockit" in e:
            p(f"{case:6} rockit: {e['rockit']['error']}")
        rl = e["replan"]
        p(
            f"{case:6} replanning loop, {rl['requests']} goals moved up to "
            f"{rl['goal_jitter']} m: ours with reuse {fmt(rl['latency_reuse'])} s, without "
            f"{fmt(rl['latency_fresh'])} s, Opti {fmt(rl['latency_opti'])} s "
            f"({fmt(rl['opti_over_reuse'])} x ours); objectives: reuse vs fresh "
            f"{fmt(rl['max_rel_diff_reuse_vs_fresh'])}, Opti vs ours "
            f"{fmt(rl['max_rel_diff_opti_vs_reuse'])}; all optimal: {rl['all_optimal']}"
        )
    p(
        "   cold = first call in a fresh interpreter (imports excluded, shown in the JSON); "
        "warm = median; x ours = warm latency / ours;"
    )
    p(
        "   rel.diff = (objective - ours) / ours; vs uniform = against our first start "
        "(its first IPOPT run on the uniform mesh: the same NLP as opti-hermite-simpson)"
    )
    b = res["inprocess"]["bvp"]
    p("")
    p("   obstacle-free case 1, Pontryagin BVP")
    for label in ("warm", "cold"):
        o, s = b[label]["ours"], b[label]["solve_bvp"]
        p(
            f"   {label:4} solve_indirect {fmt(o['latency'])} s  J = {o['objective']:.6f} "
            f"({'converged' if o['converged'] else 'NOT converged'}) | solve_bvp "
            f"{fmt(s['latency'])} s  J = {s['objective']:.6f} "
            f"({'ok' if s['success'] else 'failed'})"
            f"  rel.diff {fmt(s['rel_diff_vs_ours'])}  x ours {fmt(s['latency_ratio_vs_ours'])}"
        )
    p(f"   collocation objective {b['collocation_objective']:.6f}")

    hh = res.get("http")
    p("")
    p("2. HTTP POST /plan, case 1, collocation, 1 worker, sequential")
    if hh:
        for mode, h in hh.items():
            opti, rockit = peer_ratios(res, h["latency"])
            vs_rockit = f", rockit / ours {fmt(rockit)}" if rockit else ""
            p(
                f"   {mode:7} latency {fmt(h['latency'])} s (median of {h['repeats']}), solver "
                f"total {fmt(h['solver_total_time'])} s, outside the solver "
                f"{pct(h['non_solver_share'])}, verification {pct(h['verify_share_of_http'])}, "
                f"together {pct(h['non_solver_share_with_verification'])} of HTTP; "
                f"Opti / ours {fmt(opti)}{vs_rockit}; "
                f"all optimal: {h['all_optimal']}"
            )
    s3 = res["scaling"]
    p("")
    p("3. scaling (warm, case 1)")
    p(f"   {'nodes':>6} {'latency':>8} {'solve':>8} {'verify':>8} {'final N':>8} status")
    for n, r in s3["nodes"].items():
        p(
            f"   {n:>6} {fmt(r['latency']):>8} {fmt(r['solve_time']):>8} "
            f"{fmt(r['verify_time']):>8} {fmt(r['final_intervals']):>8} {r['status']}"
        )
    p(
        f"   exponent vs nodes: latency {fmt(s3['exponent_nodes_latency'])}, "
        f"solve {fmt(s3['exponent_nodes_solve'])}"
    )
    p(f"   {'obst.':>6} {'latency':>8} {'solve':>8} {'starts':>8} {'/start':>8} status")
    for k, r in s3["obstacles"].items():
        p(
            f"   {k:>6} {fmt(r['latency']):>8} {fmt(r['solve_time']):>8} "
            f"{fmt(r['starts_tried']):>8} {fmt(r['solve_time_per_start']):>8} {r['status']}"
        )
    p(
        f"   exponent vs obstacles: latency {fmt(s3['exponent_obstacles_latency'])}, "
        f"solve per start {fmt(s3['exponent_obstacles_per_start'])}"
    )
    t = res.get("throughput")
    p("")
    p("4. throughput, case 1 collocation over HTTP")
    if t:
        for w in ("1", "2"):
            r = t[w]
            p(
                f"   {w} worker(s): {r['ok']}/{r['requests']} ok, {r['in_flight']} in flight, "
                f"{fmt(r['requests_per_s'])} requests/s, solver time per request "
                f"{fmt(r['median_solver_time'])} s"
            )
        p(f"   ratio 2 workers / 1 worker: {fmt(t['ratio'])} (target >= 1.8)")
    r5 = res["random"]
    p("")
    p(
        f"5. random scenarios (seed {r5['seed']}): success {pct(r5['success_rate'])} of "
        f"{len(r5['scenarios'])}, median latency {fmt(r5['median_latency'])} s "
        f"(successful only {fmt(r5['median_latency_successful'])} s)"
    )
    print("\n".join(lines))
    return markdown(res)


def markdown(res: dict[str, Any]) -> str:
    m = res["machine"]
    rows = ["| figure | value |", "|---|---|"]
    add = rows.append
    for case in CASES:
        e = res["inprocess"][case]
        o = e["ours"]
        c = o.get("cold") or {}
        add(
            f"| {case}: ours, warm / cold latency | {fmt(o['latency'])} s / "
            f"{fmt(c.get('first_call'))} s (J = {o['objective']:.1f}) |"
        )
        rp = e["ours_repeat"]
        add(f"| {case}: ours, same request again (reuse) | {fmt(rp['latency'])} s |")
        for name, r in e.items():
            if name in ("ours", "ours_repeat") or "objective" not in r:
                continue
            add(
                f"| {case}: {name}, warm latency | {fmt(r['latency'])} s "
                f"({fmt(r['latency_ratio_vs_ours'])} x ours), J rel. diff "
                f"{r['rel_diff_vs_ours']:+.1e} |"
            )
        rl = e["replan"]
        add(
            f"| {case}: replanning loop (goal moved up to {rl['goal_jitter']} m) | ours "
            f"{fmt(rl['latency_reuse'])} s with reuse, {fmt(rl['latency_fresh'])} s without; "
            f"Opti {fmt(rl['latency_opti'])} s ({fmt(rl['opti_over_reuse'])} x ours) |"
        )
    b = res["inprocess"]["bvp"]["warm"]
    add(
        f"| obstacle-free case 1: solve_indirect / solve_bvp | {fmt(b['ours']['latency'])} s / "
        f"{fmt(b['solve_bvp']['latency'])} s, J rel. diff "
        f"{b['solve_bvp']['rel_diff_vs_ours']:+.1e} |"
    )
    hh = res.get("http")
    if hh:
        for mode, h in hh.items():
            opti, rockit = peer_ratios(res, h["latency"])
            vs_rockit = f", rockit {fmt(rockit)} x" if rockit else ""
            add(
                f"| HTTP POST /plan case 1, {mode} (1 worker) | {fmt(h['latency'])} s; Opti "
                f"{fmt(opti)} x{vs_rockit}; HTTP + validation "
                f"{pct(h['non_solver_share'])}, verification {pct(h['verify_share_of_http'])} |"
            )
    s3 = res["scaling"]
    add(
        f"| solve time vs nodes ({', '.join(s3['nodes'])}) | exponent "
        f"{fmt(s3['exponent_nodes_latency'])} |"
    )
    add(
        f"| solve time vs obstacles ({', '.join(s3['obstacles'])}) | exponent "
        f"{fmt(s3['exponent_obstacles_latency'])} ({fmt(s3['exponent_obstacles_per_start'])} "
        "per start) |"
    )
    t = res.get("throughput")
    if t:
        add(
            f"| throughput 1 / 2 workers | {fmt(t['1']['requests_per_s'])} / "
            f"{fmt(t['2']['requests_per_s'])} requests/s (ratio {fmt(t['ratio'])}) |"
        )
    r5 = res["random"]
    add(
        f"| {len(r5['scenarios'])} random scenarios, 1-4 moving obstacles | success "
        f"{pct(r5['success_rate'])}, median {fmt(r5['median_latency'])} s |"
    )
    head = (
        f"Measured {m['date'][:10]} on {m['cores']} cores ({m['cpu_model']}), python "
        f"{m['python']}, casadi {m['casadi']}{'' if not res.get('quick') else ', --quick'}; "
        f"medians; load average {m['load_average_start'][0]:.2f} at the start, "
        f"{m.get('load_average_end', [math.nan])[0]:.2f} at the end."
    )
    return head + "\n\n" + "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (< 3 minutes)")
    ap.add_argument("--out", type=Path, default=BENCH / "results.json", help="JSON output")
    ap.add_argument("--no-http", action="store_true", help="skip sections 2 and 4")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    res: dict[str, Any] = {"quick": args.quick, "config": asdict(cfg), "machine": machine_info()}
    walls: dict[str, float] = {}
    for key, fn in (
        ("inprocess", section_inprocess),
        ("scaling", section_scaling),
        ("random", section_random),
    ):
        ts = time.perf_counter()
        res[key] = fn(cfg)
        walls[key] = time.perf_counter() - ts
    res["section_wall_times"] = walls
    if not args.no_http:
        ts = time.perf_counter()
        log("[2, 4] HTTP, 1 worker")
        with server(1) as url:
            res["http"] = section_http(url, cfg)
            one = throughput(url, 1, cfg, warm=True)
        log("[4] HTTP, 2 workers")
        with server(2) as url:
            two = throughput(url, 2, cfg)
        res["throughput"] = {
            "1": one,
            "2": two,
            "ratio": two["requests_per_s"] / one["requests_per_s"],
        }
        walls["http"] = time.perf_counter() - ts
    res["machine"]["load_average_end"] = list(os.getloadavg())
    res["wall_time"] = time.perf_counter() - t0
    md = print_report(res)
    print(f"\ntotal bench wall time {res['wall_time']:.0f} s\n")
    print(md)
    res["markdown"] = md
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2, default=float) + "\n")
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
