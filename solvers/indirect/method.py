"""The indirect method (Pontryagin's principle) by multiple shooting, with moving obstacles.

The paper (BRIEF.md section 3) solves the necessary conditions as a two-point boundary value
problem by Newton-Raphson shooting. Here

    minimise  integral_0^T tau' tau dt   s.t.  x_dot = f(x, tau), x(0) = start, x(T) = goal,
              |tau_i| <= b_i,  (x - x_obs,j(t))^2 + (y - y_obs,j(t))^2 >= a_j^2,

with f from :func:`solvers.model.vehicle.dynamics`: nothing is written out again. The Hamiltonian is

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
shrinks with eps; the response reports the continuation history. From a given guess (the
collocation plan, a learned model) eps_final is tried at once first, the continuation run
only when that fails.

Multiple shooting: [0, T] is split into K equal segments; on each, the state-costate system is
integrated by a fixed-step RK4 (:mod:`solvers.indirect.shooting`: one CasADi Function, mapped over
the segments, the obstacle centres at the RK4 stage times as numeric inputs, so it is built -- and
compiled to C, :mod:`solvers.indirect.codegen` -- once per structure, whatever the laws). The
unknowns are lam(0) and z = [x; lam] at the other segment starts; the residuals are the continuity
conditions and x(T) - goal. Newton with CasADi's line search (:mod:`solvers.indirect.newton`; sparse
LU of the block-bidiagonal Jacobian) solves them. Costates are scaled by one number so that
both halves of z are of order one.

The solve, in named stages: :func:`_initial_guess`, :func:`_barrier_continuation` (or
:func:`_without_obstacles`), :func:`_back_off`, :func:`_result`.

Warm start: the collocation solution's states and its defect multipliers read as costates
(:meth:`solvers.direct.collocation.Transcription.defect_costates`). Without obstacles, if Newton
fails from there, the input bounds are relaxed and tightened back in steps (continuation).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.certify.assessment import assess
from solvers.certify.limits import fit_within
from solvers.certify.resimulation import CLEARANCE_RTOL
from solvers.direct.collocation import transcription
from solvers.direct.planner import PlanOptions
from solvers.direct.search.guesses import Guess, straight_line
from solvers.indirect.newton import newton
from solvers.indirect.options import (
    BARRIER_DELTA_PER_EPS,
    CONTINUATION_HALVINGS,
    CONTINUATION_STEPS,
    DIRECT_MAX_ITER,
    FORMULATION,
    NEWTON_ABSTOL,
    NEWTON_MAX_ITER,
    IndirectOptions,
    IndirectResult,
    InitialGuess,
)
from solvers.indirect.prepare import ITER_SECONDS
from solvers.indirect.shooting import (
    UNBOUNDED,
    Shooting,
    costate_field,
)
from solvers.indirect.system import control_rate
from solvers.interpolant import PiecewisePolynomial, hermite_pieces
from solvers.model.problem import Problem
from solvers.model.vehicle import N_INPUTS, N_STATES
from solvers.report import IndirectReport, SolverReport
from solvers.result import PlanResult, Progress, Trajectory

FloatArray = NDArray[np.float64]

_NO_BARRIER = np.array([0.0, 1.0])


def barrier_weight(eps: float, j_ref: float, horizon: float) -> FloatArray:
    """(w, delta) of a continuation stage: w = eps J_ref / T, relaxation delta = eps."""
    return np.array([eps * j_ref / horizon, max(eps * BARRIER_DELTA_PER_EPS, 1e-12)])


# ---------------------------------------------------------------------------- warm start
def costates_from_plan(plan: PlanResult) -> tuple[FloatArray, FloatArray]:
    """Costate estimates (times (n,), costates (6, n)) from a collocation plan's multipliers."""
    if plan.nlp is None or plan.structure is None:
        raise ValueError("the collocation plan carries no NLP multipliers")
    tr = transcription(plan.structure)
    return tr.defect_costates(plan.nlp.lam_g, plan.trajectory.states.breaks)


def interp_rows(t: FloatArray, tm: FloatArray, values: FloatArray) -> FloatArray:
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


