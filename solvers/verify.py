"""Verification of a plan before it may be called optimal.

* Clearance in continuous time (:func:`check_clearance`, in :mod:`solvers.clearance`): a
  rigorous lower bound of the distance between the plan's interpolant and each obstacle's
  motion law on [0, T], by interval arithmetic inside a branch and bound over time.
* Dynamics (:func:`resimulate`): the returned controls, read through the same interpolant, are
  integrated from the start state with an independent integrator (SUNDIALS CVODES, variable
  order Adams-Moulton with error control, tight tolerances) and compared with the returned
  states. The tests check this re-simulation against scipy's DOP853.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.clearance import CLEARANCE_RTOL, ClearanceReport, check_clearance
from solvers.interpolant import PiecewisePolynomial
from solvers.problem import Problem
from solvers.vehicle import N_INPUTS, N_STATES, VehicleParams, dynamics

FloatArray = NDArray[np.float64]

__all__ = [
    "CLEARANCE_RTOL",
    "ClearanceReport",
    "ResimulationReport",
    "check_clearance",
    "resimulate",
]


@dataclass(frozen=True)
class ResimulationReport:
    """The returned controls integrated independently and compared with the returned states.

    Attributes
    ----------
    max_position_gap : max over the samples of |(x, y)_sim - (x, y)_plan| (m).
    max_heading_gap : max |psi_sim - psi_plan| (rad).
    max_velocity_gap : max |nu_sim - nu_plan| (m/s or rad/s, largest component).
    final_state_error : |x_sim(T) - goal| (largest component).
    integrator : which integrator and tolerances.
    local_position_errors : shape (N,), per mesh interval (NaN unless asked for), the |(x, y)|
        gap at its end when integrating from the plan's own state at its start (where to
        refine the mesh).
    """

    max_position_gap: float
    max_heading_gap: float
    max_velocity_gap: float
    final_state_error: float
    integrator: str
    local_position_errors: FloatArray


#: integrator tolerances of the re-simulation (CVODES, relative and absolute).
RESIM_TOL = 1e-10
#: comparison points per mesh interval (at least; more on coarse meshes, see resimulate()).
_MIN_FRACTIONS = 4


@lru_cache(maxsize=16)
def _interval_flow(vehicle: VehicleParams, degree: int, fractions: int, tol: float) -> ca.Function:
    """(x0, p) -> (x at the interval end, x at s = 1/m, 2/m, ..., 1 stacked): one mesh interval
    of x' = f(x, u(t)) with u a polynomial of ``degree`` in s = (t - t_k) / h, integrated by
    SUNDIALS CVODES (Adams-Moulton, adaptive) in s; p = (h, the 3 x (degree + 1) coefficients
    by column).
    """
    f = dynamics(vehicle)
    x = ca.SX.sym("x", N_STATES)
    s = ca.SX.sym("s")
    h = ca.SX.sym("h")
    c = ca.SX.sym("c", N_INPUTS, degree + 1)
    u = c[:, 0]
    for j in range(1, degree + 1):
        u = u + c[:, j] * s**j
    dae = {"x": ca.vertcat(x, s), "p": ca.vertcat(h, ca.vec(c)), "ode": ca.vertcat(h * f(x, u), 1)}
    grid = np.arange(1, fractions + 1) / fractions
    # Adams-Moulton with functional iteration: the vehicle's dynamics are not stiff, and this
    # is about twice as fast as BDF with Newton here (3.3 against 7.7 ms for case 1's 100
    # intervals) with the same gaps.
    opts: dict[str, Any] = {
        "abstol": tol,
        "reltol": tol,
        "max_num_steps": 100_000,
        "linear_multistep_method": "adams",
        "nonlinear_solver_iteration": "functional",
    }
    integ = ca.integrator("resim", "cvodes", dae, 0.0, grid, opts)
    x0 = ca.MX.sym("x0", N_STATES)
    p = ca.MX.sym("p", 1 + N_INPUTS * (degree + 1))
    xs = integ(x0=ca.vertcat(x0, 0), p=p)["xf"][:N_STATES, :]
    return ca.Function("interval_flow", [x0, p], [xs[:, -1], ca.vec(xs)])


@lru_cache(maxsize=32)
def _chained_flow(
    vehicle: VehicleParams, degree: int, fractions: int, tol: float, intervals: int
) -> tuple[ca.Function, ca.Function]:
    """The interval flow chained over the mesh (mapaccum: the state carried across), and
    mapped over it (each interval from its own start state), for ``intervals`` intervals."""
    flow = _interval_flow(vehicle, degree, fractions, tol)
    return flow.mapaccum("resim_chain", intervals), flow.map(intervals)


def resimulate(
    problem: Problem,
    states: PiecewisePolynomial,
    controls: PiecewisePolynomial,
    samples: int = 201,
    tol: float = RESIM_TOL,
    local_errors: bool = False,
) -> ResimulationReport:
    """Integrate x_dot = f(x, tau(t)) with the plan's interpolated controls from the start.

    The integration runs interval by interval of the controls' mesh (the controls are
    polynomials there, so the integrator never steps over a kink), carrying the state across;
    the whole chain is one call (CasADi mapaccum over a CVODES integrator). States are
    compared at m equally spaced points of every interval, m = max(4, ceil(samples / N)).

    Parameters
    ----------
    samples : at least this many comparison points in all.
    tol : CVODES relative and absolute tolerance.
    local_errors : also integrate each interval from the plan's own state at its start, to
        tell where the mesh is too coarse (NaN when off).
    """
    breaks, coeffs = controls.breaks, controls.coeffs
    n = breaks.size - 1
    fractions = max(_MIN_FRACTIONS, math.ceil(samples / n))
    chain, mapped = _chained_flow(problem.vehicle, controls.degree, fractions, tol, n)
    h = np.diff(breaks)
    params = np.vstack([h[None, :], coeffs.transpose(2, 1, 0).reshape(-1, n)])
    local = np.full(n, np.nan)
    label = f"SUNDIALS CVODES (Adams) rtol=atol={tol:g}, per mesh interval"
    nan = math.nan
    if not (np.all(np.isfinite(params)) and np.all(np.isfinite(problem.start_array))):
        return ResimulationReport(nan, nan, nan, nan, label + ": non-finite controls", local)
    try:
        x_end, x_all = chain(problem.start_array, params)
        if local_errors:
            own_start = states(breaks[:-1])
            own_end, _ = mapped(own_start, params)
            local = np.hypot(*(np.asarray(own_end)[:2] - states(breaks[1:])[:2]))
    except RuntimeError as exc:  # CVODES gave up (a diverging plan)
        return ResimulationReport(nan, nan, nan, nan, f"{label}: failed ({exc})"[:300], local)
    sim = np.asarray(x_all).reshape(N_STATES, fractions, n, order="F")  # (6, m, N)
    grid = np.arange(1, fractions + 1) / fractions
    t = (breaks[:-1, None] + h[:, None] * grid[None, :]).ravel()  # interval-major
    sim_flat = sim.transpose(0, 2, 1).reshape(N_STATES, -1)
    gap = sim_flat - states(t)
    final = np.asarray(x_end)[:, -1]
    return ResimulationReport(
        max_position_gap=float(np.max(np.hypot(gap[0], gap[1]))),
        max_heading_gap=float(np.max(np.abs(gap[2]))),
        max_velocity_gap=float(np.max(np.abs(gap[3:6]))),
        final_state_error=float(np.max(np.abs(final - problem.goal_array))),
        integrator=label,
        local_position_errors=local,
    )
