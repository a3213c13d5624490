"""Planning by direct collocation: multi-start, verification, refinement, the result.

The problem is nonconvex (the vehicle may pass either side of each obstacle), so IPOPT is
started from several initial guesses: the straight line, a detour to either side of each
obstacle, and combinations, up to ``max_starts``. The best converged candidate is verified
(:mod:`solvers.verify`); where the continuous-time clearance fails, the mesh is refined around
the violation and the constraint backed off by the shortfall, and the NLP solved again, up to
``max_refinements`` times. Only a verified plan is ``optimal``.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from solvers.backend import (
    INFEASIBLE,
    TIME_LIMIT,
    IpoptSettings,
    NlpOutcome,
    build_estimate,
    ipopt_solver,
    solve_nlp,
)
from solvers.budget import Budget
from solvers.collocation import Scheme, StructureKey, Trajectory, transcription
from solvers.energy import Energy, energy
from solvers.interpolant import PiecewisePolynomial, hermite_pieces
from solvers.limits import check_limits, limit_problems, relative_excess
from solvers.problem import Problem
from solvers.swept import swept_disks
from solvers.verify import (
    CLEARANCE_RTOL,
    ClearanceReport,
    ResimulationReport,
    check_clearance,
    resimulate,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlanOptions:
    """Settings of one collocation plan.

    Attributes
    ----------
    nodes : mesh intervals N of the initial, uniform mesh.
    scheme : "hermite-simpson" or "radau" (Legendre-Gauss-Radau, degree 3).
    samples : uniformly spaced output samples over [0, T], both ends included.
    max_wall_time : seconds for the whole plan (each IPOPT run gets what is left; a run whose
        NLP would take longer to build than is left is not started). The planner's
        ``budget`` argument, when given, is the clock instead.
    max_starts : cap on the initial guesses tried.
    max_refinements : cap on verify -> refine -> re-solve rounds.
    dynamics_tolerance : largest re-simulated position gap (m) a plan may have to be optimal.
    reuse_solutions : True: an exact repeat of a problem this process planned before is
        confirmed from its verified plan (see :func:`plan_collocation`); "scenario": also start
        from this process's earlier solutions of the same NLP structure and scenario (one per
        homotopy class, with their clearance margins), warm (primal-dual), before the usual
        guesses (history-dependent); False: neither.
    screening : solve the guesses on a coarse mesh first (a fifth of ``nodes``, when
        ``nodes`` >= 50) and only the homotopy classes within SCREEN_MARGIN of the best coarse
        objective on the full mesh, from their coarse solutions.
    """

    nodes: int = 100
    scheme: Scheme = "hermite-simpson"
    samples: int = 201
    max_wall_time: float = 30.0
    max_starts: int = 8
    max_refinements: int = 4
    dynamics_tolerance: float = 1e-2
    reuse_solutions: bool | Literal["scenario"] = False
    screening: bool = True


#: Coarse-mesh screening: classes whose coarse objective exceeds the best by more than this
#: fraction are not solved on the full mesh.
SCREEN_MARGIN = 0.25
#: Screening needs at least this many intervals on the full mesh (below, it saves little).
SCREEN_MIN_NODES = 50


def screening_intervals(options: PlanOptions) -> int:
    """Intervals of the coarse screening mesh (0: no screening): a fifth of the full mesh."""
    if not options.screening or options.nodes < SCREEN_MIN_NODES:
        return 0
    return max(10, options.nodes // 5)


@dataclass
class PlanResult:
    """Outcome of :func:`plan_collocation`; the schemas turn it into the HTTP response."""

    status: str
    message: str
    trajectory: Trajectory
    energy: Energy
    clearance: list[ClearanceReport]
    resimulation: ResimulationReport
    solver: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    nlp: NlpOutcome | None = None
    structure: StructureKey | None = None


#: An IPOPT run whose solver must be built first starts only if the expected build takes at
#: most this share of the time left (the rest is for the solve and the verification).
BUILD_SHARE = 0.8


# ---------------------------------------------------------------------------- initial guesses
def _smoothstep(s: FloatArray) -> FloatArray:
    return s * s * (3 - 2 * s)


def _bump(t: FloatArray, t_peak: float, horizon: float) -> FloatArray:
    """Smooth bump on [0, T], 0 at both ends (with zero slope), 1 at t_peak."""
    t_peak = min(max(t_peak, 0.05 * horizon), 0.95 * horizon)
    left = np.sin(0.5 * np.pi * np.clip(t / t_peak, 0, 1)) ** 2
    right = np.sin(0.5 * np.pi * np.clip((horizon - t) / (horizon - t_peak), 0, 1)) ** 2
    return np.where(t <= t_peak, left, right)


@dataclass(frozen=True)
class Guess:
    """An initial path: the earth-frame position p(t) = line(t) + sum of offset_j bump_j(t)."""

    label: str
    offsets: tuple[tuple[float, float, float], ...] = ()  # (t_peak, dx, dy)

    def path(self, problem: Problem, t: FloatArray) -> FloatArray:
        T = problem.horizon
        s = _smoothstep(np.clip(t / T, 0, 1))
        p = problem.start_array[:3, None] + (problem.goal_array - problem.start_array)[:3, None] * s
        for t_peak, dx, dy in self.offsets:
            b = _bump(t, t_peak, T)
            p[0] += dx * b
            p[1] += dy * b
        return p

    def states(self, problem: Problem, t: FloatArray) -> FloatArray:
        """States (6, n): the path, and body-frame velocities by differencing it."""
        eps = 1e-4 * problem.horizon
        p = self.path(problem, t)
        dp = (self.path(problem, t + eps) - self.path(problem, t - eps)) / (2 * eps)
        c, sn = np.cos(p[2]), np.sin(p[2])
        u = c * dp[0] + sn * dp[1]
        v = -sn * dp[0] + c * dp[1]
        return np.vstack([p, u, v, dp[2]])


def straight_line(problem: Problem) -> Trajectory:
    """The straight-line guess as a (cubic Hermite) trajectory with zero controls, on 100
    pieces: what is shown when no solver ran (not a solution)."""
    grid = np.linspace(0.0, problem.horizon, 101)
    guess = Guess("straight")
    x = guess.states(problem, grid)
    eps = 1e-4 * problem.horizon
    dx = (guess.states(problem, grid + eps) - guess.states(problem, grid - eps)) / (2 * eps)
    h = np.diff(grid)
    zero = np.zeros((3, grid.size))
    return Trajectory(
        PiecewisePolynomial(grid, hermite_pieces(x, dx, h)),
        PiecewisePolynomial(grid, hermite_pieces(zero, zero, h)),
        0.0,
    )


def initial_guesses(problem: Problem, max_starts: int) -> list[Guess]:
    """The straight line, then a detour either side of each obstacle, then combinations."""
    straight = Guess("straight")
    guesses = [straight]
    T = problem.horizon
    t = np.linspace(0.0, T, 401)
    line = straight.path(problem, t)[:2]
    line_v = np.gradient(line, t, axis=1)
    sides: list[list[tuple[float, float, float]]] = []
    for ob in problem.obstacles:
        o = ob.position(t)
        k = int(np.argmin(np.hypot(*(line - o))))
        rel = line_v[:, k] - ob.position(t[k : k + 1], 1)[:, 0]
        if np.hypot(*rel) < 1e-9:
            rel = line[:, -1] - line[:, 0]
        if np.hypot(*rel) < 1e-9:
            rel = np.array([1.0, 0.0])
        normal = np.array([-rel[1], rel[0]]) / np.hypot(*rel)
        reach = 1.5 * ob.clearance + 0.5
        opts = []
        for side in (1.0, -1.0):
            target = o[:, k] + side * reach * normal
            dx, dy = target - line[:, k]
            opts.append((float(t[k]), float(dx), float(dy)))
        sides.append(opts)
    for j, ob in enumerate(problem.obstacles):
        for side_name, offset in zip(("left", "right"), sides[j], strict=True):
            guesses.append(Guess(f"{ob.name}:{side_name}", (offset,)))
    if len(problem.obstacles) > 1:
        for combo in itertools.product(*[range(2) for _ in problem.obstacles]):
            label = ",".join(
                f"{ob.name}:{'left' if c == 0 else 'right'}"
                for ob, c in zip(problem.obstacles, combo, strict=True)
            )
            offsets = tuple(sides[j][c] for j, c in enumerate(combo))
            guesses.append(Guess(label, offsets))
    return guesses[: max(1, max_starts)]


def homotopy_class(problem: Problem, path: Callable[[FloatArray], FloatArray]) -> tuple[int, ...]:
    """Which side of every obstacle a path passes: per obstacle, floor(W / 2 pi) of the total
    winding angle W of p(t) - o(t) about the obstacle's moving centre. Paths with the same start
    and goal have windings that differ by whole turns, so passing an obstacle on the other side
    changes its entry by one. The labels stay put when the goal moves a little with the obstacle
    between start and goal (W near +-pi, the common case); they shift when the start and end
    directions seen from the obstacle nearly coincide (W near a whole turn). ``path`` maps times
    (n,) to (>= 2, n) positions."""
    t = np.linspace(0.0, problem.horizon, _WINDING_SAMPLES)
    p = np.asarray(path(t))[:2]
    out = []
    for ob in problem.obstacles:
        rel = p - ob.position(t)
        angle = np.unwrap(np.arctan2(rel[1], rel[0]))
        out.append(math.floor(float(angle[-1] - angle[0]) / (2 * math.pi)))
    return tuple(out)


#: samples of the winding computation (the angle about an obstacle must change by less than
#: pi between samples; a path that clears the keep-out a by a, passing at relative speed V,
#: turns at most about V T / (a n) rad per sample).
_WINDING_SAMPLES = 4001


# ---------------------------------------------------------------------------- solving
@dataclass
class _Candidate:
    guess: str
    outcome: NlpOutcome
    key: StructureKey
    breaks: FloatArray
    trajectory: Trajectory
    margins: FloatArray
    swept: tuple[bool, ...] = ()  # per obstacle: swept keep-outs (solvers.swept) on


@dataclass(frozen=True)
class _Remembered:
    """A converged solution kept as a warm start for later plans of the same structure."""

    homotopy: tuple[int, ...]
    outcome: NlpOutcome
    margins: FloatArray
    start: tuple[float, ...]
    goal: tuple[float, ...]


#: What the memory is keyed by: the NLP structure and the scenario (see scenario_key).
MemoryKey = tuple[StructureKey, Hashable]


def scenario_key(problem: Problem) -> Hashable:
    """What must not change for a remembered solution to be reused: the horizon, the limits
    and the obstacles (motion laws and clearances). Start and goal may (a replanning loop)."""
    return (
        problem.horizon,
        problem.limits,
        tuple((ob.x.source, ob.y.source, ob.clearance) for ob in problem.obstacles),
    )


class SolutionMemory:
    """Per process: for each NLP structure and scenario (bounded LRU), the last converged
    solution of every
    homotopy class found on it (the full mesh with the clearance margins the plan was verified
    with; the coarse screening mesh too), and which class each initial guess converged to.
    Thread-safe (a Dask worker may run plans in threads)."""

    def __init__(self, structures: int = 16, classes: int = 8) -> None:
        self._data: OrderedDict[MemoryKey, dict[tuple[int, ...], _Remembered]] = OrderedDict()
        self._dest: OrderedDict[tuple[MemoryKey, str], tuple[int, ...]] = OrderedDict()
        self._structures = structures
        self._classes = classes
        self._lock = threading.Lock()

    def get(self, key: MemoryKey) -> list[_Remembered]:
        """The solutions kept for ``key``, best objective first."""
        with self._lock:
            entries = self._data.get(key)
            if entries is None:
                return []
            self._data.move_to_end(key)
            return sorted(entries.values(), key=lambda r: r.outcome.objective)

    def put(self, key: MemoryKey, item: _Remembered) -> None:
        with self._lock:
            entries = self._data.setdefault(key, {})
            self._data.move_to_end(key)
            entries.pop(item.homotopy, None)
            entries[item.homotopy] = item
            while len(entries) > self._classes:
                entries.pop(next(iter(entries)))
            while len(self._data) > self._structures:
                self._data.popitem(last=False)

    def destination(self, key: MemoryKey, guess: str) -> tuple[int, ...] | None:
        """The homotopy class the guess ``guess`` converged to last time on this structure."""
        with self._lock:
            return self._dest.get((key, guess))

    def put_destination(self, key: MemoryKey, guess: str, cls: tuple[int, ...]) -> None:
        with self._lock:
            self._dest[(key, guess)] = cls
            self._dest.move_to_end((key, guess))
            while len(self._dest) > 8 * self._structures * self._classes:
                self._dest.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self._dest.clear()


#: The process's solution memory (used when PlanOptions.reuse_solutions is set).
MEMORY = SolutionMemory()


def _solve_on_mesh(
    problem: Problem,
    scheme: Scheme,
    breaks: FloatArray,
    states_fn: Any,
    controls_fn: Any,
    margins: FloatArray,
    budget: Budget,
    stage: str,
    warm: NlpOutcome | None = None,
    same_problem: bool = False,
    swept: tuple[bool, ...] = (),
) -> tuple[StructureKey, NlpOutcome, Trajectory] | None:
    """One IPOPT run on the mesh ``breaks``, for at most what is left of ``budget``; from the
    guess callables, or with ``warm`` (a solution of this same structure) from that
    primal-dual point. None (and the cut recorded as ``stage``) when it cannot start in time:
    the time is up, or the NLP's solver is not built and would take too long to build. The
    obstacles flagged in ``swept`` are constrained by their swept disks where they are fast
    (:mod:`solvers.swept`)."""
    key = StructureKey.of(problem, breaks.size - 1, scheme)
    settings = IpoptSettings(
        max_wall_time=budget.remaining(),
        warm_start=warm is not None,
        same_problem=warm is not None and same_problem,
    )
    if budget.expired():
        budget.cut(stage, intervals=key.intervals, why="the time was up")
        return None
    build = build_estimate(key, settings)
    if build > BUILD_SHARE * budget.remaining():
        budget.cut(
            stage,
            intervals=key.intervals,
            why=f"building its NLP takes about {build:.2g} s, {budget.remaining():.2g} s were left",
        )
        return None
    tr = transcription(key)
    is_warm = warm is not None and warm.w.size == tr.n_w
    settings = replace(settings, warm_start=is_warm, same_problem=settings.same_problem and is_warm)
    ipopt_solver(key, settings)  # built (or found) first: the run gets what is left after it
    if budget.expired():
        budget.cut(stage, intervals=key.intervals, why="the time was up once its NLP was built")
        return None
    settings = replace(settings, max_wall_time=budget.remaining())
    lbx, ubx, lbg, ubg = tr.bounds(problem)
    p = tr.parameters(problem, breaks)
    if margins.size:
        lbg, p = _keep_outs(problem, tr, breaks, margins, swept, lbg, p)
    if warm is not None and is_warm:
        outcome = solve_nlp(
            key,
            settings,
            warm.w,
            p,
            (lbx, ubx, lbg, ubg),
            (warm.lam_x, warm.lam_g),
        )
    else:
        w0 = tr.initial_guess(breaks, states_fn, controls_fn)
        outcome = solve_nlp(key, settings, w0, p, (lbx, ubx, lbg, ubg))
    return key, outcome, tr.trajectory(outcome.w, breaks)


def _keep_outs(
    problem: Problem,
    tr: Any,
    breaks: FloatArray,
    margins: FloatArray,
    swept: tuple[bool, ...],
    lbg: FloatArray,
    p: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """The clearance rows' bounds (a + margin + rho_i)^2 and the obstacle centres in the
    parameters: the positions at the points, or the swept disks where flagged and fast."""
    n_pts, m = tr.n_points, len(problem.obstacles)
    radius = np.repeat(
        (np.array([ob.clearance for ob in problem.obstacles]) + margins)[:, None], n_pts, axis=1
    )
    p = p.copy()
    n_h = breaks.size - 1
    for j, ob in enumerate(problem.obstacles):
        if j < len(swept) and swept[j]:
            centres, rho = swept_disks(ob, tr.point_times(breaks), problem.horizon)
            p[n_h + 2 * j :: 2 * m] = centres[0]
            p[n_h + 2 * j + 1 :: 2 * m] = centres[1]
            radius[j] += rho
    lbg = lbg.copy()
    lbg[tr.n_dyn : tr.n_dyn + m * n_pts] = (radius**2).ravel()
    return lbg, p


def _refine(breaks: FloatArray, times: list[float], window: float, split: int) -> FloatArray:
    """Split every interval that intersects [t - window, t + window] for any t in times."""
    h = np.diff(breaks)
    hit = np.zeros(h.size, dtype=bool)
    for t in times:
        hit |= (breaks[1:] >= t - window) & (breaks[:-1] <= t + window)
    pieces = [breaks[:1]]
    for k in range(h.size):
        m = split if hit[k] else 1
        pieces.append(breaks[k] + h[k] * np.arange(1, m + 1) / m)
    return np.concatenate(pieces)


#: At most this many dip windows get new constraint points in one refinement.
MAX_DIP_WINDOWS = 8


def _refine_dips(breaks: FloatArray, dips: list[tuple[float, float]]) -> FloatArray:
    """Constraint points where the clearance check found a dip: 9 breaks evenly over every
    window [a, b] widened by its width on both sides, so an event shorter than the mesh
    spacing (a fast pass, a pulse) is seen by the next solve."""
    t0, tf = float(breaks[0]), float(breaks[-1])
    points = [breaks]
    widest = sorted(dips, key=lambda d: d[1] - d[0], reverse=True)[:MAX_DIP_WINDOWS]
    for a, b in widest:
        w = max(b - a, 1e-9 * (tf - t0))
        points.append(np.clip(np.linspace(a - w, b + w, 9), t0, tf))
    merged = np.unique(np.concatenate(points))
    keep = np.concatenate([[True], np.diff(merged) > 1e-9 * (tf - t0)])
    out = merged[keep]
    out[-1] = tf
    return out


def _refine_where(old: FloatArray, breaks: FloatArray, local_errors: FloatArray) -> FloatArray:
    """Halve the intervals of ``old`` whose local error is within 10x of the largest; merge
    the new points into ``breaks`` (which may already be refined elsewhere)."""
    worst = float(np.max(local_errors))
    hit = local_errors >= 0.1 * worst
    mids = 0.5 * (old[:-1] + old[1:])[hit]
    merged = np.unique(np.concatenate([breaks, mids]))
    keep = np.concatenate([[True], np.diff(merged) > 1e-9 * (merged[-1] - merged[0])])
    return merged[keep]


def _status_of_failures(outcomes: list[NlpOutcome]) -> str:
    statuses = {o.return_status for o in outcomes}
    if statuses and statuses <= INFEASIBLE:
        return "infeasible"
    if statuses & TIME_LIMIT:
        return "time_limit"
    return "not_converged"


Progress = Callable[[dict[str, Any]], None]


def plan_collocation(
    problem: Problem,
    options: PlanOptions,
    progress: Progress | None = None,
    budget: Budget | None = None,
) -> PlanResult:
    """Plan by collocation with multi-start; verify; refine where verification fails.

    With ``options.reuse_solutions`` true (the default), a problem this process has planned
    before with the same options (an exact repeat) is confirmed from the verified plan it
    ended with (a warm start on its final mesh, then verification), not searched again; any
    other problem is searched from the guesses alone. So the plan chosen for a request never
    depends on what the process solved before: a repeat only gets there faster. With
    ``"scenario"`` the search also starts from remembered solutions of other start and goal
    states of the same scenario (a replanning loop): faster, but the plan may then depend on
    the process's history, and ``solver.history_dependent`` says so.

    ``progress``, when given, is called with a small dict (phase, starts done, IPOPT
    iterations so far) after every IPOPT run. ``budget`` is the plan's clock (default:
    ``options.max_wall_time`` from now); every IPOPT run gets at most what is left of it, and
    one that cannot start in time is not started. Out of time, the plan is ``time_limit``:
    the best verified solution so far (on the screening mesh, if the full one was not
    reached), else the least-infeasible iterate, else the straight-line guess."""
    budget = budget if budget is not None else Budget(options.max_wall_time)
    if options.reuse_solutions is not True:
        result = _search(problem, options, progress, budget)
        result.solver["history_dependent"] = options.reuse_solutions == "scenario"
        return result
    key = repeat_key(problem, options)
    item = REPEATS.get(key)
    if item is not None:
        confirmed = _confirm(problem, options, item, budget)
        if confirmed is not None:
            return confirmed
    result = _search(problem, replace(options, reuse_solutions=False), progress, budget)
    result.solver["history_dependent"] = False
    if (
        result.status == "optimal"
        and result.nlp is not None
        and result.structure is not None
        and not budget.ran_out
    ):
        margins = np.array(
            [result.solver["clearance_margins"][ob.name] for ob in problem.obstacles], float
        )
        guess = str(result.solver.get("chosen_start", ""))
        names = result.solver.get("swept_keep_outs", [])
        swept = tuple(ob.name in names for ob in problem.obstacles)
        REPEATS.put(
            key, _Repeat(result.trajectory.states.breaks, result.nlp, margins, guess, swept)
        )
    return result


def _search(
    problem: Problem, options: PlanOptions, progress: Progress | None, budget: Budget
) -> PlanResult:
    """The multi-start search of :func:`plan_collocation` (memory only in "scenario" mode)."""
    t_start = time.perf_counter()
    T = problem.horizon

    breaks = np.linspace(0.0, T, options.nodes + 1)
    no_margin = np.zeros(len(problem.obstacles))
    starts = initial_guesses(problem, options.max_starts)

    def zero_controls(t: FloatArray) -> FloatArray:
        return np.zeros((3, np.size(t)))

    candidates: list[_Candidate] = []
    failures: list[NlpOutcome] = []
    failed_on: list[tuple[StructureKey, FloatArray]] = []  # the structure and mesh of each
    attempts: list[dict[str, Any]] = []
    # A detour whose path passes every obstacle on the same sides as a solution already found
    # (the same homotopy class) would, as a rule, converge to that solution again: skip it.
    found: dict[tuple[int, ...], str] = {}
    skipped: list[dict[str, Any]] = []
    # the class each converged start ended in, by (label, mesh intervals)
    classes: dict[tuple[str, int], tuple[int, ...]] = {}
    key0 = StructureKey.of(problem, options.nodes, options.scheme)
    reuse = options.reuse_solutions == "scenario"
    destinations: dict[tuple[MemoryKey, str], tuple[int, ...]] = {}
    scenario = scenario_key(problem)

    def mesh_key(mesh: FloatArray) -> StructureKey:
        return replace(key0, intervals=int(mesh.size - 1))

    def memory_key(mesh: FloatArray) -> MemoryKey:
        return (mesh_key(mesh), scenario)

    def record(
        label: str,
        mesh: FloatArray,
        solved: tuple[StructureKey, NlpOutcome, Trajectory] | None,
        margins: FloatArray,
        into: list[_Candidate],
        **extra: Any,
    ) -> tuple[int, ...] | None:
        """Report one IPOPT run as an attempt; a converged one becomes a candidate and its
        homotopy class is recorded (returned; None when it did not converge)."""
        if solved is None:
            return None
        key, outcome, traj = solved
        attempt: dict[str, Any] = {
            "guess": label,
            "intervals": int(mesh.size - 1),
            **extra,
            "status": outcome.return_status,
            "objective": outcome.objective,
            "iterations": outcome.iterations,
            "wall_time": outcome.wall_time,
        }
        attempts.append(attempt)
        if not outcome.converged:
            failures.append(outcome)
            failed_on.append((key, mesh))
            return None
        into.append(_Candidate(label, outcome, key, mesh, traj, margins))
        cls = homotopy_class(problem, traj.states)
        found.setdefault(cls, label)
        classes[(label, key.intervals)] = cls
        attempt["homotopy_class"] = list(cls)
        return cls

    def run_remembered(mesh: FloatArray, items: list[_Remembered], into: list[_Candidate]) -> None:
        for item in items:
            if item.homotopy in found:
                continue
            label = "remembered:" + ",".join(str(c) for c in item.homotopy)
            solved = _solve_on_mesh(
                problem,
                options.scheme,
                mesh,
                zero_controls,
                zero_controls,
                item.margins,
                budget,
                f"start {label}",
                _moved_to(problem, item, mesh_key(mesh), mesh),
                item.start == problem.start and item.goal == problem.goal,
            )
            if solved is None:
                break
            record(label, mesh, solved, item.margins, into, clearance_margins=item.margins.tolist())

    remembered = MEMORY.get((key0, scenario)) if reuse else []
    run_remembered(breaks, remembered, candidates)

    def run_guesses(mesh: FloatArray, into: list[_Candidate]) -> None:
        for guess in starts:

            def guess_path(t: FloatArray, g: Guess = guess) -> FloatArray:
                return g.path(problem, t)

            def guess_states(t: FloatArray, g: Guess = guess) -> FloatArray:
                return g.states(problem, t)

            if found and (guess.offsets or reuse):
                # where this guess went last time on this mesh, else the side its path takes
                target = MEMORY.destination(memory_key(mesh), guess.label) if reuse else None
                same = found.get(target or homotopy_class(problem, guess_path))
                if same is not None:
                    skipped.append({"guess": guess.label, "same_class_as": same})
                    continue
            solved = _solve_on_mesh(
                problem,
                options.scheme,
                mesh,
                guess_states,
                zero_controls,
                no_margin,
                budget,
                f"start {guess.label} ({mesh.size - 1} intervals)",
            )
            if solved is None:
                break
            cls = record(guess.label, mesh, solved, no_margin, into)
            if cls is not None:
                destinations[(memory_key(mesh), guess.label)] = cls
            if progress is not None:
                progress(
                    {
                        "phase": "collocation: multi-start",
                        "starts_done": len(attempts) + len(skipped),
                        "starts": len(starts),
                        "ipopt_iterations": sum(a["iterations"] for a in attempts),
                    }
                )

    # Screening: the guesses are first solved on a coarse mesh (a fifth of the intervals,
    # several times cheaper), and only the homotopy classes whose coarse objective is within
    # SCREEN_MARGIN of the best are solved on the full mesh, from their coarse solutions.
    screen = screening_intervals(options)
    screened_out: list[dict[str, Any]] = []
    coarse: list[_Candidate] = []
    if screen:
        coarse_mesh = np.linspace(0.0, T, screen + 1)
        if reuse:
            run_remembered(coarse_mesh, MEMORY.get(memory_key(coarse_mesh)), coarse)
        run_guesses(coarse_mesh, coarse)
    else:
        run_guesses(breaks, candidates)
    if screen and coarse:
        best_coarse = min(c.outcome.objective for c in coarse + candidates)
        covered = {classes[(c.guess, c.key.intervals)] for c in candidates}  # remembered
        kept: dict[tuple[int, ...], _Candidate] = {}
        for c in sorted(coarse, key=lambda c: c.outcome.objective):
            cls = classes[(c.guess, c.key.intervals)]
            same = cls in kept or cls in covered
            if same or c.outcome.objective > (1 + SCREEN_MARGIN) * best_coarse:
                reason = "same class" if same else "objective"
                screened_out.append(
                    {"guess": c.guess, "coarse_objective": c.outcome.objective, "why": reason}
                )
                continue
            kept[cls] = c
        for c in kept.values():
            solved = _solve_on_mesh(
                problem,
                options.scheme,
                breaks,
                c.trajectory.states,
                c.trajectory.controls,
                no_margin,
                budget,
                f"start {c.guess} on the full mesh ({options.nodes} intervals)",
            )
            if solved is None:
                break
            record(
                c.guess,
                breaks,
                solved,
                no_margin,
                candidates,
                **{"from": f"coarse solution ({screen} intervals)"},
            )
    if screen and not candidates and not budget.ran_out:
        # nothing came through the screening: the guesses on the full mesh
        failures.clear()
        failed_on.clear()
        found.clear()
        skipped.clear()
        run_guesses(breaks, candidates)

    candidates.sort(key=lambda c: c.outcome.objective)
    distinct = max(
        _distinct_objectives([c.outcome.objective for c in candidates]),
        _distinct_objectives([c.outcome.objective for c in coarse]),
    )
    solver: dict[str, Any] = {
        "backend": "ipopt",
        "linear_solver": "mumps",
        "scheme": options.scheme,
        "starts_tried": len(attempts),
        "starts_skipped": skipped,
        "starts_converged": len(candidates) + len(coarse),
        "distinct_local_optima": distinct,
        "screening_intervals": screen,
        "screened_out": screened_out,
        "starts": attempts,
    }
    warnings: list[str] = []

    on_coarse = not candidates and bool(coarse)
    if on_coarse:  # out of time before the full mesh: the screening solutions compete
        candidates = sorted(coarse, key=lambda c: c.outcome.objective)
    if not candidates:
        return _no_candidate(
            problem, options, budget, failures, failed_on, solver, warnings, t_start
        )

    # Verify the candidates from the best objective down; refine and re-solve where a check
    # fails. The first one that ends verified is the plan; if none does, the best is shown
    # (and assess() reports why it is not optimal).
    verify_time = 0.0
    outcome_of: list[_Verified] = []
    for candidate in candidates[:MAX_VERIFIED_CANDIDATES]:
        if outcome_of and budget.expired():
            budget.cut(f"verification of start {candidate.guess}")
            break
        if progress is not None:
            progress({"phase": "collocation: verify and refine", "candidate": candidate.guess})
        checked = _verify_and_refine(problem, options, candidate, budget)
        verify_time += checked.verify_time
        outcome_of.append(checked)
        if checked.verified:
            break
    chosen = next((c for c in outcome_of if c.verified), outcome_of[0])
    current = chosen.candidate
    if reuse:
        _remember(problem, key0, candidates + coarse, classes, chosen)
        for (mkey, label), cls in destinations.items():
            MEMORY.put_destination(mkey, label, cls)
    warnings.extend(chosen.warnings)
    if chosen is not outcome_of[0]:
        warnings.append(
            f"the best start ({outcome_of[0].candidate.guess}) failed verification; the plan "
            f"is the next best that passed ({current.guess})"
        )
    solver["verify_time"] = verify_time
    solver["candidates_verified"] = len(outcome_of)
    solver["mesh_refinements"] = chosen.refinements
    solver["refinement_history"] = chosen.history
    solver["clearance_margins"] = {
        ob.name: float(m) for ob, m in zip(problem.obstacles, current.margins, strict=True)
    }
    solver["chosen_start"] = current.guess
    solver["swept_keep_outs"] = [
        ob.name for ob, on in zip(problem.obstacles, current.swept, strict=False) if on
    ]
    if budget.ran_out and not on_coarse:
        warnings.append(
            "the time ran out before every start was tried or refined: "
            + "; ".join(c["stage"] for c in budget.cuts)
            if budget.cuts
            else "the time ran out"
        )
    result = assess(
        problem,
        options,
        "optimal",
        "",
        current.trajectory,
        current.breaks,
        solver,
        warnings,
        t_start,
        current.outcome,
        (chosen.reports, chosen.resim),
        current.key,
        budget,
    )
    if on_coarse:
        verdict = "verified" if result.status == "optimal" else "not verified"
        result.status = "time_limit"
        result.message = (
            f"the time ran out before the {options.nodes}-interval mesh was solved; shown is the "
            f"best solution on the {screen}-interval screening mesh ({verdict}): " + result.message
        )
    return result


def _no_candidate(
    problem: Problem,
    options: PlanOptions,
    budget: Budget,
    failures: list[NlpOutcome],
    failed_on: list[tuple[StructureKey, FloatArray]],
    solver: dict[str, Any],
    warnings: list[str],
    t_start: float,
) -> PlanResult:
    """No start converged: the least-infeasible iterate (from the full mesh when there is
    one there), clearly not optimal; no start ran at all (out of time): the straight line."""
    if not failures:
        traj = straight_line(problem)
        return assess(
            problem,
            options,
            "time_limit",
            "no plan could be produced within max_wall_time "
            f"({options.max_wall_time:g} s): no IPOPT run could start in time; shown is the "
            "straight-line initial guess (not a solution)",
            traj,
            traj.states.breaks,
            solver,
            warnings,
            t_start,
            budget=budget,
        )
    status = "time_limit" if budget.ran_out else _status_of_failures(failures)
    fine = [i for i, (k, _) in enumerate(failed_on) if k.intervals == options.nodes]
    best_i = min(fine or range(len(failures)), key=lambda i: failures[i].constraint_violation)
    best = failures[best_i]
    key, breaks = failed_on[best_i]
    traj = transcription(key).trajectory(best.w, breaks)
    return assess(
        problem,
        options,
        status,
        f"no start converged (IPOPT: {best.return_status}); the iterate shown violates "
        f"constraints by up to {best.constraint_violation:.3g}",
        traj,
        breaks,
        solver,
        warnings,
        t_start,
        best,
        None,
        key,
        budget,
    )


#: How many converged candidates (best objective first) may go through verification.
MAX_VERIFIED_CANDIDATES = 3

#: Largest clearance shortfall, relative to the clearance, closed by backing the constraint off
#: on the same mesh (larger ones refine the mesh first).
BACKOFF_ONLY = 1e-2


@dataclass
class _Verified:
    candidate: _Candidate
    reports: list[ClearanceReport]
    resim: ResimulationReport
    verified: bool
    refinements: int
    history: list[dict[str, Any]]
    warnings: list[str]
    verify_time: float


def _verify_and_refine(
    problem: Problem,
    options: PlanOptions,
    current: _Candidate,
    budget: Budget,
) -> _Verified:
    """Verify a candidate; where a check fails refine the mesh and re-solve, up to the cap."""
    refinements = 0
    history: list[dict[str, Any]] = []
    warnings: list[str] = []
    verify_time = 0.0
    while True:
        t_verify = time.perf_counter()
        reports, resim = _verify(
            problem, current.trajectory, current.breaks, options.samples, budget
        )
        verify_time += time.perf_counter() - t_verify
        violated = [r for r in reports if not r.satisfied]
        # a clear path whose clearance could not be proven gains nothing from a finer mesh
        unprovable = [r for r in violated if r.shortfall <= CLEARANCE_RTOL * r.required]
        drift = not (resim.max_position_gap <= options.dynamics_tolerance)
        limits = check_limits(current.trajectory.controls, problem.input_bounds()[1])
        history.append(
            {
                "intervals": int(current.breaks.size - 1),
                "objective": current.outcome.objective,
                "worst_shortfall": max((max(r.shortfall, 0.0) for r in violated), default=0.0),
                "dynamics_max_position_gap": resim.max_position_gap,
                "control_limit_excess": relative_excess(limits),
            }
        )
        verified = not (violated or drift) and all(r.satisfied for r in limits)
        if verified or unprovable or refinements >= options.max_refinements:
            break
        if not (violated or drift):
            # only a limit fails: the NLP bounds every control piece's Bernstein coefficients,
            # so only IPOPT's tolerance can leave one beyond, and a re-solve would not change it
            break
        if budget.expired():
            budget.cut(f"mesh refinement {refinements + 1} of start {current.guess}")
            break
        refinements += 1
        # Clearance: a small dip between constraint points (at most BACKOFF_ONLY of the
        # clearance) is closed by backing the constraint off by the shortfall, on the same
        # mesh, warm-started from the solution (same structure: a few IPOPT iterations). A
        # larger one means the mesh is too coarse for the obstacle's motion: refine the mesh
        # around the violation (the dip shrinks with the spacing squared), and from the second
        # round on also back off. Dynamics: split the intervals whose local integration error is
        # largest.
        margins = current.margins.copy()
        small = all(r.required - r.min_distance <= BACKOFF_ONLY * r.required for r in violated)
        back_off = small or refinements > 1
        if back_off:
            for i, r in enumerate(reports):
                if not r.satisfied:
                    margins[i] += 1.2 * max(r.required - r.min_distance, 1e-7 * r.required)
        new_breaks = current.breaks
        # an obstacle seen violated in more windows than a refinement can serve is too fast
        # for the constraint points (aliasing): from now on its swept disks are constrained
        swept = list(current.swept or (False,) * len(reports))
        aliased = [
            i
            for i, r in enumerate(reports)
            if not r.satisfied and r.shortfall > 0 and len(r.dips) > MAX_DIP_WINDOWS
            and not swept[i]
        ]  # fmt: skip
        for i in aliased:
            swept[i] = True
        to_refine = [r for i, r in enumerate(reports) if r in violated and i not in aliased]
        if to_refine and not small:
            spacing = float(np.max(np.diff(new_breaks)))
            new_breaks = _refine(new_breaks, [r.at_time for r in to_refine], 2 * spacing, 4)
            new_breaks = _refine_dips(new_breaks, [w for r in to_refine for w in r.dips])
        if drift:
            local = resimulate(
                problem,
                current.trajectory.states,
                current.trajectory.controls,
                options.samples,
                local_errors=True,
            ).local_position_errors
            new_breaks = _refine_where(current.breaks, new_breaks, local)
        prev = current.trajectory
        same_mesh = new_breaks is current.breaks
        solved = _solve_on_mesh(
            problem,
            options.scheme,
            new_breaks,
            prev.states,
            prev.controls,
            margins,
            budget,
            f"mesh refinement {refinements} of start {current.guess}",
            current.outcome if same_mesh else None,
            swept=tuple(swept),
        )
        if solved is None:
            warnings.append(
                f"mesh refinement {refinements} was not solved: {budget.cuts[-1]['why']}"
            )
            break
        key, outcome, traj = solved
        if not outcome.converged:
            warnings.append(
                f"re-solve after mesh refinement {refinements} did not converge "
                f"(IPOPT: {outcome.return_status})"
            )
            break
        current = _Candidate(current.guess, outcome, key, new_breaks, traj, margins, tuple(swept))
    return _Verified(current, reports, resim, verified, refinements, history, warnings, verify_time)


def _moved_to(
    problem: Problem, item: _Remembered, key: StructureKey, mesh: FloatArray
) -> NlpOutcome:
    """The remembered solution with its states moved onto this problem's boundary states: the
    start's change fading out linearly in time, the goal's fading in (multipliers kept)."""
    if item.start == problem.start and item.goal == problem.goal:
        return item.outcome
    d0 = problem.start_array - np.asarray(item.start)
    d1 = problem.goal_array - np.asarray(item.goal)

    def delta(t: FloatArray) -> FloatArray:
        s = np.clip(t / problem.horizon, 0.0, 1.0)[None, :]
        return d0[:, None] * (1 - s) + d1[:, None] * s

    w = transcription(key).shift_states(item.outcome.w, mesh, delta)
    return replace(item.outcome, w=w)


def _remember(
    problem: Problem,
    key0: StructureKey,
    candidates: list[_Candidate],
    classes: dict[tuple[str, int], tuple[int, ...]],
    chosen: _Verified,
) -> None:
    """Keep every converged start of this plan (on the full or the screening mesh) in the
    memory; the chosen one as it ended, with its margins, when it ended verified on the full
    mesh."""
    for c in candidates:
        cls = classes.get((c.guess, c.key.intervals))
        if cls is not None:
            item = _Remembered(cls, c.outcome, c.margins, problem.start, problem.goal)
            MEMORY.put((c.key, scenario_key(problem)), item)
    final = chosen.candidate
    if chosen.verified and final.key == key0 and (final.guess, key0.intervals) in classes:
        item = _Remembered(
            classes[(final.guess, key0.intervals)],
            final.outcome,
            final.margins,
            problem.start,
            problem.goal,
        )
        MEMORY.put((key0, scenario_key(problem)), item)


def _distinct_objectives(values: list[float], rtol: float = 1e-6) -> int:
    distinct: list[float] = []
    for v in sorted(values):
        if not distinct or abs(v - distinct[-1]) > rtol * max(1.0, abs(v)):
            distinct.append(v)
    return len(distinct)


def assess(
    problem: Problem,
    options: PlanOptions,
    status: str,
    message: str,
    traj: Trajectory,
    breaks: FloatArray,
    solver: dict[str, Any],
    warnings: list[str],
    t_start: float,
    outcome: NlpOutcome | None = None,
    verified: tuple[list[ClearanceReport], ResimulationReport] | None = None,
    key: StructureKey | None = None,
    budget: Budget | None = None,
) -> PlanResult:
    """Verify a candidate plan (unless ``verified`` is given), compute its energy figures and
    diagnostics, and decide its status: a candidate offered as ``optimal`` keeps that status
    only if the clearance, re-simulation, boundary and actuator-limit checks pass (the
    limits proven on the returned control interpolant, :mod:`solvers.limits`).

    ``breaks`` are the times where the interpolant's pieces join (the mesh, or the shooting
    grid of the indirect method); ``outcome`` and ``key`` describe the collocation NLP when
    there is one. A plan that fails verification is ``time_limit`` when ``budget`` ran out
    (without a budget: when more than max_wall_time passed since ``t_start``), else
    ``not_converged``.
    """
    t_verify = time.perf_counter()
    reports, resim = verified or _verify(problem, traj, breaks, options.samples, budget)
    verify_time = solver.get("verify_time", 0.0) + time.perf_counter() - t_verify
    figures = energy(traj.states, traj.controls)
    start_err = float(np.max(np.abs(traj.states(0.0) - problem.start_array)))
    goal_err = float(np.max(np.abs(traj.states(problem.horizon) - problem.goal_array)))
    _, limits = problem.input_bounds()
    limit_reports = check_limits(traj.controls, limits)
    limit_excess = relative_excess(limit_reports)
    problems: list[str] = []
    if status == "optimal":
        problems.extend(f for f in (r.failure() for r in reports) if f is not None)
        if not (resim.max_position_gap <= options.dynamics_tolerance):
            problems.append(
                f"re-simulated controls drift {resim.max_position_gap:.3g} m from the plan "
                f"(tolerance {options.dynamics_tolerance:g} m)"
            )
        if max(start_err, goal_err) > 1e-6:
            problems.append(f"boundary states missed by {max(start_err, goal_err):.3g}")
        problems.extend(limit_problems(limit_reports))
        if problems:
            ran_out = (
                budget.ran_out
                if budget is not None
                else time.perf_counter() - t_start > options.max_wall_time
            )
            status = "time_limit" if ran_out else "not_converged"
            message = "the plan failed verification: " + "; ".join(problems)
        else:
            message = (
                f"locally optimal plan verified: clearance holds in continuous time, "
                f"re-simulated controls stay within {resim.max_position_gap:.2g} m"
            )
    elif limit_excess > 0.0:
        warnings.extend(limit_problems(limit_reports))
    if outcome is not None:
        solver.update(
            {
                "status_ipopt": outcome.return_status,
                "iterations": outcome.iterations,
                "nlp_objective": outcome.objective,
                "constraint_violation": outcome.constraint_violation,
                "intervals": int(breaks.size - 1),
                "mesh": breaks.tolist() if breaks.size <= 2001 else None,
            }
        )
    solver.update(
        {
            "boundary_error": max(start_err, goal_err),
            "dynamics_max_position_gap": resim.max_position_gap,
            "dynamics_max_heading_gap": resim.max_heading_gap,
            "dynamics_max_velocity_gap": resim.max_velocity_gap,
            "dynamics_final_state_error": resim.final_state_error,
            "integrator": resim.integrator,
            "control_limit_excess": limit_excess,
            "verify_time": verify_time,
            "solve_time": time.perf_counter() - t_start - verify_time,
            "total_time": time.perf_counter() - t_start,
        }
    )
    if budget is not None:
        solver["budget"] = budget.report()
    return PlanResult(
        status, message, traj, figures, reports, resim, solver, warnings, outcome, key
    )


def _verify(
    problem: Problem,
    traj: Trajectory,
    breaks: FloatArray,
    samples: int,
    budget: Budget | None = None,
) -> tuple[list[ClearanceReport], ResimulationReport]:
    """Continuous-time clearance of every obstacle and the re-simulation of the controls. The
    clearance proofs get what is left of ``budget`` (at least VERIFY_FLOOR s each): a proof
    cut short is valid but does not certify."""
    reports = []
    for ob in problem.obstacles:
        limit = math.inf if budget is None else max(budget.remaining(), VERIFY_FLOOR)
        reports.append(check_clearance(traj.states, ob, time_limit=limit))
    return reports, resimulate(problem, traj.states, traj.controls, samples)


#: Least time (s) a clearance proof gets even when the budget is spent (an easy one takes ms).
VERIFY_FLOOR = 0.1


# ---------------------------------------------------------------------------- exact repeats
@dataclass(frozen=True)
class _Repeat:
    """The verified plan a problem ended with: its mesh, NLP solution and clearance margins."""

    breaks: FloatArray
    outcome: NlpOutcome
    margins: FloatArray
    guess: str
    swept: tuple[bool, ...] = ()

    @property
    def nbytes(self) -> int:
        o = self.outcome
        return int(self.breaks.nbytes + o.w.nbytes + o.lam_x.nbytes + o.lam_g.nbytes)


def repeat_key(problem: Problem, options: PlanOptions) -> Hashable:
    """Everything that decides a collocation plan: the problem and the search options (not
    the output samples or the time budget, which do not change a plan that finished)."""
    return (
        problem.vehicle,
        scenario_key(problem),
        problem.start,
        problem.goal,
        options.nodes,
        options.scheme,
        options.max_starts,
        options.max_refinements,
        options.dynamics_tolerance,
        options.screening,
    )


class RepeatMemory:
    """Per process, the final verified plan of recent problems (LRU, bounded in bytes)."""

    def __init__(self, max_bytes: int = 64 * 2**20) -> None:
        self._data: OrderedDict[Hashable, _Repeat] = OrderedDict()
        self._bytes = 0
        self.max_bytes = max_bytes
        self._lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        return self._bytes

    def get(self, key: Hashable) -> _Repeat | None:
        with self._lock:
            item = self._data.get(key)
            if item is not None:
                self._data.move_to_end(key)
            return item

    def put(self, key: Hashable, item: _Repeat) -> None:
        with self._lock:
            old = self._data.pop(key, None)
            self._bytes -= 0 if old is None else old.nbytes
            self._data[key] = item
            self._bytes += item.nbytes
            while self._bytes > self.max_bytes and len(self._data) > 1:
                _, dropped = self._data.popitem(last=False)
                self._bytes -= dropped.nbytes

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self._bytes = 0


#: The process's exact-repeat memory (PlanOptions.reuse_solutions true).
REPEATS = RepeatMemory()


def _confirm(
    problem: Problem, options: PlanOptions, item: _Repeat, budget: Budget
) -> PlanResult | None:
    """Re-solve a repeated problem warm from its verified plan (same mesh, margins) and verify
    it; None when that does not end verified (the caller then searches afresh)."""
    t_start = time.perf_counter()

    def zero(t: FloatArray) -> FloatArray:
        return np.zeros((3, np.size(t)))

    solved = _solve_on_mesh(
        problem, options.scheme, item.breaks, zero, zero, item.margins, budget,
        "confirmation of a repeated request", item.outcome, same_problem=True,
        swept=item.swept,
    )  # fmt: skip
    if solved is None:
        return None
    key, outcome, traj = solved
    if not outcome.converged:
        return None
    candidate = _Candidate(item.guess, outcome, key, item.breaks, traj, item.margins, item.swept)
    checked = _verify_and_refine(problem, replace(options, max_refinements=0), candidate, budget)
    if not checked.verified:
        return None
    attempt = {
        "guess": f"repeat:{item.guess}",
        "intervals": int(item.breaks.size - 1),
        "status": outcome.return_status,
        "objective": outcome.objective,
        "iterations": outcome.iterations,
        "wall_time": outcome.wall_time,
    }
    solver: dict[str, Any] = {
        "backend": "ipopt",
        "linear_solver": "mumps",
        "scheme": options.scheme,
        "repeat": True,
        "history_dependent": False,
        "starts_tried": 1,
        "starts_skipped": [],
        "starts_converged": 1,
        "starts": [attempt],
        "verify_time": checked.verify_time,
        "mesh_refinements": 0,
        "refinement_history": checked.history,
        "clearance_margins": {
            ob.name: float(m) for ob, m in zip(problem.obstacles, item.margins, strict=True)
        },
        "chosen_start": item.guess,
        "swept_keep_outs": [
            ob.name for ob, on in zip(problem.obstacles, item.swept, strict=False) if on
        ],
    }
    return assess(
        problem, options, "optimal", "", traj, item.breaks, solver, list(checked.warnings),
        t_start, outcome, (checked.reports, checked.resim), key, budget,
    )  # fmt: skip
