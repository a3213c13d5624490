"""A request's zones and operating region as the solvers' obstacles (:mod:`solvers.obstacles.
zone`): GeoJSON coordinates mapped into the frame, the polygons built and proven valid by
shapely, each one once per process (the API process checks, the worker plans)."""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Protocol

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from schemas.chart import (
    MAX_RADIUS,
    FrameIn,
    MultiPolygonGeometry,
    PolygonGeometry,
    RegionIn,
    ZoneIn,
)
from solvers.model.frame import Frame
from solvers.model.problem import ProblemError
from solvers.obstacles.zone import Region, Zone

Loc = tuple[str | int, ...]


class HasZones(Protocol):
    """A request with a chart's static parts: a /plan request or the page's /zones."""

    @property
    def frame(self) -> FrameIn | None: ...

    @property
    def zones(self) -> list[ZoneIn]: ...

    @property
    def region(self) -> RegionIn | None: ...


def zones_of(req: HasZones, names: set[str]) -> tuple[Zone, ...]:
    """The request's zones, then its region (as a Zone kind); ProblemError at the field for
    an invalid geometry or a name already used (``names``: the moving obstacles')."""
    out: list[Zone] = []
    taken = set(names)
    for i, zone in enumerate(req.zones):
        name = zone.name or f"zone{i + 1}"
        if name in taken:
            raise ProblemError(("zones", i, "name"), f"the name {name!r} is already used")
        taken.add(name)
        geometry = polygon_of(zone.geometry, req.frame, ("zones", i, "geometry"))
        out.append(_zone(Zone, name, geometry, zone.clearance, ("zones", i)))
    if req.region is not None:
        geometry = polygon_of(req.region.geometry, req.frame, ("region", "geometry"))
        out.append(_zone(Region, "region", geometry, req.region.margin, ("region",)))
    return tuple(out)


@lru_cache(maxsize=64)
def _zone(
    kind: type[Zone], name: str, geometry: BaseGeometry, clearance: float, field: Loc
) -> Zone:
    """One zone object per geometry and clearance in a process: its convex pieces (computed
    when first asked, at admission) are not cut again for the worker's build or a repeat."""
    return kind(name, geometry, clearance, field)


def polygon_of(
    geometry: PolygonGeometry | MultiPolygonGeometry, frame: FrameIn | None, loc: Loc
) -> BaseGeometry:
    """The shapely (Multi)Polygon of a GeoJSON geometry in the frame's plane (m)."""
    origin = None if frame is None else (frame.origin.lat, frame.origin.lon)
    text = json.dumps(geometry.model_dump(mode="json"), sort_keys=True)
    try:
        return _polygon(text, origin)
    except _Invalid as exc:
        raise ProblemError((*loc, *exc.where), exc.message) from None


class _Invalid(Exception):
    def __init__(self, where: Loc, message: str) -> None:
        self.where, self.message = where, message


@lru_cache(maxsize=64)
def _polygon(text: str, origin: tuple[float, float] | None) -> BaseGeometry:
    spec = json.loads(text)
    polys = [spec["coordinates"]] if spec["type"] == "Polygon" else spec["coordinates"]
    parts = []
    for p, rings in enumerate(polys):
        prefix: Loc = ("coordinates",) if spec["type"] == "Polygon" else ("coordinates", p)
        local = [_ring(ring, origin, (*prefix, k)) for k, ring in enumerate(rings)]
        parts.append(Polygon(local[0], local[1:]))
    geometry: BaseGeometry = parts[0] if len(parts) == 1 else MultiPolygon(parts)
    if not shapely.is_valid(geometry):
        raise _Invalid((), f"not a valid polygon: {shapely.is_valid_reason(geometry)}")
    if geometry.area <= 0:
        raise _Invalid((), "the polygon has no area")
    return geometry


def _ring(ring: list[list[float]], origin: tuple[float, float] | None, where: Loc) -> np.ndarray:
    xy = np.array([pos[:2] for pos in ring], dtype=float)
    if not np.array_equal(xy[0], xy[-1]):
        raise _Invalid(where, "a ring must be closed: its last position equals its first")
    if len({tuple(v) for v in xy[:-1]}) < 3:
        raise _Invalid(where, "a ring needs at least 3 distinct positions")
    if origin is None:
        return xy
    lon, lat = xy[:, 0], xy[:, 1]
    if np.any(np.abs(lat) > 90) or np.any(np.abs(lon) > 180):
        raise _Invalid(where, "positions are [lon, lat] in degrees with a frame")
    x, y = Frame(*origin).to_local(lat, lon)
    far = np.hypot(x, y) > MAX_RADIUS
    if np.any(far):
        k = int(np.argmax(far))
        raise _Invalid(
            (*where, k),
            f"{np.hypot(x[k], y[k]) / 1000:.6g} km from the frame's origin; at most "
            f"{MAX_RADIUS / 1000:g} km (the projection's stated accuracy)",
        )
    return np.column_stack([x, y])
