"""The IPOPT options of the back end against IPOPT as shipped: the same local optima and plans.

:data:`solvers.direct.backend.LINEAR_SOLVER_OPTIONS` turns off MUMPS' MC64 permutation, which
changes only how the KKT systems are factorised, not the NLP or IPOPT's algorithm: both runs must
stop at the same local optimum. IPOPT stops when the scaled NLP error is below tol = 1e-8; the two
runs' objectives agree to 1e-13 relative in practice (bench/nlp.py), while distinct local
optima of these problems differ by 1e-3 relative and more (case 2's screening runs: 4.901e7
against 4.910e7). 1e-9 relative separates the two with margin on both sides. Whole plans
re-verify what they return, so they must also come out ``optimal`` with the clearances and the
actuator limits proven.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import pytest

from solvers.certify.limits import check_limits
from solvers.direct import backend
from solvers.direct.backend import AS_SHIPPED, IpoptSettings, solve_nlp
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.planner import PlanOptions, PlanResult, plan_collocation
from solvers.model.problem import Problem
from solvers.result import Trajectory
from tests.problems import example, obstacle

#: Relative objective difference allowed between the adopted options and IPOPT as shipped.
SAME_OPTIMUM = 1e-9


def _problem(name: str, clearances: dict[str, float] | None = None) -> Problem:
    """examples/<name>.json as a Problem (NEROV), with some clearances replaced."""
    body = example(name)
    clearances = clearances or {}
    limits = body.get("limits", {})
    obstacles = tuple(
        obstacle(ob["name"], ob["x"], ob["y"], clearances.get(ob["name"], ob["clearance"]))
        for ob in body["obstacles"]
    )

    def state(s: dict[str, float]) -> tuple[float, ...]:
        return tuple(float(s[k]) for k in ("x", "y", "psi", "u", "v", "r"))

    return Problem(
        start=state(body["start"]),
        goal=state(body["goal"]),
        horizon=float(body["horizon"]),
        obstacles=obstacles,
        limits=(limits.get("X"), limits.get("Y"), limits.get("Z")),
    )


#: Case 3 as stated cannot be planned (its goal is inside obstacle 3's keep-out at t = 10 s);
#: with that keep-out 2 m instead of 3 m it can.
CASES = {
    "case1": lambda: _problem("case1"),
    "case2": lambda: _problem("case2"),
    "case3": lambda: _problem("case3", {"ob3": 2.0}),
}


def _solve(
    problem: Problem, intervals: int, settings: IpoptSettings, guess: Trajectory | None
) -> tuple[backend.NlpOutcome, Trajectory]:
    """One IPOPT run on a uniform mesh, from ``guess`` (None: the straight line at rest)."""
    key = StructureKey.of(problem, intervals, "hermite-simpson")
    tr = transcription(key)
    breaks = np.linspace(0.0, problem.horizon, intervals + 1)
    a, b = problem.start_array, problem.goal_array

    def line(t: np.ndarray) -> np.ndarray:
        return a[:, None] + (b - a)[:, None] * (t / problem.horizon)[None, :]

    def rest(t: np.ndarray) -> np.ndarray:
        return np.zeros((3, t.size))

    if guess is None:
        w0 = tr.initial_guess(breaks, line, rest)
    else:
        w0 = tr.initial_guess(breaks, guess.states, guess.controls)
    out = solve_nlp(key, settings, w0, tr.parameters(problem, breaks), tr.bounds(problem))
    return out, tr.trajectory(out.w, breaks, problem)


@pytest.mark.parametrize("name", sorted(CASES))
def test_adopted_options_reach_the_optimum_of_ipopt_as_shipped(name: str) -> None:
    # the planner's path: the coarse mesh from the straight line, the full mesh from that
    problem = CASES[name]()
    limits = problem.input_bounds()[1]
    ours: Trajectory | None = None
    shipped: Trajectory | None = None
    for intervals in (20, 100):
        a, ours = _solve(problem, intervals, IpoptSettings(), ours)
        b, shipped = _solve(problem, intervals, IpoptSettings(ipopt_options=AS_SHIPPED), shipped)
        assert a.converged and b.converged, (a.return_status, b.return_status)
        assert abs(a.objective - b.objective) <= SAME_OPTIMUM * abs(b.objective)
        assert np.max(np.abs(a.w - b.w)) <= 1e-6 * max(1.0, float(np.max(np.abs(b.w))))
        # the actuator limits hold on the whole control interpolant of both solutions
        for traj in (ours, shipped):
            assert all(r.satisfied for r in check_limits(traj.controls, limits))


def test_the_options_differ_from_ipopt_as_shipped() -> None:
    # what the test above compares is a real change: the options reach IPOPT
    opts = backend.nlpsol_options(IpoptSettings())["ipopt"]
    assert opts["mumps_permuting_scaling"] == 0
    shipped = backend.nlpsol_options(IpoptSettings(ipopt_options=AS_SHIPPED))["ipopt"]
    assert shipped["mumps_permuting_scaling"] == 7 and shipped["mumps_scaling"] == 77


def _plan(problem: Problem) -> PlanResult:
    return plan_collocation(problem, PlanOptions(reuse_solutions=False))


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_plans_with_the_adopted_options_equal_those_of_ipopt_as_shipped(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    problem = CASES[name]()
    ours = _plan(problem)
    with monkeypatch.context() as m:
        m.setattr(backend, "LINEAR_SOLVER_OPTIONS", dict(AS_SHIPPED))
        m.setattr(backend, "_solvers", OrderedDict())  # solvers built with those options
        shipped = _plan(problem)
    limits = problem.input_bounds()[1]
    for plan in (ours, shipped):
        assert plan.status == "optimal", plan.message
        assert plan.clearance and all(r.satisfied for r in plan.clearance)
        assert all(r.satisfied for r in check_limits(plan.trajectory.controls, limits))
    assert ours.nlp is not None and shipped.nlp is not None
    # the plans can differ only within IPOPT's tolerance (iteration counts may differ)
    assert ours.nlp.objective == pytest.approx(shipped.nlp.objective, rel=1e-6)
    assert ours.energy.paper_work == pytest.approx(shipped.energy.paper_work, rel=1e-6)
