"""The indirect method (Pontryagin's principle) by multiple shooting, with moving obstacles.

The paper (BRIEF.md section 3) solves the necessary conditions as a two-point boundary value
problem by Newton-Raphson shooting. Here

    minimise  integral_0^T tau' tau dt   s.t.  x_dot = f(x, tau), x(0) = start, x(T) = goal,
              |tau_i| <= b_i,  (x - x_obs,j(t))^2 + (y - y_obs,j(t))^2 >= a_j^2,

with f from :func:`solvers.vehicle.dynamics`: nothing is written out again. The Hamiltonian is

    H = tau' tau + w sum_j beta(c_j(x, t)) + lam' f(x, tau),   c_j = (d_j^2 - a_j^2) / a_j^2,

the costate equations lam_dot = -dH/dx are CasADi's symbolic gradient of it, and since f is
affine in tau and H a separable quadratic in tau, the minimiser over the box is
tau* = clip(-(1/2) (df/dtau)' lam, -b, b) (the exact Pontryagin minimiser, not the paper's
alpha slack of eqs. 24-25).

Obstacles. The paper folds each constraint into the state with a slack variable (its eqs. 12,
17, 18, after Jacobson & Lele); that transformation is singular where the constraint is
active, which is where it matters. Here each obstacle adds an interior penalty: a relaxed,
truncated logarithmic barrier

    beta(c) = -log(c / c0) + c / c0 - 1      for delta <= c < c0 (zero value and slope at c0),
    beta(c) = 0                               for c >= c0,
    beta(c) = its second-order Taylor model at delta, for c < delta (defined everywhere, so a
              Newton iterate that cuts through an obstacle still has a finite vector field),

weighted by w = eps J_ref / T (J_ref the collocation objective, so eps is relative) and driven
to zero by continuation in eps. The solution of every stage is strictly clear of the obstacles
(the barrier is infinite-like at c -> 0), and the objective gap to the constrained optimum
shrinks with eps; the response reports the continuation history.

Multiple shooting: [0, T] is split into K equal segments; on each, the state-costate system is
integrated by a fixed-step RK4 (one CasADi Function, mapped over the segments). The unknowns are
lam(0) and z = [x; lam] at the other segment starts; the residuals are the continuity
conditions and x(T) - goal. CasADi's ``rootfinder`` ("newton", with its line search) solves
them. Costates are scaled by one number so that both halves of z are of order one.

Warm start: the collocation solution's states and its defect multipliers read as costates
(:meth:`solvers.collocation.Transcription.defect_costates`). Without obstacles, if Newton fails
from there, the input bounds are relaxed and tightened back in steps (continuation).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.collocation import Trajectory, transcription
from solvers.interpolant import PiecewisePolynomial, hermite_pieces
from solvers.limits import fit_within
from solvers.motion import compile_law, t_symbol
from solvers.planner import Guess, PlanOptions, PlanResult, Progress, assess, straight_line
from solvers.problem import Problem
from solvers.vehicle import N_INPUTS, N_STATES, VehicleParams, dynamics
from solvers.verify import CLEARANCE_RTOL, check_clearance

FloatArray = NDArray[np.float64]

#: Stand-in for an absent bound inside the CasADi functions (avoids inf arithmetic).
UNBOUNDED = 1e30
#: Newton stops when max |residual| (scaled) falls below this.
NEWTON_ABSTOL = 1e-9
NEWTON_MAX_ITER = 40
#: CasADi's Newton runs one iteration per call (it keeps no state between iterations, so the
#: iterates are those of one run): the budget is asked before every iteration.
NEWTON_STEP = 1
#: Number of tightening steps of the bound continuation.
CONTINUATION_STEPS = 6
#: Times a failed continuation step may be halved before giving up.
CONTINUATION_HALVINGS = 5
#: The barrier: influence up to c0 (d^2 = 2 a^2), quadratic below delta.
BARRIER_C0 = 1.0
BARRIER_DELTA_PER_EPS = 1.0

#: Rounds of clearance back-off after the continuation.
MAX_BACKOFFS = 3

N_Z = 2 * N_STATES
FORMULATION = "relaxed log-barrier interior penalty with continuation in its weight"

Laws = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class IndirectOptions:
    """Settings of the indirect solve.

    Attributes
    ----------
    segments : K, shooting segments of equal length.
    substeps : RK4 steps per segment.
    eps_start, eps_final : relative barrier weight at the first and last continuation stage.
    eps_factor : ratio between stages (< 1).
    samples : output samples over [0, T], both ends included.
    max_wall_time : seconds (when no ``budget`` is given to the solve); no Newton iteration
        starts after that, nor one expected to end after it.
    backoffs : rounds of clearance back-off after the continuation (0: none, the solution of
        the barrier problem at the nominal clearances, as a learned costate model needs).
    """

    segments: int = 40
    substeps: int = 12
    eps_start: float = 1e-3
    eps_final: float = 1e-5
    eps_factor: float = 0.1
    samples: int = 201
    max_wall_time: float = 30.0
    backoffs: int = MAX_BACKOFFS

    def __post_init__(self) -> None:
        if self.backoffs < 0:
            raise ValueError(f"expected backoffs >= 0, got {self.backoffs}")
        if self.segments < 2 or self.substeps < 1 or self.samples < 2:
            raise ValueError(
                f"expected segments >= 2, substeps >= 1, samples >= 2, got "
                f"{self.segments}, {self.substeps}, {self.samples}"
            )
        if not (0 < self.eps_final <= self.eps_start and 0 < self.eps_factor < 1):
            raise ValueError("expected 0 < eps_final <= eps_start and 0 < eps_factor < 1")


@dataclass(frozen=True)
class InitialGuess:
    """A given multiple-shooting initial guess (instead of a collocation plan or a cold start).

    Attributes
    ----------
    states, costates : shape (6, K), x and lam at the segment starts t_k = k T / K.
    j_ref : the reference objective that scales the barrier weight (w = eps J_ref / T).
    label : how the guess was made (reported as the warm start).
    """

    states: FloatArray
    costates: FloatArray
    j_ref: float
    label: str


@dataclass(frozen=True)
class IndirectResult:
    """Solution of the necessary conditions.

    Attributes
    ----------
    converged : Newton met its tolerance at the last stage and the solution is finite.
    residual_norm : 2-norm of the unscaled shooting residual (continuity + final state).
    iterations : Newton iterations, summed over all stages.
    objective : integral tau' tau dt of the solution (RK4 quadrature on the shooting grid).
    times : shape (n,), uniform samples over [0, T], both ends included.
    states : shape (6, n), x(t).
    costates : shape (6, n), lam(t).
    controls : shape (3, n), tau(t) = clip(-(1/2) (df/dtau)' lam, -b, b).
    warm_start : "collocation multipliers" or "continuation".
    trajectory : the solution as piecewise cubic Hermite polynomials on the RK4 grid (states
        with x_dot = f, controls with their exact rates), for verification and sampling.
    formulation : how obstacles are handled.
    history : one entry per continuation stage (eps, objective, iterations, residual).
    solve_time : seconds.
    clearance_margins : shape (m,), how far each clearance was backed off (m).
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
    trajectory: Trajectory
    formulation: str
    history: list[dict[str, Any]] = field(default_factory=list)
    solve_time: float = 0.0
    clearance_margins: FloatArray = field(default_factory=lambda: np.zeros(0))


# ---------------------------------------------------------------------------- symbolic parts
def _barrier(c: ca.SX, dl: ca.SX) -> ca.SX:
    c0 = BARRIER_C0
    inner = -ca.log(c / c0) + c / c0 - 1
    b_dl = -ca.log(dl / c0) + dl / c0 - 1
    slope = -1 / dl + 1 / c0
    taylor = b_dl + slope * (c - dl) + 0.5 * (c - dl) ** 2 / dl**2
    return ca.if_else(c >= c0, 0, ca.if_else(c >= dl, inner, taylor))


@lru_cache(maxsize=16)
def costate_system(
    vehicle: VehicleParams, laws: Laws = ()
) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The state-costate vector field and the optimal control law, derived from dynamics().

    Parameters
    ----------
    vehicle : the model.
    laws : the obstacles' motion laws as (x source, y source) pairs.

    Returns
    -------
    F : Function ``F(z[12], t, b[3], w, a2[m]) -> z_dot[12]``, z = [x; lam].
    control : Function ``control(z[12], b[3]) -> tau[3]``, the Pontryagin minimiser of H.
    running : Function ``running(z[12], t, b[3], w, a2[m]) -> (tau'tau, w sum beta)``.
    """
    f = dynamics(vehicle)
    x = ca.SX.sym("x", N_STATES)
    lam = ca.SX.sym("lam", N_STATES)
    tau = ca.SX.sym("tau", N_INPUTS)
    b = ca.SX.sym("b", N_INPUTS)
    w_delta = ca.SX.sym("w", 2)  # barrier weight, relaxation threshold
    w = w_delta[0]
    a2 = ca.SX.sym("a2", len(laws))
    t = t_symbol()
    penalty = ca.SX(0)
    for j, (lx, ly) in enumerate(laws):
        ox, oy = compile_law(lx).expr, compile_law(ly).expr
        c = ((x[0] - ox) ** 2 + (x[1] - oy) ** 2 - a2[j]) / a2[j]
        penalty = penalty + _barrier(c, w_delta[1])
    x_dot = f(x, tau)
    hamiltonian = ca.dot(tau, tau) + w * penalty + ca.dot(lam, x_dot)
    lam_dot = -ca.gradient(hamiltonian, x)
    # f is affine in tau: df/dtau does not depend on tau, take it at tau = 0
    dfdtau = ca.substitute(ca.jacobian(x_dot, tau), tau, ca.SX.zeros(N_INPUTS))
    tau_opt = ca.fmin(ca.fmax(-0.5 * dfdtau.T @ lam, -b), b)
    z = ca.vertcat(x, lam)
    z_dot = ca.substitute(ca.vertcat(x_dot, lam_dot), tau, tau_opt)
    args = [z, t, b, w_delta, a2]
    names = ["z", "t", "b", "w", "a2"]
    F = ca.Function("F", args, [z_dot], names, ["z_dot"])
    control = ca.Function("control", [z, b], [tau_opt], ["z", "b"], ["tau"])
    running = ca.Function(
        "running", args, [ca.dot(tau_opt, tau_opt), w * penalty], names, ["energy", "barrier"]
    )
    return F, control, running


@lru_cache(maxsize=16)
def rk4_stepper(vehicle: VehicleParams, laws: Laws, substeps: int) -> ca.Function:
    """Fixed-step RK4 of F with the running costs as quadratures.

    Returns
    -------
    Function ``step(z0[12], t0, dt, b[3], w, a2[m]) -> (z1[12], energy, barrier)``:
    ``substeps`` RK4 steps of dt / substeps from (t0, z0).
    """
    F, _, running = costate_system(vehicle, laws)
    z0 = ca.SX.sym("z0", N_Z)
    t0 = ca.SX.sym("t0")
    dt = ca.SX.sym("dt")
    b = ca.SX.sym("b", N_INPUTS)
    w = ca.SX.sym("w", 2)
    a2 = ca.SX.sym("a2", len(laws))
    h = dt / substeps

    def rhs(z: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        e, p = running(z, t, b, w, a2)
        return F(z, t, b, w, a2), e, p

    z, t = z0, t0
    energy, barrier = ca.SX(0), ca.SX(0)
    for _ in range(substeps):
        k1, e1, p1 = rhs(z, t)
        k2, e2, p2 = rhs(z + h / 2 * k1, t + h / 2)
        k3, e3, p3 = rhs(z + h / 2 * k2, t + h / 2)
        k4, e4, p4 = rhs(z + h * k3, t + h)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        energy = energy + h / 6 * (e1 + 2 * e2 + 2 * e3 + e4)
        barrier = barrier + h / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
        t = t + h
    return ca.Function(
        "rk4",
        [z0, t0, dt, b, w, a2],
        [z, energy, barrier],
        ["z0", "t0", "dt", "b", "w", "a2"],
        ["z1", "energy", "barrier"],
    )


_NO_BARRIER = np.array([0.0, 1.0])


def _barrier_weight(eps: float, j_ref: float, horizon: float) -> FloatArray:
    """(w, delta) of a continuation stage: w = eps J_ref / T, relaxation delta = eps."""
    return np.array([eps * j_ref / horizon, max(eps * BARRIER_DELTA_PER_EPS, 1e-12)])


def _n_params(m: int) -> int:
    return 6 + 6 + 1 + N_INPUTS + 1 + 2 + m  # start, goal, T, b, scale, (w, delta), a2


@lru_cache(maxsize=16)
def shooting_residual(
    vehicle: VehicleParams, laws: Laws, segments: int, substeps: int
) -> ca.Function:
    """The multiple-shooting residual, costates scaled by a parameter.

    Unknowns w = [lam(0) / s; z_1; ...; z_K-1] with z_k = [x; lam / s] at t_k = k T / K,
    shape (6 + 12 (K - 1),); parameters p = [start (6); goal (6); T; b (3); s; w; a2 (m)].

    Returns
    -------
    Function ``residual(w, p) -> r`` with r = [continuity (12 (K - 1)); x(T) - goal (6)],
    the costate rows of the continuity divided by s as well.
    """
    K, m = segments, len(laws)
    step = rk4_stepper(vehicle, laws, substeps).map(K)
    unknowns = ca.MX.sym("w", N_STATES + N_Z * (K - 1))
    p = ca.MX.sym("p", _n_params(m))
    start, goal, T, b, s, wt, a2 = _split_params(p, m)
    unscale = ca.vertcat(ca.DM.ones(N_STATES), s * ca.DM.ones(N_STATES))
    first = ca.vertcat(start, unknowns[0:N_STATES])
    Zs = ca.horzcat(first, ca.reshape(unknowns[N_STATES:], N_Z, K - 1))
    Zu = Zs * ca.repmat(unscale, 1, K)
    t0 = ca.DM(np.arange(K)).T * (T / K)
    Ze, _, _ = step(
        Zu, t0, ca.repmat(T / K, 1, K), ca.repmat(b, 1, K), ca.repmat(wt, 1, K), ca.repmat(a2, 1, K)
    )
    Ze_scaled = Ze / ca.repmat(unscale, 1, K)
    r = ca.vertcat(ca.vec(Ze_scaled[:, : K - 1] - Zs[:, 1:]), Ze[0:N_STATES, K - 1] - goal)
    return ca.Function("shooting", [unknowns, p], [r], ["w", "p"], ["r"])


def _split_params(p: Any, m: int) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
    return p[0:6], p[6:12], p[12], p[13:16], p[16], p[17:19], p[19 : 19 + m]


#: Building the Newton solver of K segments x S RK4 substeps (measured on a 2-core machine:
#: 0.43 s for 40 x 12, 2.1 s for 200 x 50, 12.7 s for 1000 x 200): about
#: NEWTON_BUILD_SECONDS x (K S / 480)^0.6; its first iteration about NEWTON_ITER_SECONDS x K^2 S
#: (measured 0.04 s, 9 s and 265 s), until one has been timed (_ITER_SECONDS).
NEWTON_BUILD_SECONDS = 0.5
NEWTON_ITER_SECONDS = 5e-6
_ITER_SECONDS: dict[tuple[int, int], float] = {}
_BUILT: set[tuple[VehicleParams, Laws, int, int]] = set()


def start_estimate(problem: Problem, options: IndirectOptions) -> float:
    """Expected seconds before the indirect method's first Newton iteration ends (building
    its functions for this vehicle and these obstacle laws, if not built yet, and the
    iteration): what a budget must allow for the method to be worth starting."""
    K, S = options.segments, options.substeps
    laws: Laws = tuple((ob.x.source, ob.y.source) for ob in problem.obstacles)
    built = (problem.vehicle, laws, K, S) in _BUILT
    build = 0.0 if built else NEWTON_BUILD_SECONDS * (K * S / 480) ** 0.6
    return build + _ITER_SECONDS.get((K, S), NEWTON_ITER_SECONDS * K * K * S)


@lru_cache(maxsize=16)
def _newton(vehicle: VehicleParams, laws: Laws, segments: int, substeps: int) -> ca.Function:
    opts: dict[str, Any] = {
        "abstol": NEWTON_ABSTOL,
        "max_iter": NEWTON_STEP,
        "line_search": True,
        "error_on_fail": False,
        "show_eval_warnings": False,
    }
    solver = ca.rootfinder(
        f"indirect_newton_{segments}_{substeps}",
        "newton",
        shooting_residual(vehicle, laws, segments, substeps),
        opts,
    )
    _BUILT.add((vehicle, laws, segments, substeps))
    return solver


# ---------------------------------------------------------------------------- warm start
def costates_from_plan(plan: PlanResult) -> tuple[FloatArray, FloatArray]:
    """Costate estimates (times (n,), costates (6, n)) from a collocation plan's multipliers."""
    if plan.nlp is None or plan.structure is None:
        raise ValueError("the collocation plan carries no NLP multipliers")
    tr = transcription(plan.structure)
    return tr.defect_costates(plan.nlp.lam_g, plan.trajectory.states.breaks)


def _interp_rows(t: FloatArray, tm: FloatArray, values: FloatArray) -> FloatArray:
    """Row-wise linear interpolation, extrapolated linearly beyond the ends."""
    out = np.empty((values.shape[0], t.size))
    for i in range(values.shape[0]):
        out[i] = np.interp(t, tm, values[i])
        for side, (j0, j1) in (("left", (0, 1)), ("right", (-2, -1))):
            mask = t < tm[0] if side == "left" else t > tm[-1]
            slope = (values[i, j1] - values[i, j0]) / (tm[j1] - tm[j0])
            anchor = j0 if side == "left" else j1
            out[i, mask] = values[i, anchor] + slope * (t[mask] - tm[anchor])
    return out


# ---------------------------------------------------------------------------- solving
@dataclass
class _Attempt:
    w: FloatArray
    success: bool
    iterations: int


class _Shooting:
    """One structure's functions and the maps between unknowns and segment starts."""

    def __init__(self, problem: Problem, options: IndirectOptions) -> None:
        self.problem = problem
        self.K = options.segments
        self.substeps = options.substeps
        self.laws: Laws = tuple((ob.x.source, ob.y.source) for ob in problem.obstacles)
        self.a = np.array([ob.clearance for ob in problem.obstacles])
        self.a2 = self.a**2
        _, hi = problem.input_bounds()
        self.b = np.where(np.isfinite(hi), hi, UNBOUNDED)
        self.seg_t = np.linspace(0.0, problem.horizon, self.K + 1)
        self.step = rk4_stepper(problem.vehicle, self.laws, self.substeps)

    def params(self, b: FloatArray, scale: float, weight: FloatArray) -> FloatArray:
        pr = self.problem
        return np.concatenate(
            [pr.start_array, pr.goal_array, [pr.horizon], b, [scale], weight, self.a2]
        )

    def newton(self, w0: FloatArray, p: FloatArray, budget: Budget) -> _Attempt:
        """Newton from w0, up to NEWTON_MAX_ITER iterations; none starts once the budget
        would be spent before it ends (as long as the last one took)."""
        solver = _newton(self.problem.vehicle, self.laws, self.K, self.substeps)
        w, total, step = w0, 0, 0.0
        while total < NEWTON_MAX_ITER:
            if total and not budget.allows(step):
                budget.cut("indirect: Newton", iterations=total)
                return _Attempt(w, False, total)
            t0 = time.perf_counter()
            w = np.asarray(solver(w, p)).ravel()
            step = time.perf_counter() - t0
            _ITER_SECONDS[(self.K, self.substeps)] = step
            stats = solver.stats()
            total += int(stats.get("iter_count", 0))
            if not np.all(np.isfinite(w)):
                return _Attempt(w, False, total)
            if stats.get("success", False):
                return _Attempt(w, True, total)
            if stats.get("return_status") != "max_iteration_reached":
                return _Attempt(w, False, total)  # the line search failed
        return _Attempt(w, False, total)

    def pack(self, x: FloatArray, lam: FloatArray, scale: float) -> FloatArray:
        """Unknowns from states and costates at the segment starts, shape (6, K) each."""
        Zs = np.vstack([x, lam / scale])
        return np.concatenate([Zs[N_STATES:, 0], Zs[:, 1:].T.ravel()])

    def starts(self, w: FloatArray, scale: float) -> FloatArray:
        """Unscaled z at the segment starts, shape (12, K)."""
        unscale = np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])
        Zs = np.hstack(
            [
                np.concatenate([self.problem.start_array, w[:N_STATES]])[:, None],
                w[N_STATES:].reshape(self.K - 1, N_Z).T,
            ]
        )
        return Zs * unscale[:, None]

    def integrate(
        self, starts: FloatArray, b: FloatArray, weight: FloatArray, times: FloatArray
    ) -> FloatArray:
        """z at arbitrary times (n,) in [0, T], from the segment starts, shape (12, n)."""
        K, T = self.K, self.problem.horizon
        k = np.minimum((times / (T / K)).astype(int), K - 1)
        n = times.size
        z, _, _ = self.step.map(n)(
            starts[:, k],
            self.seg_t[k][None, :],
            (times - self.seg_t[k])[None, :],
            np.repeat(b[:, None], n, axis=1),
            np.repeat(weight[:, None], n, axis=1),
            np.repeat(self.a2[:, None], n, axis=1),
        )
        return np.asarray(z)

    def costs(self, starts: FloatArray, b: FloatArray, weight: FloatArray) -> tuple[float, float]:
        K, T = self.K, self.problem.horizon
        _, e, p = self.step.map(K)(
            starts,
            self.seg_t[:-1][None, :],
            np.full((1, K), T / K),
            np.repeat(b[:, None], K, axis=1),
            np.repeat(weight[:, None], K, axis=1),
            np.repeat(self.a2[:, None], K, axis=1),
        )
        return float(np.sum(np.asarray(e))), float(np.sum(np.asarray(p)))

    def residual_norm(self, w: FloatArray, p: FloatArray, scale: float) -> float:
        fn = shooting_residual(self.problem.vehicle, self.laws, self.K, self.substeps)
        res = np.asarray(fn(w, p)).ravel()
        unscale = np.concatenate([np.ones(N_STATES), scale * np.ones(N_STATES)])
        cont = res[: N_Z * (self.K - 1)].reshape(self.K - 1, N_Z) * unscale
        return float(np.linalg.norm(np.concatenate([cont.ravel(), res[N_Z * (self.K - 1) :]])))


