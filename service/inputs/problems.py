"""A validated /plan request as the solvers' inputs: the Problem, the planner's and the
indirect method's options."""

from __future__ import annotations

import math
from collections.abc import Sequence

from schemas.plan import (
    AVAILABLE_METHODS,
    DEFAULT_UNCERTAINTY_FACTOR,
    Current,
    ObstacleIn,
    ObstacleMotionIn,
    PlanRequest,
    VehicleIn,
)
from service.config import get_settings
from service.forecasts.use import with_forecast
from service.inputs.colregs import VesselRule, stand_on_course, vessel_rules
from service.inputs.zones import zones_of
from service.work.ics_store import load_ready, required_model
from solvers.direct.planner import PlanOptions
from solvers.freetime import FreeTime
from solvers.indirect.options import IndirectOptions
from solvers.model.current import CurrentError, WaterCurrent, compile_current
from solvers.model.problem import (
    Problem,
    ProblemError,
    check_problem,
    current_problem,
)
from solvers.model.vehicle import NEROV, VehicleParams
from solvers.motion import Motion, MotionLawError, compile_law, track_coordinates
from solvers.obstacles import Obstacle, Widening, moving_circle
from solvers.plan import IcsUse, MethodOptions


class MethodNotAvailable(ProblemError):
    """A method the service does not offer (yet)."""


def vehicle_params(vehicle: str | VehicleIn) -> VehicleParams:
    if isinstance(vehicle, VehicleIn):
        return VehicleParams(
            mass=vehicle.mass,
            coriolis=vehicle.coriolis,
            linear_damping=vehicle.linear_damping,
            quadratic_damping=vehicle.quadratic_damping,
        )
    return NEROV


def obstacle_motion(ob: ObstacleMotionIn, index: int) -> tuple[Motion, Motion]:
    """The (x, y) motion of a validated obstacle: its compiled laws, or its track's
    interpolants (:func:`solvers.motion.track_coordinates`). ProblemError if unusable."""
    if ob.track is None:
        assert ob.x is not None and ob.y is not None  # the schema asks for both
        return compile_law(ob.x), compile_law(ob.y)
    tr = ob.track
    if tr.x is None or tr.y is None:  # a chart track not localised: no frame here
        raise ProblemError(("obstacles", index, "track"), "positions in lat/lon need a frame")
    try:
        return track_coordinates(tr.t, tr.x, tr.y, tr.extrapolate, tr.end_velocity)
    except MotionLawError as exc:
        raise ProblemError(("obstacles", index, "track"), str(exc)) from exc


def widening_of(ob: ObstacleMotionIn, factor: float) -> Widening | None:
    """k sigma(t) of an obstacle's track with ``sigma`` or ``growth`` (None otherwise)."""
    tr = ob.track
    if tr is None or (tr.sigma is None and tr.growth == 0):
        return None
    sigma = tr.sigma if tr.sigma is not None else [0.0] * len(tr.t)
    return Widening(tuple(tr.t), tuple(sigma), tr.growth, factor)


def obstacles_of(
    obstacles: Sequence[ObstacleIn], factor: float = DEFAULT_UNCERTAINTY_FACTOR
) -> tuple[Obstacle, ...]:
    """The solvers' obstacles of validated request obstacles, in order (unnamed ones are
    ``ob<i+1>``), an uncertain track's keep-out widened by ``factor`` (k) sigma(t);
    ProblemError if one is unusable."""
    return tuple(
        moving_circle(
            ob.name or f"ob{i + 1}", *obstacle_motion(ob, i), ob.clearance, widening_of(ob, factor)
        )
        for i, ob in enumerate(obstacles)
    )


def water_current(current: Current | None, where: str = "current") -> WaterCurrent | None:
    """The compiled field of a validated ``current`` (None: still water); ProblemError
    naming the component if it does not compile."""
    if current is None:
        return None
    try:
        return compile_current(current.x, current.y)
    except CurrentError as exc:
        raise current_problem(exc, where) from exc


def track_warnings(req: PlanRequest) -> list[str]:
    """A warning for each track continued at constant velocity over part of [0, T], and each
    track's notes (an AIS contact's skipped sentences)."""
    out: list[str] = []
    for i, ob in enumerate(req.obstacles):
        tr = ob.track
        if tr is not None:
            out.extend(f"obstacle {ob.name or f'ob{i + 1}'!r}: {note}" for note in tr.notes)
        if tr is None or not tr.extrapolates:
            continue
        t0, t1, T = tr.t[0], tr.t[-1], req.horizon_upper
        parts = []
        if t0 > 0:
            parts.append(f"[0, {t0:g}] s")
        if t1 < T:
            parts.append(f"[{t1:g}, {T:g}] s")
        if parts:
            out.append(
                f"obstacle {ob.name or f'ob{i + 1}'!r}: its track covers [{t0:g}, {t1:g}] s; "
                f"over {' and '.join(parts)} it is extrapolated at constant velocity"
            )
    return out


