"""The speed of a request over HTTP against its baselines, all measured in one run.

    .venv/bin/python bench/speed.py --quick      # a few minutes on 2 idle cores
    .venv/bin/python bench/speed.py [--repeats 15] [--out bench/results-speed.json]

One uvicorn server (``AUVPLAN_WORKERS=1``, bench/serving.py) and this process; case 1 of the
paper (``examples/case1.json``) on *fresh* scenarios: request k moves the obstacle at
``(2.1 + 1e-3 k) t`` so that no worker remembers a plan. Interleaved, request by request:

(a) ``method: "both"`` (the default: collocation and the indirect cross-check) against
    ``"collocation"`` alone: p50 latencies and their ratio (target <= 2);
(b) collocation alone over HTTP against the hand-written CasADi Opti of bench/peers.py built
    and solved per request in this process (the same case and obstacle law): Opti / ours
    (target >= 10, aim 30);
(c) the time outside the solver: HTTP wall time seen by the client - ``solver.total_time``,
    p50 over the collocation requests (target <= 10 ms);
(d) ICS ``approximate`` over HTTP (a model trained by POST /ics/models on the ICS case) against
    predict + integrate in this process (the same model and goals): p50 (target <= 20 ms);

and the performance guide's repeat and replanning figures, as bench/README.md describes them:
*repeat* (the same case 1 collocation request again, the service's defaults) and *replan*
(the goal moved at random by up to 0.5 m per request, ``reuse_solutions: "scenario"``), over
HTTP, each with Opti / ours. Prints a table and writes the figures as JSON (with the load
average at the start and at the end). A script, not a test: nothing here asserts a target.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import peers  # noqa: E402
from serving import server  # noqa: E402

ICS_REGION = {"x": [9.5, 10.5], "y": [12.5, 13.5]}
REPLAN_JITTER = 0.5
TARGETS = {"both_over_collocation": 2.0, "opti_over_ours": 10.0, "outside_ms": 10.0}
TARGETS["ics_ms"] = 20.0


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def p50(values: list[float]) -> float:
    return float(statistics.median(values))


def load_average() -> float | None:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def example(name: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((ROOT / "examples" / f"{name}.json").read_text())
    return body


def fresh_case1(k: int, method: str) -> dict[str, Any]:
    """Case 1 with the obstacle's x law (2.1 + 1e-3 k) t: a scenario no worker has seen."""
    body = example("case1")
    body["method"] = method
    body["obstacles"][0]["x"] = f"(2.1+{1e-3 * k:.6g})*t"
    return body


def post(client: Any, body: dict[str, Any]) -> dict[str, Any]:
    """One POST /plan: the client's wall time and what the answer says of itself."""
    t0 = time.perf_counter()
    resp = client.post("/plan", json=body)
    wall = time.perf_counter() - t0
    resp.raise_for_status()
    data = resp.json()
    solver = data["solver"]
    return {
        "wall": wall,
        "solver": float(solver.get("total_time") or 0.0),
        "status": data["status"],
        "bytes": len(resp.content),
        "objective": (data.get("energy") or {}).get("objective"),
    }


def opti(body: dict[str, Any]) -> peers.PeerResult:
    """The per-request Opti peer on the problem of a request body."""
    from schemas.plan import PlanRequest
    from service.inputs.problems import build_problem

    problem = build_problem(PlanRequest.model_validate(body))
    return peers.opti_plan(problem, nodes=body["options"]["nodes"])


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "p50": p50([r["wall"] for r in rows]),
        "solver_p50": p50([r["solver"] for r in rows]),
        "outside_p50": p50([r["wall"] - r["solver"] for r in rows]),
        "statuses": sorted({r["status"] for r in rows}),
        "n": len(rows),
        "response_bytes": int(p50([r["bytes"] for r in rows])),
    }


