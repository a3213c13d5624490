"""A stand-on vehicle's course keeping (rule 17): the cost on leaving a straight course at
constant speed (:class:`solvers.model.problem.CourseKeeping`) in both transcriptions, the
energy reported without it, and its window in a replanning step."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from schemas.plan import PlanRequest
from service.inputs.problems import build_problem
from solvers.budget import Budget
from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.model.problem import CourseKeeping, Problem
from solvers.replan import window_problem
from tests.servers import ROOT

REST = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def case1() -> Problem:
    body = json.loads((ROOT / "examples" / "case1.json").read_text())
    return build_problem(PlanRequest.model_validate(body))


def deviation(result: PlanResult, course: CourseKeeping, t: np.ndarray) -> float:
    """The largest distance (m) of the plan from the course on ``t`` (s)."""
    p = result.trajectory.states(t)[:2]
    return float(np.max(np.hypot(*(p - course.reference(t)))))


@pytest.mark.parametrize("scheme", ["hermite-simpson", "radau"])
def test_the_course_is_kept_where_it_applies_and_the_energy_is_the_energy(
    case1: Problem, scheme: str
) -> None:
    """Case 1 kept on its straight course at constant speed over [2, 5] s: the plan is
    nearer that course there than the least-energy plan, pays more energy, is proven all
    the same, and the energy it reports is the integral of its controls (not the course's
    cost); both transcriptions agree."""
    options = PlanOptions(nodes=60, scheme=scheme)  # type: ignore[arg-type]
    s, g, T = np.array(case1.start[:2]), np.array(case1.goal[:2]), case1.horizon
    course = CourseKeeping((s[0], s[1]), tuple((g - s) / T), ((2.0, 5.0),), 1e6)  # type: ignore[arg-type]
    free = plan_collocation(case1, options, None, Budget(60))
    kept = plan_collocation(replace(case1, course_keeping=course), options, None, Budget(60))
    assert free.status == kept.status == "optimal"
    inside = np.linspace(2.0, 5.0, 301)
    assert deviation(kept, course, inside) < 0.65 * deviation(free, course, inside)
    assert kept.energy.objective > free.energy.objective
    t = np.linspace(0.0, T, 40001)
    u = kept.trajectory.controls(t)
    quadrature = float(np.trapezoid(np.sum(u**2, axis=0), t))
    assert kept.energy.objective == pytest.approx(quadrature, rel=1e-4)
    assert deviation(kept, course, inside) == pytest.approx(0.3217, abs=2e-3)  # both schemes


def test_a_window_of_the_course_is_the_course_later() -> None:
    course = CourseKeeping((1.0, 2.0), (0.5, -0.25), ((2.0, 4.0), (6.0, 9.0)), 3.0)
    later = course.shifted(3.0)
    tau = np.linspace(0.0, 5.0, 11)
    assert np.allclose(later.reference(tau), course.reference(tau + 3.0))
    assert np.array_equal(later.active(tau), course.active(tau + 3.0))
    assert later.windows == ((0.0, 1.0), (3.0, 6.0)) and later.weight == 3.0
    mission = Problem(start=REST, goal=(10.0, 0.0, 0.0, 0.0, 0.0, 0.0), horizon=10.0)
    window = window_problem(replace(mission, course_keeping=course), 3.0, REST)
    assert window.course_keeping == later
