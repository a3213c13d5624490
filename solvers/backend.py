"""The numerical back end: the only module that creates CasADi solvers (nlpsol).

IPOPT (with MUMPS, as shipped in the casadi wheel) solves the collocation NLP. A solver is
created once per NLP structure and option set and kept in a bounded LRU cache; a solve only
passes numbers (start vector, parameters, bounds).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.collocation import StructureKey, transcription

FloatArray = NDArray[np.float64]

#: IPOPT return statuses that count as a converged local solution.
CONVERGED = frozenset({"Solve_Succeeded"})
ACCEPTABLE = frozenset({"Solved_To_Acceptable_Level"})
INFEASIBLE = frozenset({"Infeasible_Problem_Detected", "Restoration_Failed"})
TIME_LIMIT = frozenset({"Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"})


@dataclass(frozen=True)
class IpoptSettings:
    """IPOPT options that change the solver object (part of the cache key).

    Attributes
    ----------
    max_wall_time : seconds per solve.
    max_iter : iteration cap per solve.
    tol : IPOPT's convergence tolerance on the scaled NLP error.
    warm_start : start from a given primal-dual point (a previous solution of the same
        structure): IPOPT's warm-start initialisation with small bound pushes and a small
        barrier parameter, so a nearby problem converges in a few iterations.
    same_problem : with ``warm_start``, the point solves this very problem already (a
        repeated request): a monotone barrier from mu_init 1e-9, which only confirms it.
    """

    max_wall_time: float = 30.0
    max_iter: int = 1000
    tol: float = 1e-8
    warm_start: bool = False
    same_problem: bool = False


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


@lru_cache(maxsize=16)
def ipopt_solver(key: StructureKey, settings: IpoptSettings) -> ca.Function:
    """An IPOPT solver for one NLP structure, created once per process (bounded LRU)."""
    tr = transcription(key)
    opts: dict[str, Any] = {
        "print_time": False,
        "error_on_fail": False,
        "ipopt": {
            "print_level": 0,
            "sb": "yes",
            "max_wall_time": float(settings.max_wall_time),
            "max_iter": int(settings.max_iter),
            "tol": float(settings.tol),
            "mu_strategy": "adaptive",
            **(
                (SAME_PROBLEM_OPTIONS if settings.same_problem else WARM_START_OPTIONS)
                if settings.warm_start
                else {}
            ),
        },
    }
    return ca.nlpsol(
        "colloc_" + key.scheme.replace("-", "_") + f"_{key.intervals}", "ipopt", tr.nlp, opts
    )


def solve_nlp(
    key: StructureKey,
    settings: IpoptSettings,
    w0: FloatArray,
    p: FloatArray,
    bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    multipliers: tuple[FloatArray, FloatArray] | None = None,
) -> NlpOutcome:
    """Run IPOPT once from w0 with parameters p and bounds (lbx, ubx, lbg, ubg); with
    ``multipliers`` (lam_x0, lam_g0), from that primal-dual point (use warm-start settings)."""
    solver = ipopt_solver(key, settings)
    lbx, ubx, lbg, ubg = bounds
    duals = {} if multipliers is None else {"lam_x0": multipliers[0], "lam_g0": multipliers[1]}
    t0 = time.perf_counter()
    sol = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **duals)
    wall = time.perf_counter() - t0
    stats = solver.stats()
    g = np.asarray(sol["g"]).ravel()
    viol = float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))
    return NlpOutcome(
        w=np.asarray(sol["x"]).ravel(),
        lam_g=np.asarray(sol["lam_g"]).ravel(),
        lam_x=np.asarray(sol["lam_x"]).ravel(),
        objective=float(sol["f"]),
        return_status=str(stats.get("return_status", "unknown")),
        iterations=int(stats.get("iter_count", 0)),
        wall_time=wall,
        constraint_violation=viol,
    )
