"""Every obstacle kind through a replanning session of several steps, in process.

The kinds are found by listing the classes of :mod:`solvers.obstacles` that name a ``kind``
(not by a hand-kept list): a new kind without a scenario here fails the first test. Each
scenario plans a start plan that touches its keep-out, then steps from measured states (the
plan's own state with a small offset) warm from the last plan; every ``optimal`` and ``kept``
step is scanned densely at *mission* times against the *mission's* obstacle, with the
distance the start plan required of that kind recomputed from the raw inputs (the law's text
through numpy, the track's samples, sigma's samples, shapely) -- independent of the windows
and of the certificate. A window that forgot a kind's widening or shifted its time wrongly
plans against the wrong keep-out and fails here.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

import solvers.obstacles
from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, plan_collocation
from solvers.interpolant import PiecewisePolynomial
from solvers.model.problem import Problem
from solvers.motion import compile_law, track_coordinates
from solvers.obstacles import Obstacle, Widening, moving_circle, other_vehicle
from solvers.obstacles.moving_zone import MovingZone
from solvers.obstacles.zone import Region, Zone
from solvers.replan import (
    WarmPlan,
    check_boundaries,
    kept_verdict,
    warm_of,
    warm_step,
    window_problem,
)
from tests.problems import double_integrator

#: A scan (m) may read this far inside a keep-out proven in continuous time (float rounding
#: of the scan's own arithmetic).
SCAN_TOLERANCE = 1e-7
STEP_TIMES = (0.8, 1.6, 2.4, 3.2, 4.0)
OFFSET = np.array([0.02, -0.015, 0.0, 0.005, 0.0, 0.0])


def listed_kinds() -> dict[str, type]:
    """Every class of the solvers.obstacles package that names a ``kind``."""
    kinds: dict[str, type] = {}
    for info in pkgutil.iter_modules(solvers.obstacles.__path__):
        module = importlib.import_module(f"solvers.obstacles.{info.name}")
        for obj in vars(module).values():
            kind = getattr(obj, "kind", None)
            if (
                isinstance(obj, type)
                and obj.__module__ == module.__name__
                and isinstance(kind, str)
            ):
                kinds[kind] = obj
    return kinds


@dataclass
class Scenario:
    """A mission with one obstacle of the kind, and the oracle: the margin (m, (n,)) by which
    positions p (2, n) at mission times t (n,) keep what the start plan required (< 0: in)."""

    problem: Problem
    margin: Callable[[np.ndarray, np.ndarray], np.ndarray]


CASE1_T = np.linspace(0.0, 12.0, 25)
CASE1_X, CASE1_Y = 2.1 * CASE1_T, 11 - 2.1 * CASE1_T
SIGMA = 0.5 * np.ones_like(CASE1_T)
K = 2.0


def _case1(ob: Obstacle) -> Problem:
    return Problem(
        (0, 0, 0, 0, 0, 0), (10, 10, 0, 0, 0, 0), 10.0, (ob,), limits=(700.0, None, None)
    )


def _circle_margin(clearance: Callable[[np.ndarray], np.ndarray]) -> Callable:
    def margin(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        centre = np.vstack([2.1 * t, 11 - 2.1 * t])  # the law's text, through numpy
        return np.hypot(*(p - centre)) - clearance(t)

    return margin


def circle() -> Scenario:
    ob = moving_circle("ob1", compile_law("2.1*t"), compile_law("11 - 2.1*t"), 4.0)
    return Scenario(_case1(ob), _circle_margin(lambda t: np.full(t.size, 4.0)))


def track() -> Scenario:
    x, y = track_coordinates(CASE1_T, CASE1_X, CASE1_Y, "constant_velocity")
    ob = moving_circle("ob1", x, y, 4.0)
    return Scenario(_case1(ob), _circle_margin(lambda t: np.full(t.size, 4.0)))


def uncertain_track() -> Scenario:
    x, y = track_coordinates(CASE1_T, CASE1_X, CASE1_Y, "constant_velocity")
    widening = Widening(tuple(CASE1_T), tuple(SIGMA), 0.1, K)
    ob = moving_circle("ob1", x, y, 4.0, widening)
    return Scenario(_case1(ob), _circle_margin(lambda t: 4.0 + K * np.interp(t, CASE1_T, SIGMA)))


def case1_plan() -> PiecewisePolynomial:
    """Another vehicle's plan along case 1's obstacle, (2.1 t, 11 - 2.1 t) (m) on [0, 12] s:
    linear pieces on uneven breaks, 6 state rows (the velocities 2.1 and -2.1 m/s)."""
    breaks = np.array([0.0, 1.7, 4.0, 5.5, 8.25, 10.1, 12.0])
    h = np.diff(breaks)
    coeffs = np.zeros((h.size, 6, 4))
    coeffs[:, 0, 0], coeffs[:, 0, 1] = 2.1 * breaks[:-1], 2.1 * h
    coeffs[:, 1, 0], coeffs[:, 1, 1] = 11 - 2.1 * breaks[:-1], -2.1 * h
    coeffs[:, 3, 0], coeffs[:, 4, 0] = 2.1, -2.1
    return PiecewisePolynomial(breaks, coeffs)


def vehicle() -> Scenario:
    ob = other_vehicle("ob1", case1_plan(), 4.0)
    return Scenario(_case1(ob), _circle_margin(lambda t: np.full(t.size, 4.0)))


def _line(obstacle: Obstacle) -> Problem:
    return Problem((0, 0, 0, 0, 0, 0), (20, 0, 0, 0, 0, 0), 10.0, (obstacle,),
                   vehicle=double_integrator())  # fmt: skip


def zone() -> Scenario:
    wall = box(5, 0.6, 15, 40)

    def margin(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.asarray(shapely.distance(wall, shapely.points(p[0], p[1]))) - 1.0

    return Scenario(_line(Zone("wall", wall, 1.0)), margin)


def region() -> Scenario:
    area = Polygon([(-2, -3), (8, -3), (10, 1), (12, -3), (22, -3), (22, 5), (-2, 5)])

    def margin(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        pts = shapely.points(p[0], p[1])
        edge = np.asarray(shapely.distance(area.boundary, pts)) - 0.5
        return np.where(shapely.covers(area, pts), edge, -1.0)

    return Scenario(_line(Region("region", area, 0.5, ("region",))), margin)


def moving_zone() -> Scenario:
    """A vessel steaming along +x at 0.3 m/s, its keep-out off its port side (y < 0)."""
    frame = box(-3, -5, 3, 0)
    ob = MovingZone("keep", compile_law("10 + 0.3*t"), compile_law("3"), frame, 1.0)

    def margin(p: np.ndarray, t: np.ndarray) -> np.ndarray:
        moved = [box(7 + 0.3 * ti, -2, 13 + 0.3 * ti, 3) for ti in t]  # course 0: no turn
        return (
            np.array([m.distance(shapely.Point(*q)) for m, q in zip(moved, p.T, strict=True)]) - 1.0
        )

    return Scenario(_line(ob), margin)


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "circle": circle,
    "track": track,
    "uncertain_track": uncertain_track,
    "zone": zone,
    "region": region,
    "moving_zone": moving_zone,
    "vehicle": vehicle,
}


def test_every_listed_kind_has_a_session_scenario() -> None:
    kinds = listed_kinds()
    assert {"circle", "zone"} <= kinds.keys()  # the listing finds the kinds at all
    assert kinds.keys() == SCENARIOS.keys(), "a kind without a replanning scenario"


def _scan(states: object, t0: float, horizon: float, margin: Callable) -> float:
    tau = np.linspace(0.0, horizon, 6001)
    p = states(tau)[:2]  # type: ignore[operator]
    return float(np.min(margin(p, tau + t0)))


@pytest.mark.parametrize("kind", sorted(SCENARIOS))
def test_a_session_keeps_each_kinds_keep_out_at_every_step(kind: str) -> None:
    sc = SCENARIOS[kind]()
    options = PlanOptions(nodes=40, max_refinements=1, reuse_solutions=False)
    start = plan_collocation(sc.problem, options, None, Budget(60))
    assert start.status == "optimal", start.message
    warm: WarmPlan | None = warm_of(start, sc.problem, 0.0)
    assert warm is not None
    start_margin = _scan(start.trajectory.states, 0.0, sc.problem.horizon, sc.margin)
    assert start_margin >= -SCAN_TOLERANCE
    assert start_margin < 0.05, "the scenario's start plan must touch its keep-out"
    statuses = []
    for t in STEP_TIMES:
        on_plan = warm.trajectory.states(np.array([t - warm.t0]))[:, 0]
        # measured a little off the plan, on the side away from the keep-out
        moved = [on_plan + s * OFFSET for s in (1.0, -1.0)]
        state = tuple(max(moved, key=lambda s: float(sc.margin(s[:2, None], np.array([t]))[0])))
        window = window_problem(sc.problem, t, state)
        assert [ob.kind for ob in window.obstacles] == [kind]
        check_boundaries(window)
        result = warm_step(window, warm, t, options, Budget(30))
        if result is not None and result.status == "optimal":
            statuses.append("optimal")
            got = _scan(result.trajectory.states, t, window.horizon, sc.margin)
            assert got >= -SCAN_TOLERANCE, (kind, t, got)
            warm = warm_of(result, window, t)
            assert warm is not None
            continue
        if result is not None and result.solver.get("next_margins") is not None:
            grown = np.maximum(warm.margins, result.solver["next_margins"])  # as a session
            warm = replace(warm, margins=grown)
        kept = kept_verdict(warm, window, t, 10.0)
        statuses.append("kept" if kept.proven else "no_plan")
        if kept.proven:
            got = _scan(kept.states, t, window.horizon, sc.margin)
            assert got >= kept.offset - SCAN_TOLERANCE, (kind, t, got)
    assert statuses.count("optimal") >= 2, statuses
