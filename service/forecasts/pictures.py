"""What the pictures draw of a forecast: the field a plan request's forecast (or inline grid)
becomes and the land it keeps out of, made as the plan's own (one field everywhere)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from shapely.geometry.base import BaseGeometry

from schemas.plan import PlanRequest
from service.forecasts.use import LAND_FIELD
from service.inputs.problems import build_problem
from solvers.model.current import WaterCurrent


def is_forecast(spec: Any) -> bool:
    """Whether a request's ``current`` (as sent or validated) is a dataset or a grid."""
    return isinstance(spec, Mapping) and ("dataset" in spec or "grid" in spec)


def forecast_of(request: Mapping[str, Any]) -> tuple[WaterCurrent | None, BaseGeometry | None]:
    """The request's gridded field and its land (local m; None without); ProblemError if the
    request cannot be planned."""
    return forecast_of_request(PlanRequest.model_validate(dict(request)))


def forecast_of_request(req: PlanRequest) -> tuple[WaterCurrent | None, BaseGeometry | None]:
    """:func:`forecast_of` of a validated request."""
    problem = build_problem(req, check=False)
    land = [ob for ob in problem.obstacles if getattr(ob, "field", None) == LAND_FIELD]
    geometry = getattr(land[0], "geometry", None) if land else None
    return problem.water, geometry


def land_rings(land: BaseGeometry | None) -> list[dict[str, list[float]]]:
    """The land's exterior rings as ``{"x": [...], "y": [...]}`` (m), for the page."""
    if land is None:
        return []
    out = []
    for poly in getattr(land, "geoms", [land]):
        x, y = poly.exterior.xy
        out.append({"x": [float(v) for v in x], "y": [float(v) for v in y]})
    return out
