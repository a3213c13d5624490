"""The numerical back end: the only module that creates CasADi solvers (nlpsol).

IPOPT (with MUMPS, as shipped in the casadi wheel) solves the collocation NLP. A solver is
created once per NLP structure and option set and kept in a bounded LRU cache; a solve only
passes numbers (start vector, parameters, bounds).

The wall time of a run is not one of those options: IPOPT's own ``max_wall_time`` is fixed when
a solver is created, so every solver carries an iteration callback that stops IPOPT once the
run's deadline (set by :func:`solve_nlp` from ``IpoptSettings.max_wall_time``) has passed. One
solver per structure and warm-start mode serves every budget. Creating a solver for a new
structure takes seconds for large meshes and cannot be interrupted: :func:`build_estimate`
predicts it (from the builds this process has done) so that a planner does not start one that
cannot finish in its budget.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.direct.collocation import StructureKey, transcription

FloatArray = NDArray[np.float64]

#: IPOPT return statuses that count as a converged local solution.
CONVERGED = frozenset({"Solve_Succeeded"})
ACCEPTABLE = frozenset({"Solved_To_Acceptable_Level"})
INFEASIBLE = frozenset({"Infeasible_Problem_Detected", "Restoration_Failed"})
TIME_LIMIT = frozenset({"Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"})
#: IPOPT's status when the iteration callback stopped it; reported as Maximum_WallTime_Exceeded
#: when the run's deadline had passed (that is the callback's only reason to stop).
USER_STOP = "User_Requested_Stop"


@dataclass(frozen=True)
class IpoptSettings:
    """IPOPT options that change the solver object (part of the cache key).

    Attributes
    ----------
    max_wall_time : seconds of this run (a deadline checked at every IPOPT iteration; not
        part of the solver's identity, so any value reuses the cached solver).
    max_iter : iteration cap per solve.
    tol : IPOPT's convergence tolerance on the scaled NLP error.
    warm_start : start from a given primal-dual point (a previous solution of the same
        structure): IPOPT's warm-start initialisation with small bound pushes and a small
        barrier parameter, so a nearby problem converges in a few iterations.
    same_problem : with ``warm_start``, the point solves this very problem already (a
        repeated request): a monotone barrier from mu_init 1e-9, which only confirms it.
    ipopt_options : IPOPT options set over this module's defaults (:data:`LINEAR_SOLVER_OPTIONS`
        and the warm-start options), as (name, value) pairs; for comparisons and benchmarks
        (``AS_SHIPPED`` restores IPOPT's own MUMPS defaults).
    """

    max_wall_time: float = 30.0
    max_iter: int = 1000
    tol: float = 1e-8
    warm_start: bool = False
    same_problem: bool = False
    ipopt_options: tuple[tuple[str, str | int | float], ...] = ()


#: IPOPT options of a warm start. Measured on replanning loops (10 goals moved by up to
#: 0.5 m, from the remembered solutions): the adaptive barrier from mu_init 1e-6 with small
#: pushes, 57 ms (case 1) and 117 ms (ICS scenario) median, against 67 and 166 ms with a
#: monotone barrier (which is a little quicker only on an unchanged problem: 40 against 50 ms).
WARM_START_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-6,
}
#: ... and of a warm start from a solution of the same problem (case 1: 1 iteration, 9 ms,
#: against 5 iterations, 20 ms, with the options above).
SAME_PROBLEM_OPTIONS: dict[str, Any] = {
    **WARM_START_OPTIONS,
    "mu_init": 1e-9,
    "mu_strategy": "monotone",
}


#: IPOPT's MUMPS options. Where a full-mesh run's time goes (case 1, 100 intervals, 1797
#: variables, 9 iterations, about 40 ms; profiled with perf): MUMPS and the BLAS under it 57 %
#: (numeric LDL^T factorisations; the symbolic analysis of the KKT matrix, repeated by IPOPT at
#: every run, about 4 ms of it), IPOPT's own vector work 12 %, CasADi's NLP function
#: evaluations 14 %, malloc 8 %, the iteration callback 5 %. MUMPS' maximum-transversal
#: permutation (MC64, ``mumps_permuting_scaling`` 7 by default) is computed in every analysis
#: and buys nothing on these KKT matrices: without it the runs follow the same iterates (the
#: objectives agree to 1e-13 relative on cases 1, 2, 3 and the ICS case) in 0.60-0.96 of the
#: CPU time per solve, the warm-started ones gaining most; 0.88 of a fresh case-1 plan's IPOPT
#: time, 0.81 of a replanning loop's (bench/nlp.py). Turning off MUMPS' own scaling too
#: (``mumps_scaling`` 0) was as quick on case 1 but took 165 iterations instead of 124 on a
#: case-2 screening run (1.6 x the time), so the scaling stays.
LINEAR_SOLVER_OPTIONS: dict[str, Any] = {"mumps_permuting_scaling": 0}
#: IPOPT's MUMPS settings as shipped (the options before :data:`LINEAR_SOLVER_OPTIONS`), for
#: ``IpoptSettings.ipopt_options`` when comparing against them.
AS_SHIPPED: tuple[tuple[str, str | int | float], ...] = (
    ("mumps_permuting_scaling", 7),
    ("mumps_scaling", 77),
)


@dataclass(frozen=True)
class NlpOutcome:
    """One IPOPT run.

    Attributes
    ----------
    w : shape (n_w,), the last iterate.
    lam_g : shape (n_g,), constraint multipliers.
    lam_x : shape (n_w,), bound multipliers.
    objective : NLP objective at w.
    return_status : IPOPT's status string.
    iterations : IPOPT iterations.
    wall_time : seconds.
    constraint_violation : max violation of g bounds at w.
    """

    w: FloatArray
    lam_g: FloatArray
    lam_x: FloatArray
    objective: float
    return_status: str
    iterations: int
    wall_time: float
    constraint_violation: float

    @property
    def converged(self) -> bool:
        return self.return_status in CONVERGED


#: IPOPT's own wall-time option (s): only a backstop behind the per-run deadline.
IPOPT_WALL_CAP = 3600.0
#: Solvers kept per process (LRU).
SOLVER_CACHE_SIZE = 16


class _Deadline(ca.Callback):
    """IPOPT's iteration callback: returns 1 (stop) once the calling thread's deadline has
    passed. Its inputs are nlpsol's outputs (x, f, g, lam_x, lam_g, lam_p); none is read."""

    def __init__(self, name: str, n_w: int, n_g: int, n_p: int) -> None:
        ca.Callback.__init__(self)
        self._sizes = {"x": n_w, "lam_x": n_w, "g": n_g, "lam_g": n_g, "lam_p": n_p, "f": 1}
        self.construct(name, {})

    def get_n_in(self) -> int:
        return int(ca.nlpsol_n_out())

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return str(ca.nlpsol_out(i))

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = self._sizes.get(str(ca.nlpsol_out(i)), 0)
        return ca.Sparsity.dense(n, 1) if n else ca.Sparsity(0, 0)

    def _past_deadline(self, arg: Sequence[ca.DM]) -> list[ca.DM]:
        return [ca.DM(1 if time.perf_counter() >= _run.deadline else 0)]

    # CasADi calls a Callback's numeric evaluation by this attribute name (it evaluates no
    # text: the name is CasADi's API, bound here to the deadline check)
    eval = _past_deadline


class _RunState(threading.local):
    deadline: float = float("inf")


_run = _RunState()
_solvers: OrderedDict[tuple[StructureKey, IpoptSettings], tuple[ca.Function, _Deadline]] = (
    OrderedDict()
)
_solvers_lock = threading.Lock()


def _identity(settings: IpoptSettings) -> IpoptSettings:
    """The settings that make a solver: all but the run's wall time."""
    return replace(settings, max_wall_time=IPOPT_WALL_CAP)


def solver_ready(key: StructureKey, settings: IpoptSettings) -> bool:
    """Whether the solver of this structure and option set is built (no build cost)."""
    return (key, _identity(settings)) in _solvers


def nlpsol_options(settings: IpoptSettings) -> dict[str, Any]:
    """The options of :func:`ca.nlpsol` for ``settings`` (all but the iteration callback)."""
    return {
        "print_time": False,
        "error_on_fail": False,
        "ipopt": {
            "print_level": 0,
            "sb": "yes",
            "max_wall_time": IPOPT_WALL_CAP,
            "max_iter": int(settings.max_iter),
            "tol": float(settings.tol),
            "mu_strategy": "adaptive",
            **LINEAR_SOLVER_OPTIONS,
            **(
                (SAME_PROBLEM_OPTIONS if settings.same_problem else WARM_START_OPTIONS)
                if settings.warm_start
                else {}
            ),
            **dict(settings.ipopt_options),
        },
    }


def ipopt_solver(key: StructureKey, settings: IpoptSettings) -> ca.Function:
    """An IPOPT solver for one NLP structure, created once per process (bounded LRU)."""
    ident = (key, _identity(settings))
    with _solvers_lock:
        hit = _solvers.get(ident)
        if hit is not None:
            _solvers.move_to_end(ident)
            return hit[0]
    t0 = time.perf_counter()
    tr = transcription(key)
    opts = nlpsol_options(settings)
    name = "colloc_" + key.scheme.replace("-", "_") + f"_{key.intervals}"
    callback = _Deadline(name + "_deadline", tr.n_w, tr.n_g, tr.n_p)
    opts["iteration_callback"] = callback
    solver = ca.nlpsol(name, "ipopt", tr.nlp, opts)
    _learn_build(key, time.perf_counter() - t0)
    with _solvers_lock:
        _solvers[ident] = (solver, callback)
        while len(_solvers) > SOLVER_CACHE_SIZE:
            _solvers.popitem(last=False)
    return solver


#: Seconds per mesh interval of building an NLP and its IPOPT solver (transcription, Hessian
#: of the Lagrangian), per scheme, for one obstacle; measured on a 2-core machine: 1.7-2.7 ms
#: (Hermite-Simpson), 3.8-5.8 ms (Radau) for 20 to 2000 intervals. Updated by every build.
_BUILD_RATE = {"hermite-simpson": 3e-3, "radau": 6e-3}
#: ... plus this much per solver, and this fraction more per obstacle beyond the first.
_BUILD_FIXED = 0.03
_BUILD_PER_OBSTACLE = 0.15


def _build_size(key: StructureKey) -> float:
    return key.intervals * (1.0 + _BUILD_PER_OBSTACLE * max(0, key.n_obstacles - 1))


def build_estimate(key: StructureKey, settings: IpoptSettings) -> float:
    """Expected seconds to build the solver of ``key`` (0 when it is built already)."""
    if solver_ready(key, settings):
        return 0.0
    return _BUILD_FIXED + _BUILD_RATE.get(key.scheme, 6e-3) * _build_size(key)


def _learn_build(key: StructureKey, seconds: float) -> None:
    """Move the scheme's build rate halfway to what this build took (it follows the load)."""
    if key.intervals < 20 or key.scheme not in _BUILD_RATE:
        return
    observed = max(seconds - _BUILD_FIXED, 0.0) / _build_size(key)
    _BUILD_RATE[key.scheme] = 0.5 * _BUILD_RATE[key.scheme] + 0.5 * observed


def solve_nlp(
    key: StructureKey,
    settings: IpoptSettings,
    w0: FloatArray,
    p: FloatArray,
    bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    multipliers: tuple[FloatArray, FloatArray] | None = None,
) -> NlpOutcome:
    """Run IPOPT once from w0 with parameters p and bounds (lbx, ubx, lbg, ubg); with
    ``multipliers`` (lam_x0, lam_g0), from that primal-dual point (use warm-start settings).
    The run stops after ``settings.max_wall_time`` s (counted from the start of the run, after
    the solver was built)."""
    duals = {} if multipliers is None else {"lam_x0": multipliers[0], "lam_g0": multipliers[1]}
    solver = ipopt_solver(key, settings)
    return _run_solver(solver, w0, p, bounds, settings.max_wall_time, duals)


def _run_solver(
    solver: ca.Function,
    w0: FloatArray,
    p: FloatArray,
    bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    max_wall_time: float,
    duals: dict[str, FloatArray],
) -> NlpOutcome:
    """One run of a solver made with the deadline callback, stopped after ``max_wall_time``
    s (counted from the start of the run)."""
    lbx, ubx, lbg, ubg = bounds
    t0 = time.perf_counter()
    _run.deadline = t0 + max(0.0, float(max_wall_time))
    try:
        sol = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **duals)
    finally:
        deadline, _run.deadline = _run.deadline, float("inf")
    wall = time.perf_counter() - t0
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    if status == USER_STOP and time.perf_counter() >= deadline:
        status = "Maximum_WallTime_Exceeded"
    g = np.asarray(sol["g"]).ravel()
    viol = float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))
    return NlpOutcome(
        w=np.asarray(sol["x"]).ravel(),
        lam_g=np.asarray(sol["lam_g"]).ravel(),
        lam_x=np.asarray(sol["lam_x"]).ravel(),
        objective=float(sol["f"]),
        return_status=status,
        iterations=int(stats.get("iter_count", 0)),
        wall_time=wall,
        constraint_violation=viol,
    )


