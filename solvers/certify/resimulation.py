"""Verification of a plan before it may be called optimal.

* Clearance in continuous time (:func:`check_clearance`, in :mod:`solvers.certify.clearance`): a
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

from solvers.certify.clearance import CLEARANCE_RTOL, ClearanceReport, check_clearance
from solvers.interpolant import PiecewisePolynomial
from solvers.model.current import WaterCurrent
from solvers.model.problem import Problem
from solvers.model.vehicle import N_INPUTS, N_STATES, VehicleParams, dynamics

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
#: meshes of at least this many intervals are re-simulated in one CVODES call over the whole
#: mesh (:func:`_mesh_flow`): a restart costs about 20 us however short the interval, most of
#: the time on a fine mesh (the ICS answer's 480 pieces: 13.6 against 6.4 ms). Coarser meshes
#: are integrated interval by interval, each from a fresh start (as fast there, and tighter).
ONE_CALL_INTERVALS = 200
#: the one call's tolerance as a fraction of ``tol``: without the restarts' small first steps
#: the same tolerance would leave a larger error; at tol / 10 the error against a 1e-13
#: reference is no larger than that of the per-interval integration at tol (measured: 5e-9
#: against 8e-9 m on the ICS answer; tests/solvers/test_verify.py checks both against each other).
ONE_CALL_TOL_FACTOR = 0.1


def _cvodes_options(tol: float) -> dict[str, Any]:
    """CVODES at tolerance ``tol`` (absolute and relative): Adams-Moulton with functional
    iteration (the vehicle's dynamics are not stiff)."""
    return {
        "abstol": tol,
        "reltol": tol,
        "max_num_steps": 100_000,
        "linear_multistep_method": "adams",
        "nonlinear_solver_iteration": "functional",
    }


@lru_cache(maxsize=16)
def _interval_flow(
    vehicle: VehicleParams, current: WaterCurrent | None, degree: int, fractions: int, tol: float
) -> ca.Function:
    """(x0, p) -> (x at the interval end, x at s = 1/m, 2/m, ..., 1 stacked): one mesh interval
    of x' = f(x, u(t), t) with u a polynomial of ``degree`` in s = (t - t_k) / h, integrated by
    SUNDIALS CVODES (Adams-Moulton, adaptive) in s; p = (h, t_k, the 3 x (degree + 1)
    coefficients by column).
    """
    f = dynamics(vehicle, current)
    x = ca.SX.sym("x", N_STATES)
    s = ca.SX.sym("s")
    h = ca.SX.sym("h")
    t0 = ca.SX.sym("t0")
    c = ca.SX.sym("c", N_INPUTS, degree + 1)
    u = c[:, 0]
    for j in range(1, degree + 1):
        u = u + c[:, j] * s**j
    dae = {
        "x": ca.vertcat(x, s),
        "p": ca.vertcat(h, t0, ca.vec(c)),
        "ode": ca.vertcat(h * f(x, u, t0 + s * h), 1),
    }
    grid = np.arange(1, fractions + 1) / fractions
    # Adams-Moulton with functional iteration: the vehicle's dynamics are not stiff, and this
    # is about twice as fast as BDF with Newton here (3.3 against 7.7 ms for case 1's 100
    # intervals) with the same gaps.
    opts = _cvodes_options(tol)
    integ = ca.integrator("resim", "cvodes", dae, 0.0, grid, opts)
    x0 = ca.MX.sym("x0", N_STATES)
    p = ca.MX.sym("p", 2 + N_INPUTS * (degree + 1))
    xs = integ(x0=ca.vertcat(x0, 0), p=p)["xf"][:N_STATES, :]
    return ca.Function("interval_flow", [x0, p], [xs[:, -1], ca.vec(xs)])


@lru_cache(maxsize=32)
def _chained_flow(
    vehicle: VehicleParams,
    current: WaterCurrent | None,
    degree: int,
    fractions: int,
    tol: float,
    intervals: int,
) -> tuple[ca.Function, ca.Function]:
    """The interval flow chained over the mesh (mapaccum: the state carried across), and
    mapped over it (each interval from its own start state), for ``intervals`` intervals."""
    flow = _interval_flow(vehicle, current, degree, fractions, tol)
    return flow.mapaccum("resim_chain", intervals), flow.map(intervals)


@lru_cache(maxsize=16)
def _mesh_flow(
    vehicle: VehicleParams,
    current: WaterCurrent | None,
    degree: int,
    fractions: int,
    tol: float,
    intervals: int,
) -> ca.Function:
    """(x0, u) -> x at every comparison point of the mesh, shape (6, N m): one CVODES call
    over the whole mesh (no restart at the interval ends, where the integrator stops exactly).

    The independent variable is sigma = k + s on interval k (s = (t - t_k) / h_k in [0, 1]), so
    the output grid sigma = k + j / m depends on the mesh size only and the integrator is
    cached; u, piecewise constant on that grid (CasADi's controls), carries interval k's
    (h_k, k, t_k, coefficients by column) on its m grid intervals, and dx/dsigma =
    h_k f(x, tau(s), t_k + s h_k).
    """
    f = dynamics(vehicle, current)
    x = ca.SX.sym("x", N_STATES)
    sigma = ca.SX.sym("sigma")
    u = ca.SX.sym("u", 3 + N_INPUTS * (degree + 1))
    c = ca.reshape(u[3:], N_INPUTS, degree + 1)
    s = sigma - u[1]
    tau = c[:, degree]
    for j in range(degree - 1, -1, -1):
        tau = tau * s + c[:, j]
    dae = {"x": x, "t": sigma, "u": u, "ode": u[0] * f(x, tau, u[2] + s * u[0])}
    grid = (
        np.arange(intervals)[:, None] + np.arange(1, fractions + 1)[None, :] / fractions
    ).ravel()
    opts = _cvodes_options(tol)
    return ca.integrator("resim_mesh", "cvodes", dae, 0.0, grid, opts)


def resimulate(
    problem: Problem,
    states: PiecewisePolynomial,
    controls: PiecewisePolynomial,
    samples: int = 201,
    tol: float = RESIM_TOL,
    local_errors: bool = False,
) -> ResimulationReport:
    """Integrate x_dot = f(x, tau(t)) with the plan's interpolated controls from the start.

    The integrator stops at every interval end of the controls' mesh (the controls are
    polynomials between them, so it never steps over a kink), carrying the state across. On
    a coarse mesh every interval is integrated from a fresh start (CasADi mapaccum over a
    CVODES integrator, one call); from ONE_CALL_INTERVALS intervals on, the whole mesh is one
    CVODES integration that only stops there, at tol * ONE_CALL_TOL_FACTOR. States are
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
    h = np.diff(breaks)
    params = np.vstack([h[None, :], breaks[None, :-1], coeffs.transpose(2, 1, 0).reshape(-1, n)])
    local = np.full(n, np.nan)
    one_call = n >= ONE_CALL_INTERVALS
    label = (
        f"SUNDIALS CVODES (Adams) rtol=atol={tol * ONE_CALL_TOL_FACTOR:g}, one call over the mesh"
        if one_call
        else f"SUNDIALS CVODES (Adams) rtol=atol={tol:g}, per mesh interval"
    )
    nan = math.nan
    if not (np.all(np.isfinite(params)) and np.all(np.isfinite(problem.start_array))):
        return ResimulationReport(nan, nan, nan, nan, label + ": non-finite controls", local)
    try:
        sim = _simulate(problem, params, controls.degree, fractions, tol, one_call)
        if local_errors:
            _, mapped = _chained_flow(
                problem.vehicle, problem.water, controls.degree, fractions, tol, n
            )
            own_end, _ = mapped(states(breaks[:-1]), params)
            local = np.hypot(*(np.asarray(own_end)[:2] - states(breaks[1:])[:2]))
    except RuntimeError as exc:  # CVODES gave up (a diverging plan)
        return ResimulationReport(nan, nan, nan, nan, f"{label}: failed ({exc})"[:300], local)
    grid = np.arange(1, fractions + 1) / fractions
    t = (breaks[:-1, None] + h[:, None] * grid[None, :]).ravel()  # interval-major
    gap = sim - states(t)
    final = sim[:, -1]
    return ResimulationReport(
        max_position_gap=float(np.max(np.hypot(gap[0], gap[1]))),
        max_heading_gap=float(np.max(np.abs(gap[2]))),
        max_velocity_gap=float(np.max(np.abs(gap[3:6]))),
        final_state_error=float(np.max(np.abs(final - problem.goal_array))),
        integrator=label,
        local_position_errors=local,
    )


def _simulate(
    problem: Problem,
    params: FloatArray,
    degree: int,
    fractions: int,
    tol: float,
    one_call: bool,
) -> FloatArray:
    """The re-simulated states at the m = ``fractions`` comparison points of every interval,
    interval-major, shape (6, N m); ``params`` shape (2 + 3 (degree + 1), N): h_k, t_k and
    the coefficients by column."""
    n = params.shape[1]
    water = problem.water
    if one_call:
        integ = _mesh_flow(problem.vehicle, water, degree, fractions, tol * ONE_CALL_TOL_FACTOR, n)
        u = np.vstack([params[:1], np.arange(n, dtype=float)[None, :], params[1:]])
        xf = integ(x0=problem.start_array, u=np.repeat(u, fractions, axis=1))["xf"]
        return np.asarray(xf)
    chain, _ = _chained_flow(problem.vehicle, water, degree, fractions, tol, n)
    _, x_all = chain(problem.start_array, params)
    sim = np.asarray(x_all).reshape(N_STATES, fractions, n, order="F")  # (6, m, N)
    return sim.transpose(0, 2, 1).reshape(N_STATES, -1)
