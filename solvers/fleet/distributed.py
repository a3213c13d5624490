"""A distributed fleet: decoupled sequential convex programming on buffered half-planes.

Each vehicle solves only its own NLP, and the solves of one iteration are independent, so
they run side by side (a process pool, a Dask cluster) through a ``mapper``. The scheme (the
buffered Voronoi cells of Zhou, Wang, Bandyopadhyay and Schwager, 2017, in time, as in the
decoupled incremental sequential convex programming of Chen, Cutler and How, 2015): from a
start (the vehicles' plans alone, or a prioritized fleet), iterate

* for every pair (i, j) and constraint point t_k (the Hermite-Simpson nodes and midpoints of
  one uniform mesh of ``nodes`` intervals), the previous iterate's positions give the midpoint
  m_ijk = (p_i + p_j) / 2 and the unit normal n_ijk = (p_i - p_j) / |p_i - p_j|;
* every vehicle i solves its own transcription (:class:`solvers.direct.collocation.
  Transcription`: its obstacles, zones, limits, current) with, for every other vehicle j and
  point k, the linear row n_ijk . (p_i(t_k) - m_ijk) >= s_ij (1 + :data:`MARGIN`) / 2. Vehicle
  j keeps the opposite half-plane (n_jik = -n_ijk, one midpoint), so when both keep theirs the
  pair is at least s_ij (1 + MARGIN) apart at every point whatever the other did;
* stop when no position moved more than ``tolerance`` (m) or the fleet's energy changed by
  less than :data:`ENERGY_TOLERANCE`, or after ``iterations``, or when the budget is spent.

The rows' normals and offsets are NLP *parameters*: a vehicle's solver is built once per
structure (its transcription's key and its number of others) in each process and reused by
every iteration (:func:`solvers.direct.backend.solve_parametric`). A task
(:class:`VehicleTask`) and its answer are plain picklable data and :func:`solve_vehicle` a
top-level function, so any map-like callable runs them: the builtin ``map`` (the default,
sequential), ``ProcessPoolExecutor.map`` (:func:`process_pool`: one BLAS/OpenMP thread per
worker), or a Dask ``Client``'s map and gather.

The last iterate's plans are then proven as the joint NLP's (:func:`solvers.fleet.joint.
assessed`: each vehicle among the others' plans as obstacles; every pair by
:func:`solvers.fleet.pairs.check_pairs`), and when they are not, the iterate before it. The
answer is kept only when all of it is proven and, when the start was proven, it costs less;
otherwise the start is returned.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from solvers.budget import Budget
from solvers.direct.backend import NlpOutcome, solve_parametric
from solvers.direct.collocation import StructureKey, Transcription, transcription
from solvers.fleet.joint import assessed, point_positions
from solvers.fleet.pairs import check_pairs
from solvers.fleet.prioritized import FleetOutcome
from solvers.fleet.problem import Fleet
from solvers.model.problem import Problem
from solvers.plan import MethodOptions

FloatArray = NDArray[np.float64]

#: the half-planes keep each vehicle this fraction more than half the separation from the
#: midpoint (the certificate proves the separation itself between the points).
MARGIN = 0.01
#: iterations at most.
ITERATIONS = 20
#: the iterations stop when no position at a point moved more than this (m) ...
TOLERANCE = 0.01
#: ... or the fleet's energy changed by less than this fraction.
ENERGY_TOLERANCE = 1e-3
#: the iterates proven, the last first, before the start is returned.
PROOF_TRIES = 2
#: the least time (s) a vehicle's solve gets.
MIN_SOLVE = 0.5
#: BLAS/OpenMP thread counts set to 1 in a worker process.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class VehicleTask:
    """One vehicle's solve in one iteration (picklable).

    Attributes
    ----------
    problem : the vehicle's own problem (its shared obstacles; no other vehicle).
    nodes : mesh intervals n of the uniform mesh over its horizon.
    w0 : shape (n_w,), the start of its NLP (its previous iterate).
    normals : shape (m, 2, 2n + 1), the unit normals n_ijk of its m others at the constraint
        points (nodes, then midpoints).
    offsets : shape (m, 2n + 1), n_ijk . m_ijk + s_ij (1 + MARGIN) / 2 (m).
    max_wall_time : the solve's time limit (s).
    """

    problem: Problem
    nodes: int
    w0: FloatArray
    normals: FloatArray
    offsets: FloatArray
    max_wall_time: float


@dataclass(frozen=True)
class VehicleAnswer:
    """What a vehicle's solve answers: its NLP vector ``w`` (n_w,), its objective (N^2 s),
    IPOPT's status, whether it converged, its wall time (s), and the run as an iterate of the
    vehicle's own transcription (its multipliers without the half-plane rows': what a
    replanning step starts from)."""

    w: FloatArray
    objective: float
    status: str
    converged: bool
    seconds: float
    own: NlpOutcome | None = None


Mapper = Callable[[Callable[[VehicleTask], VehicleAnswer], Iterable[VehicleTask]], Iterable[Any]]


def _key(problem: Problem, nodes: int) -> StructureKey:
    return StructureKey.of(problem, nodes, "hermite-simpson")


def _half_plane_nlp(key: StructureKey, others: int) -> dict[str, ca.SX]:
    """The vehicle's NLP with its half-plane rows last: parameters [its own; normals' x
    (others * P); normals' y; offsets], P = 2n + 1 points, o-major."""
    tr = transcription(key)
    pos = point_positions(tr, tr.w)
    n_rows = others * int(pos.shape[1])
    q = ca.SX.sym("half_planes", 3 * n_rows)
    px, py = ca.repmat(pos[0, :].T, others, 1), ca.repmat(pos[1, :].T, others, 1)
    rows = q[:n_rows] * px + q[n_rows : 2 * n_rows] * py - q[2 * n_rows :]
    return {"x": tr.w, "p": ca.vertcat(tr.p, q), "f": tr.J, "g": ca.vertcat(tr.g, rows)}


