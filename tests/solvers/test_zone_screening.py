"""The full-mesh NLP among zones keeps only the convex pieces near the screened candidates'
paths; the certificate measures every piece. Checked against the same plan with every piece
in its NLP, by an independent shapely scan of the whole zones, with a screening so tight
that the plan must put the pieces back, and for an exact repeat.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

import solvers.obstacles.zone as zone_module
from solvers.direct.planner import REPEATS, PlanOptions, plan_collocation
from solvers.model.problem import Problem
from solvers.obstacles.zone import Region, Zone
from tests.problems import double_integrator

WALL = box(5, 0.6, 15, 40)
FAR = Polygon([(40, -30), (60, -30), (60, -10), (50, -5), (40, -10)])  # two or more pieces
AREA = box(-10, -40, 70, 45)


def problem() -> Problem:
    zones = (
        Zone("wall", WALL, 1.0, ("zones", 0)),
        Zone("far", FAR, 1.0, ("zones", 1)),
        Region("region", AREA, 0.5, ("region",)),
    )
    return Problem((0, 0, 0, 0, 0, 0), (20, 0, 0, 0, 0, 0), 10.0, zones,
                   vehicle=double_integrator())  # fmt: skip


def scan(result: object, p: Problem) -> float:
    """The least margin (m) of the plan's dense samples from every zone, the whole of it."""
    t = np.linspace(0.0, p.horizon, 8001)
    xy = result.trajectory.states(t)[:2]  # type: ignore[attr-defined]
    pts = shapely.points(xy[0], xy[1])
    margins = [np.asarray(shapely.distance(WALL, pts)) - 1.0,
               np.asarray(shapely.distance(FAR, pts)) - 1.0,
               np.where(shapely.covers(AREA, pts),
                        np.asarray(shapely.distance(AREA.boundary, pts)) - 0.5, -1.0)]  # fmt: skip
    return float(min(np.min(m) for m in margins))


OPTIONS = PlanOptions(nodes=60, reuse_solutions=False)


def test_far_pieces_are_left_out_and_the_plan_is_the_same(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    p = problem()
    screened = plan_collocation(p, OPTIONS)
    assert screened.status == "optimal", screened.message
    assert screened.planned is not None
    kept = {ob.name: len(ob.pieces) for ob in screened.planned}
    whole = {ob.name: len(ob.pieces) for ob in p.obstacles}
    assert kept["far"] == 0 < whole["far"] and kept["region"] < whole["region"]
    assert kept["wall"] == whole["wall"]
    assert scan(screened, p) >= -1e-6
    assert {r.name for r in screened.clearance} == {"wall", "far", "region"}
    monkeypatch.setattr(zone_module, "SCREEN_REACH", 1e9)  # every piece in the NLP
    every = plan_collocation(p, OPTIONS)
    assert every.status == "optimal" and every.planned is None
    assert screened.nlp is not None and every.nlp is not None
    assert screened.nlp.w.size < every.nlp.w.size
    assert screened.energy.objective == pytest.approx(every.energy.objective, rel=1e-6)


def test_a_screening_too_tight_puts_the_pieces_back(monkeypatch: pytest.MonkeyPatch) -> None:
    """No piece within reach of the coarse path (it keeps its clearance): the screened NLP has
    no zone rows, its plan cuts through the wall and is not proven, and the plan is made
    again among every piece."""
    monkeypatch.setattr(zone_module, "SCREEN_FACTOR", 0.0)
    monkeypatch.setattr(zone_module, "SCREEN_REACH", 0.0)
    p = problem()
    result = plan_collocation(p, OPTIONS)
    assert result.status == "optimal", result.message
    assert result.planned is None  # planned among every piece in the end
    assert scan(result, p) >= -1e-6


def test_an_exact_repeat_is_confirmed_in_the_screened_nlp() -> None:
    REPEATS.clear()
    p = problem()
    options = PlanOptions(nodes=60, reuse_solutions=True)
    first = plan_collocation(p, options)
    again = plan_collocation(p, options)
    assert first.status == again.status == "optimal"
    assert again.solver["starts"][0]["guess"].startswith("repeat:")
    assert first.nlp is not None and again.nlp is not None
    assert again.nlp.w.size == first.nlp.w.size  # the screened NLP, warm from its solution
    assert again.planned == first.planned
    assert again.energy.objective == pytest.approx(first.energy.objective, rel=1e-12)
    assert scan(again, p) >= -1e-6
