"""A plan request's forecast current, made once at admission (and again, from the same
stored file, in the worker): the gridded field in the local frame and the land it must be
proven clear of, as a zone (:class:`solvers.obstacles.zone.Zone`, the same keep-out and
certificate as a request's zones).

The start, goal and every vertex of the region must lie inside the forecast's box (a 422
naming which); the region the plan may use is cut from the file as
:mod:`service.forecasts.field` says.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from schemas.forecast import DatasetCurrent, GridCurrent
from schemas.plan import PlanRequest
from service.config import get_settings
from service.forecasts.field import FieldError, PlanField, plan_field
from service.forecasts.reader import Forecast
from service.forecasts.store import NoSuchDataset, dataset_record, load_forecast
from service.inputs.zones import polygon_of
from solvers.model.current import CurrentError
from solvers.model.frame import Frame
from solvers.model.gridded import GriddedCurrent, gridded_current, outside, too_fast_warning
from solvers.model.problem import Problem, ProblemError
from solvers.obstacles.zone import Zone, ZoneError

FloatArray = np.ndarray
LAND = "land"
#: where the land zone is in the request (errors about it point there)
LAND_FIELD = ("current", "land_clearance")


def with_forecast(req: PlanRequest, problem: Problem) -> Problem:
    """``problem`` with the request's gridded current (and the forecast's land as a zone);
    the problem itself for a formula current or still water. ProblemError naming the field."""
    spec = req.current
    if isinstance(spec, GridCurrent):
        try:
            return replace(problem, current=gridded_current(spec.grid.grid(), "inline grid"))
        except CurrentError as exc:
            raise ProblemError(("current", "grid"), str(exc)) from exc
    if not isinstance(spec, DatasetCurrent):
        return problem
    try:
        fc = load_forecast(get_settings().data_dir, spec.dataset)
    except NoSuchDataset:
        raise ProblemError(("current", "dataset"), f"no dataset with id {spec.dataset!r}") from None
    frame = req.frame.frame() if req.frame is not None else None
    check_inside(fc, frame, _named_points(req, problem))
    corners = _corners(problem)
    try:
        field = _field(spec.dataset, fc, frame, spec.depth, spec.instant(), problem.horizon,
                       tuple(map(tuple, corners.round(3))))  # fmt: skip
    except FieldError as exc:
        raise ProblemError(exc.loc, str(exc)) from None
    label = f"dataset {spec.dataset}" + ("" if spec.depth is None else f" at {spec.depth:g} m")
    current = gridded_current(field.grid, label)
    obstacles = problem.obstacles
    land = _land_zone(field, spec.land_clearance, {ob.name for ob in obstacles})
    if land is not None:
        obstacles = (*obstacles, land)
    return replace(problem, current=current, obstacles=obstacles)


def check_dataset_owner(req: PlanRequest, owner: str, data_dir: str | Path) -> None:
    """A plan may use only the caller's own datasets: another key's is refused as one that
    does not exist (ProblemError at current.dataset, 422)."""
    spec = req.current
    if not isinstance(spec, DatasetCurrent):
        return
    try:
        dataset_record(data_dir, spec.dataset, owner)
    except NoSuchDataset:
        raise ProblemError(("current", "dataset"), f"no dataset with id {spec.dataset!r}") from None


def _corners(problem: Problem) -> FloatArray:
    """Points (2, k) (m) the plan's region must cover (as solvers.model.problem.check_water)."""
    points = [problem.start[:2], problem.goal[:2]]
    for ob in problem.obstacles:
        points.extend(ob.reach(problem.horizon).T)
    return np.array(points, dtype=float).T


def _named_points(req: PlanRequest, problem: Problem) -> list[tuple[str, FloatArray]]:
    """(name, points (2, k) m) that must be inside the forecast: start, goal, the region."""
    out = [("start", np.array(problem.start[:2])[:, None]),
           ("goal", np.array(problem.goal[:2])[:, None])]  # fmt: skip
    if req.region is not None:
        geometry = polygon_of(req.region.geometry, req.frame, ("region", "geometry"))
        x0, y0, x1, y1 = geometry.bounds
        out.append(("region", np.array([[x0, x0, x1, x1], [y0, y1, y0, y1]])))
    return out


def check_inside(fc: Forecast, frame: Frame | None, points: list[tuple[str, FloatArray]]) -> None:
    """ProblemError at the first named point outside the forecast's box."""
    for name, xy in points:
        if fc.geographic:
            if frame is None:
                raise ProblemError(("frame",), "a forecast on latitude/longitude needs a frame")
            lat, lon = frame.to_geo(xy[0], xy[1])
            n, e, unit = np.asarray(lat), np.asarray(lon), "deg"
        else:
            n, e, unit = xy[0], xy[1], "m"
        out = (n < fc.north[0]) | (n > fc.north[-1]) | (e < fc.east[0]) | (e > fc.east[-1])
        if np.any(out):
            k = int(np.argmax(out))
            raise ProblemError(
                (name,),
                f"{name} ({n[k]:.7g}, {e[k]:.7g} {unit}) is outside the forecast's box "
                f"[{fc.north[0]:.7g}, {fc.north[-1]:.7g}] x [{fc.east[0]:.7g}, "
                f"{fc.east[-1]:.7g}] {unit}",
            )


@lru_cache(maxsize=16)
def _field(
    dataset: str,
    fc: Forecast,
    frame: Frame | None,
    depth: float | None,
    start: np.datetime64 | None,
    horizon: float,
    corners: tuple[tuple[float, ...], ...],
) -> PlanField:
    """:func:`plan_field`, once per dataset and use in a process."""
    return plan_field(fc, frame, depth, start, horizon, np.array(corners, dtype=float))


def _land_zone(field: PlanField, clearance: float, taken: set[str]) -> Zone | None:
    if field.land is None or field.land.is_empty:
        return None
    name = LAND if LAND not in taken else "forecast land"
    try:
        return _zone(name, field, clearance)
    except ZoneError as exc:
        raise ProblemError(("current", "dataset"), f"the forecast's land: {exc}") from None


@lru_cache(maxsize=16)
def _zone(name: str, field: PlanField, clearance: float) -> Zone:
    assert field.land is not None  # the caller looked
    return Zone(name, field.land, clearance, LAND_FIELD)


def speed_warnings(problem: Problem, trajectory: Mapping[str, Sequence[float]]) -> list[str]:
    """A warning where the problem's gridded field, along the answer's ``trajectory`` (its
    t, x, y samples), is faster than the vehicle can hold station against."""
    if not isinstance(problem.water, GriddedCurrent) or not trajectory.get("t"):
        return []
    path = np.array([trajectory["x"], trajectory["y"], trajectory["t"]], dtype=float)
    v = problem.vehicle
    damping = (v.linear_damping[0], v.quadratic_damping[0])
    warning = too_fast_warning(problem.water, damping, problem.limits[0], path)
    out = [] if warning is None else [warning]
    left = outside(problem.water, path)
    if left is not None:
        x0, x1, y0, y1 = problem.water.box()
        out.append(
            f"the plan leaves the current's grid (x in [{x0:g}, {x1:g}] m, y in [{y0:g}, "
            f"{y1:g}] m) at t = {left:.3g} s: beyond it the water is taken as the nearest "
            "edge's (give a region inside the grid to keep the plan where the field is known)"
        )
    return out
