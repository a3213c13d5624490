"""Verification of a plan before it may be called optimal.

* Clearance in continuous time (:func:`check_clearance`): the distance between the vehicle's
  interpolated path and an obstacle's centre, d(t) = |p(t) - o(t)|, is Lipschitz with constant
  V >= max |p'(t) - o'(t)|. On a grid of spacing dt, an interval [t_i, t_i+1] cannot go below
  (d_i + d_i+1 - V dt) / 2. The grid is chosen from how fast the obstacle moves relative to the
  vehicle (V dt <= 1 % of the clearance), every interval whose bound falls below the required
  distance is subdivided (branch and bound, a few levels), and the smallest value is refined by
  a bounded scalar minimisation. The result says whether the bound certifies the clearance.
* Dynamics (:func:`resimulate`): the returned controls, read through the same interpolant, are
  integrated from the start state with an independent integrator (scipy's DOP853, tight
  tolerances) and compared with the returned states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from solvers.interpolant import PiecewisePolynomial
from solvers.problem import Obstacle, Problem
from solvers.vehicle import dynamics

FloatArray = NDArray[np.float64]

#: relative tolerance of the clearance test: satisfied means d >= a (1 - CLEARANCE_RTOL).
CLEARANCE_RTOL = 1e-6
_MAX_GRID = 1_000_000
_CHUNK = 100_000
_LEVELS = 6
_SPLIT = 8
_MAX_FLAGGED = 400_000


@dataclass(frozen=True)
class ClearanceReport:
    """Minimum distance to one obstacle over continuous time.

    Attributes
    ----------
    name, required : the obstacle and its clearance a (m).
    min_distance : smallest distance found (m), refined locally.
    at_time : when (s).
    lower_bound : a bound below which d(t) cannot go on [0, T] (from the Lipschitz argument).
    satisfied : min_distance >= a (1 - CLEARANCE_RTOL) and the bound certifies it.
    samples : distance evaluations spent.
    """

    name: str
    required: float
    min_distance: float
    at_time: float
    lower_bound: float
    satisfied: bool
    samples: int


def _distance(path: PiecewisePolynomial, ob: Obstacle, t: FloatArray) -> FloatArray:
    out = np.empty(t.size)
    for i in range(0, t.size, _CHUNK):
        tt = t[i : i + _CHUNK]
        p = path(tt)
        o = ob.position(tt)
        out[i : i + _CHUNK] = np.hypot(p[0] - o[0], p[1] - o[1])
    return out


def check_clearance(states: PiecewisePolynomial, ob: Obstacle) -> ClearanceReport:
    """Continuous-time minimum distance between the planned path and one obstacle."""
    path = states.component(slice(0, 2))
    t0, tf = states.t0, states.tf
    n_coarse = max(2001, 16 * (states.breaks.size - 1) + 1)
    tc = np.linspace(t0, tf, n_coarse)
    rel_v = path(tc, 1) - ob.position(tc, 1)
    rel_a = path(tc, 2) - ob.position(tc, 2)
    dtc = tc[1] - tc[0]
    lipschitz = float(np.max(np.hypot(*rel_v)) + np.max(np.hypot(*rel_a)) * dtc) + 1e-12
    a = ob.clearance
    if not math.isfinite(lipschitz):
        nan = math.nan
        return ClearanceReport(ob.name, a, nan, nan, nan, False, n_coarse)
    n = int(min(_MAX_GRID, max(n_coarse, math.ceil((tf - t0) * lipschitz / (0.01 * a)) + 1)))
    t = np.linspace(t0, tf, n)
    d = _distance(path, ob, t)
    samples = n
    threshold = a * (1 - CLEARANCE_RTOL)
    i_best = int(np.argmin(d))
    best_d, best_t = float(d[i_best]), float(t[i_best])
    dt = t[1] - t[0]
    # Branch and bound on intervals [left, left + dt]: an interval whose Lipschitz bound stays
    # above the threshold is settled (it only feeds the floor); the others are subdivided.
    lb = 0.5 * (d[:-1] + d[1:] - lipschitz * dt)
    floor = math.inf
    flagged = lb < threshold
    if np.any(~flagged):
        floor = float(np.min(lb[~flagged]))
    idx = np.nonzero(flagged)[0]
    left, d_left, d_right, lb_open = t[idx], d[idx], d[idx + 1], lb[idx]
    for _ in range(_LEVELS):
        if left.size == 0 or left.size * _SPLIT > _MAX_FLAGGED:
            break
        dt /= _SPLIT
        sub = left[:, None] + dt * np.arange(_SPLIT + 1)[None, :]  # (m, SPLIT + 1)
        ds = np.empty_like(sub)
        ds[:, 0], ds[:, -1] = d_left, d_right
        inner = sub[:, 1:-1].ravel()
        ds[:, 1:-1] = _distance(path, ob, inner).reshape(sub.shape[0], _SPLIT - 1)
        samples += inner.size
        j = int(np.argmin(ds))
        if ds.flat[j] < best_d:
            best_d, best_t = float(ds.flat[j]), float(sub.flat[j])
        lb_sub = 0.5 * (ds[:, :-1] + ds[:, 1:] - lipschitz * dt)
        open_ = lb_sub < threshold
        if np.any(~open_):
            floor = min(floor, float(np.min(lb_sub[~open_])))
        rows, cols = np.nonzero(open_)
        left, lb_open = sub[rows, cols], lb_sub[rows, cols]
        d_left, d_right = ds[rows, cols], ds[rows, cols + 1]
    if left.size:
        floor = min(floor, float(np.min(lb_open)))
    # local refinement of the smallest value found
    lo, hi = max(t0, best_t - dt), min(tf, best_t + dt)
    if hi > lo:
        res = minimize_scalar(
            lambda s: float(_distance(path, ob, np.array([s]))[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-12},
        )
        samples += int(res.nfev)
        if float(res.fun) < best_d:
            best_d, best_t = float(res.fun), float(res.x)
    certified = left.size == 0
    lower = max(0.0, min(floor, best_d))
    return ClearanceReport(
        name=ob.name,
        required=a,
        min_distance=best_d,
        at_time=best_t,
        lower_bound=lower,
        satisfied=bool(certified and best_d >= threshold),
        samples=samples,
    )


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


def resimulate(
    problem: Problem,
    states: PiecewisePolynomial,
    controls: PiecewisePolynomial,
    times: FloatArray,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    local_errors: bool = False,
) -> ResimulationReport:
    """Integrate x_dot = f(x, tau(t)) with the plan's interpolated controls from the start.

    The integration runs interval by interval of the mesh (the controls are polynomials there,
    so the integrator never steps over a kink), carrying the state across.

    Parameters
    ----------
    times : shape (n,), increasing, in [0, T], where the states are compared.
    local_errors : also integrate each interval from the plan's own state at its start, to
        tell where the mesh is too coarse (costs a second integration; NaN when off).
    """
    f = dynamics(problem.vehicle)
    buf, run = f.buffer()
    x_in, u_in, out = np.zeros(6), np.zeros(3), np.zeros(6)
    for i, arr in enumerate((x_in, u_in)):
        buf.set_arg(i, arr.data)  # type: ignore[call-arg]
    buf.set_res(0, out.data)  # type: ignore[call-arg]
    breaks, coeffs = controls.breaks, controls.coeffs
    t_eval_all = np.unique(np.concatenate([times, breaks]))
    x = problem.start_array.copy()
    sim_t: list[FloatArray] = []
    sim_x: list[FloatArray] = []
    local = np.full(breaks.size - 1, np.nan)
    plan_at_breaks = states(breaks)
    for k in range(breaks.size - 1):
        t0, t1 = float(breaks[k]), float(breaks[k + 1])
        h = t1 - t0
        ck = coeffs[k][:, ::-1]  # highest power first, for Horner

        def rhs(
            t: float, y: FloatArray, ck: FloatArray = ck, t0: float = t0, h: float = h
        ) -> FloatArray:
            s = (t - t0) / h
            acc = ck[:, 0].copy()
            for j in range(1, ck.shape[1]):
                acc = acc * s + ck[:, j]
            x_in[:] = y
            u_in[:] = acc
            run()
            return out.copy()

        lo = np.searchsorted(t_eval_all, t0, side="left")
        hi = np.searchsorted(t_eval_all, t1, side="right")
        sol = solve_ivp(
            rhs, (t0, t1), x, method="DOP853", t_eval=t_eval_all[lo:hi], rtol=rtol, atol=atol
        )
        if not sol.success:
            nan = math.nan
            return ResimulationReport(nan, nan, nan, nan, f"DOP853 failed: {sol.message}", local)
        if local_errors:
            own = solve_ivp(
                rhs, (t0, t1), plan_at_breaks[:, k], method="DOP853", rtol=rtol, atol=atol
            )
            local[k] = float(np.hypot(*(own.y[:2, -1] - plan_at_breaks[:2, k + 1])))
        sim_t.append(sol.t)
        sim_x.append(sol.y)
        x = sol.y[:, -1].copy()  # t_eval holds every mesh time, so this is x(t1)
    t_all = np.concatenate(sim_t)
    y_all = np.concatenate(sim_x, axis=1)
    plan = states(t_all)
    gap = y_all - plan
    return ResimulationReport(
        max_position_gap=float(np.max(np.hypot(gap[0], gap[1]))),
        max_heading_gap=float(np.max(np.abs(gap[2]))),
        max_velocity_gap=float(np.max(np.abs(gap[3:6]))),
        final_state_error=float(np.max(np.abs(x - problem.goal_array))),
        integrator=f"scipy DOP853 rtol={rtol:g} atol={atol:g}, per mesh interval",
        local_position_errors=local,
    )
