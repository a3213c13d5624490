"""Request bounds: the per-request resource limits of the settings (AUVPLAN_MAX_*), not to be
confused with a plan's actuator limits (the request's ``limits``, proven by
:mod:`solvers.certify.limits`).

The request schemas bound every size on their own; these limits let an operator lower the
bounds (and bound what the schema leaves open, such as the horizon) without a code change.
A request over a limit is refused with 422 problem+json naming the field, the limit and the
setting, before it takes a worker or a job slot.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import Request
from pydantic import BaseModel

from schemas.chart import MultiPolygonGeometry, PolygonGeometry, RegionIn, ZoneIn
from schemas.plan import Current, ObstacleMotionIn, PlanRequest
from service.config import Settings, get_settings
from solvers.model.problem import ProblemError

#: Smallest accepted positive quantity (input limit, clearance, mass): the schema asks > 0 only.
MIN_POSITIVE = 1e-6


class BoundExceeded(ProblemError):
    """A request over one of the configured limits."""

    problem_type = "/problems/limit-exceeded"

    def __init__(
        self,
        loc: tuple[str | int, ...],
        value: float,
        limit: float,
        setting: str,
        *,
        below: bool = False,
    ) -> None:
        what = "is below the minimum" if below else "exceeds the limit"
        super().__init__(loc, f"{_fmt(value)} {what} of {_fmt(limit)} ({setting})")
        self.value = value
        self.limit = limit
        self.setting = setting
        self.below = below

    def __reduce__(self) -> tuple[Any, ...]:  # picklable (it may cross a process boundary)
        return (_rebuild, (self.loc, self.value, self.limit, self.setting, self.below))

    @property
    def details(self) -> dict[str, Any]:
        return {"limit": self.limit, "setting": self.setting}


def _fmt(number: float) -> str:
    return str(number) if isinstance(number, int) else f"{number:.10g}"


def _rebuild(
    loc: tuple[str | int, ...], value: float, limit: float, setting: str, below: bool
) -> BoundExceeded:
    return BoundExceeded(loc, value, limit, setting, below=below)


def _env(name: str) -> str:
    return f"AUVPLAN_{name.upper()}"


def _at_most(loc: tuple[str | int, ...], value: float, limit: float, name: str) -> None:
    if value > limit:
        raise BoundExceeded(loc, value, limit, _env(name))


def _magnitude(
    loc: tuple[str | int, ...], value: float | None, settings: Settings, positive: bool = False
) -> None:
    if value is None:
        return
    _at_most(loc, abs(value), settings.max_magnitude, "max_magnitude")
    if positive and value < MIN_POSITIVE:  # a denormal bound or radius breaks the arithmetic
        raise ProblemError(loc, f"{_fmt(value)} is below the smallest accepted {MIN_POSITIVE:g}")


def _law_length(loc: tuple[str | int, ...], law: str | float | None, settings: Settings) -> None:
    if isinstance(law, str):
        _at_most(loc, len(law), settings.max_expression_length, "max_expression_length")


def check_obstacles(
    obstacles: Sequence[ObstacleMotionIn], settings: Settings, prefix: tuple[str | int, ...] = ()
) -> None:
    """The number of obstacles, the length of each motion law, the samples of each track and
    their magnitudes."""
    _at_most((*prefix, "obstacles"), len(obstacles), settings.max_obstacles, "max_obstacles")
    for i, ob in enumerate(obstacles):
        for axis in ("x", "y"):
            _law_length((*prefix, "obstacles", i, axis), getattr(ob, axis), settings)
        if ob.track is not None:
            loc = (*prefix, "obstacles", i, "track")
            n = len(ob.track.t)
            _at_most((*loc, "t"), n, settings.max_track_samples, "max_track_samples")
            for axis in ("t", "x", "y"):
                values = getattr(ob.track, axis)
                if values is not None:  # lat/lon (not localised: no frame) are bounded
                    _magnitude((*loc, axis), max(values, key=abs), settings)


def check_current_length(
    current: Current, settings: Settings, loc: tuple[str | int, ...] = ("current",)
) -> None:
    """The length of each of a current's expressions."""
    for axis in ("x", "y"):
        _law_length((*loc, axis), getattr(current, axis), settings)