def solve_indirect(
    problem: Problem,
    plan: PlanResult | None,
    options: IndirectOptions | None = None,
    *,
    guess: InitialGuess | None = None,
    progress: Progress | None = None,
    budget: Budget | None = None,
) -> IndirectResult:
    """Solve the Pontryagin BVP by multiple shooting, warm-started from a collocation plan.

    Parameters
    ----------
    problem : start, goal, horizon, obstacles, actuator limits, vehicle.
    plan : a collocation plan of the same problem (its states and defect multipliers give
        the initial guess; its objective scales the barrier weight), or None for a cold
        start (the straight line and zero costates, the barrier weight scaled by the double
        integrator's closed-form energy).
    options : discretisation and continuation settings.
    guess : states and costates at the segment starts and the barrier's reference objective
        (e.g. from a learned costate model); when given, ``plan`` is not used.
    budget : the clock (default: ``options.max_wall_time`` from now); no continuation stage,
        back-off round or Newton iteration starts once it is spent.
    """
    opts = options or IndirectOptions()
    t_start = time.perf_counter()
    budget = budget if budget is not None else Budget(opts.max_wall_time)
    sh = _Shooting(problem, opts)
    T = problem.horizon
    seg = sh.seg_t[:-1]
    if guess is not None:
        if guess.states.shape != (N_STATES, sh.K) or guess.costates.shape != (N_STATES, sh.K):
            raise ValueError(f"expected a guess of shape (6, {sh.K}) at the segment starts")
        x_guess, lam_guess = guess.states, guess.costates
        j_ref = max(guess.j_ref, 1e-12)
        label = guess.label
    elif plan is not None:
        lam_t, lam_v = costates_from_plan(plan)
        lam_guess = _interp_rows(seg, lam_t, lam_v)
        x_guess = plan.trajectory.states(seg)
        j_ref = max(plan.energy.objective, 1e-12)
        label = "collocation multipliers"
    else:
        x_guess = Guess("straight").states(problem, seg)
        lam_guess = np.zeros((N_STATES, seg.size))
        mass = float(np.mean(problem.vehicle.mass))
        dist = float(np.hypot(*(problem.goal_array[:2] - problem.start_array[:2])))
        j_ref = 12 * mass**2 * max(dist, 1.0) ** 2 / T**3
        label = "cold (straight line, zero costates)"
    # costates are of the order of 2 m |tau| (tau = -(1/2) M^-1 lam_nu)
    typical = 2 * float(np.mean(problem.vehicle.mass)) * math.sqrt(j_ref / T)
    given = plan is not None or guess is not None
    scale = float(max(1.0, np.max(np.abs(lam_guess)) if given else typical))
    w = sh.pack(x_guess, lam_guess, scale)
    history: list[dict[str, Any]] = []
    iterations = 0

    def out_of_time() -> bool:
        return budget.expired()

    def stage(w0: FloatArray, eps: float, b: FloatArray) -> _Attempt:
        nonlocal iterations
        if out_of_time():
            budget.cut(f"indirect: continuation stage eps {eps:.3g}")
            return _Attempt(w0, False, 0)
        weight = _barrier_weight(eps, j_ref, T)
        p = sh.params(b, scale, weight)
        attempt = sh.newton(w0, p, budget)
        iterations += attempt.iterations
        entry: dict[str, Any] = {
            "eps": eps,
            "barrier_weight": float(weight[0]),
            "relaxation": float(weight[1]),
            "converged": attempt.success,
            "iterations": attempt.iterations,
            "residual_norm": sh.residual_norm(attempt.w, p, scale),
        }
        if attempt.success:
            energy, barrier = sh.costs(sh.starts(attempt.w, scale), b, weight)
            entry.update({"objective": energy, "barrier_cost": barrier})
        history.append(entry)
        if progress is not None:
            progress(
                {
                    "phase": "indirect: Newton",
                    "stage": len(history),
                    "eps": eps,
                    "newton_iterations": iterations,
                }
            )
        return attempt

    eps = opts.eps_final
    if problem.obstacles:
        # continuation in the barrier weight: eps_start -> eps_final by eps_factor,
        # halving the step (in log) when a stage fails
        eps = opts.eps_start
        attempt = stage(w, eps, sh.b)
        tries = 0
        while not attempt.success and tries < 2 and not out_of_time():
            eps *= 10
            tries += 1
            attempt = stage(w, eps, sh.b)
        if attempt.success:
            w = attempt.w
            log_step = math.log(opts.eps_factor)
            min_step = abs(log_step) / 2**CONTINUATION_HALVINGS
            while eps > opts.eps_final * (1 + 1e-12) and abs(log_step) >= min_step:
                eps_next = max(opts.eps_final, eps * math.exp(log_step))
                trial = stage(w, eps_next, sh.b)
                if trial.success:
                    w, eps, attempt = trial.w, eps_next, trial
                else:
                    log_step /= 2
            if eps > opts.eps_final * (1 + 1e-12):
                attempt = _Attempt(w, False, 0)
    else:
        attempt = stage(w, eps, sh.b)
        if not attempt.success:
            label += ", then bound continuation"
            attempt = _bound_continuation(sh, w, scale, budget)
            iterations += attempt.iterations
        if attempt.success:
            w = attempt.w
    # From here w is the last converged solution, or the initial guess when none converged:
    # a failed solve reports finite numbers, never a diverged iterate.

    weight = _barrier_weight(eps, j_ref, T)
    margins = np.zeros(len(problem.obstacles))
    if problem.obstacles and attempt.success:
        # The relaxed barrier lets the path graze a keep-out by a hair (and RK4 on the shooting
        # grid resolves the contact only so far): back the clearance off by what is missing
        # and re-solve, as the collocation does.
        for _ in range(opts.backoffs):
            if out_of_time():
                budget.cut("indirect: clearance back-off")
                break
            traj = _hermite_trajectory(sh, sh.starts(w, scale), weight, 0.0)
            reports = [check_clearance(traj.states, ob) for ob in problem.obstacles]
            short = np.array([max(0.0, r.required - r.min_distance) for r in reports])
            if not np.all(np.isfinite(short)) or not np.any(short > CLEARANCE_RTOL * sh.a):
                break
            margins += 1.5 * short + CLEARANCE_RTOL * sh.a
            sh.a2 = (sh.a + margins) ** 2
            trial = stage(w, eps, sh.b)
            if not trial.success:
                attempt = trial
                break
            w, attempt = trial.w, trial
    p = sh.params(sh.b, scale, weight)
    starts = sh.starts(w, scale)
    objective, _ = sh.costs(starts, sh.b, weight)
    times = np.linspace(0.0, T, opts.samples)
    zs = sh.integrate(starts, sh.b, weight, times)
    _, control, _ = costate_system(problem.vehicle, sh.laws)
    tau = np.asarray(control.map(times.size)(zs, np.repeat(sh.b[:, None], times.size, axis=1)))
    residual = sh.residual_norm(w, p, scale)
    finite = bool(np.all(np.isfinite(zs)) and np.isfinite(objective) and np.isfinite(residual))
    return IndirectResult(
        converged=attempt.success and finite,
        residual_norm=residual,
        iterations=iterations,
        objective=objective,
        times=times,
        states=zs[:N_STATES],
        costates=zs[N_STATES:],
        controls=tau,
        warm_start=label,
        trajectory=_hermite_trajectory(sh, starts, weight, objective),
        formulation=FORMULATION if problem.obstacles else "none (no obstacles)",
        clearance_margins=margins,
        history=history,
        solve_time=time.perf_counter() - t_start,
    )


