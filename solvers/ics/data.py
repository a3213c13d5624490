"""Training data for a learned costate model, and training.

Exact data (the default): the BVP is solved for goals spread over the region (Halton points,
the centre first). The centre by collocation, then the indirect method with its barrier
continuation; its collocation objective fixes the barrier weight of the whole model (so that
all samples, the prediction and the polish solve one and the same family of BVPs). Every
other goal is solved by Newton at the final barrier weight, warm-started from the solution of
its nearest solved neighbour; only when that fails, by collocation and the continuation.
Goals are processed in batches of ``batch`` (each warm-started from what is solved before the
batch), so that an ``executor`` (a map, e.g. ``ProcessPoolExecutor.map``) can solve a batch in
parallel; without one they go one by one (batch 1, the nearest neighbour every time).

The paper's way (``mode="forward"``): initial costates sampled around the centre's solution,
integrated forward, final states recorded; the model then maps the final state (6) to the
knots. The perturbations are drawn as lambda(0) + J^+ dx for targets dx over the region
(J = d x(T) / d lambda(0)), which is the only way to land anywhere near the region at all;
with this vehicle most still diverge (see :mod:`solvers.ics`), and those are dropped.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.stats import qmc

from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.ics.model import Activation, IcsModel, fit_model
from solvers.ics.scenario import GoalRegion, circles_of, scenario_dict, scenario_hash, with_goal
from solvers.ics.use import (
    Discretisation,
    ics_forward,
    knot_integrator,
    n_outputs,
    pack_outputs,
)
from solvers.indirect.method import (
    GridShooting,
    IndirectOptions,
    InitialGuess,
    barrier_weight,
    costates_from_plan,
    interp_rows,
    solve_indirect,
)
from solvers.model.problem import Problem, ProblemError, check_problem
from solvers.model.vehicle import N_STATES

FloatArray = NDArray[np.float64]
Executor = Callable[[Callable[[Any], Any], Iterable[Any]], Iterator[Any]]
Mode = Literal["exact", "forward"]

#: Version string recorded in the report.
ICS_VERSION = "1"


@dataclass(frozen=True)
class TrainSettings:
    """How a model is trained.

    Attributes
    ----------
    samples : goals to solve (exact) or costates to sample (forward).
    mode : "exact" (BVP solutions over the region) or "forward" (the paper's sampling).
    hidden : hidden layer widths (the paper: one of 17).
    activation : of the hidden layers.
    knots : M, predicted knot times (must divide segments); 1 = lambda(0) alone.
    segments, substeps, eps_final : the shooting grid and the final barrier weight.
    validation : share of the samples held out for the validation figures (at least 1).
    plan_nodes, plan_starts : the collocation used for the centre (and for fallbacks).
    batch : goals solved per batch (in parallel when an executor is given).
    seed : of the point set's scrambling (forward) and the network's initialisation.
    """

    samples: int = 200
    mode: Mode = "exact"
    hidden: tuple[int, ...] = (17,)
    activation: Activation = "tanh"
    knots: int = 8
    segments: int = 40
    substeps: int = 12
    eps_final: float = 1e-5
    validation: float = 0.2
    plan_nodes: int = 100
    plan_starts: int = 8
    batch: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.samples < 3:
            raise ValueError("expected samples >= 3")
        if self.knots < 1 or self.segments % self.knots:
            raise ValueError(f"knots ({self.knots}) must divide segments ({self.segments})")
        if not 0 < self.validation < 1:
            raise ValueError("expected 0 < validation < 1")


@dataclass
class Sample:
    """One solved goal: its final state (the model input) and z at the knots (12, M)."""

    goal: FloatArray
    final_state: FloatArray
    z_knots: FloatArray
    z_starts: FloatArray  # (12, K): the warm start of its neighbours
    iterations: int
    how: str
    seconds: float
    j_ref: float = 0.0


@dataclass
class TrainingSet:
    samples: list[Sample]
    failed: list[dict[str, Any]] = field(default_factory=list)
    j_ref: float = 0.0
    seconds: float = 0.0


@dataclass(frozen=True)
class _Task:
    problem: Problem
    options: IndirectOptions
    plan_options: PlanOptions
    knots: int
    j_ref: float
    guess: tuple[FloatArray, FloatArray] | None  # neighbour's states, costates at starts


def goal_points(region: GoalRegion, n: int) -> FloatArray:
    """n goals over the region: the centre, then a (deterministic) Halton sequence."""
    pts = qmc.Halton(d=2, scramble=False).random(n)  # first point is the corner (0, 0)
    pts[0] = 0.5
    return region.lo + pts * region.span


def _sample_of(task: _Task, res: Any, how: str, seconds: float, j_ref: float) -> Sample:
    K = task.options.segments
    z = np.vstack([res.states, res.costates])  # (12, K + 1): samples = K + 1
    per = K // task.knots
    return Sample(
        goal=task.problem.goal_array[:2].copy(),
        final_state=res.states[:, -1].copy(),
        z_knots=z[:, :K:per][:, : task.knots].copy(),
        z_starts=z[:, :K].copy(),
        iterations=int(res.iterations),
        how=how,
        seconds=seconds,
        j_ref=j_ref,
    )


def solve_goal(task: _Task) -> Sample | dict[str, Any]:
    """One goal: Newton from the neighbour's solution, else collocation + continuation.
    Returns the sample, or a dict saying why it failed (a picklable top-level function)."""
    t0 = time.perf_counter()
    problem = task.problem
    if task.guess is not None:
        x, lam = task.guess
        guess = InitialGuess(x, lam, task.j_ref, "nearest solved neighbour")
        res = solve_indirect(problem, None, task.options, guess=guess)
        if res.converged:
            return _sample_of(task, res, "neighbour", time.perf_counter() - t0, task.j_ref)
    plan = plan_collocation(problem, task.plan_options)
    if plan.status != "optimal":
        return {"goal": problem.goal[:2], "reason": f"collocation {plan.status}"}
    seg = np.linspace(0.0, problem.horizon, task.options.segments + 1)[:-1]
    lam_t, lam_v = costates_from_plan(plan)
    j_ref = task.j_ref if task.j_ref > 0 else plan.energy.objective
    guess = InitialGuess(
        plan.trajectory.states(seg), interp_rows(seg, lam_t, lam_v), j_ref, "collocation"
    )
    opts = IndirectOptions(
        segments=task.options.segments,
        substeps=task.options.substeps,
        eps_final=task.options.eps_final,
        samples=task.options.samples,
        backoffs=0,
    )
    res = solve_indirect(problem, None, opts, guess=guess)
    if not res.converged:
        return {"goal": problem.goal[:2], "reason": "Newton did not converge"}
    return _sample_of(task, res, "collocation", time.perf_counter() - t0, j_ref)


def exact_data(
    problem: Problem,
    region: GoalRegion,
    settings: TrainSettings,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TrainingSet:
    """BVP solutions for ``settings.samples`` goals over the region (see the module)."""
    t_start = time.perf_counter()
    goals = goal_points(region, settings.samples)
    options = IndirectOptions(
        segments=settings.segments,
        substeps=settings.substeps,
        eps_final=settings.eps_final,
        eps_start=settings.eps_final,
        samples=settings.segments + 1,
        backoffs=0,
    )
    plan_opts = PlanOptions(nodes=settings.plan_nodes, max_starts=settings.plan_starts)
    solved: list[Sample] = []
    failed: list[dict[str, Any]] = []
    valid: list[Problem] = []
    for g in goals:
        p = with_goal(problem, float(g[0]), float(g[1]))
        try:
            check_problem(p)
        except ProblemError as exc:
            failed.append({"goal": [float(g[0]), float(g[1])], "reason": exc.message})
            continue
        valid.append(p)
    if not valid:
        return TrainingSet([], failed, 0.0, time.perf_counter() - t_start)
    mapper: Executor = executor if executor is not None else map
    # the centre first (it fixes the barrier weight and seeds the warm starts), through the
    # executor too, so that no solve runs where the executor is not
    (centre,) = list(
        mapper(solve_goal, [_Task(valid[0], options, plan_opts, settings.knots, 0.0, None)])
    )
    if not isinstance(centre, Sample):
        failed.append(centre)
        return TrainingSet([], failed, 0.0, time.perf_counter() - t_start)
    solved.append(centre)
    j_ref = centre.j_ref
    rest = valid[1:]
    # order by distance from the centre: each batch warm-starts from what is solved already
    rest.sort(key=lambda p: float(np.hypot(*(p.goal_array[:2] - valid[0].goal_array[:2]))))
    batch = max(1, settings.batch if executor is not None else 1)
    for i in range(0, len(rest), batch):
        chunk = rest[i : i + batch]
        tasks = []
        for p in chunk:
            g = p.goal_array[:2]
            near = _nearest(solved, g)
            guess = (near.z_starts[:N_STATES], near.z_starts[N_STATES:])
            tasks.append(_Task(p, options, plan_opts, settings.knots, j_ref, guess))
        for out in mapper(solve_goal, tasks):
            if isinstance(out, Sample):
                solved.append(out)
            else:
                failed.append(out)
        if progress is not None:
            progress(len(solved) + len(failed), len(goals))
    return TrainingSet(solved, failed, j_ref, time.perf_counter() - t_start)


def forward_data(problem: Problem, region: GoalRegion, settings: TrainSettings) -> TrainingSet:
    """The paper's way: costates sampled around the centre's solution, integrated forward."""
    t_start = time.perf_counter()
    centre_set = exact_data(problem, region, TrainSettings(**{**_fields(settings), "samples": 3}))
    if not centre_set.samples:
        return centre_set
    centre = centre_set.samples[0]
    j_ref = centre_set.j_ref
    K, M = settings.segments, 1
    cx, cy = region.centre
    p = with_goal(problem, cx, cy)
    laws = tuple((ob.x.source, ob.y.source) for ob in circles_of(p))
    fn = knot_integrator(p.vehicle, laws, K, settings.substeps, M)
    sh = GridShooting(p, IndirectOptions(segments=K, substeps=settings.substeps))
    w = barrier_weight(settings.eps_final, j_ref, p.horizon)
    T = p.horizon
    fixed = (
        np.arange(K)[None, :] * (T / K),
        np.full((1, K), T / K),
        np.repeat(sh.b[:, None], K, axis=1),
        np.repeat(w[:, None], K, axis=1),
        np.repeat(sh.a2[:, None], K, axis=1),
    )
    lam = ca.MX.sym("lam", N_STATES)
    ends, _, _ = fn(ca.vertcat(ca.DM(p.start_array), lam), *fixed)
    jac = ca.Function("dxT_dlam0", [lam], [ca.jacobian(ends[:N_STATES, -1], lam)])
    lam0 = centre.z_knots[N_STATES:, 0]
    J = np.asarray(jac(lam0))
    rng = np.random.default_rng(settings.seed)
    samples: list[Sample] = []
    failed: list[dict[str, Any]] = []
    per = K // settings.knots
    for _ in range(settings.samples):
        target = np.zeros(N_STATES)
        target[:2] = region.lo + rng.random(2) * region.span - centre.final_state[:2]
        d_lam = np.linalg.lstsq(J, target, rcond=1e-10)[0]
        lam_i = lam0 + d_lam
        z_end, _, _ = fn(np.concatenate([p.start_array, lam_i]), *fixed)
        z_end = np.asarray(z_end)
        starts = np.hstack([np.concatenate([p.start_array, lam_i])[:, None], z_end[:, :-1]])
        if not np.all(np.isfinite(z_end)):
            failed.append({"lambda0": lam_i.tolist(), "reason": "the integration diverged"})
            continue
        samples.append(
            Sample(
                goal=z_end[:2, -1].copy(),
                final_state=z_end[:N_STATES, -1].copy(),
                z_knots=starts[:, ::per][:, : settings.knots].copy(),
                z_starts=starts,
                iterations=0,
                how="forward",
                seconds=0.0,
            )
        )
    return TrainingSet(samples, failed, j_ref, time.perf_counter() - t_start)


def _nearest(solved: list[Sample], goal: FloatArray) -> Sample:
    return min(solved, key=lambda s: float(np.hypot(*(s.goal - goal))))


def _fields(s: TrainSettings) -> dict[str, Any]:
    return {k: getattr(s, k) for k in s.__dataclass_fields__}


def train(
    problem: Problem,
    region: GoalRegion,
    settings: TrainSettings | None = None,
    executor: Executor | None = None,
    model_id: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> IcsModel:
    """Make the training data, fit the model, measure it on held-out samples.

    ``problem``'s goal is ignored (the scenario is everything else). Raises ValueError when
    too few samples could be solved to fit anything.
    """
    st = settings or TrainSettings()
    t0 = time.perf_counter()
    if st.mode == "exact":
        data = exact_data(problem, region, st, executor, progress)
    else:
        data = forward_data(problem, region, st)
    if len(data.samples) < 3:
        reasons = sorted({str(f["reason"]) for f in data.failed})
        raise ValueError(
            f"only {len(data.samples)} of {st.samples} samples could be solved "
            f"({'; '.join(reasons) or 'no reason recorded'})"
        )
    n = len(data.samples)
    n_val = min(n - 2, max(1, round(st.validation * n)))
    rng = np.random.default_rng(st.seed)
    order = rng.permutation(np.arange(1, n))  # the centre always trains
    val_idx = set(order[:n_val].tolist())
    train_s = [s for i, s in enumerate(data.samples) if i not in val_idx]
    val_s = [s for i, s in enumerate(data.samples) if i in val_idx]

    def inputs(ss: list[Sample]) -> FloatArray:
        if st.mode == "exact":
            return np.array([s.goal for s in ss])
        return np.array([s.final_state for s in ss])

    outputs = np.array([pack_outputs(s.z_knots) for s in train_s])
    assert outputs.shape[1] == n_outputs(st.knots)
    t_fit = time.perf_counter()
    model = fit_model(inputs(train_s), outputs, st.hidden, st.activation, seed=st.seed)
    fit_time = time.perf_counter() - t_fit
    disc = Discretisation(st.segments, st.substeps, st.knots, st.eps_final, data.j_ref)
    model.meta = {
        "id": model_id,
        "version": ICS_VERSION,
        "scenario_hash": scenario_hash(problem),
        "scenario": scenario_dict(problem),
        "goal_region": region.as_dict(),
        "mode": st.mode,
        "inputs": "goal (x, y)" if st.mode == "exact" else "final state (6)",
        "outputs": "lambda(0) and z = [x; lambda] at the interior knots",
        "hidden": list(st.hidden),
        "discretisation": disc.as_dict(),
        "samples_requested": st.samples,
        "samples": n,
        "samples_failed": len(data.failed),
        "failures": data.failed[:20],
        "train_samples": len(train_s),
        "validation_samples": len(val_s),
        "data_time": data.seconds,
        "fit_time": fit_time,
        "newton_iterations_mean": float(np.mean([s.iterations for s in data.samples])),
        "warm_starts": {
            h: sum(s.how == h for s in data.samples) for h in ("neighbour", "collocation")
        },
    }
    model.meta["validation"] = validate(model, problem, val_s, st.mode)
    model.meta["training_error"] = validate(model, problem, train_s, st.mode)
    model.meta["train_time"] = time.perf_counter() - t0
    return model


def validate(
    model: IcsModel, problem: Problem, samples: list[Sample], mode: Mode
) -> dict[str, Any]:
    """Terminal error of the integrated prediction and relative output error, per sample."""
    errors, rel = [], []
    for s in samples:
        goal = s.final_state if mode == "forward" else np.concatenate([s.goal, np.zeros(4)])
        p = with_goal(problem, float(goal[0]), float(goal[1]))
        if mode == "forward":
            from dataclasses import replace

            p = replace(p, goal=tuple(float(v) for v in goal))
        fwd = ics_forward(model, p)
        errors.append(float(np.hypot(*(fwd.final_state[:2] - s.final_state[:2]))))
        y = pack_outputs(s.z_knots)
        y_hat = model.predict(goal[: model.n_inputs])
        rel.append(float(np.linalg.norm(y_hat - y)) / max(float(np.linalg.norm(y)), 1e-300))
    finite = [e for e in errors if np.isfinite(e)]
    return {
        "terminal_error_max": max(errors) if errors else None,
        "terminal_error_mean": float(np.mean(finite)) if finite else None,
        "relative_output_error_max": max(rel) if rel else None,
        "diverged": len(errors) - len(finite),
    }
