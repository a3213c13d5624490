"""The rules of the road of a validated request: each vessel's encounter, classified once on
the straight first guess (:func:`solvers.colregs.classify`), and its rule's keep-out as a
moving zone (:class:`solvers.obstacles.moving_zone.MovingZone`) the plan must keep out of and
the certificate proves.

Only with ``options.colregs``; a vessel is an obstacle with ``vessel: true`` (AIS contacts
are). A keep-out the start or the goal is already inside (the vessel too near to apply the
rule) is left out, and the answer says so.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from schemas.colregs import ColregsIn
from schemas.plan import ObstacleIn, PlanRequest
from solvers.colregs import (
    Classified,
    Encounter,
    Settings,
    classify,
    keep_out,
    near_window,
    passage,
)
from solvers.direct.search.guesses import Guess
from solvers.model.problem import CourseKeeping, Problem
from solvers.motion import Motion
from solvers.obstacles.base import FloatArray
from solvers.obstacles.moving_zone import MovingZone


@dataclass(frozen=True)
class VesselRule:
    """One vessel's encounter and what it adds to the problem.

    Attributes
    ----------
    name, index : the vessel's obstacle and its place in ``obstacles``.
    classified : the encounter (:class:`solvers.colregs.Classified`).
    zone : the rule's keep-out (a moving zone named ``<vessel> (rule N)``), or None.
    motion : the vessel's (x, y) motion.
    note : what the answer says of it (why no keep-out, what is expected of the vessel).
    stand_on : standing on, the times (t0, t1) (s) the straight course is within the risk
        distance of the vessel, and the weight of keeping it then (see
        :class:`solvers.model.problem.CourseKeeping`); None otherwise.
    """

    name: str
    index: int
    classified: Classified
    zone: MovingZone | None
    motion: tuple[Motion, Motion]
    note: str | None
    stand_on: tuple[tuple[float, float], float] | None = None


def settings_of(option: bool | ColregsIn) -> Settings | None:
    """The classification's settings of ``options.colregs`` (None: the rules are off)."""
    if option is False:
        return None
    given = option if isinstance(option, ColregsIn) else ColregsIn()
    return Settings(**given.model_dump(exclude={"encounters"}))


def fixed_encounters(option: bool | ColregsIn) -> dict[str, Encounter]:
    """The encounters ``options.colregs`` fixes by vessel name (none by default)."""
    return dict(option.encounters or {}) if isinstance(option, ColregsIn) else {}


def kept_encounters(req: PlanRequest, rules: Sequence[VesselRule] | None) -> PlanRequest:
    """``req`` with every vessel's encounter fixed as ``rules`` classified it (its plan job's;
    None: the rules are off): what a replanning session keeps, so that an update that moves
    a vessel does not classify it again."""
    if rules is None:
        return req
    found = {r.name: r.classified.encounter for r in rules}
    given = req.options.colregs if isinstance(req.options.colregs, ColregsIn) else ColregsIn()
    colregs = given.model_copy(update={"encounters": {**found, **(given.encounters or {})}})
    options = req.options.model_copy(update={"colregs": colregs})
    return req.model_copy(update={"options": options})


#: an obstacle's (x, y) motion: :func:`service.inputs.problems.obstacle_motion`.
MotionOf = Callable[[ObstacleIn, int], tuple[Motion, Motion]]


def vessel_rules(req: PlanRequest, motion_of: MotionOf) -> list[VesselRule]:
    """Every vessel's encounter and keep-out, in the order of ``obstacles`` (empty when the
    rules are off); ``motion_of`` gives a request obstacle's motion."""
    settings = settings_of(req.options.colregs)
    if settings is None:
        return []
    T = req.horizon_upper
    straight = Problem(req.start.as_tuple(), req.goal.as_tuple(), T)
    guess = Guess("straight")

    def path(t: FloatArray) -> FloatArray:
        return guess.path(straight, t)[:2]

    fixed = fixed_encounters(req.options.colregs)
    out = []
    for i, ob in enumerate(req.obstacles):
        if not ob.vessel:
            continue
        name = ob.name or f"ob{i + 1}"
        x, y = motion_of(ob, i)

        def vessel(t: FloatArray, order: int, x: Motion = x, y: Motion = y) -> FloatArray:
            return np.vstack([x.evaluate(t, order), y.evaluate(t, order)])

        found = classify(path, vessel, T, ob.clearance, settings)
        if name in fixed:  # kept (a session's), not classified again
            found = replace(found, encounter=fixed[name])
        rule = _rule(name, i, found, (x, y), ob.clearance, settings, straight, ob.track)
        near = near_window(path, vessel, T, settings.risk(ob.clearance))
        if found.encounter == "crossing_stand_on" and near and settings.stand_on_weight > 0:
            rule = replace(rule, stand_on=(near, settings.stand_on_weight))
        out.append(rule)
    return out


