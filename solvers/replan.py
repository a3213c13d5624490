"""Receding steps of a live replanning session: a shrinking horizon from a measured state.

A session plans once from its request (``t = 0``); every update then brings the vehicle's
measured state at a mission time ``t`` and what is known now (obstacles, goal). A step plans
the *window* problem (:func:`window_problem`): from the measured state at ``t`` to the goal at
the original arrival time T, on the local time ``tau = t' - t`` in [0, T - t] (the obstacles'
laws and tracks shifted by ``t``, a steady current as it is). The step is warm
(:func:`warm_step`): the previous plan, shifted to ``t`` and moved onto the measured state,
is the primal start; its multipliers, interpolated in time onto the new mesh
(:meth:`solvers.direct.collocation.Transcription.lift_multipliers`), the dual start; one IPOPT
run, then the same verification as any plan (clearance in continuous time, re-simulation,
limits): only a verified step is ``optimal``.

When no new plan is proven in time, the previous plan's remainder may be kept
(:func:`kept_verdict`): its pieces from ``t`` on (:func:`restrict`), proven clear of the
*updated* obstacles, each keep-out grown by the distance between the measured position and the
plan's position at ``t`` (a vehicle that stays within that offset of the plan is clear), its
controls proven within the limits, and ending at the current goal. Nothing here imports the
service.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.certify.assessment import assess
from solvers.certify.bounds import BoxMargins
from solvers.certify.clearance import CLEARANCE_RTOL
from solvers.certify.energy import Energy, energy
from solvers.certify.limits import check_limits, limit_problems
from solvers.certify.resimulation import ClearanceReport
from solvers.direct.backend import IpoptSettings, NlpOutcome, ipopt_solver
from solvers.direct.collocation import Scheme, StructureKey, transcription
from solvers.direct.search.options import PlanOptions
from solvers.direct.search.refine import verify_and_refine
from solvers.direct.search.solve import Candidate, TimeFunction, solve_on_mesh
from solvers.direct.search.stages import margins_by_name, swept_names
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import Problem
from solvers.obstacles import Obstacle
from solvers.report import ChosenReport, SolverReport, StepReport
from solvers.result import PlanResult, Trajectory

FloatArray = NDArray[np.float64]

#: The remainder of a plan shorter than this (s) is not kept (the arrival time is reached).
MIN_REMAINDER = 1e-6
#: The share of a step's budget its IPOPT run may take (the rest: the verification).
IPOPT_SHARE = 0.7
#: Relative and absolute tolerance on the remainder's end against the goal (as ``assess``).
GOAL_TOLERANCE = 1e-6


class ReplanError(ValueError):
    """An update that cannot be planned as a window (t outside the mission, a current that
    changes in time); ``loc`` names the field."""

    def __init__(self, loc: tuple[str | int, ...], message: str) -> None:
        super().__init__(message)
        self.loc = loc
        self.message = message

    def __reduce__(self) -> tuple[type[ReplanError], tuple[tuple[str | int, ...], str]]:
        return (type(self), (self.loc, self.message))


@dataclass(frozen=True)
class WarmPlan:
    """A session's last proven plan, in its own local time.

    Attributes
    ----------
    t0 : the mission time (s) of the plan's first instant (its local time 0).
    breaks : shape (N + 1,), its mesh in local time, from 0 to T - t0 (s).
    outcome : the IPOPT solution it was read from (w, lam_x, lam_g).
    key : its NLP structure.
    margins : shape (m,), the clearance margins (m) it was solved with, per obstacle.
    swept : per obstacle, whether swept keep-outs constrained it.
    trajectory : its states (6 rows) and controls (3 rows) interpolants on ``breaks``.
    proofs : per obstacle, its certificate over the whole plan (:class:`StoredProof`): what
        :func:`kept_verdict` re-uses for a remainder when the obstacle did not change.
    """

    t0: float
    breaks: FloatArray
    outcome: NlpOutcome
    key: StructureKey
    margins: FloatArray
    swept: tuple[bool, ...]
    trajectory: Trajectory = field(repr=False)
    proofs: tuple[StoredProof, ...] = ()

    @property
    def end(self) -> float:
        """The mission time (s) the plan arrives (T)."""
        return self.t0 + float(self.breaks[-1])


@dataclass(frozen=True)
class StoredProof:
    """One obstacle's certificate of a whole plan, kept for its remainders.

    Attributes
    ----------
    identity : the obstacle's data on *mission* time (:meth:`Obstacle.identity` of the
        mission's obstacle, not of a window's shifted copy): the proof holds for the same data.
    margin : a rigorous lower bound (m) of distance - required distance over the plan
        (lower_bound - required of its :class:`ClearanceReport`, rounded down).
    clearance : the obstacle's base clearance a (m), the scale of the proof's tolerance.
    boxes : the proof's final boxes in the plan's local time with their margins
        (:attr:`ClearanceReport.boxes`), so that a remainder from ``since`` is bounded by the
        boxes it meets only; None: ``margin`` bounds every remainder.
    """

    identity: Hashable
    margin: float
    clearance: float
    boxes: BoxMargins | None = field(default=None, compare=False, repr=False)

    def bound(self, since: float) -> float:
        """A rigorous lower bound (m) of distance - required distance on the plan from its
        local time ``since`` (s) on."""
        if self.boxes is None or not math.isfinite(self.margin):
            return self.margin
        _, hi, margin = self.boxes
        meets = hi > since
        return float(np.min(margin[meets])) if np.any(meets) else self.margin

    def covers(self, offset: float, since: float = 0.0) -> bool:
        """Whether the proof holds with the keep-out grown by ``offset`` (m) on the plan from
        ``since`` (s, its local time) on: the certificate's own rule, margin >= -CLEARANCE_RTOL
        (a + offset), applied to the margin less the offset."""
        return self.bound(since) - offset >= -CLEARANCE_RTOL * (self.clearance + offset)


def stored_proofs(
    reports: list[ClearanceReport], problem: Problem, identities: Sequence[Hashable]
) -> tuple[StoredProof, ...]:
    """The proofs of a verified plan's reports (one per obstacle of ``problem``, in order),
    under the mission identities of its obstacles; () when they do not line up."""
    if len(reports) != len(problem.obstacles) or len(identities) != len(reports):
        return ()
    out = []
    for r, ob, ident in zip(reports, problem.obstacles, identities, strict=True):
        margin = float(r.lower_bound) - float(r.required)
        if not (r.satisfied and r.lower_bound > 0 and math.isfinite(margin)):
            margin = -math.inf
        # the subtraction rounded: step down by a few units in the last place of its terms
        margin -= 4 * math.ulp(max(abs(float(r.lower_bound)), abs(float(r.required)), 1.0))
        boxes = r.boxes if r.satisfied else None
        out.append(StoredProof(ident, margin, float(ob.clearance), boxes))
    return tuple(out)


def warm_of(
    result: PlanResult,
    problem: Problem,
    t0: float,
    identities: Sequence[Hashable] | None = None,
) -> WarmPlan | None:
    """The warm plan of an ``optimal`` collocation result of ``problem`` (planned from mission
    time ``t0``), None for any other result. ``identities``: the mission identities of its
    obstacles (default: their own, right for a plan of the mission itself), under which its
    certificate is stored."""
    start = iterate_of(result, problem, t0)
    if result.status != "optimal" or start is None:
        return None
    ids = identities if identities is not None else [ob.identity() for ob in problem.obstacles]
    return replace(start, proofs=stored_proofs(result.clearance, problem, ids))


def iterate_of(result: PlanResult, problem: Problem, t0: float) -> WarmPlan | None:
    """A result's NLP iterate as the start of another run only (any status, nothing stored
    of its certificate: it is not a plan to keep); None without an NLP solution."""
    if result.nlp is None or result.structure is None:
        return None
    given = result.solver.get("clearance_margins", {})
    margins = np.array([float(given.get(ob.name, 0.0)) for ob in problem.obstacles], float)
    names = result.solver.get("swept_keep_outs", [])
    swept = tuple(ob.name in names for ob in problem.obstacles)
    breaks = np.asarray(result.trajectory.states.breaks, dtype=float)
    return WarmPlan(t0, breaks, result.nlp, result.structure, margins, swept, result.trajectory)


# ---------------------------------------------------------------------------- the window
def window_problem(problem: Problem, t: float, state: tuple[float, ...]) -> Problem:
    """The problem of a step at mission time ``t`` (s): from ``state`` (6,) to the goal at
    T, on the local time [0, T - t], every obstacle its own window (:meth:`Obstacle.window`:
    the same kind, clearance and widening, its time shifted by t). ``problem`` is the
    mission's (local time = mission time, with the update's obstacles and goal).
    ReplanError when t is not in [0, T) or a formula current changes in time (a steady field
    is the same at every t; a forecast's grid is shifted by t, :meth:`WaterCurrent.window`)."""
    T = problem.horizon
    if not (math.isfinite(t) and 0.0 <= t < T - MIN_REMAINDER):
        raise ReplanError(("t",), f"expected a time in [0, {T:g}) s (the arrival time), got {t}")
    water = problem.water
    shifted = water.window(t) if water is not None else None
    if water is not None and shifted is None:
        raise ReplanError(
            ("request", "current"),
            "replanning needs a current that does not change in time, or a forecast's (a "
            "formula's window would start at another t)",
        )
    return replace(
        problem,
        current=shifted,
        start=tuple(float(v) for v in state),
        horizon=T - t,
        obstacles=tuple(ob.window(t) for ob in problem.obstacles),
        course_keeping=None
        if problem.course_keeping is None
        else problem.course_keeping.shifted(t),
    )


def check_boundaries(window: Problem) -> None:
    """The checks of :func:`solvers.model.problem.check_problem` that a window adds to its
    mission's, for obstacles already proven on the mission's horizon (a window's laws are
    the same functions on [t, T]): each obstacle's own check of the measured start at its
    time 0 and of the goal at its end (:meth:`Obstacle.check_ends`). ProblemError at
    ``start`` or ``goal``."""
    ends = (("start", window.start, 0.0), ("goal", window.goal, window.horizon))
    for ob in window.obstacles:
        ob.check_ends(ends)


# ---------------------------------------------------------------------------- the warm step
def warm_step(
    window: Problem,
    warm: WarmPlan,
    t: float,
    options: PlanOptions,
    budget: Budget,
    ipopt_options: tuple[tuple[str, str | int | float], ...] = (),
    duals: bool = True,
) -> PlanResult | None:
    """Plan ``window`` (the step at mission time ``t``) warm from ``warm`` on a uniform mesh
    of ``options.nodes`` intervals: one IPOPT run within ``budget``, then the verification of
    any plan (and at most ``options.max_refinements`` back-offs or refinements). None when
    the run could not start in time (the cut is in ``budget``). ``duals`` false: IPOPT
    starts its own multipliers (a benchmark's lever)."""
    t_start = time.perf_counter()
    dt = t - warm.t0
    scheme: Scheme = options.scheme
    breaks = np.linspace(0.0, window.horizon, options.nodes + 1)
    key = StructureKey.of(window, options.nodes, scheme)
    states_fn, controls_fn, start = _warm_start(window, warm, key, breaks, dt, duals)
    # the solver this run uses, built (or found) here whatever the budget: a step never
    # refuses to build (a worker new to the session pays for it once, that step ends past
    # its deadline and the session answers without it; the next steps find it)
    ipopt_solver(key, IpoptSettings(warm_start=start is not None, ipopt_options=ipopt_options))
    m = len(window.obstacles)
    same = warm.margins.size == m  # the obstacles' number changed: no margins carried over
    margins = warm.margins if same else np.zeros(m)
    swept = warm.swept if same else ()
    # the IPOPT run stops in time for the verification to end within the budget
    solve_seconds = IPOPT_SHARE * budget.remaining()
    if solve_seconds <= 0.0:
        budget.cut("replanning step", why="the time was up")
        return None
    solve_budget = Budget(solve_seconds)
    solved = solve_on_mesh(
        window, scheme, breaks, states_fn, controls_fn, margins, solve_budget,
        "replanning step", start, swept=swept, ipopt_options=ipopt_options,
    )  # fmt: skip
    budget.cuts.extend(solve_budget.cuts)
    if solved is None:
        return None
    key, outcome, traj = solved
    step = StepReport(
        scheme, "previous plan" + (", with its multipliers" if start is not None else "")
    )
    chosen = ChosenReport(
        0, [], margins_by_name(window, margins), "previous plan", swept_names(window, swept)
    )
    report = SolverReport(step=step, chosen=chosen)
    if not outcome.converged:
        message = f"the warm IPOPT run ended {outcome.return_status}"
        status = "time_limit" if budget.expired() else "not_converged"
        return assess(
            window, options, status, message, traj, breaks, report, [], t_start, outcome,
            None, key, budget,
        )  # fmt: skip
    candidate = Candidate("previous plan", outcome, key, breaks, traj, margins, swept)
    checked = verify_and_refine(window, options, candidate, budget)
    final = checked.candidate
    report.chosen = ChosenReport(
        checked.refinements,
        checked.history,
        margins_by_name(window, final.margins),
        "previous plan",
        swept_names(window, final.swept),
    )
    failed = "time_limit" if budget.ran_out else "not_converged"
    status = "optimal" if checked.verified else failed
    message = ""
    if not checked.verified:
        problems = [f for f in (r.failure() for r in checked.reports) if f is not None]
        if checked.resim.max_position_gap > options.dynamics_tolerance:
            problems.append(f"re-simulation drift {checked.resim.max_position_gap:.3g} m")
        message = "the step's plan is not verified: " + ("; ".join(problems) or "limits")
        step.next_margins = next_margins(final.margins, checked.reports).tolist()
    return assess(
        window, options, status, message, final.trajectory, final.breaks, report,
        list(checked.warnings), t_start, final.outcome, (checked.reports, checked.resim),
        final.key, budget, verify_time=checked.verify_time,
    )  # fmt: skip


def next_margins(margins: FloatArray, reports: list[ClearanceReport]) -> FloatArray:
    """The clearance margins (m, per obstacle) for the next step after a step whose proof
    failed: each short obstacle's margin grown by 1.2 times its shortfall, as the back-off of
    :func:`solvers.direct.search.refine.plan_refinement` (a hint for the next NLP: a plan is
    still proven before it is ``optimal``)."""
    out = np.array(margins, dtype=float, copy=True)
    for i, r in enumerate(reports):
        if not r.satisfied and math.isfinite(r.min_distance) and i < out.size:
            out[i] += 1.2 * max(r.required - r.min_distance, 1e-7 * r.required)
    return out


def _warm_start(
    window: Problem, warm: WarmPlan, key: StructureKey, breaks: FloatArray, dt: float, duals: bool
) -> tuple[TimeFunction, TimeFunction, NlpOutcome | None]:
    """The start of a step: the previous plan's states and controls at tau + dt (times
    (n,) -> (6, n) and (3, n)), the states moved onto the measured start (the difference
    fading out linearly over the window); and the primal-dual point of those with its
    multipliers interpolated onto the new mesh, or, where they cannot be interpolated (rows
    that are not one per point, such as a zone's) but the structure is the previous plan's,
    its multipliers as they are (the k-th point's for the k-th point of a mesh of as many
    intervals). None when ``duals`` is off or the structure changed."""
    states, controls = warm.trajectory.states, warm.trajectory.controls
    end = float(warm.breaks[-1])
    d0 = window.start_array - np.asarray(states(np.array([min(dt, end)])))[:, 0]

    def shifted_states(tau: FloatArray) -> FloatArray:
        s = np.clip(tau / window.horizon, 0.0, 1.0)[None, :]
        return np.asarray(states(np.minimum(tau + dt, end))) + d0[:, None] * (1 - s)

    def shifted_controls(tau: FloatArray) -> FloatArray:
        return np.asarray(controls(np.minimum(tau + dt, end)))

    if not (duals and warm.key.obstacles == key.obstacles and warm.key.limited == key.limited):
        return shifted_states, shifted_controls, None
    tr = transcription(key)
    lifted = tr.lift_multipliers(
        transcription(warm.key), warm.breaks, breaks + dt, warm.outcome.lam_x, warm.outcome.lam_g
    )
    if lifted is None and warm.key == key:
        lifted = (warm.outcome.lam_x, warm.outcome.lam_g)
    if lifted is None:
        return shifted_states, shifted_controls, None
    w0 = tr.initial_guess(breaks, shifted_states, shifted_controls, window)
    point = replace(warm.outcome, w=w0, lam_x=lifted[0], lam_g=lifted[1])
    return shifted_states, shifted_controls, point


# ---------------------------------------------------------------------------- keeping a plan
def restrict(poly: PiecewisePolynomial, a: float) -> PiecewisePolynomial:
    """``poly`` on [a, tf] as a piecewise polynomial of the local time tau = t - a on
    [0, tf - a]: the piece holding ``a`` re-expanded from there (its coefficients in
    s' = (t - a) / (t_k+1 - a)), the later pieces as they are. ``a`` in [t0, tf)."""
    b = poly.breaks
    k = int(np.clip(np.searchsorted(b, a, side="right") - 1, 0, b.size - 2))
    if b[k + 1] - a <= 1e-12 * max(1.0, abs(a)) and k + 1 < b.size - 1:
        k += 1  # a is at the end of its piece: start with the next one
    h = b[k + 1] - b[k]
    s0 = (a - b[k]) / h
    c = 1.0 - s0
    first = poly.coeffs[k]  # (dim, deg + 1), in s = s0 + c s'
    deg = first.shape[1] - 1
    out = np.zeros_like(first)
    basis = np.zeros(deg + 1)
    basis[0] = 1.0  # (s0 + c s')**j in powers of s', j = 0
    for j in range(deg + 1):
        out += first[:, j : j + 1] * basis[None, :]
        basis = np.concatenate([[0.0], basis[:-1]]) * c + basis * s0  # times (s0 + c s')
    breaks = np.concatenate([[0.0], b[k + 1 :] - a])
    coeffs = np.concatenate([out[None], poly.coeffs[k + 1 :]], axis=0)
    return PiecewisePolynomial(breaks, coeffs)


@dataclass
class Kept:
    """The verdict on keeping the previous plan's remainder at a step.

    Attributes
    ----------
    proven : whether the remainder is proven clear of the updated keep-outs (grown by
        ``offset``), within the limits and ending at the goal.
    reason : why not (empty when proven).
    offset : the measured position's distance (m) from the plan's position at t.
    states, controls : the remainder in the window's local time (None when there is none).
    clearance : one report per obstacle (``required`` = its clearance + ``offset``).
    energy : the remainder's energy figures (None without a remainder).
    """

    proven: bool
    reason: str
    offset: float = math.nan
    states: PiecewisePolynomial | None = None
    controls: PiecewisePolynomial | None = None
    clearance: list[ClearanceReport] = field(default_factory=list)
    energy: Energy | None = None
    reused: int = 0


def _stored_for(
    warm: WarmPlan, identities: Sequence[Hashable] | None, n: int
) -> list[StoredProof | None]:
    """The plan's stored proof of each of the window's n obstacles (None where there is
    none or the obstacle's mission data changed)."""
    if identities is None or len(identities) != n or len(warm.proofs) != n:
        return [None] * n
    return [p if p.identity == i else None for p, i in zip(warm.proofs, identities, strict=True)]


def _report_of(ob: Obstacle, proof: StoredProof, offset: float, since: float) -> ClearanceReport:
    """The report of a remainder (from the plan's local time ``since``) proven by a stored
    proof: its keep-out grown by ``offset``, the distance bounded below by the grown
    requirement plus the stored margin of the remainder's boxes less the offset (the figures
    are the bound's: the remainder was not searched again)."""
    required = ob.clearance + offset
    bound = required + proof.bound(since) - offset
    return ClearanceReport(ob.name, required, bound, math.nan, bound, True, 0, True)


def kept_verdict(
    warm: WarmPlan | None,
    window: Problem,
    t: float,
    time_limit: float,
    identities: Sequence[Hashable] | None = None,
) -> Kept:
    """Whether the remainder of ``warm`` from mission time ``t`` may be kept for ``window``
    (see the module). An obstacle whose mission data did not change (``identities``, the
    mission identities of the window's obstacles, match the plan's stored proofs) and whose
    stored margin covers the offset is proven by that proof, without a new branch and bound
    (the remainder is part of the plan it bounds); the others are proven again, within
    ``time_limit`` s in all (a proof cut short does not prove)."""
    if warm is None:
        return Kept(False, "there is no previous plan to keep")
    local = t - warm.t0
    end = float(warm.breaks[-1])
    if not (0.0 <= local < end - MIN_REMAINDER):
        return Kept(False, f"the previous plan does not cover t = {t:g} s")
    states = restrict(warm.trajectory.states, local)
    controls = restrict(warm.trajectory.controls, local)
    x0 = states(np.array([0.0]))[:, 0]
    offset = float(math.hypot(window.start[0] - x0[0], window.start[1] - x0[1]))
    kept = Kept(False, "", offset, states, controls)
    goal_gap = float(np.max(np.abs(states(np.array([end - local]))[:, 0] - window.goal_array)))
    if goal_gap > GOAL_TOLERANCE * max(1.0, float(np.max(np.abs(window.goal_array)))):
        kept.reason = f"the previous plan ends {goal_gap:.3g} away from the goal (it changed)"
        return kept
    deadline = time.perf_counter() + time_limit
    stored = _stored_for(warm, identities, len(window.obstacles))
    for ob, proof in zip(window.obstacles, stored, strict=True):
        if proof is not None and proof.covers(offset, local):
            kept.clearance.append(_report_of(ob, proof, offset, local))
            kept.reused += 1
            continue
        grown = ob.widened(offset)
        left = max(0.0, deadline - time.perf_counter())
        kept.clearance.append(grown.certify(states, left))
    failures = [f for f in (r.failure() for r in kept.clearance) if f is not None]
    _, limits = window.input_bounds()
    failures.extend(limit_problems(check_limits(controls, limits)))
    kept.energy = energy(states, controls, window.water)
    if failures:
        kept.reason = (
            f"the previous plan's remainder (keep-outs grown by the offset {offset:.3g} m "
            "from the measured position) is not proven: " + "; ".join(failures)
        )
        return kept
    kept.proven = True
    return kept