def solve_vehicle(task: VehicleTask) -> VehicleAnswer:
    """One vehicle's NLP with its half-plane rows (a top-level function: a worker runs it)."""
    key = _key(task.problem, task.nodes)
    tr = transcription(key)
    others = int(task.normals.shape[0])
    breaks = np.linspace(0.0, task.problem.horizon, task.nodes + 1)
    lbx, ubx, lbg, ubg = tr.bounds(task.problem, breaks)
    rows = others * (2 * task.nodes + 1)
    q = np.concatenate(
        [task.normals[:, 0].ravel(), task.normals[:, 1].ravel(), task.offsets.ravel()]
    )
    p = np.concatenate([tr.parameters(task.problem, breaks), q])
    bounds = (
        lbx,
        ubx,
        np.concatenate([lbg, np.zeros(rows)]),
        np.concatenate([ubg, np.full(rows, np.inf)]),
    )
    out = solve_parametric(
        ("half-planes", key, others),
        f"fleet_half_planes_{task.nodes}_{others}",
        lambda: _half_plane_nlp(key, others),
        task.w0, p, bounds, task.max_wall_time,
    )  # fmt: skip
    own = replace(out, lam_g=out.lam_g[: tr.n_g])
    return VehicleAnswer(
        out.w, out.objective, out.return_status, out.converged, out.wall_time, own
    )  # fmt: skip


def one_thread() -> None:
    """A worker process's initializer: one BLAS/OpenMP thread (the machine's cores are the
    workers'), by the environment and, for libraries loaded already, by threadpoolctl."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]
    except ImportError:  # pragma: no cover - threadpoolctl comes with the dependencies
        return
    threadpool_limits(1)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` fresh (spawned) processes of one BLAS thread each; its ``map``
    is a mapper. The caller shuts it down."""
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(workers, mp_context=context, initializer=one_thread)