def _hermite_trajectory(
    sh: _Shooting, starts: FloatArray, weight: FloatArray, objective: float
) -> Trajectory:
    """The solution as piecewise cubic Hermite polynomials on the RK4 grid."""
    n = sh.K * sh.substeps
    grid = np.linspace(0.0, sh.problem.horizon, n + 1)
    z = sh.integrate(starts, sh.b, weight, grid)
    F, control, _ = costate_system(sh.problem.vehicle, sh.laws)
    m = grid.size
    bb = np.repeat(sh.b[:, None], m, axis=1)
    args = (
        z,
        grid[None, :],
        bb,
        np.repeat(weight[:, None], m, axis=1),
        np.repeat(sh.a2[:, None], m, axis=1),
    )
    z_dot = np.asarray(F.map(m)(*args))
    tau = np.asarray(control.map(m)(z, bb))
    # d tau / dt = (d control / dz) z_dot (zero on a saturated arc)
    zs = ca.SX.sym("z", N_Z)
    zd = ca.SX.sym("zd", N_Z)
    bs = ca.SX.sym("b", N_INPUTS)
    rate = ca.Function("rate", [zs, zd, bs], [ca.jtimes(control(zs, bs), zs, zd)])
    tau_dot = np.asarray(rate.map(m)(z, z_dot, bb))
    h = np.diff(grid)
    # the samples are within the limits (clipped), a cubic between them may overshoot where
    # a control saturates: those pieces get smaller end slopes (solvers.limits.fit_within)
    _, hi = sh.problem.input_bounds()
    controls = fit_within(PiecewisePolynomial(grid, hermite_pieces(tau, tau_dot, h)), hi)
    return Trajectory(
        PiecewisePolynomial(grid, hermite_pieces(z[:N_STATES], z_dot[:N_STATES], h)),
        controls,
        objective,
    )