def stand_on_course(
    rules: Sequence[VesselRule], start: Sequence[float], goal: Sequence[float], horizon: float
) -> CourseKeeping | None:
    """The straight course from ``start`` to ``goal`` (states, m) at constant speed over
    ``horizon`` (s), kept while a vessel the vehicle stands on for is near (rule 17); None
    without one. The weight is the largest of the rules'."""
    standing = [r.stand_on for r in rules if r.stand_on is not None]
    if not standing:
        return None
    (x0, y0), (x1, y1) = start[:2], goal[:2]
    velocity = ((x1 - x0) / horizon, (y1 - y0) / horizon)
    windows = tuple(window for window, _ in standing)
    return CourseKeeping((x0, y0), velocity, windows, max(w for _, w in standing))


#: a vessel whose course changes by more than this (rad) over the horizon is said to turn
TURNING = math.radians(10.0)


def course_change(motion: tuple[Motion, Motion], horizon: float, samples: int = 401) -> float:
    """How far (rad) the vessel's course turns over [0, horizon], from its velocity on
    ``samples`` times (where it moves)."""
    t = np.linspace(0.0, horizon, samples)
    vx, vy = motion[0].evaluate(t, 1), motion[1].evaluate(t, 1)
    moving = np.hypot(vx, vy) > 1e-9
    if np.count_nonzero(moving) < 2:
        return 0.0
    course = np.unwrap(np.arctan2(vy[moving], vx[moving]))
    return float(np.ptp(course))


def _rule(
    name: str,
    index: int,
    found: Classified,
    motion: tuple[Motion, Motion],
    clearance: float,
    settings: Settings,
    straight: Problem,
    track: object,
) -> VesselRule:
    """The keep-out of one classified encounter (left out where an end is inside it)."""
    notes = []
    if track is not None:
        notes.append("classified on its track's prediction at the closest approach")
    turn = course_change(motion, straight.horizon)
    if turn > TURNING:
        notes.append(f"its course changes by {math.degrees(turn):.0f} deg over the horizon: "
                     "classified on its course at the closest approach")  # fmt: skip
    if found.encounter == "crossing_stand_on":
        notes.append("the vessel is expected to give way; the vehicle stands on (rule 17)")
    if found.encounter == "overtaken":
        notes.append("the vessel is overtaking and is to keep clear (rule 13)")
    polygon = keep_out(found.encounter, clearance, settings)
    zone = None
    if polygon is not None:
        zone = MovingZone(
            f"{name} ({found.rule})", *motion, polygon, settings.keep_out_clearance,
            rest=found.vessel_course, passage=passage(found.encounter, clearance),
            field=("obstacles", index),
        )  # fmt: skip
        ends = np.array([straight.start[:2], straight.goal[:2]], dtype=float).T
        d = zone.distances(ends, np.array([0.0, straight.horizon]))
        if np.any(d < zone.clearance):
            notes.append("the start or the goal is inside the rule's keep-out: not applied")
            zone = None
    return VesselRule(name, index, found, zone, motion, "; ".join(notes) or None)


def rule_keep_outs(req: PlanRequest, motion_of: MotionOf) -> tuple[MovingZone, ...]:
    """The keep-outs the rules add to the problem (none when they are off)."""
    return tuple(r.zone for r in vessel_rules(req, motion_of) if r.zone is not None)
