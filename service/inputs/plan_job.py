"""A /plan request translated once: :class:`PlanJob`, made from the validated request where
it is admitted (or where a stored request is taken up: a job, a plot, an export), and read by
every later stage: the solvers (its problem and method), the answer (what the response needs of
the request) and the tracking simulation (its options, the plant translated). Nothing after
:func:`plan_job` goes back to the request.

A job crosses to a worker process pickled: its problem's motion laws travel as serialised
CasADi expressions, restored once per process and law (:mod:`solvers.motion.law`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from schemas.plan import PlanRequest, TrackingIn
from service.inputs.problems import (
    build_problem,
    heading_warnings,
    method_options,
    track_warnings,
    vehicle_params,
    water_current,
)
from solvers.model.current import WaterCurrent
from solvers.model.frame import Frame
from solvers.model.problem import Problem, check_water
from solvers.model.vehicle import VehicleParams
from solvers.plan import MethodOptions


@dataclass(frozen=True)
class Answering:
    """What the answer needs of the request.

    Attributes
    ----------
    samples : the number of uniform times on [0, T] the answer samples the plan at.
    time_weight : the weight of the arrival time in the total cost (1/s of objective).
    max_wall_time : the plan's budget (s), for a backstop answer's message.
    frame : the chart frame positions are also given in (lat/lon), or None.
    warnings : the request's own warnings (headings beyond a turn, tracks extrapolated or
        with skipped sentences), first in the answer's list.
    """

    samples: int
    time_weight: float
    max_wall_time: float
    frame: Frame | None
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class Following:
    """A request's ``tracking`` block translated: the options, the simulated vehicle (None:
    the plan's own) and the water it meets (None: the plan's current)."""

    spec: TrackingIn
    plant: VehicleParams | None
    plant_current: WaterCurrent | None


def following_of(spec: TrackingIn) -> Following:
    """The tracking options with the plant's vehicle and current translated (ProblemError at
    ``tracking.current`` for a current that does not compile)."""
    plant = None if spec.plant is None else vehicle_params(spec.plant)
    return Following(spec, plant, water_current(spec.current, "tracking.current"))


@dataclass(frozen=True)
class PlanJob:
    """A plan request as every stage after admission reads it.

    Attributes
    ----------
    problem : the solvers' problem (the horizon a range's upper end for a free arrival time).
    method : how the solvers plan it (the method, the planners' options, an ICS model).
    answering : what the answer needs of the request.
    following : the tracking simulation's inputs, or None without a ``tracking`` block.
    """

    problem: Problem
    method: MethodOptions
    answering: Answering
    following: Following | None

    @property
    def method_name(self) -> str:
        """The method asked for (the answer says the one that answered)."""
        return self.method.method

    def with_problem(self, problem: Problem) -> PlanJob:
        """The same job for another problem (a replanning session's obstacles)."""
        return replace(self, problem=problem)


def plan_job(req: PlanRequest, *, check: bool = True) -> PlanJob:
    """Translate a validated request; ProblemError (naming the field) if it cannot be planned.

    ``check=False`` skips the proofs that the problem can be planned (see
    :func:`service.inputs.problems.build_problem`): for a stored request admitted before."""
    problem = build_problem(req, check=check)
    method = method_options(req)
    following = None if req.tracking is None else following_of(req.tracking)
    if check and following is not None and following.plant_current is not None:
        check_water(problem, following.plant_current, "tracking.current")
    answering = Answering(
        samples=req.options.samples,
        time_weight=req.time_weight,
        max_wall_time=req.options.max_wall_time,
        frame=None if req.frame is None else req.frame.frame(),
        warnings=(*heading_warnings(req), *track_warnings(req)),
    )
    return PlanJob(problem, method, answering, following)
