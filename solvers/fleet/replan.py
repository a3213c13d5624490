"""Receding steps of a fleet: every vehicle replanned from its measured state, proven as a whole.

A fleet's session plans the fleet once (:func:`solvers.fleet.plan_fleet`); each update then
brings the mission time ``t`` and the measured states (a vehicle not measured is where its
plan has it at ``t``). A step (:func:`fleet_step`) plans every vehicle's window
(:func:`solvers.replan.window_problem`, on the local time ``tau = t' - t``) by priorities, in
the order the fleet was planned in: each vehicle warm from its previous plan
(:func:`solvers.replan.warm_step`) among the shared obstacles and, as moving keep-outs, the
new plans of the vehicles before it (:func:`solvers.obstacles.other_vehicle`). Each plan is
verified as any step's, then every pair is proven apart on the new plans
(:func:`solvers.fleet.pairs.check_pairs`): the step is ``optimal`` only when all of it holds.

When no new fleet plan is proven, the previous plans' remainders may be kept
(:func:`fleet_kept`): each vehicle's remainder proven clear of the updated shared keep-outs
grown by its offset (the measured position's distance from its plan,
:func:`solvers.replan.kept_verdict`), and every pair proven apart by their separation plus
both offsets (two vehicles that each stay within their offset of their plans are then at
least the separation apart). Nothing here imports the service.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.fleet.pairs import PairReport, check_pair
from solvers.fleet.prioritized import FleetOutcome
from solvers.fleet.problem import Fleet
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import Problem
from solvers.obstacles import other_vehicle
from solvers.replan import (
    MIN_REMAINDER,
    Kept,
    WarmPlan,
    kept_verdict,
    warm_of,
    warm_step,
    window_problem,
)
from solvers.result import PlanResult

#: the least share (s) of a step's budget one vehicle's solve gets.
MIN_VEHICLE_SHARE = 0.02


@dataclass(frozen=True)
class FleetWarm:
    """A fleet session's last proven plans.

    Attributes
    ----------
    order : the order the vehicles are planned in (indices into the fleet).
    plans : each vehicle's warm plan (fleet order), planned among the shared obstacles and
        the vehicles before it (or, for a joint start, all the others).
    """

    order: tuple[int, ...]
    plans: tuple[WarmPlan, ...]

    def position(self, k: int, t: float) -> tuple[float, ...]:
        """Vehicle k's planned state (6,) at mission time ``t`` (s; held at its goal after
        its arrival)."""
        warm = self.plans[k]
        local = min(max(t - warm.t0, 0.0), float(warm.breaks[-1]))
        return tuple(float(v) for v in warm.trajectory.states(np.array([local]))[:, 0])


def warm_fleet(outcome: FleetOutcome, keep_margin: float = 0.0) -> FleetWarm | None:
    """The warm plans of a proven fleet (planned from mission time 0), every clearance margin
    at least ``keep_margin`` (m); None when the fleet is not proven."""
    if not outcome.proven:
        return None
    plans = []
    for o in outcome.outcomes:
        warm = warm_of(o.tracked, o.problem, 0.0)
        if warm is None:
            return None
        plans.append(_floored(warm, keep_margin))
    return FleetWarm(outcome.order, tuple(plans))


def _floored(warm: WarmPlan, keep_margin: float) -> WarmPlan:
    if not warm.margins.size or keep_margin <= 0:
        return warm
    return replace(warm, margins=np.maximum(warm.margins, keep_margin))


@dataclass
class FleetStep:
    """One step's plans.

    Attributes
    ----------
    results : each vehicle's result (fleet order; None for a vehicle not planned: the step
        stopped at an earlier one's failure or the budget).
    windows : each vehicle's window as it was planned (the shared obstacles, then the
        vehicles before it), local time 0 = mission time ``t``.
    pairs : every pair's proof on the new plans (empty unless every vehicle was planned).
    failure : what is not proven (None when all of it is).
    warm : the new warm plans when all of it is proven.
    """

    results: list[PlanResult | None]
    windows: list[Problem]
    pairs: tuple[PairReport, ...] = ()
    failure: str | None = None
    warm: FleetWarm | None = None
    seconds: float = 0.0

    @property
    def proven(self) -> bool:
        return self.failure is None and self.warm is not None


def fleet_step(
    fleet: Fleet,
    warm: FleetWarm | None,
    order: Sequence[int],
    t: float,
    options: PlanOptions,
    budget: Budget,
    identities: Sequence[Sequence[Hashable]] = (),
    keep_margin: float = 0.0,
) -> FleetStep:
    """Plan the windows ``fleet.problems`` (each vehicle's window at mission time ``t``, its
    shared obstacles only) by priorities in ``order`` (see the module) within ``budget``;
    ``identities`` per vehicle the mission identities of its shared obstacles.

    ``keep_margin`` (m): the room a plan keeps so that it can be kept from a measured state
    up to that far off it. Every clearance margin of the warm plans is at least it, and to a
    vehicle the ones before it are keep-outs of their separation plus it: with its margin, a
    pair is planned at least the separation plus twice the keep margin apart, the room
    :func:`fleet_kept` needs for two offsets."""
    t0 = time.perf_counter()
    n = fleet.size
    step = FleetStep([None] * n, list(fleet.problems))
    done: list[int] = []
    for pos, k in enumerate(order):
        window = fleet.problems[k]
        others = tuple(  # the separation and the keep margin: see fleet_step
            other_vehicle(
                fleet.names[i], _states(step.results[i]), fleet.required(i, k) + keep_margin
            )
            for i in done
        )
        full = replace(window, obstacles=(*window.obstacles, *others))
        step.windows[k] = full
        share = Budget(max(MIN_VEHICLE_SHARE, budget.remaining() / (n - pos)))
        previous = warm.plans[k] if warm is not None else None
        result: PlanResult | None
        if previous is None:
            result = plan_collocation(full, options, None, share)
        else:
            result = warm_step(full, previous, t, options, share)
        budget.cuts.extend(share.cuts)
        step.results[k] = result
        if result is None or result.status != "optimal":
            what = "no IPOPT run could start in time" if result is None else result.message
            status = "time_limit" if result is None else result.status
            step.failure = f"vehicle {fleet.names[k]!r}: {status}: {what}"
            step.seconds = time.perf_counter() - t0
            return step
        done.append(k)
    step.pairs = _step_pairs(fleet, step, order)
    failures = [f for p in step.pairs if (f := p.failure()) is not None]
    if failures:
        step.failure = "; ".join(failures)
    else:
        step.warm = _warm_step_plans(step, order, t, identities, keep_margin)
        if step.warm is None:
            step.failure = "a vehicle's plan has no NLP solution to start the next step from"
    step.seconds = time.perf_counter() - t0
    return step


def _step_pairs(fleet: Fleet, step: FleetStep, order: Sequence[int]) -> tuple[PairReport, ...]:
    """Every pair's proof on a step's plans (all ``optimal``). The vehicle planned later in a
    pair had the other's new plan among its obstacles, a keep-out of the pair's separation
    plus the keep margin, and its certificate proved it: the same branch and bound on the
    same two polynomials, with a larger radius, over its window. That proof is the pair's
    when its window is the longer one (the other is held at its goal after its end);
    otherwise the pair is proven on its own (:func:`solvers.fleet.pairs.check_pair`)."""
    position = {k: p for p, k in enumerate(order)}
    names, out = fleet.names, []
    for i, j in fleet.pairs():
        first, later = sorted((i, j), key=position.__getitem__)
        a, b = _states(step.results[i]), _states(step.results[j])
        required = fleet.required(i, j)
        window = step.windows[later]
        shared = len(window.obstacles) - position[later]  # the vehicles before it come last
        report = _result(step.results[later]).clearance[shared + position[first]]
        covers = window.horizon >= step.windows[first].horizon and report.satisfied
        if covers and report.name == names[first]:
            out.append(replace(PairReport.of(names[i], names[j], report), required=required))
        else:
            out.append(check_pair(names[i], a, names[j], b, required))
    return tuple(out)


def _result(result: PlanResult | None) -> PlanResult:
    assert result is not None  # every vehicle of a step was planned before its pairs
    return result


def _states(result: PlanResult | None) -> PiecewisePolynomial:
    assert result is not None  # a vehicle before another was planned first
    return result.trajectory.states


def _warm_step_plans(
    step: FleetStep,
    order: Sequence[int],
    t: float,
    identities: Sequence[Sequence[Hashable]],
    keep_margin: float,
) -> FleetWarm | None:
    """The step's warm plans, each's certificate stored under its shared obstacles' mission
    identities (the other vehicles' under their own data: new every step)."""
    plans = []
    for k, (result, window) in enumerate(zip(step.results, step.windows, strict=True)):
        assert result is not None
        ids: list[Hashable] = [ob.identity() for ob in window.obstacles]
        if k < len(identities):
            ids[: len(identities[k])] = list(identities[k])
        warm = warm_of(result, window, t, ids)
        if warm is None:
            return None
        plans.append(_floored(warm, keep_margin))
    return FleetWarm(tuple(order), tuple(plans))


@dataclass
class FleetKept:
    """Whether the previous plans' remainders may be kept (:func:`fleet_kept`).

    Attributes
    ----------
    proven : every remainder and every pair proven.
    reason : why not (empty when proven).
    vehicles : each vehicle's :class:`solvers.replan.Kept` (fleet order; its states and
        controls the remainder from local time 0 = mission time t).
    pairs : every pair's proof on the remainders, each separation grown by both offsets.
    """

    proven: bool
    reason: str
    vehicles: list[Kept] = field(default_factory=list)
    pairs: tuple[PairReport, ...] = ()


def fleet_kept(
    warm: FleetWarm | None,
    fleet: Fleet,
    t: float,
    time_limit: float,
    identities: Sequence[Sequence[Hashable]] = (),
) -> FleetKept:
    """Whether the remainders of ``warm`` from mission time ``t`` may be kept for the windows
    ``fleet.problems`` (shared obstacles only; see the module), within ``time_limit`` s."""
    if warm is None:
        return FleetKept(False, "there is no previous fleet plan to keep")
    deadline = time.perf_counter() + time_limit
    out = FleetKept(False, "")
    reasons = []
    for k, window in enumerate(fleet.problems):
        ids = identities[k] if k < len(identities) else None
        left = max(0.0, deadline - time.perf_counter()) / (fleet.size - k + 1)
        kept = kept_verdict(warm.plans[k], window, t, left, ids)
        out.vehicles.append(kept)
        if not kept.proven:
            reasons.append(f"vehicle {fleet.names[k]!r}: {kept.reason}")
    if reasons:
        out.reason = "; ".join(reasons)
        return out
    names = fleet.names
    left = max(0.0, deadline - time.perf_counter())
    pairs = []
    for i, j in fleet.pairs():
        a, b = out.vehicles[i], out.vehicles[j]
        assert a.states is not None and b.states is not None
        grown = fleet.required(i, j) + a.offset + b.offset
        pairs.append(check_pair(names[i], a.states, names[j], b.states, grown, left))
    out.pairs = tuple(pairs)
    failures = [f for p in out.pairs if (f := p.failure()) is not None]
    if failures:
        out.reason = "the pairs, each separation grown by both offsets: " + "; ".join(failures)
        return out
    out.proven = True
    return out


def measured_apart(fleet: Fleet) -> str | None:
    """What is wrong when two windows' starts (the measured positions) are closer than their
    separation (None when every pair is apart)."""
    for i, j in fleet.pairs():
        a, b = fleet.problems[i].start, fleet.problems[j].start
        d = math.hypot(a[0] - b[0], a[1] - b[1])
        if d < fleet.required(i, j):
            return (
                f"vehicles {fleet.names[i]!r} and {fleet.names[j]!r} are {d:.6g} m apart, "
                f"closer than their separation {fleet.required(i, j):g} m"
            )
    return None


def settled_fleet(
    fleet: Fleet, warm: FleetWarm, options: PlanOptions, keep_margin: float, seconds: float
) -> FleetWarm:
    """The mission planned again from its start as a step (warm from ``warm``, on the mesh of
    ``options``) with the keep margin (:func:`fleet_step`): plans that can be kept from
    measured states a little off them. ``warm`` itself when that is not proven in time."""
    windows = tuple(window_problem(p, 0.0, p.start) for p in fleet.problems)
    ids = tuple(tuple(ob.identity() for ob in p.obstacles) for p in fleet.problems)
    step = fleet_step(
        replace(fleet, problems=windows), warm, warm.order, 0.0, options, Budget(seconds),
        ids, keep_margin,
    )  # fmt: skip
    return step.warm if step.proven and step.warm is not None else warm


def fleet_windows(
    fleet: Fleet, t: float, states: Sequence[tuple[float, ...]]
) -> tuple[Fleet, tuple[bool, ...]]:
    """The fleet's windows at mission time ``t`` from ``states`` (each (6,)), and which
    vehicles had arrived: a vehicle past its arrival time holds its goal until the last
    arrival (its window a station keeping to the goal at the fleet's last arrival time, on
    which its keep-outs are not yet proven). ReplanError when t is past the last arrival."""
    last = max(p.horizon for p in fleet.problems)
    windows, arrived = [], []
    for mission, state in zip(fleet.problems, states, strict=True):
        done = t >= mission.horizon - MIN_REMAINDER
        held = replace(mission, horizon=last) if done else mission
        windows.append(window_problem(held, t, state))
        arrived.append(done)
    return replace(fleet, problems=tuple(windows)), tuple(arrived)