@dataclass(frozen=True)
class _Start:
    """The initial guess: unknowns w, the barrier's reference objective, the costate scale."""

    w: FloatArray
    j_ref: float
    scale: float
    label: str
    given: bool


def _initial_guess(sh: Shooting, plan: PlanResult | None, guess: InitialGuess | None) -> _Start:
    """From a given guess, the collocation plan's states and multipliers, or cold (the
    straight line, zero costates, the barrier weight from the double integrator's energy)."""
    problem, T = sh.problem, sh.problem.horizon
    seg = sh.seg_t[:-1]
    if guess is not None:
        if guess.states.shape != (N_STATES, sh.K) or guess.costates.shape != (N_STATES, sh.K):
            raise ValueError(f"expected a guess of shape (6, {sh.K}) at the segment starts")
        x0, lam0, j_ref, label = guess.states, guess.costates, max(guess.j_ref, 1e-12), guess.label
    elif plan is not None:
        lam_t, lam_v = costates_from_plan(plan)
        lam0 = interp_rows(seg, lam_t, lam_v)
        x0 = plan.trajectory.states(seg)
        j_ref, label = max(plan.energy.objective, 1e-12), "collocation multipliers"
    else:
        x0 = Guess("straight").states(problem, seg)
        lam0 = np.zeros((N_STATES, seg.size))
        mass = float(np.mean(problem.vehicle.mass))
        dist = float(np.hypot(*(problem.goal_array[:2] - problem.start_array[:2])))
        j_ref = 12 * mass**2 * max(dist, 1.0) ** 2 / T**3
        label = "cold (straight line, zero costates)"
    given = plan is not None or guess is not None
    # costates are of the order of 2 m |tau| (tau = -(1/2) M^-1 lam_nu)
    typical = 2 * float(np.mean(problem.vehicle.mass)) * math.sqrt(j_ref / T)
    scale = float(max(1.0, np.max(np.abs(lam0)) if given else typical))
    return _Start(sh.pack(x0, lam0, scale), j_ref, scale, label, given)


# ---------------------------------------------------------------------------- solving
@dataclass
class _Attempt:
    w: FloatArray
    success: bool
    iterations: int


class GridShooting(Shooting):
    """:class:`solvers.indirect.shooting.Shooting` on the grid of the given options."""

    def __init__(self, problem: Problem, options: IndirectOptions) -> None:
        super().__init__(problem, options.segments, options.substeps)


def _newton(
    sh: Shooting,
    w0: FloatArray,
    b: FloatArray,
    scale: float,
    weight: FloatArray,
    budget: Budget,
    max_iter: int = NEWTON_MAX_ITER,
) -> _Attempt:
    """Newton from w0, up to max_iter iterations, under the budget."""
    key = (sh.K, sh.substeps)
    out = newton(
        lambda w: sh.residual(w, b, scale, weight),
        lambda w, r: sh.newton_step(w, r, b, scale, weight),
        w0,
        budget,
        max_iter=max_iter,
        abstol=NEWTON_ABSTOL,
        first_step_seconds=0.0,
    )
    if out.step_seconds > 0:
        ITER_SECONDS[key] = out.step_seconds
    return _Attempt(out.w, out.success, out.iterations)