def check_zones(
    zones: Sequence[ZoneIn], region: RegionIn | None, on_chart: bool, settings: Settings
) -> None:
    """The positions of each zone and of the region (all rings), their magnitudes in metres
    (``on_chart``: degrees, bounded by the frame's radius instead), clearances and margin."""
    areas: list[tuple[tuple[str | int, ...], PolygonGeometry | MultiPolygonGeometry]] = [
        (("zones", i, "geometry"), z.geometry) for i, z in enumerate(zones)
    ]
    if region is not None:
        areas.append((("region", "geometry"), region.geometry))
    for loc, geometry in areas:
        vertices = sum(len(ring) for poly in geometry.polygons() for ring in poly)
        _at_most(loc, vertices, settings.max_zone_vertices, "max_zone_vertices")
        if not on_chart:
            biggest = max(abs(c) for poly in geometry.polygons() for ring in poly for p in ring
                          for c in p)  # fmt: skip
            _magnitude(loc, biggest, settings)
    for i, zone in enumerate(zones):
        _magnitude(("zones", i, "clearance"), zone.clearance, settings, positive=True)
    if region is not None:
        _magnitude(("region", "margin"), region.margin, settings)


def check_state_bounds(state: BaseModel, settings: Settings, loc: tuple[str | int, ...]) -> None:
    """Every number of a state (a request's start or goal, a replanning update's measured
    state) within AUVPLAN_MAX_MAGNITUDE; the error names ``loc`` and the field."""
    for name, value in state.model_dump().items():
        if isinstance(value, int | float):
            _magnitude((*loc, name), value, settings)


def check_request_bounds(req: PlanRequest, settings: Settings) -> None:
    """Raise :class:`BoundExceeded` (a ProblemError: 422) if ``req`` is over a limit."""
    lower, upper = req.horizon_bounds
    ranged = req.free_horizon  # a range's errors name its end: horizon.min or horizon.max
    if lower < settings.min_horizon:
        where = ("horizon", "min") if ranged else ("horizon",)
        raise BoundExceeded(where, lower, settings.min_horizon, _env("min_horizon"), below=True)
    _at_most(
        ("horizon", "max") if ranged else ("horizon",), upper, settings.max_horizon, "max_horizon"
    )
    for key in ("start", "goal"):
        check_state_bounds(getattr(req, key), settings, (key,))
    for name, value in req.limits.model_dump().items():
        _magnitude(("limits", name), value, settings, positive=True)
    if not isinstance(req.vehicle, str):
        for name, values in req.vehicle.model_dump().items():
            for i, value in enumerate(values):
                _magnitude(("vehicle", name, i), value, settings, positive=name == "mass")
    for i, ob in enumerate(req.obstacles):
        _magnitude(("obstacles", i, "clearance"), ob.clearance, settings, positive=True)
    check_obstacles(req.obstacles, settings)
    check_zones(req.zones, req.region, req.frame is not None, settings)
    _at_most(("options", "nodes"), req.options.nodes, settings.max_nodes, "max_nodes")
    _at_most(("options", "samples"), req.options.samples, settings.max_samples, "max_samples")
    plant = req.tracking.current if req.tracking is not None else None
    for loc, current in ((("current",), req.current), (("tracking", "current"), plant)):
        if isinstance(current, Current):  # a forecast's or a grid's size is checked there
            check_current_length(current, settings, loc)


def app_settings(request: Request) -> Settings:
    """The settings the app was created with (a route dependency)."""
    settings: Settings | None = getattr(request.app.state, "settings", None)
    return settings if settings is not None else get_settings()
