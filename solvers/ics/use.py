"""Using a learned costate model: predict, integrate once; or polish into an exact plan."""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.certify.assessment import assess
from solvers.certify.limits import fit_within
from solvers.direct.planner import PlanOptions
from solvers.ics.model import IcsModel
from solvers.ics.scenario import GoalRegion, circles_of, scenario_hash
from solvers.indirect.method import (
    GridShooting,
    IndirectOptions,
    IndirectResult,
    InitialGuess,
    barrier_weight,
    indirect_plan,
)
from solvers.indirect.system import control_rate, costate_system, rk4_stepper
from solvers.interpolant import PiecewisePolynomial, hermite_pieces
from solvers.model.problem import Problem
from solvers.model.vehicle import N_STATES, VehicleParams
from solvers.report import ForwardReport, IcsReport, SolverReport
from solvers.result import PlanResult, Trajectory

FloatArray = NDArray[np.float64]
N_Z = 2 * N_STATES
Laws = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Discretisation:
    """The shooting grid and barrier a model was trained on (its integration repeats them)."""

    segments: int
    substeps: int
    knots: int
    eps_final: float
    j_ref: float

    def options(self, samples: int = 201, **changes: Any) -> IndirectOptions:
        base: dict[str, Any] = {
            "segments": self.segments,
            "substeps": self.substeps,
            "eps_final": self.eps_final,
            "eps_start": self.eps_final,
            "samples": samples,
        }
        base.update(changes)
        return IndirectOptions(**base)

    def as_dict(self) -> dict[str, Any]:
        return {
            "segments": self.segments,
            "substeps": self.substeps,
            "knots": self.knots,
            "eps_final": self.eps_final,
            "j_ref": self.j_ref,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Discretisation:
        return cls(
            int(d["segments"]),
            int(d["substeps"]),
            int(d["knots"]),
            float(d["eps_final"]),
            float(d["j_ref"]),
        )


def n_outputs(knots: int) -> int:
    """lambda(0) and z at the interior knots."""
    return N_STATES + N_Z * (knots - 1)


def pack_outputs(z_knots: FloatArray) -> FloatArray:
    """Knot values z (12, M) -> the model's output vector [lambda(0); z_1; ...; z_M-1]."""
    return np.concatenate([z_knots[N_STATES:, 0], z_knots[:, 1:].T.ravel()])


def unpack_outputs(start: FloatArray, y: FloatArray, knots: int) -> FloatArray:
    """The model's output vector -> z at the knots, shape (12, M)."""
    first = np.concatenate([start, y[:N_STATES]])
    rest = y[N_STATES:].reshape(knots - 1, N_Z).T
    return np.hstack([first[:, None], rest])


@lru_cache(maxsize=16)
def knot_integrator(
    vehicle: VehicleParams, laws: Laws, segments: int, substeps: int, knots: int
) -> ca.Function:
    """Every knot interval integrated from its start in one call.

    Returns
    -------
    Function ``(z0[12 x M], t0[1 x K], dt[1 x K], b[3 x K], w[2 x K], a2[m x K]) ->
    (z_end[12 x K], energy[1 x K], barrier[1 x K])``: z at the end of every shooting segment,
    each knot interval (K / M segments) accumulated from its own start.
    """
    per = segments // knots
    step = rk4_stepper(vehicle, laws, substeps)
    return step.mapaccum("ics_interval", per).map(knots)


@dataclass
class IcsForward:
    """One ICS answer: the predicted knots integrated once.

    Attributes
    ----------
    starts : z at the K segment starts, shape (12, K) (the multiple-shooting guess).
    final_state : x(T), shape (6,).
    terminal_error : |position of x(T) - goal| (m).
    knot_gap : largest position jump (m) where an interval's end meets the next predicted knot.
    objective : integral tau' tau dt along the integration.
    predict_time, integrate_time : seconds.
    """

    starts: FloatArray
    final_state: FloatArray
    terminal_error: float
    knot_gap: float
    objective: float
    predict_time: float
    integrate_time: float


def model_inputs(model: IcsModel, goal: tuple[float, ...] | FloatArray) -> FloatArray:
    g = np.asarray(goal, dtype=float)
    return g[: model.n_inputs]


def ics_forward(model: IcsModel, problem: Problem) -> IcsForward:
    """Predict the knots for the problem's goal and integrate every interval once."""
    disc = Discretisation.from_dict(model.meta["discretisation"])
    K, M, T = disc.segments, disc.knots, problem.horizon
    t0 = time.perf_counter()
    y = model.predict(model_inputs(model, problem.goal_array))
    z_knots = unpack_outputs(problem.start_array, y, M)
    t1 = time.perf_counter()
    laws = tuple((ob.x.source, ob.y.source) for ob in circles_of(problem))
    fn = knot_integrator(problem.vehicle, laws, K, disc.substeps, M)
    b, w, a2 = _fixed_inputs(problem, disc)
    ends, energy, _ = fn(
        z_knots,
        np.arange(K)[None, :] * (T / K),
        np.full((1, K), T / K),
        np.repeat(b[:, None], K, axis=1),
        np.repeat(w[:, None], K, axis=1),
        np.repeat(a2[:, None], K, axis=1),
    )
    ends = np.asarray(ends)
    t2 = time.perf_counter()
    per = K // M
    starts = np.hstack([z_knots[:, :1], ends[:, :-1]])
    starts[:, ::per] = z_knots
    gaps = [float(np.hypot(*(ends[:2, i * per - 1] - z_knots[:2, i]))) for i in range(1, M)]
    final = ends[:N_STATES, -1]
    error = float(np.hypot(*(final[:2] - problem.goal_array[:2])))
    return IcsForward(
        starts=starts,
        final_state=final,
        terminal_error=error if np.isfinite(error) else float("inf"),
        knot_gap=max(gaps, default=0.0),
        objective=float(np.sum(np.asarray(energy))),
        predict_time=t1 - t0,
        integrate_time=t2 - t1,
    )


@lru_cache(maxsize=16)
def substep_integrator(
    vehicle: VehicleParams, laws: Laws, segments: int, substeps: int
) -> ca.Function:
    """Every RK4 step of every shooting segment, each segment from its own start, in one call.

    Returns
    -------
    Function ``(z0[12 x K], t0[1 x K S], dt[1 x K S], b[3 x K S], w[2 x K S], a2[m x K S]) ->
    (z[12 x K S], energy[1 x K S], barrier[1 x K S])``: z after each of the S = ``substeps``
    steps of segment k in columns k S ... k S + S - 1 (the steps ics_forward takes).
    """
    return rk4_stepper(vehicle, laws, 1).mapaccum("ics_substeps", substeps).map(segments)


def substep_trajectory(
    problem: Problem, disc: Discretisation, fwd: IcsForward, weight: FloatArray
) -> Trajectory:
    """The integrated prediction as piecewise cubic Hermite polynomials on the RK4 grid
    (K segments x S steps): z at every step of the one integration (a segment's first point
    its predicted start, so the knots' gaps stay visible), the state and control slopes from
    the vector field, the control pieces kept within the limits
    (solvers.certify.limits.fit_within)."""
    K, S, T = disc.segments, disc.substeps, problem.horizon
    laws = tuple((ob.x.source, ob.y.source) for ob in circles_of(problem))
    b, _, a2 = _fixed_inputs(problem, disc)
    n = K * S
    h = T / n
    fn = substep_integrator(problem.vehicle, laws, K, S)
    steps, _, _ = fn(
        fwd.starts,
        (np.arange(n) * h)[None, :],
        np.full((1, n), h),
        np.repeat(b[:, None], n, axis=1),
        np.repeat(weight[:, None], n, axis=1),
        np.repeat(a2[:, None], n, axis=1),
    )
    steps = np.asarray(steps)
    z = np.hstack([fwd.starts[:, :1], steps])
    z[:, S:n:S] = fwd.starts[:, 1:]  # each segment from its own start
    grid = np.linspace(0.0, T, n + 1)
    F, control, _ = costate_system(problem.vehicle, laws)
    m = grid.size
    bb = np.repeat(b[:, None], m, axis=1)
    z_dot = np.asarray(
        F.map(m)(
            z,
            grid[None, :],
            bb,
            np.repeat(weight[:, None], m, axis=1),
            np.repeat(a2[:, None], m, axis=1),
        )
    )
    tau = np.asarray(control.map(m)(z, bb))
    tau_dot = np.asarray(control_rate(problem.vehicle).map(m)(z, z_dot, bb))
    dt = np.diff(grid)
    _, hi = problem.input_bounds()
    controls = fit_within(PiecewisePolynomial(grid, hermite_pieces(tau, tau_dot, dt)), hi)
    states = PiecewisePolynomial(grid, hermite_pieces(z[:N_STATES], z_dot[:N_STATES], dt))
    return Trajectory(states, controls, fwd.objective)


def _fixed_inputs(problem: Problem, disc: Discretisation) -> tuple[FloatArray, ...]:
    sh = GridShooting(problem, disc.options())
    return sh.b, barrier_weight(disc.eps_final, disc.j_ref, problem.horizon), sh.a2


def applicability(model: IcsModel, problem: Problem) -> str | None:
    """Why the model cannot answer this problem (None when it can)."""
    if model.meta.get("scenario_hash") != scenario_hash(problem):
        return (
            "the scenario (start, horizon, obstacles, limits or vehicle) differs from the one "
            "the model was trained on"
        )
    region = GoalRegion(**{k: tuple(v) for k, v in model.meta["goal_region"].items()})
    g = problem.goal_array
    if not region.contains(g):
        return (
            f"the goal ({g[0]:g}, {g[1]:g}) is outside the model's domain "
            f"x in [{region.x[0]:g}, {region.x[1]:g}], y in [{region.y[0]:g}, {region.y[1]:g}]"
        )
    if np.any(np.abs(g[2:]) > 1e-12):
        return "the model was trained for goals at rest with heading 0"
    return None


def forward_trajectory_plan(
    model: IcsModel,
    problem: Problem,
    plan_options: PlanOptions,
    fwd: IcsForward,
) -> PlanResult:
    """The integrated prediction as a plan (status approximate), with the usual checks."""
    t_start = time.perf_counter()
    disc = Discretisation.from_dict(model.meta["discretisation"])
    weight = barrier_weight(disc.eps_final, disc.j_ref, problem.horizon)
    traj = substep_trajectory(problem, disc, fwd, weight)
    report = SolverReport(
        forward=ForwardReport("ics (learned knot costates, one fixed-step RK4 pass)"),
        ics=ics_report(model, fwd),
        terminal_error=fwd.terminal_error,
    )
    message = (
        f"approximate: integrated once from the learned costates, it ends "
        f"{fwd.terminal_error:.3g} m from the goal (not verified as optimal)"
    )
    return assess(
        problem,
        plan_options,
        "approximate",
        message,
        traj,
        traj.states.breaks,
        report,
        [],
        t_start,
    )


def ics_report(model: IcsModel, fwd: IcsForward) -> IcsReport:
    """The model's report of its prediction ``fwd``."""
    return IcsReport(
        model=model.meta.get("id"),
        prediction_time=fwd.predict_time,
        integration_time=fwd.integrate_time,
        terminal_error=fwd.terminal_error,
        knot_gap=fwd.knot_gap,
        knots=int(model.meta["discretisation"]["knots"]),
    )


def polish(
    model: IcsModel,
    problem: Problem,
    plan_options: PlanOptions,
    fwd: IcsForward,
    max_wall_time: float = 30.0,
    budget: Budget | None = None,
) -> tuple[PlanResult, IndirectResult]:
    """Newton from the integrated prediction (the multiple-shooting guess), then verified;
    within ``budget`` (default: ``max_wall_time`` from now)."""
    disc = Discretisation.from_dict(model.meta["discretisation"])
    guess = InitialGuess(fwd.starts[:N_STATES], fwd.starts[N_STATES:], disc.j_ref, "ics prediction")
    opts = disc.options(plan_options.samples, max_wall_time=max_wall_time)
    return indirect_plan(problem, None, plan_options, opts, guess=guess, budget=budget)


def ics_plan(
    model: IcsModel,
    problem: Problem,
    plan_options: PlanOptions,
    polished: bool = False,
    budget: Budget | None = None,
) -> tuple[PlanResult | None, IcsForward | None, str | None]:
    """The ICS plan of a problem, or (None, ..., reason) when the model cannot answer it.

    Returns (plan, forward, reason): without ``polished`` the plan is the integrated
    prediction (approximate); with it the Newton solution from there (optimal when it
    converges and passes verification). The caller falls back to the regular methods when
    the plan is None or, polished, not optimal.
    """
    reason = applicability(model, problem)
    if reason is not None:
        return None, None, reason
    fwd = ics_forward(model, problem)
    if not np.all(np.isfinite(fwd.starts)) or not np.isfinite(fwd.terminal_error):
        return None, fwd, "the integrated prediction is not finite"
    if not polished:
        return forward_trajectory_plan(model, problem, plan_options, fwd), fwd, None
    plan, res = polish(model, problem, plan_options, fwd, plan_options.max_wall_time, budget)
    plan.report.ics = ics_report(model, fwd)
    plan.report.terminal_error = float(np.hypot(*(res.states[:2, -1] - problem.goal_array[:2])))
    return plan, fwd, None
