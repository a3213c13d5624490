"""The obstacle protocol: what a kind provides, and how the stages use nothing else."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from solvers.budget import Budget
from solvers.certify.clearance import MovingCentre
from solvers.certify.swept import swept_disks
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.planner import PlanOptions
from solvers.indirect.options import IndirectOptions
from solvers.model.problem import ProblemError, check_problem
from solvers.motion import track_coordinates
from solvers.obstacles import MovingCircle, TrackedCircle, moving_circle
from solvers.plan import MethodOptions, plan
from tests.problems import case1, obstacle


def test_moving_circle_picks_the_kind_from_the_motion() -> None:
    law = obstacle("a", "8 + t", 3.0, 1.0)
    t = np.linspace(0.0, 10.0, 11)
    track = moving_circle("b", *track_coordinates(t, 8 + t, 3 + 0 * t), 1.0)
    assert type(law) is MovingCircle and law.kind == "circle"
    assert type(track) is TrackedCircle and track.kind == "track"
    # the same circle about the same motion: the same keep-out numbers
    times = np.linspace(0.0, 10.0, 21)
    a, b = law.keep_out(times, 10.0, 0.1), track.keep_out(times, 10.0, 0.1)
    np.testing.assert_allclose(a.parameters, b.parameters, atol=1e-12)
    np.testing.assert_array_equal(a.lower, b.lower)


def test_circle_keep_out_owns_its_parameters_and_bounds() -> None:
    ob = obstacle("ob", "8 + 2*cos(t)", "3 + 2*sin(t)", 1.5)
    times = np.array([0.0, 0.5, 2.0])
    k = ob.keep_out(times, 10.0, margin=0.25)
    want = np.vstack([8 + 2 * np.cos(times), 3 + 2 * np.sin(times)])
    np.testing.assert_allclose(k.parameters, want.T.ravel(), rtol=1e-15)  # (x0, y0, x1, y1...)
    np.testing.assert_array_equal(k.lower, np.full(3, 1.75**2))
    assert np.all(np.isinf(k.upper))
    # swept: the disks of solvers.certify.swept, the radius grown by each disk's rho
    fast = obstacle("fast", "20*t", "3 - 15*t", 1.0)
    cells = np.linspace(0.0, 10.0, 9)
    s = fast.keep_out(cells, 10.0, swept=True)
    centres, rho = swept_disks(fast, cells, 10.0)
    np.testing.assert_array_equal(s.parameters, centres.T.ravel())
    np.testing.assert_array_equal(s.lower, (1.0 + rho) ** 2)
    assert np.any(rho > 0)


def test_the_nlp_puts_each_obstacle_in_its_own_slices() -> None:
    problem = replace(
        case1(),
        obstacles=(obstacle("a", "8 + t", 3.0, 1.0), obstacle("b", 5.0, "-4 + t", 2.0)),
    )
    key = StructureKey.of(problem, 10, "hermite-simpson")
    tr = transcription(key)
    breaks = np.linspace(0.0, problem.horizon, 11)
    p = tr.parameters(problem, breaks)
    _, _, lbg, _ = tr.bounds(problem, breaks)
    times = tr.point_times(breaks)
    n_h = breaks.size - 1
    for ob, ps, rows in zip(problem.obstacles, tr.param_slices, tr.row_slices, strict=True):
        np.testing.assert_array_equal(p[n_h:][ps], ob.keep_out(times, problem.horizon).parameters)
        np.testing.assert_array_equal(lbg[tr.n_dyn :][rows], np.full(times.size, ob.clearance**2))


def test_a_track_error_names_the_track() -> None:
    t = np.array([0.0, 1.0, 2.0])
    short = moving_circle("b", *track_coordinates(t, t, t), 1.0)
    with pytest.raises(ProblemError) as err:
        check_problem(replace(case1(), obstacles=(short,)))
    assert err.value.loc == ("obstacles", 0, "track")


@dataclass(frozen=True)
class _NoCostate(MovingCircle):
    """A circle that, like a kind without a costate term, offers the indirect method none."""

    kind = "no-costate"

    def barrier(self) -> MovingCentre | None:
        return None


def test_a_kind_without_costate_term_is_planned_by_collocation_and_said_so() -> None:
    ob = case1().obstacles[0]
    assert isinstance(ob, MovingCircle)
    problem = replace(case1(), obstacles=(_NoCostate(ob.name, ob.x, ob.y, ob.clearance),))
    both = MethodOptions("both", PlanOptions(), IndirectOptions())
    out = plan(problem, both, Budget(60.0))
    assert out.plan.status == "optimal"
    assert out.indirect is not None and out.indirect.status == "not_run"
    assert "no costate term for obstacles 'ob1'" in out.indirect.message
    assert any("no indirect cross-check" in w for w in out.warnings)
    assert out.costates is None and out.cross_check is not None
    assert out.cross_check["checked_by_collocation_only"] == ["ob1"]
    assert out.cross_check["indirect_objective"] is None
    # the same plan as a circle's collocation plan: only the indirect method saw the kind
    plain = plan(case1(), replace(both, method="collocation"), Budget(60.0))
    assert out.plan.energy.objective == plain.plan.energy.objective
    alone = plan(problem, replace(both, method="indirect"), Budget(60.0))
    assert alone.indirect is not None and alone.indirect.status == "not_run"
    assert any("shown is the collocation plan" in w for w in alone.warnings)


def test_ics_refuses_a_kind_without_costate_term() -> None:
    from solvers.ics.scenario import scenario_dict

    ob = case1().obstacles[0]
    assert isinstance(ob, MovingCircle)
    problem = replace(case1(), obstacles=(_NoCostate(ob.name, ob.x, ob.y, ob.clearance),))
    with pytest.raises(ProblemError) as err:
        scenario_dict(problem)
    assert err.value.loc == ("obstacles",)