class _Run:
    """One solve's state: the grid, the guess's scales, the clock, the stages' history."""

    def __init__(
        self, sh: Shooting, start: _Start, budget: Budget, progress: Progress | None
    ) -> None:
        self.sh, self.start, self.budget, self.progress = sh, start, budget, progress
        self.history: list[dict[str, Any]] = []
        self.iterations = 0

    def weight(self, eps: float) -> FloatArray:
        return barrier_weight(eps, self.start.j_ref, self.sh.problem.horizon)

    def stage(self, w0: FloatArray, eps: float, max_iter: int = NEWTON_MAX_ITER) -> _Attempt:
        """Newton at barrier weight eps from w0, recorded in the history."""
        sh, scale = self.sh, self.start.scale
        if self.budget.expired():
            self.budget.cut(f"indirect: continuation stage eps {eps:.3g}")
            return _Attempt(w0, False, 0)
        weight = self.weight(eps)
        attempt = _newton(sh, w0, sh.b, scale, weight, self.budget, max_iter)
        self.iterations += attempt.iterations
        entry: dict[str, Any] = {
            "eps": eps,
            "barrier_weight": float(weight[0]),
            "relaxation": float(weight[1]),
            "converged": attempt.success,
            "iterations": attempt.iterations,
            "residual_norm": sh.residual_norm(attempt.w, sh.b, scale, weight),
        }
        if attempt.success:
            energy, barrier = sh.costs(sh.starts(attempt.w, scale), sh.b, weight)
            entry.update({"objective": energy, "barrier_cost": barrier})
        self.history.append(entry)
        if self.progress is not None:
            self.progress(
                {
                    "phase": "indirect: Newton",
                    "stage": len(self.history),
                    "eps": eps,
                    "newton_iterations": self.iterations,
                }
            )
        return attempt


def _barrier_continuation(
    run: _Run, w: FloatArray, opts: IndirectOptions
) -> tuple[FloatArray, _Attempt, float]:
    """eps_start -> eps_final by eps_factor, the step halved (in log) when a stage fails;
    returns the last converged unknowns (w when none), the last attempt and its eps. From a
    given guess (``opts.direct``) eps_final is tried at once first: the collocation optimum
    is already next to the barrier problem's, which the continuation's stages only approach
    (case 1: 7-10 Newton iterations in place of 10-22, the same objective to 1e-9)."""
    if opts.direct and run.start.given and opts.eps_start > opts.eps_final:
        direct = run.stage(w, opts.eps_final, DIRECT_MAX_ITER)
        if direct.success:
            return direct.w, direct, opts.eps_final
    eps = opts.eps_start
    attempt = run.stage(w, eps)
    tries = 0
    while not attempt.success and tries < 2 and not run.budget.expired():
        eps *= 10
        tries += 1
        attempt = run.stage(w, eps)
    if not attempt.success:
        return w, attempt, eps
    w = attempt.w
    log_step = math.log(opts.eps_factor)
    min_step = abs(log_step) / 2**CONTINUATION_HALVINGS
    while eps > opts.eps_final * (1 + 1e-12) and abs(log_step) >= min_step:
        eps_next = max(opts.eps_final, eps * math.exp(log_step))
        trial = run.stage(w, eps_next)
        if trial.success:
            w, eps, attempt = trial.w, eps_next, trial
        else:
            log_step /= 2
    if eps > opts.eps_final * (1 + 1e-12):
        attempt = _Attempt(w, False, 0)
    return w, attempt, eps


def _without_obstacles(run: _Run, w: FloatArray, eps: float) -> tuple[FloatArray, _Attempt, str]:
    """One Newton solve; when it fails, the bound continuation. Returns the unknowns, the
    attempt and what to add to the warm start's label."""
    attempt = run.stage(w, eps)
    extra = ""
    if not attempt.success:
        extra = ", then bound continuation"
        attempt = _bound_continuation(run.sh, w, run.start.scale, run.budget)
        run.iterations += attempt.iterations
    return (attempt.w if attempt.success else w), attempt, extra


@dataclass
class _BackedOff:
    """What :func:`_back_off` leaves: the unknowns, the last attempt, the margins (m,), and
    the Hermite trajectory of w when one was built for it (None otherwise)."""

    w: FloatArray
    attempt: _Attempt
    margins: FloatArray
    trajectory: Trajectory | None = None


#: The plan's clearance margins start the indirect solve up to this share of the clearance
#: (a back-off's size: solvers.direct.search.refine.BACKOFF_ONLY is 1e-2, times 1.2).
MARGIN_FROM_PLAN = 0.0125