def _bound_continuation(sh: _Shooting, w0: FloatArray, scale: float, budget: Budget) -> _Attempt:
    """Solve without bounds, then tighten them geometrically to b, re-solving each time."""
    b = sh.b
    free = np.full(N_INPUTS, UNBOUNDED)
    attempt = sh.newton(w0, sh.params(free, scale, _NO_BARRIER), budget)
    total = attempt.iterations
    if not attempt.success or np.all(b >= UNBOUNDED):
        return _Attempt(attempt.w, attempt.success, total)
    # the peak of each control in the unconstrained solution
    grid = np.linspace(0.0, sh.problem.horizon, 4 * sh.K + 1)
    z = sh.integrate(sh.starts(attempt.w, scale), free, _NO_BARRIER, grid)
    _, control, _ = costate_system(sh.problem.vehicle, sh.laws)
    tau = np.abs(np.asarray(control.map(grid.size)(z, np.repeat(free[:, None], grid.size, axis=1))))
    peak = np.max(tau, axis=1)
    w = attempt.w
    start_b = np.where(b < UNBOUNDED, np.maximum(peak, b), UNBOUNDED)
    s, ds = 0.0, 1.0 / CONTINUATION_STEPS
    while s < 1.0:
        s_next = min(1.0, s + ds)
        bs = np.where(b < UNBOUNDED, start_b ** (1 - s_next) * b**s_next, UNBOUNDED)
        if budget.expired():
            budget.cut("indirect: bound continuation")
            return _Attempt(w, False, total)
        attempt = sh.newton(w, sh.params(bs, scale, _NO_BARRIER), budget)
        total += attempt.iterations
        if attempt.success:
            w, s = attempt.w, s_next
        else:
            ds /= 2
            if ds < 1.0 / (CONTINUATION_STEPS * 2**CONTINUATION_HALVINGS):
                return _Attempt(attempt.w, False, total)
    return _Attempt(w, True, total)