def heading_warnings(req: PlanRequest) -> list[str]:
    """A warning for each start or goal heading beyond one turn (|psi| > 2 pi rad): most
    likely degrees where radians are meant (such a heading is planned as given)."""
    out = []
    for key in ("start", "goal"):
        psi = getattr(getattr(req, key, None), "psi", None)
        if isinstance(psi, int | float) and abs(psi) > 2 * math.pi:
            out.append(
                f"{key}.psi = {psi:g} rad is more than a full turn: headings are in radians "
                f"(if {psi:g} was meant in degrees, it is {math.radians(psi):.4g} rad)"
            )
    return out


def build_problem(
    req: PlanRequest, *, check: bool = True, rules: Sequence[VesselRule] | None = None
) -> Problem:
    """The solver-side problem of a validated request; raises ProblemError if unplannable.
    With ``options.colregs``, the vessels' rules (``rules`` where the caller classified them,
    :func:`service.inputs.colregs.vessel_rules`) add their keep-outs after the obstacles.

    ``check=False`` skips the proofs that the problem can be planned (the motion laws well
    behaved on [0, T], the boundary states clear): for a stored request whose problem was
    proven when it was admitted (a job taken up, a plot, an export). The tracking block's
    current is checked by :func:`service.inputs.plan_job.plan_job`, the ICS model by
    :func:`method_options`."""
    if req.method not in AVAILABLE_METHODS:
        raise MethodNotAvailable(
            ("method",),
            f"method {req.method!r} is not available yet; available: "
            + ", ".join(repr(m) for m in AVAILABLE_METHODS),
        )
    moving = obstacles_of(req.obstacles, req.options.uncertainty_factor)
    rules = vessel_rules(req, obstacle_motion) if rules is None else rules
    keep_outs = tuple(r.zone for r in rules if r.zone is not None)  # options.colregs
    obstacles = (*moving, *keep_outs, *zones_of(req, {ob.name for ob in moving}))
    problem = Problem(
        start=req.start.as_tuple(),
        goal=req.goal.as_tuple(),
        horizon=req.horizon_upper,  # a range: its upper end (laws proven on [0, max])
        obstacles=obstacles,
        limits=(req.limits.X, req.limits.Y, req.limits.Z),
        vehicle=vehicle_params(req.vehicle),
        current=water_current(req.current if isinstance(req.current, Current) else None),
        course_keeping=stand_on_course(
            rules, req.start.as_tuple(), req.goal.as_tuple(), req.horizon_upper
        ),
    )
    problem = with_forecast(req, problem)  # a forecast's gridded field and its land
    if check:
        check_problem(problem)
    return problem


def plan_options(req: PlanRequest) -> PlanOptions:
    o = req.options
    return PlanOptions(
        nodes=o.nodes,
        scheme=o.scheme,
        samples=o.samples,
        max_wall_time=o.max_wall_time,
        max_starts=o.max_starts,
        max_refinements=o.max_refinements,
        dynamics_tolerance=o.dynamics_tolerance,
        reuse_solutions=o.reuse_solutions,
        screening=o.screening,
    )


def indirect_options(req: PlanRequest) -> IndirectOptions:
    """The indirect method's settings (its clock is the plan's budget, passed separately)."""
    o = req.options
    return IndirectOptions(
        segments=o.segments,
        substeps=o.substeps,
        eps_final=o.barrier_final,
        eps_start=max(o.barrier_final, IndirectOptions.eps_start),
        samples=o.samples,
        max_wall_time=o.max_wall_time,
    )


def method_options(req: PlanRequest) -> MethodOptions:
    """How the solvers plan a validated request (:func:`solvers.plan.plan`): the method, the
    planners' options, a free arrival time's range, and for method ics its model, loaded
    here (ProblemError at ``options.ics_model`` when it is missing or not ready)."""
    ics = None
    if req.method == "ics":
        model_id = required_model(req)
        ics = IcsUse(load_ready(get_settings().data_dir, model_id), model_id, req.options.polish)
    lower, upper = req.horizon_bounds
    return MethodOptions(
        method=req.method,
        plan=plan_options(req),
        indirect=indirect_options(req),
        warm_start=req.options.warm_start,
        time_weight=req.time_weight,
        free=FreeTime(lower, upper, req.time_weight) if req.free_horizon else None,
        ics=ics,
    )
