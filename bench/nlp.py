"""Per-solve times of the collocation NLP on case 1: IPOPT as shipped against the alternatives.

    .venv/bin/python bench/nlp.py [--case case1] [--repeats 7] [--all]

The NLPs are the ones a plan solves: the planner runs once on the case (fresh, then the same
request again) and every ``solve_nlp`` call is recorded (structure, settings, start,
parameters, bounds, multipliers): the coarse screening runs (straight line, detour), the
full-mesh run from the coarse solution, the warm-started full-mesh run (a refinement, from the
previous solution's primal-dual point) and the repeat's confirmation (same problem, warm).
Each recorded solve is then run again by every alternative, interleaved over ``--repeats``
rounds; the figure is the median process CPU time of one run (the solver is built before
timing), the ratio is to IPOPT as shipped in the same run.

Alternatives (see solvers/direct/backend.py for what was adopted and why):

* ``as shipped``: IPOPT with MUMPS' default scaling and permutation, the deadline callback at
  every iteration (the back end before; the baseline);
* ``adopted``: :func:`solvers.direct.backend.solve_nlp` as it is now (MC64 permutation off);
* ``MC64 off only``: the same through an nlpsol of its own (what the bench's own runner costs);
  ``no callback``: without the deadline callback; ``callback 1 in 2``: the callback at every
  second iteration only (``iteration_callback_step``; what the callback costs);
* ``MUMPS scaling off``, ``mu_oracle loqo``, ``monotone mu``, ``no NLP scaling``, ``bound
  mult mu-based``, ``SPRAL`` (IPOPT's other linear solver in the wheel; HSL's are not in it):
  other IPOPT options (with ``--all`` also the limited-memory Hessian);
* ``MX graph``: the NLP as an MX expression calling the SX functions (the transcription is SX,
  so ``expand`` changes nothing);
* ``lifted duals``: the full-mesh run from the coarse solution's multipliers, interpolated
  onto the full mesh, warm (monotone barrier from 1e-6) -- only on the full-mesh fresh run;
* ``FATROP``: the same Hermite-Simpson NLP ordered stage-wise for FATROP's structure detection
  (state (X_k, U_k), control (Xm_k, Um_k, X_k+1, U_k+1), gap-closing rows with an identity);
* with ``--all`` also ``sqpmethod+HPIPM`` (same stage-wise NLP; warm runs only, slow) and
  ``jit`` (the NLP functions compiled to C; builds take 25-100 s).

Every line shows the iterations and the objective's difference to the as-shipped run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import cases  # noqa: E402

import solvers  # noqa: E402
from solvers.direct import backend  # noqa: E402
from solvers.direct.backend import AS_SHIPPED, IpoptSettings, solve_nlp  # noqa: E402
from solvers.direct.collocation import StructureKey, Transcription, transcription  # noqa: E402
from solvers.direct.planner import PlanOptions, plan_collocation  # noqa: E402
from solvers.model.problem import Problem  # noqa: E402

Bounds = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class Solve:
    """One recorded solve_nlp call and its outcome in the plan."""

    label: str
    key: StructureKey
    settings: IpoptSettings
    w0: np.ndarray
    p: np.ndarray
    bounds: Bounds
    multipliers: tuple[np.ndarray, np.ndarray] | None
    objective: float


# -------------------------------------------------------------------------- recording
def _recorded(plans: list[tuple[Problem, PlanOptions]]) -> tuple[list[Solve], list[int]]:
    """Every solve_nlp call of the plans, in turn; and the index of each plan's first call."""
    calls: list[Solve] = []
    firsts: list[int] = []

    def spy(
        key: StructureKey,
        settings: IpoptSettings,
        w0: np.ndarray,
        p: np.ndarray,
        bounds: Bounds,
        multipliers: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> backend.NlpOutcome:
        out = solve_nlp(key, settings, w0, p, bounds, multipliers)
        copied = None if multipliers is None else (multipliers[0].copy(), multipliers[1].copy())
        bs = (bounds[0].copy(), bounds[1].copy(), bounds[2].copy(), bounds[3].copy())
        calls.append(Solve("", key, settings, w0.copy(), p.copy(), bs, copied, out.objective))
        return out

    # every module of the package that calls solve_nlp calls the spy (wherever it lives)
    patched = [
        m
        for n, m in sys.modules.items()
        if n.startswith("solvers.") and getattr(m, "solve_nlp", None) is solve_nlp
    ]
    for m in patched:
        m.solve_nlp = spy  # type: ignore[attr-defined]
    try:
        for problem, options in plans:
            firsts.append(len(calls))
            plan_collocation(problem, options)
    finally:
        for m in patched:
            m.solve_nlp = solve_nlp  # type: ignore[attr-defined]
    return calls, firsts


def _label(c: Solve, suffix: str = "") -> str:
    mesh = "coarse" if c.key.intervals < 50 else "full"
    kind = (
        "repeat, warm same problem"
        if c.settings.same_problem
        else "warm"
        if c.settings.warm_start
        else "fresh"
    )
    return f"{mesh} {c.key.intervals}, {kind}{suffix}"


def record(name: str) -> list[Solve]:
    """The solve_nlp calls of a fresh plan of ``name``, then of the same request repeated
    (only its warm confirmation: the rest repeats the first plan)."""
    problem = cases.example(name)
    options = PlanOptions(reuse_solutions=True)
    calls, firsts = _recorded([(problem, options), (problem, options)])
    kept = [c for i, c in enumerate(calls) if i < firsts[1] or c.settings.same_problem]
    seen: dict[str, int] = {}
    for c in kept:
        base = _label(c)
        seen[base] = seen.get(base, 0) + 1
        c.label = base + (f" #{seen[base]}" if seen[base] > 1 else "")
    return kept


#: replanning: the goal of each request moves by up to this much (m) in x and y (as in
#: bench/run.py's replanning loop).
REPLAN_JITTER = 0.5


def record_replanning(name: str, count: int, seed: int = 7) -> list[Solve]:
    """The warm-started solves of a replanning loop (``reuse_solutions: "scenario"``): the
    goal of case ``name`` moved at random ``count`` times, planned in turn after the case."""
    from solvers.direct.planner import MEMORY

    problem = cases.example(name)
    rng = np.random.default_rng(seed)
    plans = [(problem, PlanOptions(reuse_solutions="scenario"))]
    for _ in range(count):
        goal = list(problem.goal)
        goal[0] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        goal[1] += float(rng.uniform(-REPLAN_JITTER, REPLAN_JITTER))
        plans.append((replace(problem, goal=tuple(goal)), PlanOptions(reuse_solutions="scenario")))
    MEMORY.clear()
    try:
        calls, firsts = _recorded(plans)
    finally:
        MEMORY.clear()
    kept = []
    for i, c in enumerate(calls):
        if i >= firsts[1] and c.settings.warm_start and c.multipliers is not None:
            c.label = _label(c, f", replanning from a remembered solution #{len(kept) + 1}")
            kept.append(c)
    return kept


# -------------------------------------------------------------------------- alternatives
Runner = Callable[[], tuple[float, int, str]]  # () -> (objective, iterations, status)


def _via_backend(c: Solve, options: tuple[tuple[str, Any], ...] | None) -> Runner:
    settings = c.settings if options is None else replace(c.settings, ipopt_options=options)
    settings = replace(settings, max_wall_time=60.0)
    backend.ipopt_solver(c.key, settings)

    def run() -> tuple[float, int, str]:
        out = solve_nlp(c.key, settings, c.w0, c.p, c.bounds, c.multipliers)
        return out.objective, out.iterations, out.return_status

    return run


def _own_solver(
    c: Solve, step: int | None, options: tuple[tuple[str, Any], ...] | None = None
) -> Runner:
    """IPOPT with the back end's options (``options`` set over them), the deadline callback
    every ``step`` iterations (None: no callback), a deadline 60 s ahead as solve_nlp sets."""
    tr = transcription(c.key)
    settings = c.settings if options is None else replace(c.settings, ipopt_options=options)
    opts = backend.nlpsol_options(settings)
    keep: list[Any] = []
    if step is not None:
        cb = backend._Deadline(f"bench_cb_{id(c)}_{step}_{id(options)}", tr.n_w, tr.n_g, tr.n_p)
        keep.append(cb)
        opts = {**opts, "iteration_callback": cb, "iteration_callback_step": step}
    solver = ca.nlpsol("bench", "ipopt", tr.nlp, opts)
    return _nlpsol_runner(solver, c, keep)


def _nlpsol_runner(solver: ca.Function, c: Solve, keep: list[Any]) -> Runner:
    lbx, ubx, lbg, ubg = c.bounds
    duals = (
        {} if c.multipliers is None else {"lam_x0": c.multipliers[0], "lam_g0": c.multipliers[1]}
    )

    def run() -> tuple[float, int, str]:
        assert keep is not None  # the callback object lives as long as the runner
        backend._run.deadline = time.perf_counter() + 60.0
        try:
            sol = solver(x0=c.w0, p=c.p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **duals)
        finally:
            backend._run.deadline = float("inf")
        st = solver.stats()
        return float(sol["f"]), int(st.get("iter_count", -1)), str(st.get("return_status"))

    return run


def _mx(c: Solve) -> Runner:
    """The same NLP as an MX graph calling the SX functions (what ``expand`` would undo)."""
    tr = transcription(c.key)
    fg = ca.Function("bench_fg", [tr.w, tr.p], [tr.J, tr.g])
    w, p = ca.MX.sym("w", tr.n_w), ca.MX.sym("p", tr.n_p)
    cost, g = fg(w, p)
    solver = ca.nlpsol(
        "bench_mx", "ipopt", {"x": w, "p": p, "f": cost, "g": g}, backend.nlpsol_options(c.settings)
    )
    return _nlpsol_runner(solver, c, [])


def _jit(c: Solve) -> Runner:
    tr = transcription(c.key)
    opts = {
        **backend.nlpsol_options(c.settings),
        "jit": True,
        "compiler": "shell",
        "jit_options": {"flags": ["-O1"]},
    }
    t0 = time.perf_counter()
    solver = ca.nlpsol("bench_jit", "ipopt", tr.nlp, opts)
    print(f"  (jit build of {c.label}: {time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return _nlpsol_runner(solver, c, [])


# ---- multipliers of a coarse solution on the full mesh (Hermite-Simpson, uniform meshes)
def lift_multipliers(
    coarse: Transcription, fine: Transcription, lam_g: np.ndarray, lam_x: np.ndarray, horizon: float
) -> tuple[np.ndarray, np.ndarray]:
    """(lam_x, lam_g) of ``fine`` interpolated from a solution of ``coarse`` in time: the
    defect multipliers (costates) as they are, every multiplier of a pointwise constraint
    (midpoint defects, clearances, Bernstein rows, control bounds) scaled by h_fine/h_coarse."""
    nc, nf = coarse.key.intervals, fine.key.intervals
    m, nl = coarse.key.n_obstacles, sum(coarse.key.limited)
    r = nc / nf
    tc, tf = np.linspace(0, horizon, nc + 1), np.linspace(0, horizon, nf + 1)
    mc, mf = (tc[:-1] + tc[1:]) / 2, (tf[:-1] + tf[1:]) / 2

    def at(vals: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        return np.vstack([np.interp(dst, src, v) for v in vals])

    n6 = 6 * nc
    mid, dyn = lam_g[:n6].reshape(nc, 6).T, lam_g[n6 : 2 * n6].reshape(nc, 6).T
    parts = [at(mid, mc, mf).T.ravel() * r, at(dyn, mc, mf).T.ravel()]
    pc, pf = np.concatenate([tc, mc]), np.concatenate([tf, mf])
    order = np.argsort(pc)
    obs = lam_g[2 * n6 : 2 * n6 + m * (2 * nc + 1)].reshape(m, 2 * nc + 1)
    parts += [np.interp(pf, pc[order], obs[j][order]) * r for j in range(m)]
    if nl:
        lim = lam_g[2 * n6 + m * (2 * nc + 1) :].reshape(nc, nl).T
        parts.append(at(lim, mc, mf).T.ravel() * r)
    src = coarse._split(lam_x)
    ends = at(src["X"], tc, tf)
    x = np.zeros((6, nf + 1))
    x[:, [0, -1]] = ends[:, [0, -1]]
    lifted = {"X": x, "U": at(src["U"], tc, tf) * r, "Xm": np.zeros((6, nf))}
    lifted["Um"] = at(src["Um"], mc, mf) * r
    return fine._join(lifted), np.concatenate(parts)


def _lifted(c: Solve, coarse: Solve, horizon: float) -> Runner:
    first = solve_nlp(coarse.key, coarse.settings, coarse.w0, coarse.p, coarse.bounds)
    lam_x, lam_g = lift_multipliers(
        transcription(coarse.key), transcription(c.key), first.lam_g, first.lam_x, horizon
    )
    warm = replace(c, settings=replace(c.settings, warm_start=True), multipliers=(lam_x, lam_g))
    return _via_backend(warm, (("mu_strategy", "monotone"),))


# ---- the stage-wise NLP for FATROP and HPIPM
def stage_nlp(tr: Transcription) -> tuple[dict[str, ca.SX], list[bool], np.ndarray, np.ndarray]:
    """Hermite-Simpson in FATROP's stage form: x_k = (X_k, U_k), u_k = (Xm, Um, Xe, Ue) with
    the gap-closing rows x_k+1 - (Xe, Ue) first in each stage, then the stage's defects,
    clearances and Bernstein rows. Returns the NLP, the equality flags, and for every stage
    variable / row its index in the transcription's w / g (-1: a gap-closing row)."""
    key, f = tr.key, tr.f
    n, m = key.intervals, key.n_obstacles
    lim = [i for i, on in enumerate(key.limited) if on]
    h = ca.SX.sym("h", n)
    centres = ca.SX.sym("O", 2 * m, 2 * n + 1)
    xs = [ca.SX.sym(f"X{k}", 6) for k in range(n + 1)]
    us = [ca.SX.sym(f"U{k}", 3) for k in range(n + 1)]
    w: list[ca.SX] = []
    g: list[ca.SX] = []
    eq: list[bool] = []
    cost = 0

    def clear(pos: ca.SX, col: int) -> list[ca.SX]:
        return [ca.sumsqr(pos - centres[2 * j : 2 * j + 2, col]) for j in range(m)]

    for k in range(n):
        xm, um = ca.SX.sym(f"Xm{k}", 6), ca.SX.sym(f"Um{k}", 3)
        xe, ue = ca.SX.sym(f"Xe{k}", 6), ca.SX.sym(f"Ue{k}", 3)
        w += [xs[k], us[k], xm, um, xe, ue]
        fk, fm, fe = f(xs[k], us[k]), f(xm, um), f(xe, ue)
        g += [xs[k + 1] - xe, us[k + 1] - ue]
        g.append(xm - 0.5 * (xs[k] + xe) - h[k] / 8 * (fk - fe))
        g.append(xe - xs[k] - h[k] / 6 * (fk + 4 * fm + fe))
        eq += [True] * 21
        rows = clear(xs[k][0:2], k) + clear(xm[0:2], n + 1 + k)
        if lim:
            rows.append(2 * um[lim] - 0.5 * (us[k][lim] + ue[lim]))
        g += rows
        eq += [False] * (2 * m + len(lim))
        cost += h[k] / 6 * (ca.sumsqr(us[k]) + 4 * ca.sumsqr(um) + ca.sumsqr(ue))
    w += [xs[n], us[n]]
    g += clear(xs[n][0:2], n)
    eq += [False] * m
    nlp = {"x": ca.vertcat(*w), "p": ca.vertcat(h, ca.vec(centres)), "f": cost, "g": ca.vertcat(*g)}
    ox, ou = 0, 6 * (n + 1)
    oxm, oum = ou + 3 * (n + 1), ou + 3 * (n + 1) + 6 * n
    wi: list[int] = []
    gi: list[int] = []
    n6, npt = 6 * n, 2 * n + 1
    for k in range(n + 1):
        wi += [*range(ox + 6 * k, ox + 6 * k + 6), *range(ou + 3 * k, ou + 3 * k + 3)]
        if k == n:
            break
        wi += [*range(oxm + 6 * k, oxm + 6 * k + 6), *range(oum + 3 * k, oum + 3 * k + 3)]
        wi += [*range(ox + 6 * k + 6, ox + 6 * k + 12), *range(ou + 3 * k + 3, ou + 3 * k + 6)]
        gi += [-1] * 9 + [*range(6 * k, 6 * k + 6), *range(n6 + 6 * k, n6 + 6 * k + 6)]
        gi += [2 * n6 + j * npt + k for j in range(m)]
        gi += [2 * n6 + j * npt + n + 1 + k for j in range(m)]
        gi += [2 * n6 + m * npt + k * len(lim) + i for i in range(len(lim))]
    gi += [2 * n6 + j * npt + n for j in range(m)]
    return nlp, eq, np.array(wi), np.array(gi)


def _stagewise(c: Solve, solver_name: str) -> Runner:
    tr = transcription(c.key)
    nlp, eq, wi, gi = stage_nlp(tr)
    n, m, nl = c.key.intervals, c.key.n_obstacles, sum(c.key.limited)
    if solver_name == "fatrop":
        opts: dict[str, Any] = {
            "structure_detection": "auto",
            "equality": eq,
            "fatrop": {"print_level": 0, "tol": 1e-8, "max_iter": 1000},
        }
        if c.multipliers is not None:
            opts["fatrop"].update({"mu_init": 1e-6, "bound_push": 1e-9, "bound_frac": 1e-9})
        solver = ca.nlpsol("bench_fatrop", "fatrop", nlp, {**opts, "print_time": False})
    else:
        qp = {
            "N": n,
            "nx": [9] * (n + 1),
            "nu": [18] * n + [0],
            "ng": [12 + 2 * m + nl] * n + [m],
            "error_on_fail": False,
            "hpipm": {"iter_max": 100, "mode": "robust"},
        }
        sqp = {"qpsol": "hpipm", "qpsol_options": qp, "convexify_strategy": "eigen-clip"}
        sqp |= {"print_header": False, "print_iteration": False, "print_status": False}
        sqp |= {"max_iter": 50, "tol_du": 1e-8, "tol_pr": 1e-8, "print_time": False}
        solver = ca.nlpsol("bench_sqp", "sqpmethod", nlp, {**sqp, "error_on_fail": False})
    own = np.ones(wi.size, bool)
    for k in range(n):
        own[27 * k + 18 : 27 * k + 27] = False  # the copies (Xe, Ue) carry no bounds
    row = gi >= 0
    lbx, ubx, lbg, ubg = c.bounds
    args = {
        "x0": c.w0[wi],
        "p": c.p,
        "lbx": np.where(own, lbx[wi], -np.inf),
        "ubx": np.where(own, ubx[wi], np.inf),
        "lbg": np.where(row, lbg[np.maximum(gi, 0)], 0.0),
        "ubg": np.where(row, ubg[np.maximum(gi, 0)], 0.0),
    }
    if c.multipliers is not None:
        args["lam_x0"] = np.where(own, c.multipliers[0][wi], 0.0)
        args["lam_g0"] = np.where(row, c.multipliers[1][np.maximum(gi, 0)], 0.0)

    def run() -> tuple[float, int, str]:
        sol = solver(**args)
        st = solver.stats()
        return float(sol["f"]), int(st.get("iter_count", -1)), str(st.get("return_status"))

    return run


def alternatives(c: Solve, coarse: Solve | None, horizon: float, every: bool) -> dict[str, Runner]:
    """The runners of one recorded solve, the baseline first."""
    alts: dict[str, Runner] = {
        "as shipped": _own_solver(c, 1, AS_SHIPPED),
        "adopted": _via_backend(c, None),
        "MC64 off only": _own_solver(c, 1),
        "no callback": _own_solver(c, None),
        "callback 1 in 2": _own_solver(c, 2),
        "MUMPS scaling off": _via_backend(c, (("mumps_scaling", 0),)),
        "mu_oracle loqo": _via_backend(c, (("mu_oracle", "loqo"),)),
        "monotone mu": _via_backend(c, (("mu_strategy", "monotone"),)),
        "no NLP scaling": _via_backend(c, (("nlp_scaling_method", "none"),)),
        "bound mult mu-based": _via_backend(c, (("bound_mult_init_method", "mu-based"),)),
        "SPRAL": _via_backend(c, (("linear_solver", "spral"),)),
        "MX graph": _mx(c),
    }
    if every:
        alts["L-BFGS Hessian"] = _via_backend(c, (("hessian_approximation", "limited-memory"),))
    if coarse is not None:
        alts["lifted duals"] = _lifted(c, coarse, horizon)
    if c.key.scheme == "hermite-simpson":
        alts["FATROP"] = _stagewise(c, "fatrop")
        if every and c.multipliers is not None:
            alts["sqpmethod+HPIPM"] = _stagewise(c, "sqpmethod")
    if every and c.key.intervals < 50:
        alts["jit"] = _jit(c)
    return alts


# -------------------------------------------------------------------------- timing
def measure(alts: dict[str, Runner], repeats: int) -> dict[str, tuple[float, float, int, str]]:
    """Median process CPU seconds per run, interleaved; with the last objective, iterations
    and status."""
    times: dict[str, list[float]] = {k: [] for k in alts}
    last: dict[str, tuple[float, int, str]] = {}
    for _ in range(repeats):
        for name, run in alts.items():
            t0 = time.process_time()
            last[name] = run()
            times[name].append(time.process_time() - t0)
    return {k: (float(np.median(times[k])), *last[k]) for k in alts}


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="case1")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--all", action="store_true", help="also sqpmethod+HPIPM and jit (slow)")
    ap.add_argument("--replans", type=int, default=4, help="goal moves of the replanning loop")
    args = ap.parse_args()
    print(f"casadi {ca.__version__}, solvers from {Path(solvers.__file__).parent}")
    print("load at start:", _uptime())
    plan = record(args.case)
    replanning = record_replanning(args.case, args.replans)
    horizon = cases.example(args.case).horizon
    coarse_runs = [c for c in plan if c.key.intervals < 50 and not c.settings.warm_start]
    totals: dict[str, dict[str, list[float]]] = {"plan": {}, "replanning": {}}
    for c in plan + replanning:
        group = totals["plan" if c in plan else "replanning"]
        coarse = None
        if c.key.intervals >= 50 and not c.settings.warm_start and coarse_runs:
            coarse = min(coarse_runs, key=lambda s: abs(s.objective - c.objective))
        alts = alternatives(c, coarse, horizon, args.all)
        res = measure(alts, args.repeats)
        base_t, base_f = res["as shipped"][0], res["as shipped"][1]
        print(f"\n{c.label} ({transcription(c.key).n_w} variables)")
        print(f"  {'alternative':20s} {'CPU ms':>8s} {'ratio':>6s} {'iter':>5s}  obj - as shipped")
        for name, (t, f, it, status) in res.items():
            rel = (f - base_f) / abs(base_f)
            flag = "" if status in ("Solve_Succeeded", "0") else f"  {status}"
            print(f"  {name:20s} {t * 1e3:8.2f} {t / base_t:6.2f} {it:5d}  {rel:+.1e}{flag}")
            group.setdefault(name, []).append(t)
    for title, group in totals.items():
        runs = len(group.get("as shipped", []))
        if not runs:
            continue
        what = "a fresh plan and its repeat" if title == "plan" else "the replanning loop"
        print(f"\nsum over the {runs} solves of {what} (alternatives run on every one):")
        base = sum(group["as shipped"])
        for name, ts in group.items():
            if len(ts) == runs:
                print(f"  {name:20s} {sum(ts) * 1e3:8.2f} ms  {sum(ts) / base:.2f}")
    print("\nload at end:", _uptime())


if __name__ == "__main__":
    main()
