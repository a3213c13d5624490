"""One joint NLP for a small fleet: every vehicle's collocation in one problem, the pairs as rows.

Each vehicle keeps its own Hermite-Simpson transcription of its problem (its obstacles, zones,
limits, current: :class:`solvers.direct.collocation.Transcription`), on one uniform mesh of
``nodes`` intervals over the fleet's common horizon; the NLP stacks their variables, sums their
objectives and adds, for every pair, |p_i - p_j|^2 >= (s_ij (1 + JOINT_MARGIN))^2 at every
constraint point (nodes and midpoints). It starts from a proven fleet (the prioritized plans)
and is solved once by IPOPT (:func:`solvers.direct.backend.solve_composed`).

The joint plans are then proven as any fleet's: each vehicle's plan is assessed as a plan of
its problem with the other vehicles' joint plans as obstacles (certificate, re-simulation,
limits: :func:`solvers.certify.assessment.assess`), and every pair by
:func:`solvers.fleet.pairs.check_pairs`. The joint answer is kept only when all of it is
proven and it costs less than the fleet it started from; otherwise that fleet is returned.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import casadi as ca
import numpy as np

from solvers.budget import Budget
from solvers.certify.assessment import assess
from solvers.direct.backend import NlpOutcome, solve_composed
from solvers.direct.collocation import StructureKey, Transcription, transcription
from solvers.fleet.pairs import check_pairs
from solvers.fleet.prioritized import FleetOutcome
from solvers.fleet.problem import Fleet
from solvers.interpolant import Trajectory
from solvers.obstacles import other_vehicle
from solvers.plan import MethodOptions, Outcome
from solvers.report import SolverReport

#: the pairs' rows keep this fraction more than the separation at the points (the
#: certificate proves the separation itself between them).
JOINT_MARGIN = 0.01


def point_positions(tr: Transcription, w: ca.SX) -> ca.SX:
    """The positions (2, 2n + 1) at the constraint points (nodes, then midpoints) of a
    Hermite-Simpson transcription's variables ``w`` (X, U, Xm, Um, ... in that order)."""
    n = tr.key.intervals
    X = ca.reshape(w[: 6 * (n + 1)], 6, n + 1)
    start = 6 * (n + 1) + 3 * (n + 1)
    Xm = ca.reshape(w[start : start + 6 * n], 6, n)
    return ca.horzcat(X[0:2, :], Xm[0:2, :])


def _compose(
    fleet: Fleet, trs: Sequence[Transcription]
) -> tuple[dict[str, ca.SX], list[slice], list[slice]]:
    """The joint NLP (x, p, f, g): each vehicle's own NLP on fresh symbols, then the pairs'
    rows; the slices of each vehicle's variables and rows."""
    ws, ps, fs, gs, pos = [], [], [], [], []
    w_slices, g_slices = [], []
    i_w = i_g = 0
    for k, tr in enumerate(trs):
        w = ca.SX.sym(f"w{k}", tr.n_w)
        p = ca.SX.sym(f"p{k}", tr.n_p)
        f, g = ca.substitute([tr.J, tr.g], [tr.w, tr.p], [w, p])
        ws.append(w)
        ps.append(p)
        fs.append(f)
        gs.append(g)
        pos.append(point_positions(tr, w))
        w_slices.append(slice(i_w, i_w + tr.n_w))
        g_slices.append(slice(i_g, i_g + tr.n_g))
        i_w, i_g = i_w + tr.n_w, i_g + tr.n_g
    pairs = [ca.sum1((pos[i] - pos[j]) ** 2).T for i, j in fleet.pairs()]
    nlp = {
        "x": ca.vertcat(*ws),
        "p": ca.vertcat(*ps),
        "f": sum(fs[1:], fs[0]),
        "g": ca.vertcat(*gs, *pairs),
    }
    return nlp, w_slices, g_slices


