"""A fleet request translated once: :class:`FleetJob`, each vehicle's own :class:`PlanJob` (its
request among the shared obstacles, admitted as any plan's) and the solvers' :class:`Fleet`.

The fleet's own 422s come first, before any vehicle is translated: more vehicles than the
setting ``max_vehicles``, two vehicles starting (or ending) closer than their separation. A
vehicle's error is located in the fleet (``vehicles.<i>.start``); a shared field's as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.fleet import FleetRequest
from service.config import Settings
from service.forecasts.use import check_dataset_owner
from service.inputs.plan_job import PlanJob, plan_job
from service.inputs.request_bounds import check_request_bounds
from service.work.ics_store import check_model_owner
from solvers.fleet import Fleet
from solvers.fleet.schemes import Scheme
from solvers.model.problem import ProblemError

#: a vehicle's own fields: an error at one is located at ``vehicles.<i>.<field>``.
OWN_FIELDS = ("start", "goal", "horizon", "vehicle", "limits", "tracking")


@dataclass(frozen=True)
class FleetJob:
    """A fleet request as every stage after admission reads it.

    Attributes
    ----------
    fleet : the solvers' fleet (names, each vehicle's problem, the separations).
    jobs : each vehicle's plan job, in the fleet's order.
    max_wall_time : the whole fleet's budget (s).
    scheme : which schemes plan it (:func:`solvers.fleet.plan_fleet`).
    sweeps : best-response sweeps after the prioritized pass.
    """

    fleet: Fleet
    jobs: tuple[PlanJob, ...]
    max_wall_time: float
    scheme: Scheme = "auto"
    sweeps: int = 0


def _check_size(req: FleetRequest, settings: Settings) -> None:
    n = len(req.vehicles)
    if n > settings.max_vehicles:
        raise ProblemError(
            ("vehicles",),
            f"a fleet of {n} vehicles is larger than this service plans: at most "
            f"{settings.max_vehicles} (setting AUVPLAN_MAX_VEHICLES)",
        )


def _check_apart(req: FleetRequest) -> None:
    """Every two vehicles' starts, and goals, at least their separation apart."""
    own = req.pair_separation()
    vs = req.vehicles
    for end in ("start", "goal"):
        for j in range(len(vs)):
            for i in range(j):
                a, b = getattr(vs[i], end), getattr(vs[j], end)
                d = math.hypot(a.x - b.x, a.y - b.y)
                first, second = sorted((vs[i].name, vs[j].name))
                need = own.get((first, second), req.separation)
                if d < need:
                    raise ProblemError(
                        ("vehicles", j, end),
                        f"vehicles {vs[i].name!r} and {vs[j].name!r} {end} {d:.6g} m apart, "
                        f"closer than their separation {need:g} m",
                    )


def _vehicle_job(
    req: FleetRequest, i: int, settings: Settings, owner: str | None, check: bool
) -> PlanJob:
    """Vehicle i's plan job; its errors located in the fleet."""
    one = req.vehicle_request(i)
    try:
        if check:
            check_request_bounds(one, settings)
        if owner is not None:
            check_model_owner(one, owner, settings.data_dir)
            check_dataset_owner(one, owner, settings.data_dir)
        return plan_job(one, check=check)
    except ProblemError as exc:
        loc = exc.loc
        if loc and loc[0] in OWN_FIELDS:
            loc = ("vehicles", i, *loc)
        raise ProblemError(loc, f"vehicle {req.vehicles[i].name!r}: {exc.message}") from exc


def fleet_job(
    req: FleetRequest, settings: Settings, owner: str | None, *, check: bool = True
) -> FleetJob:
    """Translate a validated fleet request of ``owner`` (the caller's key id; None for a
    stored request, admitted before); ProblemError (naming the field) if it cannot be planned
    (nothing is solved). With ``check``, as a single plan's admission: the service's limits,
    the ICS model and the forecast the caller's own, the problems proven plannable."""
    _check_size(req, settings)
    _check_apart(req)
    jobs = tuple(_vehicle_job(req, i, settings, owner, check) for i in range(len(req.vehicles)))
    fleet = Fleet(
        tuple(v.name for v in req.vehicles),
        tuple(j.problem for j in jobs),
        req.separation,
        req.pair_separation(),
    )
    return FleetJob(fleet, jobs, req.options.max_wall_time, req.scheme, req.sweeps)