def _plan_margins(problem: Problem, plan: PlanResult | None) -> FloatArray:
    """The clearance margins (m, per obstacle) the collocation plan was solved with (zeros
    without a plan): the indirect solve starts from the same keep-outs, so both methods solve
    one problem and the back-off round is needed only where the relaxed barrier cuts in
    deeper than the collocation's constraint points did (case 1: 0.25 mm against the plan's
    0.8 mm margin, so no re-solve). Only margins up to MARGIN_FROM_PLAN of the clearance."""
    chosen = plan.report.chosen if plan is not None else None
    given = chosen.clearance_margins if chosen is not None else {}
    margins = np.array([float(given.get(ob.name, 0.0)) for ob in problem.obstacles])
    a = np.array([ob.clearance for ob in problem.obstacles])
    # a larger margin (the collocation's answer to an obstacle too fast for its mesh) is no
    # guide to the barrier's cut, and a barrier problem that much tighter may not converge
    small = np.isfinite(margins) & (margins > 0) & (margins <= MARGIN_FROM_PLAN * a)
    return np.where(small, margins, 0.0)


def _back_off(
    run: _Run, w: FloatArray, attempt: _Attempt, eps: float, rounds: int, margins: FloatArray
) -> _BackedOff:
    """The relaxed barrier lets the path graze a keep-out by a hair (and RK4 on the shooting
    grid resolves the contact only so far): back the clearance off by what is missing and
    re-solve, as the collocation does. ``margins`` (m,): those the solve started with."""
    sh, problem = run.sh, run.sh.problem
    margins = margins.copy()
    weight = run.weight(eps)
    for _ in range(rounds):
        if run.budget.expired():
            run.budget.cut("indirect: clearance back-off")
            break
        traj = hermite_trajectory(sh, sh.starts(w, run.start.scale), weight, 0.0)
        reports = [ob.certify(traj.states, math.inf) for ob in problem.obstacles]
        short = np.array([max(0.0, r.required - r.min_distance) for r in reports])
        if not np.all(np.isfinite(short)) or not np.any(short > CLEARANCE_RTOL * sh.a):
            return _BackedOff(w, attempt, margins, traj)
        margins += 1.5 * short + CLEARANCE_RTOL * sh.a
        sh.a2 = (sh.a + margins) ** 2
        trial = run.stage(w, eps)
        if not trial.success:
            return _BackedOff(w, trial, margins)
        w, attempt = trial.w, trial
    return _BackedOff(w, attempt, margins)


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
    sh = GridShooting(problem, opts)
    start = _initial_guess(sh, plan, guess)
    run = _Run(sh, start, budget, progress)
    label = start.label
    from_plan = guess is None and opts.backoffs > 0 and opts.plan_margins
    margins = _plan_margins(problem, plan) if from_plan else np.zeros(len(problem.obstacles))
    sh.a2 = (sh.a + margins) ** 2
    if problem.obstacles:
        w, attempt, eps = _barrier_continuation(run, start.w, opts)
    else:
        eps = opts.eps_final
        w, attempt, extra = _without_obstacles(run, start.w, eps)
        label += extra
    # From here w is the last converged solution, or the initial guess when none converged:
    # a failed solve reports finite numbers, never a diverged iterate.
    done = _BackedOff(w, attempt, margins)
    if problem.obstacles and attempt.success:
        done = _back_off(run, w, attempt, eps, opts.backoffs, margins)
    return _result(run, done, eps, label, opts, t_start)


def _result(
    run: _Run, done: _BackedOff, eps: float, label: str, opts: IndirectOptions, t_start: float
) -> IndirectResult:
    """Sample, integrate and package the solution of the stage at eps."""
    sh, scale, T = run.sh, run.start.scale, run.sh.problem.horizon
    w, success = done.w, done.attempt.success
    weight = run.weight(eps)
    starts = sh.starts(w, scale)
    objective, _ = sh.costs(starts, sh.b, weight)
    times = np.linspace(0.0, T, opts.samples)
    zs = sh.integrate(starts, sh.b, weight, times)
    _, control, _ = costate_field(sh.problem.vehicle, sh.m)
    tau = np.asarray(control.map(times.size)(zs, np.repeat(sh.b[:, None], times.size, axis=1)))
    residual = sh.residual_norm(w, sh.b, scale, weight)
    finite = bool(np.all(np.isfinite(zs)) and np.isfinite(objective) and np.isfinite(residual))
    return IndirectResult(
        converged=success and finite,
        residual_norm=residual,
        iterations=run.iterations,
        objective=objective,
        times=times,
        states=zs[:N_STATES],
        costates=zs[N_STATES:],
        controls=tau,
        warm_start=label,
        trajectory=(
            replace(done.trajectory, objective=objective)
            if done.trajectory is not None
            else hermite_trajectory(sh, starts, weight, objective)
        ),
        formulation=FORMULATION if sh.problem.obstacles else "none (no obstacles)",
        clearance_margins=done.margins,
        history=run.history,
        solve_time=time.perf_counter() - t_start,
        codegen=sh.functions.compiled,
    )


