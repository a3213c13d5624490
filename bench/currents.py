"""The cost of a plan in a water current: a uniform current given by its numbers against the
same current compiled into the dynamics (the baseline: how every field is planned), in one run;
with ``--forecast``, a plan in the example forecast (examples/harbour-forecast.nc).

Case 1 in ``--currents`` fresh uniform currents (random, up to 0.3 m/s), each planned twice,
interleaved: once as given (a uniform field: one NLP and one set of shooting functions for
all of them, the numbers as parameters) and once written as a field that varies in space by a
negligible 1e-12 * x (compiled into the NLP and the shooting functions, built per field).
Prints process CPU times (collocation, then the indirect method from its plan) as medians,
the ratio, and the largest objective difference between the two forms. Still water is
planned first, so the shared parts are built before anything is timed.

    OMP_NUM_THREADS=1 .venv/bin/python bench/currents.py --currents 8

``--forecast``: a 50 m passage in 50 s, eastward against the tidal stream south of the
example's headland at 06:00 (0.35 m/s ebb), at the surface, planned three ways in one run:
in the forecast (the gridded spline), as if the water were still (then flown in the forecast:
the still-water path followed in the forecast's water by its inverse dynamics,
tau = M (nu_dot - f(x, 0, t))), and in the formula the forecast was made from, written in the
frame's metres (the same shape). Prints the energies (the forecast's plan against the
still-water path flown) and the CPU times (the forecast against its formula).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")  # the VM in both forms: like with like
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.indirect.method import IndirectOptions, solve_indirect
from solvers.model.current import compile_current
from solvers.model.problem import Problem
from tests.problems import case1


def timed(problem: Problem) -> tuple[float, float, float, float]:
    """(collocation CPU s, indirect CPU s, collocation objective, indirect objective)."""
    t0 = time.process_time()
    plan = plan_collocation(problem, PlanOptions())
    t1 = time.process_time()
    ind = solve_indirect(problem, plan, IndirectOptions())
    t2 = time.process_time()
    if plan.status != "optimal" or not ind.converged:
        raise SystemExit(f"not solved: {plan.status}, indirect {ind.converged}")
    return t1 - t0, t2 - t1, plan.trajectory.objective, ind.objective


HEADLAND_FORMULA = (  # scripts/make_forecast.py's flow in the frame's metres (x north, y east)
    "U*(-2*R2*(y - 450)*(x - 700)/((x - 700)**2 + (y - 450)**2)**2) + 0.03",
    "U*(1 - R2*((y - 450)**2 - (x - 700)**2)/((x - 700)**2 + (y - 450)**2)**2)",
)


def formula_current():  # type: ignore[no-untyped-def]
    u = "(0.35*cos(2*pi*(6 + t/3600)/12.42))"
    x, y = (c.replace("U", u).replace("R2", "48400") for c in HEADLAND_FORMULA)
    return compile_current(x, y)


def flown_energy(problem: Problem, path: Problem, states) -> float:  # type: ignore[no-untyped-def]
    """Energy (N^2 s) of following ``states`` (a still-water plan's interpolant) in
    ``problem``'s water: tau = M (nu_dot - f(x, 0, t)) on a fine grid, trapezoid rule."""
    from solvers.model.vehicle import dynamics

    t = np.linspace(0.0, problem.horizon, 4001)
    xs, xdot = states(t), states(t, 1)
    f = dynamics(problem.vehicle, problem.water).map(t.size)
    free = np.asarray(f(xs, np.zeros((3, t.size)), t[None, :]))
    tau = np.asarray(problem.vehicle.mass)[:, None] * (xdot[3:6] - free[3:6])
    return float(np.trapezoid(np.sum(tau**2, axis=0), t))


def forecast_figures() -> None:
    import json
    import tempfile

    tmp = tempfile.mkdtemp(prefix="auvplan-bench-")
    os.environ["AUVPLAN_DATA_DIR"] = tmp
    from schemas.plan import PlanRequest
    from service.forecasts.store import save_dataset
    from service.inputs.problems import build_problem

    root = Path(__file__).resolve().parent.parent
    nc = (root / "examples" / "harbour-forecast.nc").read_bytes()
    record = save_dataset(tmp, "", nc, "harbour-forecast.nc")
    harbour = json.loads((root / "examples" / "harbour.json").read_text())
    body = {
        "frame": harbour["frame"], "start": {"x": 300, "y": -25, "psi": 1.5707963267948966},
        "goal": {"x": 300, "y": 25, "psi": 1.5707963267948966},
        "horizon": 50, "limits": {"X": 700},
        "current": {"dataset": record["id"], "depth": 0.0, "start_time": "2026-12-23T06:00:00Z"},
    }  # fmt: skip
    forecast = build_problem(PlanRequest.model_validate(body))
    still = replace(forecast, current=None)
    formula = replace(forecast, current=formula_current())
    options = PlanOptions(max_wall_time=600)
    plans, cpu = {}, {}
    for name, problem in (("still", still), ("forecast", forecast), ("formula", formula)):
        t0 = time.process_time()
        plans[name] = plan_collocation(problem, options)
        cpu[name] = time.process_time() - t0
        print(f"{name:<9} {plans[name].status:<10} objective {plans[name].trajectory.objective:.6g}"
              f" N^2 s, CPU {cpu[name]:.2f} s")  # fmt: skip
        if plans[name].status != "optimal":
            print(f"    {plans[name].message[:200]}")
    flown = flown_energy(forecast, still, plans["still"].trajectory.states)
    planned = plans["forecast"].trajectory.objective
    print(f"the still-water path flown in the forecast: {flown:.6g} N^2 s; the forecast's own "
          f"plan {planned:.6g} N^2 s ({100 * (1 - planned / flown):.1f} % less)")  # fmt: skip
    print(
        f"CPU forecast / formula of the same shape: {cpu['forecast'] / cpu['formula']:.2f} x "
        f"(objectives {planned:.6g} and {plans['formula'].trajectory.objective:.6g})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--currents", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--forecast", action="store_true", help="the example forecast's figures")
    args = parser.parse_args()
    if args.forecast:
        forecast_figures()
        return
    base = case1()
    timed(base)
    rng = np.random.default_rng(args.seed)
    rows: dict[str, list[tuple[float, float, float, float]]] = {"uniform": [], "field": []}
    for _ in range(args.currents):
        vx, vy = (round(float(v), 4) for v in rng.uniform(-0.3, 0.3, 2))
        forms = {
            "uniform": compile_current(vx, vy),
            "field": compile_current(f"{vx} + 1e-12*x", vy),
        }
        for name, current in forms.items():
            rows[name].append(timed(replace(base, current=current)))
    print(f"load average {os.getloadavg()[0]:.2f}; {args.currents} fresh uniform currents")
    print(f"{'form':<10}{'collocation CPU s':>20}{'indirect CPU s':>18}")
    med = {}
    for name, got in rows.items():
        med[name] = (statistics.median(r[0] for r in got), statistics.median(r[1] for r in got))
        print(f"{name:<10}{med[name][0]:>20.3f}{med[name][1]:>18.3f}")
    print(
        f"field / uniform: collocation {med['field'][0] / med['uniform'][0]:.1f} x, "
        f"indirect {med['field'][1] / med['uniform'][1]:.1f} x"
    )
    gaps = [
        abs(u[k] - f[k]) / f[k]
        for u, f in zip(rows["uniform"], rows["field"], strict=True)
        for k in (2, 3)
    ]
    print(f"largest relative objective difference between the forms: {max(gaps):.2e}")


if __name__ == "__main__":
    main()