def indirect_plan(
    problem: Problem,
    collocation: PlanResult | None,
    plan_options: PlanOptions,
    options: IndirectOptions | None = None,
    *,
    guess: InitialGuess | None = None,
    progress: Progress | None = None,
    budget: Budget | None = None,
) -> tuple[PlanResult, IndirectResult]:
    """Solve indirectly and verify the result like any plan (clearance, re-simulation);
    ``guess``, when given, is the initial guess instead of ``collocation``. ``budget`` is the
    clock (default: the options' max_wall_time from now)."""
    t_start = time.perf_counter()
    budget = budget if budget is not None else Budget((options or IndirectOptions()).max_wall_time)
    res = solve_indirect(
        problem, collocation, options, guess=guess, progress=progress, budget=budget
    )
    solver: dict[str, Any] = {
        "backend": "newton (casadi rootfinder, line search)",
        "bvp": "multiple shooting, fixed-step RK4",
        "segments": (options or IndirectOptions()).segments,
        "substeps": (options or IndirectOptions()).substeps,
        "newton_iterations": res.iterations,
        "bvp_residual": res.residual_norm,
        "warm_start": res.warm_start,
        "obstacle_formulation": res.formulation,
        "continuation": res.history,
        "clearance_margins": {
            ob.name: float(m)
            for ob, m in zip(problem.obstacles, res.clearance_margins, strict=True)
        },
        "indirect_solve_time": res.solve_time,
    }
    trajectory = res.trajectory
    if res.converged:
        status, message = "optimal", ""
    elif not _finite(trajectory):
        # Newton diverged and even its start cannot be integrated: show the plan it started
        # from (never a non-finite number), clearly labelled
        status = "not_converged"
        if collocation is not None:
            trajectory = collocation.trajectory
            shown = "the collocation plan it started from"
        else:
            trajectory = straight_line(problem)
            shown = "the straight-line initial guess (not a solution)"
        message = (
            f"Newton diverged after {res.iterations} iterations: the state-costate system "
            f"cannot be integrated from any iterate; shown is {shown}"
        )
    else:
        cut = any(c["stage"].startswith("indirect") for c in budget.cuts)
        status = "time_limit" if cut or budget.expired() else "not_converged"
        message = (
            f"Newton did not converge (residual {res.residual_norm:.3g} after "
            f"{res.iterations} iterations); the last iterate is shown"
        )
    plan = assess(
        problem,
        plan_options,
        status,
        message,
        trajectory,
        trajectory.states.breaks,
        solver,
        [],
        t_start,
        budget=budget,
    )
    return plan, res


def _finite(traj: Trajectory) -> bool:
    return bool(
        np.all(np.isfinite(traj.states.coeffs)) and np.all(np.isfinite(traj.controls.coeffs))
    )