def hermite_trajectory(
    sh: Shooting, starts: FloatArray, weight: FloatArray, objective: float
) -> Trajectory:
    """The solution as piecewise cubic Hermite polynomials on the RK4 grid."""
    n = sh.K * sh.substeps
    grid = np.linspace(0.0, sh.problem.horizon, n + 1)
    z = sh.integrate(starts, sh.b, weight, grid)
    F, control, _ = costate_field(sh.problem.vehicle, sh.m, sh.water)
    m = grid.size
    bb = np.repeat(sh.b[:, None], m, axis=1)
    centres = sh.point_samples(grid)
    args = (
        z,
        grid[None, :],
        bb,
        np.repeat(weight[:, None], m, axis=1),
        np.repeat(sh.a2[:, None], m, axis=1),
        centres,
    )
    z_dot = np.asarray(F.map(m)(*args))
    tau = np.asarray(control.map(m)(z, bb))
    tau_dot = np.asarray(control_rate(sh.problem.vehicle).map(m)(z, z_dot, bb))
    h = np.diff(grid)
    # the samples are within the limits (clipped), a cubic between them may overshoot where
    # a control saturates: those pieces get smaller end slopes (solvers.certify.limits.fit_within)
    _, hi = sh.problem.input_bounds()
    controls = fit_within(PiecewisePolynomial(grid, hermite_pieces(tau, tau_dot, h)), hi)
    return Trajectory(
        PiecewisePolynomial(grid, hermite_pieces(z[:N_STATES], z_dot[:N_STATES], h)),
        controls,
        objective,
    )


def _bound_continuation(sh: Shooting, w0: FloatArray, scale: float, budget: Budget) -> _Attempt:
    """Solve without bounds, then tighten them geometrically to b, re-solving each time."""
    b = sh.b
    free = np.full(N_INPUTS, UNBOUNDED)
    attempt = _newton(sh, w0, free, scale, _NO_BARRIER, budget)
    total = attempt.iterations
    if not attempt.success or np.all(b >= UNBOUNDED):
        return _Attempt(attempt.w, attempt.success, total)
    # the peak of each control in the unconstrained solution
    grid = np.linspace(0.0, sh.problem.horizon, 4 * sh.K + 1)
    z = sh.integrate(sh.starts(attempt.w, scale), free, _NO_BARRIER, grid)
    _, control, _ = costate_field(sh.problem.vehicle, sh.m)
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
        attempt = _newton(sh, w, bs, scale, _NO_BARRIER, budget)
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
    opts = options or IndirectOptions()
    report = IndirectReport(
        backend="newton (line search as casadi's rootfinder, sparse LU)",
        bvp="multiple shooting, fixed-step RK4",
        segments=opts.segments,
        substeps=opts.substeps,
        newton_iterations=res.iterations,
        bvp_residual=res.residual_norm,
        warm_start=res.warm_start,
        obstacle_formulation=res.formulation,
        continuation=res.history,
        clearance_margins={
            ob.name: float(m)
            for ob, m in zip(problem.obstacles, res.clearance_margins, strict=True)
        },
        indirect_solve_time=res.solve_time,
        codegen=res.codegen,
    )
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
        SolverReport(indirect=report),
        [],
        t_start,
        budget=budget,
    )
    return plan, res


def _finite(traj: Trajectory) -> bool:
    return bool(
        np.all(np.isfinite(traj.states.coeffs)) and np.all(np.isfinite(traj.controls.coeffs))
    )
