"""The chart's parts of a request: a geodetic frame, positions in latitude and longitude, and
static zones and the operating region as GeoJSON (RFC 7946) polygons.

With a ``frame``, a position may be ``{"lat", "lon"}`` (WGS84 degrees) instead of ``{"x",
"y"}``; the request's validators map it into the frame's NED plane
(:class:`solvers.model.frame.Frame`: x north, y east, m) where it is given, so everything
after validation sees metres. A zone's or the region's coordinates are ``[lon, lat]`` with a
frame, ``[x, y]`` (m) without, and are mapped when the problem is built.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from schemas.base import StrictModel
from solvers.model.frame import MAX_RADIUS, Frame

Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]

#: Most zones of one request, and most vertices of one zone or the region (the setting
#: AUVPLAN_MAX_ZONE_VERTICES may lower the latter).
MAX_ZONES = 32
MAX_VERTICES = 5000


class LatLon(StrictModel):
    """A position on the WGS84 ellipsoid (degrees)."""

    lat: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False, strict=True)]
    lon: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False, strict=True)]


class FrameIn(StrictModel):
    """The chart frame: Fossen's NED plane at ``origin`` (x north, y east, m; psi a heading
    clockwise from north), by pyproj's azimuthal equidistant projection."""

    origin: LatLon

    def frame(self) -> Frame:
        return Frame(self.origin.lat, self.origin.lon)


def localise(frame: FrameIn | None, lat: float, lon: float, where: str) -> tuple[float, float]:
    """(x, y) (m) of a chart position in the frame; ValueError naming ``where`` without a
    frame or beyond MAX_RADIUS from the origin."""
    if frame is None:
        raise ValueError(f"{where}: a position in lat/lon needs a frame (give frame.origin)")
    x, y = frame.frame().to_local([lat], [lon])
    check_radius(float(x[0]), float(y[0]), where)
    return float(x[0]), float(y[0])


def check_radius(x: float, y: float, where: str) -> None:
    """ValueError naming ``where`` if (x, y) is farther than MAX_RADIUS from the origin."""
    r = (x * x + y * y) ** 0.5
    if r > MAX_RADIUS:
        raise ValueError(
            f"{where}: {r / 1000:.6g} km from the frame's origin; at most "
            f"{MAX_RADIUS / 1000:g} km (the projection's stated accuracy)"
        )


Position = Annotated[list[Finite], Field(min_length=2, max_length=3)]
Ring = Annotated[list[Position], Field(min_length=4, max_length=MAX_VERTICES)]


class PolygonGeometry(StrictModel):
    """A GeoJSON Polygon: its exterior ring, then its holes; each ring closed (first
    position = last), positions ``[lon, lat]`` with a frame, ``[x, y]`` (m) without."""

    type: Literal["Polygon"]
    coordinates: Annotated[list[Ring], Field(min_length=1, max_length=1000)]

    def polygons(self) -> list[list[list[list[float]]]]:
        return [self.coordinates]


class MultiPolygonGeometry(StrictModel):
    """A GeoJSON MultiPolygon: a list of Polygons' coordinates."""

    type: Literal["MultiPolygon"]
    coordinates: Annotated[
        list[Annotated[list[Ring], Field(min_length=1, max_length=1000)]],
        Field(min_length=1, max_length=1000),
    ]

    def polygons(self) -> list[list[list[list[float]]]]:
        return list(self.coordinates)


Geometry = Annotated[PolygonGeometry | MultiPolygonGeometry, Field(discriminator="type")]


class ZoneIn(StrictModel):
    """A static zone to keep out of: a pier, a breakwater, land, an exclusion area."""

    name: Annotated[str, Field(min_length=1, max_length=64)] | None = Field(
        default=None, description="defaults to zone1, zone2, ... in list order"
    )
    geometry: Geometry = Field(description="a GeoJSON Polygon or MultiPolygon (holes allowed)")
    clearance: Positive = Field(
        description="the distance the vehicle's reference point keeps from the zone (m)"
    )


class RegionIn(StrictModel):
    """The operating region: the whole plan stays inside, ``margin`` from its boundary."""

    geometry: Geometry = Field(description="a GeoJSON Polygon or MultiPolygon")
    margin: NonNegative = Field(default=0.0, description="distance kept from the boundary (m)")