def plan_joint(
    fleet: Fleet, options: Sequence[MethodOptions], budget: Budget, start: FleetOutcome
) -> FleetOutcome:
    """The fleet planned jointly from the proven fleet ``start`` (see the module); ``start``
    itself when the joint answer is not proven or not cheaper (or the horizons differ)."""
    t0 = time.perf_counter()
    horizons = {p.horizon for p in fleet.problems}
    if len(horizons) != 1 or not start.proven:
        return start
    (horizon,) = horizons
    popts = options[0].plan
    breaks = np.linspace(0.0, horizon, popts.nodes + 1)
    trs = [
        transcription(StructureKey.of(p, popts.nodes, "hermite-simpson")) for p in fleet.problems
    ]
    nlp, w_slices, g_slices = _compose(fleet, trs)
    w0, p0, lo_x, hi_x, lo_g, hi_g = [], [], [], [], [], []
    for tr, problem, out in zip(trs, fleet.problems, start.outcomes, strict=True):
        traj = out.plan.trajectory
        w0.append(tr.initial_guess(breaks, traj.states, traj.controls, problem))
        p0.append(tr.parameters(problem, breaks))
        lbx, ubx, lbg, ubg = tr.bounds(problem, breaks)
        lo_x.append(lbx)
        hi_x.append(ubx)
        lo_g.append(lbg)
        hi_g.append(ubg)
    n_points = 2 * popts.nodes + 1
    for i, j in fleet.pairs():
        lo_g.append(np.full(n_points, (fleet.required(i, j) * (1 + JOINT_MARGIN)) ** 2))
        hi_g.append(np.full(n_points, np.inf))
    bounds = (
        np.concatenate(lo_x), np.concatenate(hi_x), np.concatenate(lo_g), np.concatenate(hi_g)
    )  # fmt: skip
    w_start, p_all = np.concatenate(w0), np.concatenate(p0)
    nlp_out = solve_composed(
        f"fleet_joint_{fleet.size}", nlp, w_start, p_all, bounds, budget.remaining()
    )
    if not nlp_out.converged:
        return start
    trajs = [
        tr.trajectory(nlp_out.w[sl], breaks, problem)
        for tr, sl, problem in zip(trs, w_slices, fleet.problems, strict=True)
    ]
    parts = zip(trs, w_slices, g_slices, p0, strict=True)
    own = [_own(nlp_out, sw, sg, tr, p) for tr, sw, sg, p in parts]
    outcomes = tuple(
        assessed(fleet, k, trajs, breaks, options[k], budget, t0, own=own[k])
        for k in range(fleet.size)
    )
    pairs = check_pairs(fleet, [t.states for t in trajs])
    joint = FleetOutcome(
        "joint", start.order, outcomes, pairs, start.swaps,
        start.seconds + time.perf_counter() - t0,
    )  # fmt: skip
    if joint.proven and joint.total_energy < start.total_energy:
        return joint
    return replace(start, seconds=joint.seconds)


def _own(
    out: NlpOutcome, w: slice, g: slice, tr: Transcription, p: np.ndarray
) -> tuple[NlpOutcome, StructureKey]:
    """A vehicle's part of the joint solution: its variables and multipliers as an iterate of
    its own transcription (the pairs' rows left out) with its own objective (``p`` its
    parameters), and that transcription's structure (a replanning step starts from it: its
    primal, and its multipliers where the structure is the step's)."""
    objective = ca.Function("vehicle_objective", [tr.w, tr.p], [tr.J])
    mine = float(objective(out.w[w], p))
    part = replace(out, w=out.w[w], lam_x=out.lam_x[w], lam_g=out.lam_g[g], objective=mine)
    return part, tr.key


def assessed(
    fleet: Fleet,
    k: int,
    trajs: Sequence[Trajectory],
    breaks: np.ndarray,
    opts: MethodOptions,
    budget: Budget,
    t0: float,
    message: str = "joint NLP converged",
    own: tuple[NlpOutcome, StructureKey] | None = None,
) -> Outcome:
    """Vehicle k's plan among ``trajs`` (the fleet's, on the mesh ``breaks``) assessed as a
    plan of its problem with the other vehicles' plans as obstacles. ``own``: its NLP
    iterate on its own transcription, and that structure (what a replanning step starts
    from); None when there is none."""
    nlp, key = own if own is not None else (None, None)
    problem = fleet.problems[k]
    others = tuple(
        other_vehicle(fleet.names[i], t.states, fleet.required(i, k))
        for i, t in enumerate(trajs)
        if i != k
    )
    full = replace(problem, obstacles=(*problem.obstacles, *others))
    result = assess(
        full, opts.plan, "optimal", message, trajs[k],
        breaks, SolverReport(), [], t0, nlp, key=key, budget=budget,
    )  # fmt: skip
    return Outcome("collocation", result, full, result)
