"""The indirect method (Pontryagin's principle) for the obstacle-free problem, by multiple shooting.

The paper (BRIEF.md section 3) solves the necessary conditions as a two-point boundary value
problem by Newton-Raphson shooting. Here, for the problem without obstacles,

    minimise  integral_0^T tau' tau dt   s.t.  x_dot = f(x, tau), x(0) = start, x(T) = goal,
              |tau_i| <= b_i,

the Hamiltonian is H = tau' tau + lam' f(x, tau) with f from :func:`solvers.vehicle.dynamics`
(nothing is written out again: the costate equations lam_dot = -dH/dx are CasADi's symbolic
gradient of it). f is affine in tau, so the unconstrained minimiser of H is
tau* = -(1/2) (df/dtau)' lam and, H being a separable quadratic in tau, the minimiser over the
box is tau* clipped to [-b, b] componentwise. With it, z = [x; lam] obeys the 12-dimensional
vector field z_dot = F(z).

Multiple shooting: [0, T] is split into K equal segments; on each, F is integrated by a
fixed-step RK4 (``substeps`` steps, one CasADi Function, mapped over the segments). The
unknowns are lam(0) and z at the other segment starts; the residuals are the continuity
conditions and x(T) - goal. CasADi's ``rootfinder`` ("newton", with its line search) solves them.

Warm start: the Hermite-Simpson collocation NLP is solved (IPOPT) and the multipliers of its
defect constraints X_k+1 - X_k - h/6 (f_k + 4 f_m + f_k+1) = 0 are read back as costates. With
IPOPT's Lagrangian J + lam_g' g, stationarity in the node controls gives
2 U + (df/dtau)' (-lam_def) = 0, i.e. the continuous costate at the interval midpoint is

    lam(t_k + h_k / 2) ~= -lam_def_k              (no 1/h_k: the defect is already integrated)

because the defect is h_k times the discretised (f - x_dot) with a minus sign. The tests check
this against the converged BVP costates. If Newton fails from that start, the bounds are
relaxed (the unconstrained problem) and tightened back in steps (continuation).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.backend import IpoptSettings, solve_nlp
from solvers.collocation import StructureKey, transcription
from solvers.planner import Guess
from solvers.problem import Problem
from solvers.vehicle import N_INPUTS, N_STATES, VehicleParams, dynamics

FloatArray = NDArray[np.float64]

#: Stand-in for an absent bound inside the CasADi functions (avoids inf arithmetic).
UNBOUNDED = 1e30
#: Newton stops when max |residual| (scaled) falls below this.
NEWTON_ABSTOL = 1e-10
NEWTON_MAX_ITER = 50
#: Number of tightening steps of the bound continuation.
CONTINUATION_STEPS = 6
#: Times a failed continuation step may be halved before giving up.
CONTINUATION_HALVINGS = 5

N_Z = 2 * N_STATES


@dataclass(frozen=True)
class IndirectResult:
    """Solution of the necessary conditions.

    Attributes
    ----------
    converged : Newton met its tolerance (``NEWTON_ABSTOL`` on the scaled residual) and the
        solution is finite.
    residual_norm : 2-norm of the unscaled shooting residual (continuity + final state).
    iterations : Newton iterations of the last (successful) solve; for the continuation the
        sum over its stages.
    objective : integral tau' tau dt of the BVP solution (RK4 quadrature on the shooting grid).
    times : shape (n,), uniform samples over [0, T], both ends included.
    states : shape (6, n), x(t).
    costates : shape (6, n), lam(t).
    controls : shape (3, n), tau(t) = clip(-(1/2) (df/dtau)' lam, -b, b).
    warm_start : "collocation multipliers" or "continuation" (what Newton converged from).
    """

    converged: bool
    residual_norm: float
    iterations: int
    objective: float
    times: FloatArray
    states: FloatArray
    costates: FloatArray
    controls: FloatArray
    warm_start: str


# ---------------------------------------------------------------------------- symbolic parts
@lru_cache(maxsize=16)
def costate_system(vehicle: VehicleParams) -> tuple[ca.Function, ca.Function]:
    """The state-costate vector field and the optimal control law, derived from dynamics().

    Returns
    -------
    F : Function ``F(z[12], b[3]) -> z_dot[12]``, z = [x; lam].
    control : Function ``control(z[12], b[3]) -> tau[3]``, the Pontryagin minimiser of H.
    """
    f = dynamics(vehicle)
    x = ca.SX.sym("x", N_STATES)
    lam = ca.SX.sym("lam", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    b = ca.SX.sym("b", N_INPUTS)
    x_dot = f(x, tau)
    hamiltonian = ca.dot(tau, tau) + ca.dot(lam, x_dot)
    lam_dot = -ca.gradient(hamiltonian, x)
    # f is affine in tau: df/dtau does not depend on tau, take it at tau = 0
    dfdtau = ca.substitute(ca.jacobian(x_dot, tau), tau, ca.SX.zeros(N_INPUTS))
    tau_free = -0.5 * dfdtau.T @ lam
    tau_opt = ca.fmin(ca.fmax(tau_free, -b), b)
    z = ca.vertcat(x, lam)
    z_dot = ca.substitute(ca.vertcat(x_dot, lam_dot), tau, tau_opt)
    F = ca.Function("F", [z, b], [z_dot], ["z", "b"], ["z_dot"])
    control = ca.Function("control", [z, b], [tau_opt], ["z", "b"], ["tau"])
    return F, control


@lru_cache(maxsize=16)
def rk4_stepper(vehicle: VehicleParams, substeps: int) -> ca.Function:
    """Fixed-step RK4 of F with the running cost as a quadrature.

    Returns
    -------
    Function ``step(z0[12], b[3], dt) -> (z1[12], cost)``: ``substeps`` RK4 steps of dt /
    substeps from z0; cost = integral tau' tau over the span (RK4 quadrature).
    """
    F, control = costate_system(vehicle)
    z0 = ca.SX.sym("z0", N_Z)
    b = ca.SX.sym("b", N_INPUTS)
    dt = ca.SX.sym("dt")
    h = dt / substeps

    def rhs(z: ca.SX) -> tuple[ca.SX, ca.SX]:
        tau = control(z, b)
        return F(z, b), ca.dot(tau, tau)

    z = z0
    cost = ca.SX(0)
    for _ in range(substeps):
        k1, c1 = rhs(z)
        k2, c2 = rhs(z + h / 2 * k1)
        k3, c3 = rhs(z + h / 2 * k2)
        k4, c4 = rhs(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        cost = cost + h / 6 * (c1 + 2 * c2 + 2 * c3 + c4)
    return ca.Function("rk4", [z0, b, dt], [z, cost], ["z0", "b", "dt"], ["z1", "cost"])


@lru_cache(maxsize=16)
def shooting_residual(vehicle: VehicleParams, segments: int, substeps: int) -> ca.Function:
    """The multiple-shooting residual, costates scaled by a parameter.

    Unknowns w = [lam(0) / s; z_1; ...; z_K-1] with z_k = [x; lam / s] at t_k = k T / K,
    shape (6 + 12 (K - 1),); parameters p = [start (6); goal (6); T; b (3); s], shape (17,).

    Returns
    -------
    Function ``residual(w, p) -> r`` with r = [continuity (12 (K - 1)); x(T) - goal (6)],
    the costate rows of the continuity divided by s as well.
    """
    K = segments
    step = rk4_stepper(vehicle, substeps).map(K)
    n_w = N_STATES + N_Z * (K - 1)
    w = ca.MX.sym("w", n_w)
    p = ca.MX.sym("p", 17)
    start, goal, T, b, s = p[0:6], p[6:12], p[12], p[13:16], p[16]
    unscale = ca.vertcat(ca.DM.ones(N_STATES), s * ca.DM.ones(N_STATES))
    first = ca.vertcat(start, w[0:N_STATES])
    Zs = ca.horzcat(first, ca.reshape(w[N_STATES:], N_Z, K - 1))  # scaled starts
    Zu = Zs * ca.repmat(unscale, 1, K)
    Ze, _ = step(Zu, ca.repmat(b, 1, K), ca.repmat(T / K, 1, K))
    Ze_scaled = Ze / ca.repmat(unscale, 1, K)
    r = ca.vertcat(ca.vec(Ze_scaled[:, : K - 1] - Zs[:, 1:]), Ze[0:N_STATES, K - 1] - goal)
    return ca.Function("shooting", [w, p], [r], ["w", "p"], ["r"])


@lru_cache(maxsize=16)
def _newton(vehicle: VehicleParams, segments: int, substeps: int) -> ca.Function:
    opts: dict[str, Any] = {
        "abstol": NEWTON_ABSTOL,
        "max_iter": NEWTON_MAX_ITER,
        "line_search": True,
        "error_on_fail": False,
    }
    return ca.rootfinder(
        f"indirect_newton_{segments}_{substeps}",
        "newton",
        shooting_residual(vehicle, segments, substeps),
        opts,
    )


# ---------------------------------------------------------------------------- warm start
@dataclass(frozen=True)
class CollocationWarmStart:
    """The collocation solution and its defect multipliers read as costates.

    Attributes
    ----------
    breaks : shape (N + 1,), the mesh.
    states : shape (6, N + 1), the states at the mesh nodes.
    costate_times : shape (N,), interval midpoints.
    costates : shape (6, N), -lam_def_k (the costate estimate at the midpoints).
    objective : the NLP objective.
    converged : IPOPT succeeded.
    """

    breaks: FloatArray
    states: FloatArray
    costate_times: FloatArray
    costates: FloatArray
    objective: float
    converged: bool

    def costate_at(self, t: FloatArray) -> FloatArray:
        """Costate estimate at times t, shape (6, n): linear in t, extrapolated at the ends."""
        tm, lm = self.costate_times, self.costates
        out = np.empty((N_STATES, np.size(t)))
        tt = np.atleast_1d(t)
        for i in range(N_STATES):
            out[i] = np.interp(tt, tm, lm[i])
            left, right = tt < tm[0], tt > tm[-1]
            slope0 = (lm[i, 1] - lm[i, 0]) / (tm[1] - tm[0])
            slope1 = (lm[i, -1] - lm[i, -2]) / (tm[-1] - tm[-2])
            out[i, left] = lm[i, 0] + slope0 * (tt[left] - tm[0])
            out[i, right] = lm[i, -1] + slope1 * (tt[right] - tm[-1])
        return out

    def state_at(self, t: FloatArray) -> FloatArray:
        """States at times t, shape (6, n), linear between nodes."""
        tt = np.atleast_1d(t)
        return np.vstack([np.interp(tt, self.breaks, self.states[i]) for i in range(N_STATES)])


def collocation_warm_start(problem: Problem, nodes: int = 100) -> CollocationWarmStart:
    """Solve the Hermite-Simpson NLP once (straight-line guess) and read its multipliers.

    The constraint vector is [vec(g_mid); vec(g_def); g_obs] (column-major, 6 per interval),
    so the defect multipliers of interval k are lam_g[6 N + 6 k : 6 N + 6 k + 6].
    """
    T = problem.horizon
    breaks = np.linspace(0.0, T, nodes + 1)
    key = StructureKey(problem.vehicle, len(problem.obstacles), nodes, "hermite-simpson")
    tr = transcription(key)
    guess = Guess("straight")

    def states_fn(t: FloatArray) -> FloatArray:
        return guess.states(problem, t)

    def controls_fn(t: FloatArray) -> FloatArray:
        return np.zeros((N_INPUTS, np.size(t)))

    w0 = tr.initial_guess(breaks, states_fn, controls_fn)
    outcome = solve_nlp(
        key, IpoptSettings(), w0, tr.parameters(problem, breaks), tr.bounds(problem)
    )
    n6 = N_STATES * nodes
    lam_def = outcome.lam_g[n6 : 2 * n6].reshape(nodes, N_STATES).T
    X = outcome.w[: N_STATES * (nodes + 1)].reshape(nodes + 1, N_STATES).T
    return CollocationWarmStart(
        breaks=breaks,
        states=X,
        costate_times=0.5 * (breaks[:-1] + breaks[1:]),
        costates=-lam_def,
        objective=outcome.objective,
        converged=outcome.converged,
    )


# ---------------------------------------------------------------------------- solving
@dataclass
class _Attempt:
    w: FloatArray
    success: bool
    iterations: int


def _params(problem: Problem, b: FloatArray, scale: float) -> FloatArray:
    return np.concatenate([problem.start_array, problem.goal_array, [problem.horizon], b, [scale]])


def _run_newton(
    problem: Problem, segments: int, substeps: int, w0: FloatArray, p: FloatArray
) -> _Attempt:
    solver = _newton(problem.vehicle, segments, substeps)
    w = np.asarray(solver(w0, p)).ravel()
    stats = solver.stats()
    ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
    return _Attempt(w, ok, int(stats.get("iter_count", 0)))


def solve_indirect(
    problem: Problem,
    *,
    segments: int = 20,
    substeps: int = 16,
    collocation_nodes: int = 100,
    samples: int = 201,
) -> IndirectResult:
    """Solve the Pontryagin BVP of an obstacle-free problem by multiple shooting.

    Parameters
    ----------
    problem : start, goal, horizon, actuator limits, vehicle. Must have no obstacles.
    segments : K, shooting segments (equal length T / K).
    substeps : RK4 steps per segment.
    collocation_nodes : intervals of the Hermite-Simpson NLP whose multipliers warm-start Newton.
    samples : output samples over [0, T], both ends included.

    Returns
    -------
    IndirectResult with states (6, samples), costates (6, samples), controls (3, samples).

    Raises
    ------
    ValueError
        If the problem has obstacles (the state-constraint transformation of the paper,
        eqs. 12, 17, 18, is a later step), or segments < 2, substeps < 1, samples < 2.
    """
    if problem.obstacles:
        raise ValueError(
            f"solve_indirect: the problem has {len(problem.obstacles)} obstacle(s); the "
            "indirect method handles only obstacle-free problems so far (obstacle "
            "constraints are a later step)"
        )
    if segments < 2 or substeps < 1 or samples < 2:
        raise ValueError(
            f"solve_indirect: expected segments >= 2, substeps >= 1, samples >= 2, got "
            f"{segments}, {substeps}, {samples}"
        )
    K = segments
    T = problem.horizon
    _, hi = problem.input_bounds()
    b = np.where(np.isfinite(hi), hi, UNBOUNDED)
    seg_t = np.linspace(0.0, T, K + 1)

    warm = collocation_warm_start(problem, collocation_nodes)
    lam_guess = warm.costate_at(seg_t[:-1])
    x_guess = warm.state_at(seg_t[:-1])
    scale = float(max(1.0, np.max(np.abs(lam_guess))))
    Zs = np.vstack([x_guess, lam_guess / scale])
    w0 = np.concatenate([Zs[N_STATES:, 0], Zs[:, 1:].T.ravel()])

    attempt = _run_newton(problem, K, substeps, w0, _params(problem, b, scale))
    label = "collocation multipliers"
    if not attempt.success:
        label = "continuation"
        attempt = _continuation(problem, K, substeps, w0, b, scale)

    w = attempt.w
    p = _params(problem, b, scale)
    res = np.asarray(shooting_residual(problem.vehicle, K, substeps)(w, p)).ravel()
    # unscale the costate rows of the continuity residual for the reported norm
    unscale = np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])
    cont = res[: N_Z * (K - 1)].reshape(K - 1, N_Z) * unscale
    residual_norm = float(np.linalg.norm(np.concatenate([cont.ravel(), res[N_Z * (K - 1) :]])))

    starts = (
        np.hstack(
            [
                np.concatenate([problem.start_array, w[:N_STATES]])[:, None],
                w[N_STATES:].reshape(K - 1, N_Z).T,
            ]
        )
        * unscale[:, None]
    )
    step = rk4_stepper(problem.vehicle, substeps)
    bK = np.repeat(b[:, None], K, axis=1)
    _, seg_cost = step.map(K)(starts, bK, np.full((1, K), T / K))
    objective = float(np.sum(np.asarray(seg_cost)))

    times = np.linspace(0.0, T, samples)
    k = np.minimum((times / (T / K)).astype(int), K - 1)
    dts = times - seg_t[k]
    zs, _ = step.map(samples)(starts[:, k], np.repeat(b[:, None], samples, axis=1), dts[None, :])
    zs = np.asarray(zs)
    _, control = costate_system(problem.vehicle)
    tau = np.asarray(control.map(samples)(zs, np.repeat(b[:, None], samples, axis=1)))
    finite = bool(np.all(np.isfinite(zs)) and np.isfinite(objective) and np.isfinite(residual_norm))
    return IndirectResult(
        converged=attempt.success and finite,
        residual_norm=residual_norm,
        iterations=attempt.iterations,
        objective=objective,
        times=times,
        states=zs[:N_STATES],
        costates=zs[N_STATES:],
        controls=tau,
        warm_start=label,
    )


def _continuation(
    problem: Problem, K: int, substeps: int, w0: FloatArray, b: FloatArray, scale: float
) -> _Attempt:
    """Solve without bounds, then tighten them geometrically to b, re-solving each time."""
    free = np.full(N_INPUTS, UNBOUNDED)
    attempt = _run_newton(problem, K, substeps, w0, _params(problem, free, scale))
    total = attempt.iterations
    if not attempt.success or np.all(b >= UNBOUNDED):
        return _Attempt(attempt.w, attempt.success, total)
    # the peak of each control in the unconstrained solution
    step = rk4_stepper(problem.vehicle, substeps)
    _, control = costate_system(problem.vehicle)
    unscale = np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])
    starts = (
        np.hstack(
            [
                np.concatenate([problem.start_array, attempt.w[:N_STATES]])[:, None],
                attempt.w[N_STATES:].reshape(K - 1, N_Z).T,
            ]
        )
        * unscale[:, None]
    )
    ends, _ = step.map(K)(starts, np.repeat(free[:, None], K, axis=1), np.full((1, K), 0.0))
    tau = np.abs(np.asarray(control.map(K)(ends, np.repeat(free[:, None], K, axis=1))))
    peak = np.max(tau, axis=1)
    w = attempt.w
    start_b = np.where(b < UNBOUNDED, np.maximum(peak, b), UNBOUNDED)
    s, ds = 0.0, 1.0 / CONTINUATION_STEPS
    while s < 1.0:
        # from the free peak (inactive) to the true bound, geometrically; halve on failure
        s_next = min(1.0, s + ds)
        bs = np.where(b < UNBOUNDED, start_b ** (1 - s_next) * b**s_next, UNBOUNDED)
        attempt = _run_newton(problem, K, substeps, w, _params(problem, bs, scale))
        total += attempt.iterations
        if attempt.success:
            w, s = attempt.w, s_next
        else:
            ds /= 2
            if ds < 1.0 / (CONTINUATION_STEPS * 2**CONTINUATION_HALVINGS):
                return _Attempt(attempt.w, False, total)
    return _Attempt(w, True, total)