def section_fresh(client: Any, repeats: int) -> dict[str, Any]:
    """(a), (b), (c): both, collocation and Opti interleaved on fresh scenarios."""
    both, colloc, opti_t = [], [], []
    for k in range(1, repeats + 1):
        both.append(post(client, fresh_case1(2 * k, "both")))
        colloc.append(post(client, fresh_case1(2 * k + 1, "collocation")))
        opti_t.append(opti(fresh_case1(2 * k + 1, "collocation")).total_time)
        log(
            f"  fresh {k}/{repeats}: both {both[-1]['wall']:.3f} s, collocation "
            f"{colloc[-1]['wall']:.3f} s, Opti {opti_t[-1]:.3f} s"
        )
    out = {"both": summary(both), "collocation": summary(colloc), "opti_p50": p50(opti_t)}
    out["both_over_collocation"] = out["both"]["p50"] / out["collocation"]["p50"]
    out["opti_over_ours"] = out["opti_p50"] / out["collocation"]["p50"]
    out["outside_ms"] = 1e3 * out["collocation"]["outside_p50"]
    return out


def section_reuse(client: Any, repeats: int) -> dict[str, Any]:
    """The performance guide's HTTP repeat and replan rows (collocation, the service's defaults;
    replan with reuse_solutions "scenario"), against Opti on the same problems."""
    base = example("case1")
    base["method"] = "collocation"
    repeat_rows = [post(client, base) for _ in range(repeats + 1)][1:]
    replan = copy.deepcopy(base)
    replan["options"]["reuse_solutions"] = "scenario"
    rng = np.random.default_rng(11)
    post(client, replan)  # the scenario's first plan, remembered
    replan_rows, opti_t = [], []
    for _ in range(repeats):
        b = copy.deepcopy(replan)
        b["goal"]["x"] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        b["goal"]["y"] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        replan_rows.append(post(client, b))
        opti_t.append(opti(b).total_time)
    opti_repeat = p50([opti(base).total_time for _ in range(max(3, repeats // 3))])
    out = {"repeat": summary(repeat_rows), "replan": summary(replan_rows)}
    out["repeat"]["opti_over_ours"] = opti_repeat / out["repeat"]["p50"]
    out["replan"]["opti_over_ours"] = p50(opti_t) / out["replan"]["p50"]
    return out


def train_model(client: Any, samples: int) -> str:
    body = example("ics")
    scenario = {k: body[k] for k in ("start", "horizon", "obstacles")}
    resp = client.post(
        "/ics/models", json={"scenario": scenario, "goal_region": ICS_REGION, "samples": samples}
    )
    resp.raise_for_status()
    model_id: str = resp.json()["id"]
    deadline = time.monotonic() + 900
    while True:
        status = client.get(f"/ics/models/{model_id}").json()
        if status["status"] == "ready":
            return model_id
        if status["status"] != "training" or time.monotonic() > deadline:
            raise RuntimeError(f"the ICS model did not train: {status}")
        time.sleep(1.0)


def ics_goals(count: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(5)
    lo = np.array([ICS_REGION["x"][0], ICS_REGION["y"][0]])
    span = np.array([ICS_REGION["x"][1], ICS_REGION["y"][1]]) - lo
    return [tuple(map(float, lo + 0.1 * span + 0.8 * span * rng.random(2))) for _ in range(count)]


def ics_body(model_id: str, goal: tuple[float, float]) -> dict[str, Any]:
    body = example("ics")
    body["goal"] = {"x": goal[0], "y": goal[1]}
    body["method"] = "ics"
    body["options"] = {**body["options"], "ics_model": model_id}
    return body


def section_ics(client: Any, data_dir: Path, samples: int, repeats: int) -> dict[str, Any]:
    """(d): ICS approximate over HTTP against predict + integrate in this process."""
    from schemas.plan import PlanRequest
    from service.inputs.problems import build_problem
    from solvers.ics.model import load_model
    from solvers.ics.use import ics_forward

    t0 = time.perf_counter()
    model_id = train_model(client, samples)
    train_time = time.perf_counter() - t0
    log(f"  ICS model trained on {samples} goals in {train_time:.1f} s")
    model = load_model(data_dir / "ics" / model_id)
    goals = ics_goals(repeats)
    post(client, ics_body(model_id, goals[0]))  # the worker loads the model
    rows, local = [], []
    for goal in goals:
        body = ics_body(model_id, goal)
        rows.append(post(client, body))
        indirect = {**body, "method": "indirect"}
        indirect["options"] = {k: v for k, v in body["options"].items() if k != "ics_model"}
        problem = build_problem(PlanRequest.model_validate(indirect))
        ics_forward(model, problem)  # the integrator of this structure, built once
        fwd = [ics_forward(model, problem) for _ in range(5)]
        local.append(p50([f.predict_time + f.integrate_time for f in fwd]))
    out = summary(rows)
    out.update(
        {
            "in_process_p50": p50(local),
            "train_samples": samples,
            "train_time": train_time,
            "ics_ms": 1e3 * out["p50"],
        }
    )
    return out


def table(res: dict[str, Any]) -> str:
    f, r, ics = res["fresh"], res["reuse"], res["ics"]
    ms = 1e3
    lines = [
        "| figure | measured | baseline, same run | target |",
        "|---|---|---|---|",
        f"| (a) default `both`, p50 | {f['both']['p50']:.3f} s | collocation alone "
        f"{f['collocation']['p50']:.3f} s: {f['both_over_collocation']:.2f} x | <= 2 x |",
        f"| (b) collocation alone over HTTP, p50 | {f['collocation']['p50']:.3f} s | Opti per "
        f"request {f['opti_p50']:.3f} s: {f['opti_over_ours']:.1f} x slower | >= 10 x |",
        f"| (c) time outside the solver, p50 | {f['outside_ms']:.1f} ms | of "
        f"{f['collocation']['p50'] * ms:.0f} ms wall | <= 10 ms |",
        f"| (d) ICS approximate over HTTP, p50 | {ics['p50'] * ms:.1f} ms | predict + "
        f"integrate in-process {ics['in_process_p50'] * ms:.2f} ms | <= 20 ms |",
        f"| HTTP case 1 repeat, p50 | {r['repeat']['p50'] * ms:.1f} ms (outside the solver "
        f"{r['repeat']['outside_p50'] * ms:.1f} ms) | Opti {r['repeat']['opti_over_ours']:.1f} "
        "x slower | not worse |",
        f"| HTTP case 1 replan, p50 | {r['replan']['p50'] * ms:.1f} ms (outside the solver "
        f"{r['replan']['outside_p50'] * ms:.1f} ms) | Opti {r['replan']['opti_over_ours']:.1f} "
        "x slower | not worse |",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, a smaller ICS model")
    ap.add_argument("--repeats", type=int, default=None, help="requests per figure")
    ap.add_argument("--ics-samples", type=int, default=None, help="ICS training goals")
    ap.add_argument("--port", type=int, default=None, help="the server's port (default: free)")
    ap.add_argument("--out", default=str(BENCH / "results-speed.json"))
    args = ap.parse_args(argv)
    repeats = args.repeats or (7 if args.quick else 15)
    samples = args.ics_samples or (9 if args.quick else 20)
    import httpx

    res: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "quick": args.quick,
        "repeats": repeats,
        "load_start": load_average(),
        "targets": TARGETS,
    }
    with tempfile.TemporaryDirectory(prefix="auvplan-speed-") as tmp:
        extra = {"AUVPLAN_DATA_DIR": tmp}
        with (
            server(1, port=args.port, **extra) as url,
            httpx.Client(base_url=url, timeout=120) as client,
        ):
            steps: list[tuple[str, Callable[[], dict[str, Any]]]] = [
                ("fresh", lambda: section_fresh(client, repeats)),
                ("reuse", lambda: section_reuse(client, repeats)),
                ("ics", lambda: section_ics(client, Path(tmp), samples, repeats)),
            ]
            for name in ("both", "collocation"):  # warm the worker and this process
                post(client, fresh_case1(0, name))
            opti(fresh_case1(0, "collocation"))
            for name, step in steps:
                log(f"{name} ...")
                res[name] = step()
    res["load_end"] = load_average()
    text = table(res)
    print(text)
    print(f"\nload average {res['load_start']} at the start, {res['load_end']} at the end")
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