def positions(tr: Transcription, w: FloatArray) -> FloatArray:
    """The positions (2, 2n + 1) at the constraint points (nodes, then midpoints) of ``w``."""
    parts = tr._split(w)
    return np.hstack([parts["X"][:2], parts["Xm"][:2]])


def _passing_side(fleet: Fleet, i: int, j: int) -> FloatArray:
    """The unit vector (2,) to the right of i's course relative to j's (start to goal), the
    side i passes j on when their plans meet (both keep right: n_ji = -n_ij)."""
    pi, pj = fleet.problems[i], fleet.problems[j]
    rel = np.subtract(pi.goal[:2], pi.start[:2]) - np.subtract(pj.goal[:2], pj.start[:2])
    if float(np.hypot(*rel)) < 1e-9:  # one course: apart along the starts' line instead
        rel = np.array([[0.0, -1.0], [1.0, 0.0]]) @ np.subtract(pi.start[:2], pj.start[:2])
    side = np.array([rel[1], -rel[0]])
    return side / max(float(np.hypot(*side)), 1e-12)


def half_planes(
    fleet: Fleet,
    i: int,
    pos: Sequence[FloatArray],
    margin: float = MARGIN,
    keep_right: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """Vehicle i's rows against every other j (in the fleet's order): the normals (m, 2, P)
    and offsets (m, P) of n_ijk . p_i(t_k) >= n_ijk . m_ijk + s_ij (1 + margin) / 2, from
    the points' positions ``pos`` (each (2, P), m).

    With ``keep_right`` (a start whose pairs meet: the vehicles alone), n is the direction of
    d + s_ij max(0, 2 - |d| / s_ij) r, d = p_i - p_j and r the side i passes j on
    (:func:`_passing_side`): where two plans meet, d flips as they cross, and half-planes
    along d alone would ask each to jump across the other; turned towards r they pass."""
    normals, offsets = [], []
    for j in range(fleet.size):
        if j == i:
            continue
        s_ij = fleet.required(i, j)
        d = pos[i] - pos[j]
        if keep_right:
            weight = s_ij * np.maximum(0.0, 2.0 - np.hypot(d[0], d[1]) / s_ij)
            d = d + weight * _passing_side(fleet, i, j)[:, None]
        dist = np.hypot(d[0], d[1])
        side = _passing_side(fleet, i, j)
        n = np.where(dist > 1e-9, d / np.maximum(dist, 1e-12), side[:, None])
        mid = (pos[i] + pos[j]) / 2
        normals.append(n)
        offsets.append(np.sum(n * mid, axis=0) + s_ij * (1 + margin) / 2)
    return np.array(normals), np.array(offsets)


def _proven(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    trs: Sequence[Transcription],
    ws: Sequence[FloatArray],
    start: FleetOutcome,
    t0: float,
    owns: Sequence[NlpOutcome | None] = (),
) -> FleetOutcome:
    """The iterate ``ws`` proven as the joint NLP's plans are (see the module); ``owns`` each
    vehicle's run that made its ``w`` (None for a start's), kept with its plan."""
    nodes = options[0].plan.nodes
    breaks = np.linspace(0.0, fleet.problems[0].horizon, nodes + 1)
    trajs = [tr.trajectory(w, breaks, p) for tr, w, p in zip(trs, ws, fleet.problems, strict=True)]
    message = "distributed half-planes converged"
    runs = list(owns) or [None] * fleet.size
    outcomes = tuple(
        assessed(fleet, k, trajs, breaks, options[k], budget, t0, message, _own(runs[k], trs[k]))
        for k in range(fleet.size)
    )
    pairs = check_pairs(fleet, [t.states for t in trajs])
    seconds = start.seconds + time.perf_counter() - t0
    return FleetOutcome("distributed", start.order, outcomes, pairs, start.swaps, seconds)


def _own(run: NlpOutcome | None, tr: Transcription) -> tuple[NlpOutcome, StructureKey] | None:
    return None if run is None else (run, tr.key)


#: One iterate: each vehicle's NLP vector, and the run that made it (None for the start's).
Iterate = tuple[list[FloatArray], list[NlpOutcome | None]]


def iterate(
    fleet: Fleet,
    nodes: int,
    budget: Budget,
    start: FleetOutcome,
    mapper: Mapper = map,
    iterations: int = ITERATIONS,
    tolerance: float = TOLERANCE,
) -> list[Iterate]:
    """The iterates (per iteration each vehicle's NLP vector and the run that made it; the
    start first) of the half-plane scheme from ``start``'s plans (see the module)."""
    breaks = np.linspace(0.0, fleet.problems[0].horizon, nodes + 1)
    trs = [transcription(_key(p, nodes)) for p in fleet.problems]
    ws = [
        tr.initial_guess(breaks, o.plan.trajectory.states, o.plan.trajectory.controls, p)
        for tr, o, p in zip(trs, start.outcomes, fleet.problems, strict=True)
    ]
    owns: list[NlpOutcome | None] = [None] * fleet.size
    history: list[Iterate] = [(ws, owns)]
    energy = math.inf
    costs = [o.plan.energy.objective for o in start.outcomes]
    keep_right = not all(p.satisfied for p in start.pairs)
    for step in range(iterations):
        if budget.expired():
            break
        pos = [positions(tr, w) for tr, w in zip(trs, ws, strict=True)]
        limit = max(MIN_SOLVE, budget.remaining() / (2 * fleet.size))
        tasks = []
        for i, problem in enumerate(fleet.problems):
            normals, offsets = half_planes(fleet, i, pos, keep_right=keep_right and step == 0)
            tasks.append(VehicleTask(problem, nodes, ws[i], normals, offsets, limit))
        answers = list(mapper(solve_vehicle, tasks))
        if not any(a.converged for a in answers):
            break
        ws = [a.w if a.converged else w for a, w in zip(answers, ws, strict=True)]
        owns = [a.own if a.converged else o for a, o in zip(answers, owns, strict=True)]
        costs = [a.objective if a.converged else c for a, c in zip(answers, costs, strict=True)]
        history.append((ws, owns))
        moved = max(
            float(np.max(np.abs(positions(tr, w) - p)))
            for tr, w, p in zip(trs, ws, pos, strict=True)
        )
        last, energy = energy, float(sum(costs))
        if moved < tolerance or abs(energy - last) < ENERGY_TOLERANCE * energy:
            break
    return history


def plan_distributed(
    fleet: Fleet,
    options: Sequence[MethodOptions],
    budget: Budget,
    start: FleetOutcome,
    mapper: Mapper = map,
    iterations: int = ITERATIONS,
) -> FleetOutcome:
    """The fleet planned by buffered half-planes from ``start`` (see the module), the
    per-vehicle solves of an iteration run by ``mapper``; ``start`` itself when no iterate is
    proven (or, ``start`` proven, none is cheaper), or when the horizons differ."""
    t0 = time.perf_counter()
    if len({p.horizon for p in fleet.problems}) != 1:
        return start
    nodes = options[0].plan.nodes
    trs = [transcription(_key(p, nodes)) for p in fleet.problems]
    history = iterate(fleet, nodes, budget, start, mapper, iterations)
    tried = replace(start, seconds=start.seconds + time.perf_counter() - t0)
    for ws, owns in list(reversed(history[1:]))[:PROOF_TRIES]:
        if budget.expired():
            break
        out = _proven(fleet, options, budget, trs, ws, start, t0, owns)
        tried = replace(start, seconds=out.seconds)
        if out.proven and (not start.proven or out.total_energy < start.total_energy):
            return out
    return tried