def _deadline_solver(name: str, nlp: dict[str, ca.SX]) -> tuple[ca.Function, _Deadline]:
    """An IPOPT solver of ``nlp`` (x, p, f, g) with the deadline callback of
    :func:`solve_nlp` (the callback is kept alive beside it)."""
    n_w, n_g, n_p = (int(nlp[k].numel()) for k in ("x", "g", "p"))
    callback = _Deadline(name + "_deadline", n_w, n_g, n_p)
    opts = nlpsol_options(IpoptSettings())
    opts["iteration_callback"] = callback
    return ca.nlpsol(name, "ipopt", nlp, opts), callback


#: Parametric NLPs composed elsewhere (a fleet vehicle's NLP with its half-plane rows as
#: parameters), their solvers kept per process by the caller's identity (bounded LRU).
_composed: OrderedDict[Hashable, tuple[ca.Function, _Deadline]] = OrderedDict()


def composed_solver(
    ident: Hashable, name: str, build: Callable[[], dict[str, ca.SX]]
) -> ca.Function:
    """An IPOPT solver of the NLP ``build()`` (x, p, f, g), created once per process for
    ``ident`` (bounded LRU) with the deadline callback of :func:`solve_nlp`."""
    with _solvers_lock:
        hit = _composed.get(ident)
        if hit is not None:
            _composed.move_to_end(ident)
            return hit[0]
    solver, callback = _deadline_solver(name, build())
    with _solvers_lock:
        _composed[ident] = (solver, callback)
        while len(_composed) > SOLVER_CACHE_SIZE:
            _composed.popitem(last=False)
    return solver


def solve_parametric(
    ident: Hashable,
    name: str,
    build: Callable[[], dict[str, ca.SX]],
    w0: FloatArray,
    p: FloatArray,
    bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    max_wall_time: float,
) -> NlpOutcome:
    """Run IPOPT once on the cached solver of ``build()`` (:func:`composed_solver`) from
    ``w0`` with parameters ``p`` and ``bounds``, stopped after ``max_wall_time`` s; the
    outcome as :func:`solve_nlp`'s."""
    solver = composed_solver(ident, name, build)
    return _run_solver(solver, w0, p, bounds, max_wall_time, {})


def solve_composed(
    name: str,
    nlp: dict[str, ca.SX],
    w0: FloatArray,
    p: FloatArray,
    bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    max_wall_time: float,
) -> NlpOutcome:
    """Run IPOPT once on an NLP composed elsewhere (a fleet's joint NLP: several vehicles'
    transcriptions and the rows between them), built for this run only, within
    ``max_wall_time`` s; the outcome as :func:`solve_nlp`'s."""
    solver, _alive = _deadline_solver(name, nlp)  # the callback lives as long as the run
    return _run_solver(solver, w0, p, bounds, max_wall_time, {})
